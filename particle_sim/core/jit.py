"""Numba flags in one place, and a writable cache when the package folder is read-only."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _choose_cache_dir() -> str | None:
    """NUMBA_CACHE_DIR as set, else None when the package folder is writable, else a user cache."""
    if os.environ.get('NUMBA_CACHE_DIR'):
        return os.environ['NUMBA_CACHE_DIR']
    package_dir = Path(__file__).resolve().parent
    if os.access(package_dir, os.W_OK):
        return None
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

from numba import njit  # noqa: E402  (NUMBA_CACHE_DIR must be set before numba is imported)

KERNELS = []


def kernel(function):
    """Compile a serial kernel with the project's flags (cached, no fastmath: results stay exact)."""
    dispatcher = njit(cache=True, fastmath=False, nogil=True, error_model='numpy')(function)
    KERNELS.append(dispatcher)
    return dispatcher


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
