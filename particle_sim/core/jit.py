"""Numba flags in one place, and a writable cache when the package folder is read-only."""
from __future__ import annotations

import hashlib
import operator
import os
import sys
import tempfile
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

KERNEL_MARKS = (b'@kernel', b'@helper', b'@parallel_kernel')


def source_digest(folder: Path) -> str:
    """A digest of every .py file under ``folder`` that defines kernels or helpers (all of the core, colors.py,
    the cloud's writer): numba keys a cached kernel by its own file alone, so a kernel that inlines a helper of
    another file (the engines inline contact.py's responses, the cloud inlines the speed colours) would load
    stale code after that file changed; a cache folder per digest cannot."""
    digest = hashlib.sha1()
    for path in sorted(folder.rglob('*.py')):
        text = path.read_bytes()
        if any(mark in text for mark in KERNEL_MARKS) or path.parent.name == 'core':
            digest.update(path.relative_to(folder).as_posix().encode())
            digest.update(text)
    return digest.hexdigest()[:12]


SOURCE_DIGEST = source_digest(Path(__file__).resolve().parents[1])


def _choose_cache_dir() -> str | None:
    """NUMBA_CACHE_DIR as set, else a per-user cache ($XDG_CACHE_HOME or ~/.cache, /particle_sim/numba/ and the
    digest of the core's sources), which make, the scripts and the API share; else (no writable home) the
    temporary folder; else None, numba's own choice beside the package."""
    if os.environ.get('NUMBA_CACHE_DIR'):
        return os.environ['NUMBA_CACHE_DIR']
    home_cache = Path(os.environ.get('XDG_CACHE_HOME', Path.home() / '.cache'))
    for base in (home_cache, Path(tempfile.gettempdir())):
        candidate = base / 'particle_sim' / 'numba' / SOURCE_DIGEST
        try:
            candidate.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(candidate, os.W_OK):
            os.environ['NUMBA_CACHE_DIR'] = str(candidate)
            return str(candidate)
    return None


CACHE_DIR = _choose_cache_dir()

# NUMBA_CACHE_DIR must be set before numba is imported; prange is re-exported for the parallel kernels, and
# get_num_threads for their callers (read inside a kernel, it would keep the kernel out of the cache).
from llvmlite import ir  # noqa: E402
from numba import config, get_num_threads, njit, prange, set_num_threads  # noqa: E402, F401
from numba import types as numba_types  # noqa: E402
from numba._dispatcher import compute_fingerprint  # noqa: E402
from numba.core import cgutils  # noqa: E402
from numba.extending import intrinsic  # noqa: E402

KERNELS: list = []  # every compiled dispatcher, for the compile counts


def kernel(function: Callable) -> Any:
    """Compile a serial kernel with the project's flags (cached, no fastmath: results stay exact)."""
    dispatcher = njit(cache=True, fastmath=False, nogil=True, error_model='numpy')(function)
    KERNELS.append(dispatcher)
    return dispatcher


class DirectCall:
    """A kernel called once per frame with the same NamedTuples of arrays, straight into the compiled code numba
    chose for them. At each call numba's dispatcher types every array inside each NamedTuple afresh: 6 of the 8-14
    us a call of the cell engine with 40 arrays in its state. A NamedTuple cannot change, nor can the types of its
    arrays, so the NamedTuples are compared by identity (held, so that no other object takes their id) and the
    other arguments by numba's own fingerprint of their types; numba compiles a new version for new types (exact
    matches only), so with a single version that version is the one the first call ran. Holding them keeps the
    last caller's state alive until a call with others (one world's state per kernel, freed by the next world)."""

    def __init__(self, dispatcher: Any) -> None:
        self.dispatcher = dispatcher
        self.entry: Any = None  # the compiled code's entry point, or None: through the dispatcher
        self.plain: Callable = tuple  # takes the arguments that are not NamedTuples out of the arguments
        self.nested: Callable = tuple  # and the NamedTuples
        self.plain_print = b''  # numba's fingerprint of the former
        self.tuples: tuple = ()  # and the latter, when the entry point was taken

    def __call__(self, *args: Any) -> Any:
        if (self.entry is not None and compute_fingerprint(self.plain(args)) == self.plain_print
                and all(map(operator.is_, self.nested(args), self.tuples))):
            return self.entry(*args)
        result = self.dispatcher(*args)
        versions = list(self.dispatcher.overloads.values())
        nested = [k for k, arg in enumerate(args) if isinstance(arg, tuple)]
        plain = [k for k in range(len(args)) if k not in nested]
        # Two of each at least: an itemgetter of one index returns that argument, not a tuple of it.
        self.entry = versions[0].entry_point if len(versions) == 1 and len(nested) > 1 and len(plain) > 1 else None
        if self.entry is not None:
            self.plain, self.nested = operator.itemgetter(*plain), operator.itemgetter(*nested)
            self.plain_print, self.tuples = compute_fingerprint(self.plain(args)), self.nested(args)
        return result


# Below this many rows the parallel kernels run serially: waking the thread pool costs more than the work.
# Measured on two cores: the gravity kick of 1 000 rows 7 us serial, 8 on both; of 5 000, 31 against 23; the
# fountain_large scene settled at 5 000 / 10 000 / 20 000 / 30 000 alive, alternating in one process with the
# threshold then (50 000): frames 5.8 / 10.0 / 16.0 / 23.5 ms against 7.1 / 13.3 / 25.4 / 37.3; from 1 000
# rows the 1 500-particle curve_flow's frames took 0.87 ms against 0.75. PARTICLE_SIM_PARALLEL_FROM changes
# it (0: always parallel, as the thread tests do).
PARALLEL_FROM = int(os.environ.get('PARTICLE_SIM_PARALLEL_FROM', 5_000))


