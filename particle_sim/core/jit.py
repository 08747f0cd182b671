"""Numba flags in one place, and a writable cache when the package folder is read-only."""
from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path


def _choose_cache_dir() -> str | None:
    """NUMBA_CACHE_DIR as set, else a per-user cache ($XDG_CACHE_HOME or ~/.cache, /particle_sim/numba), so
    every script of the user shares one compiled copy; else (no writable home) the temporary folder; else
    None, numba's own choice beside the package."""
    if os.environ.get('NUMBA_CACHE_DIR'):
        return os.environ['NUMBA_CACHE_DIR']
    home_cache = Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache'))
    for base in (home_cache, Path(tempfile.gettempdir())):
        candidate = base / 'particle_sim' / 'numba'
        try:
            candidate.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(candidate, os.W_OK):
            os.environ['NUMBA_CACHE_DIR'] = str(candidate)
            return str(candidate)
    return None


CACHE_DIR = _choose_cache_dir()

# NUMBA_CACHE_DIR must be set before numba is imported; prange is re-exported for the parallel kernels.
from numba import config, njit, prange, set_num_threads  # noqa: E402, F401

KERNELS = []


def kernel(function):
    """Compile a serial kernel with the project's flags (cached, no fastmath: results stay exact)."""
    dispatcher = njit(cache=True, fastmath=False, nogil=True, error_model='numpy')(function)
    KERNELS.append(dispatcher)
    return dispatcher


def parallel_kernel(function):
    """A kernel whose ``prange`` loop runs on all cores; only for loops where each iteration writes its own
    rows, so the result does not depend on the number of threads."""
    dispatcher = njit(cache=True, fastmath=False, nogil=True, error_model='numpy', parallel=True)(function)
    KERNELS.append(dispatcher)
    return dispatcher


def use_threads(threads: int) -> int:
    """Run the parallel kernels on ``threads`` cores (0: all); returns how many. Results do not depend on it."""
    count = config.NUMBA_NUM_THREADS if threads <= 0 else min(threads, config.NUMBA_NUM_THREADS)
    set_num_threads(count)
    return count


def helper(function):
    """A small kernel inlined into its callers (no call overhead, no reference counting per call)."""
    return njit(cache=True, fastmath=False, nogil=True, error_model='numpy', inline='always')(function)


def compile_counts() -> tuple[int, int]:
    """(kernels compiled in this process, kernels loaded from the cache) so far."""
    misses = sum(sum(k.stats.cache_misses.values()) for k in KERNELS)
    hits = sum(sum(k.stats.cache_hits.values()) for k in KERNELS)
    return misses, hits


def cache_location() -> str:
    return CACHE_DIR or str(Path(__file__).resolve().parent / '__pycache__')



class CompileNotice:
    """Writes one line on stderr when kernels compiled inside the ``with`` block, so a first run's pause is
    explained (numba compiles each kernel once; later runs load it from the cache)."""

    def __enter__(self):
        self.misses, self.started = compile_counts()[0], time.perf_counter()
        return self

    def __exit__(self, *exc):
        compiled = compile_counts()[0] - self.misses
        if compiled:
            sys.stderr.write(f'particle_sim: compiled {compiled} numba kernels in '
                             f'{time.perf_counter() - self.started:.1f} s (once: later runs load them from '
                             f'{cache_location()})\n')