class ParallelKernel:
    """A kernel compiled twice, with ``prange`` loops on all cores and serially; a call takes the parallel
    one for at least PARALLEL_FROM rows (the first argument's length). Only for loops where each iteration
    writes its own rows, so both give the same result, whatever the thread count."""

    def __init__(self, function: Callable) -> None:
        # numba names a cache entry after the function's qualified name, whatever the flags: compiled from the
        # same function, the second version would load the first one's machine code from the cache. Each gets a
        # name of its own (new to caches written before, where the plain name may hold either version).
        self.parallel = njit(parallel=True, cache=True, fastmath=False, nogil=True,
                             error_model='numpy')(self._renamed(function, 'parallel'))
        self.serial = njit(cache=True, fastmath=False, nogil=True,
                           error_model='numpy')(self._renamed(function, 'serial'))
        KERNELS.extend([self.parallel, self.serial])
        self.__name__, self.__doc__ = function.__name__, function.__doc__

    @staticmethod
    def _renamed(function, suffix: str):
        """The same function under the qualified name ``<name>_<suffix>``."""
        renamed = types.FunctionType(function.__code__, function.__globals__, function.__name__,
                                     function.__defaults__, function.__closure__)
        renamed.__qualname__ = f'{function.__qualname__}_{suffix}'
        return renamed

    def __call__(self, *args):
        rows = args[0].shape[0]
        return (self.parallel if rows >= PARALLEL_FROM else self.serial)(*args)


parallel_kernel = ParallelKernel  # the decorator


def use_threads(threads: int) -> int:
    """Run the parallel kernels on ``threads`` cores (0: all); returns how many. Results do not depend on it."""
    # NUMBA_NUM_THREADS is set on numba's config at import, from the machine.
    cores = int(config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    count = cores if threads <= 0 else min(threads, cores)
    set_num_threads(count)
    return count


def helper(function: Callable) -> Any:
    """A small kernel inlined into its callers (no call overhead, no reference counting per call)."""
    return njit(cache=True, fastmath=False, nogil=True, error_model='numpy', inline='always')(function)


@helper
def hold(a: Any, b: Any, c: Any, d: Any) -> None:
    """Nothing, on four arrays: called last in a helper that uses an array only in some branches, it makes the
    arrays' last use unconditional, so numba's pass that prunes reference counts removes the helper's. Without it
    numba 0.68 keeps an increment and a decrement per array and call (measured: 35-45 ns a call of a helper that
    does almost nothing, against 2-4 ns)."""
    return None


@intrinsic
def _prefetch_row(typingctx: Any, array: Any, row: Any) -> Any:
    """Ask the CPU to bring the cache line of ``array[row, 0...]`` in, without waiting for it (LLVM's prefetch:
    a read, kept in every level): a row the event loop will read soon arrives while it works on the present one."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        array_type = signature.args[0]
        rows = context.make_array(array_type)(context, builder, args[0])
        index = ([context.cast(builder, args[1], signature.args[1], numba_types.intp)]
                 + [context.get_constant(numba_types.intp, 0)] * (array_type.ndim - 1))
        pointer = builder.bitcast(cgutils.get_item_pointer(context, builder, array_type, rows, index),
                                  ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        prefetch = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [pointer.type, i32, i32, i32]), 'llvm.prefetch.p0i8')
        builder.call(prefetch, [pointer, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()
    return numba_types.void(array, row), codegen


prefetch_row: Any = _prefetch_row  # called as prefetch_row(array, row) in kernels (numba supplies typingctx)


def compile_counts() -> tuple[int, int]:
    """(kernels compiled in this process, kernels loaded from the cache) so far."""
    misses = sum(sum(k.stats.cache_misses.values()) for k in KERNELS)
    hits = sum(sum(k.stats.cache_hits.values()) for k in KERNELS)
    return misses, hits


def cache_location() -> str:
    return CACHE_DIR or str(Path(__file__).resolve().parent / '__pycache__')


COMPILE_SECONDS = 0.1  # no kernel compiles faster: a block that took less compiled nothing
_MISSES = [-1]  # kernels compiled in this process when last counted (-1: not yet)


class CompileNotice:
    """Writes one line on stderr when kernels compiled inside the ``with`` block, so a first run's pause is
    explained (numba compiles each kernel once; later runs load it from the cache). Only a block that took
    COMPILE_SECONDS or more reads the compile counts (about 1 us a kernel: too much for every frame); it also
    counts kernels compiled outside any block since the last count."""

    def __enter__(self):
        if _MISSES[0] < 0:
            _MISSES[0] = compile_counts()[0]
        self.started = time.perf_counter()
        return self

    def __exit__(self, *exc):
        if time.perf_counter() - self.started < COMPILE_SECONDS:
            return
        misses = compile_counts()[0]
        compiled, _MISSES[0] = misses - _MISSES[0], misses
        if compiled:
            sys.stderr.write(f'particle_sim: compiled {compiled} numba kernels in '
                             f'{time.perf_counter() - self.started:.1f} s (once: later runs load them from '
                             f'{cache_location()})\n')
