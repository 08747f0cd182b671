"""Numba's cache goes somewhere writable when the package folder is not."""
import os
from pathlib import Path

import pytest

from particle_sim.core import jit


def test_cache_moves_to_the_user_cache_when_the_package_is_read_only(monkeypatch, tmp_path):
    package_dir = os.path.dirname(jit.__file__)
    real_access = os.access
    monkeypatch.setattr(os, 'access', lambda path, mode: False if str(path) == package_dir else real_access(path, mode))
    monkeypatch.delenv('NUMBA_CACHE_DIR', raising=False)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    chosen = jit._choose_cache_dir()
    assert chosen == str(tmp_path / 'particle_sim' / 'numba' / jit.SOURCE_DIGEST)
    assert os.environ['NUMBA_CACHE_DIR'] == chosen and os.path.isdir(chosen)


def test_without_a_setting_the_cache_is_per_user(monkeypatch, tmp_path):
    monkeypatch.delenv('NUMBA_CACHE_DIR', raising=False)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert jit._choose_cache_dir() == str(tmp_path / 'particle_sim' / 'numba' / jit.SOURCE_DIGEST)


def test_a_changed_helper_in_another_file_gets_a_cache_of_its_own(tmp_path):
    """numba would load a kernel compiled with the old helper inlined: the cache folder follows the sources."""
    import shutil

    copy = tmp_path / 'particle_sim'
    shutil.copytree(Path(jit.__file__).parents[1], copy, ignore=shutil.ignore_patterns('__pycache__'))
    before = jit.source_digest(copy)
    assert before == jit.SOURCE_DIGEST
    contact = copy / 'core' / 'collisions' / 'contact.py'
    contact.write_text(contact.read_text().replace('SEPARATION_ULPS = 64.0', 'SEPARATION_ULPS = 32.0'))
    changed = jit.source_digest(copy)
    assert changed != before
    colors = copy / 'colors.py'  # a helper outside the core, inlined by the cloud's writer
    colors.write_text(colors.read_text().replace('(0.267004, 0.004874, 0.329415)', '(0.0, 0.0, 0.0)'))
    with_colors = jit.source_digest(copy)
    assert with_colors != changed
    sweep = copy / 'sweep.py'  # no kernel in it: the same cache
    sweep.write_text(sweep.read_text() + '\n')
    assert jit.source_digest(copy) == with_colors


def test_an_explicit_cache_dir_wins(monkeypatch, tmp_path):
    monkeypatch.setenv('NUMBA_CACHE_DIR', str(tmp_path))
    assert jit._choose_cache_dir() == str(tmp_path)


@pytest.mark.slow
def test_a_first_run_says_it_compiles_and_a_second_is_silent(tmp_path):
    import subprocess
    import sys

    script = ("from particle_sim import Scene, World\n"
              "World(Scene.from_dict({'effects': {'gravity': {}}})).step(2)\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    runs = [subprocess.run([sys.executable, '-c', script], env=env, capture_output=True, text=True, timeout=300)
            for _ in range(2)]
    assert 'particle_sim: compiled' in runs[0].stderr and str(tmp_path) in runs[0].stderr, runs[0].stderr
    assert runs[1].stderr == '', runs[1].stderr


@pytest.mark.slow
def test_a_second_run_of_the_parallel_list_engine_loads_every_kernel_from_the_cache(tmp_path):
    """Every kernel a large scene's engine compiles is cached: one that reads a pointer at run time (numba's
    get_num_threads inside a kernel) is compiled again by every process, and a simulator of 100 000 particles then
    spends its first 30-110 s compiling at each start."""
    import subprocess
    import sys

    script = ("from particle_sim.bench.common import gas_world\n"
              "gas_world(400, 0.4, mode='reflect', neighbours='swept', rate=60.0).step(2)\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), PARTICLE_SIM_PARALLEL_FROM='0')  # the parallel builds
    runs = [subprocess.run([sys.executable, '-c', script], env=env, capture_output=True, text=True, timeout=900)
            for _ in range(2)]
    assert 'particle_sim: compiled' in runs[0].stderr, runs[0].stderr
    assert runs[1].stderr == '', runs[1].stderr


@pytest.mark.slow
def test_the_serial_and_parallel_versions_of_a_kernel_keep_their_own_cache_entries(tmp_path):
    """numba names cache entries after the function: without their own names, the version compiled second
    would load the first one's code (the serial kicks then ran on the thread pool, or the parallel ones on one
    core)."""
    import subprocess
    import sys

    script = ("import sys, numpy as np\nfrom particle_sim.core.effects.gravity import gravity_kick\n"
              "pos = np.random.rand(64, 3)\n"
              "first, second = (gravity_kick.serial, gravity_kick.parallel)[::int(sys.argv[1])]\n"
              "first(pos, np.zeros_like(pos), np.zeros(3), 1.0, 0.1, 0.01, 1e6)\n"
              "second(pos, np.zeros_like(pos), np.zeros(3), 1.0, 0.1, 0.01, 1e6)\n"
              "print(second.stats.cache_hits.total(), second.stats.cache_misses.total())\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    for order in ('1', '-1'):
        result = subprocess.run([sys.executable, '-c', script, order], env=env, capture_output=True, text=True,
                                timeout=300, check=True)
        hits, misses = map(int, result.stdout.split())
        assert (hits, misses) == ((0, 1) if order == '1' else (1, 0)), order  # compiled once each, then loaded
    assert sorted(path.name.split('-')[0] for path in tmp_path.rglob('gravity.gravity_kick*.nbi')) == [
        'gravity.gravity_kick_parallel', 'gravity.gravity_kick_serial']


def test_prefetch_row_leaves_every_array_as_it_was_and_takes_any_row_type():
    """A prefetch is a hint: kernels that ask for rows of 1-d and 2-d arrays of several types, by int32 and int64
    rows, compile and compute what they computed without it; the arrays are unchanged."""
    import platform

    import numpy as np

    from particle_sim.core.jit import njit, prefetch_row

    @njit
    def summed(rows, table, flags, order):
        total = 0.0
        for k in range(order.shape[0]):
            prefetch_row(table, order[k])
            prefetch_row(rows, np.int32(order[k]))
            prefetch_row(flags, order[k])
            total += table[order[k], 1] + rows[order[k]] + flags[order[k]]
        return total

    rng = np.random.default_rng(3)
    rows, table = rng.random(50), rng.random((50, 8))
    flags, order = rng.random(50) < 0.5, rng.permutation(50)
    kept = rows.copy(), table.copy(), flags.copy()
    assert summed(rows, table, flags, order) == pytest.approx(table[order, 1].sum() + rows.sum() + flags.sum())
    assert all(np.array_equal(a, b) for a, b in zip((rows, table, flags), kept))
    if platform.machine() in ('x86_64', 'AMD64'):  # the hint reaches the machine code, once per array
        assert next(iter(summed.inspect_asm().values())).count('prefetcht0') >= 3


def test_a_direct_call_skips_numbas_typing_only_for_the_types_it_was_taken_at():
    """Same NamedTuples and argument types: the compiled code straight away, with the kernel's results; new
    NamedTuples go through the dispatcher again; an array of another type is not read as the first one's type
    (numba compiles a version for it), and with two versions every call goes through the dispatcher."""
    from typing import NamedTuple

    import numpy as np

    from particle_sim.core.jit import DirectCall, njit

    class Held(NamedTuple):
        values: np.ndarray

    @njit
    def weighted(first, second, more, scale):
        return (first.values.sum() + second.values.sum() + more.sum()) * scale

    call = DirectCall(weighted)
    first, second = Held(np.arange(3.0)), Held(np.ones(2))
    assert call(first, second, np.ones(4), 2.0) == 18.0
    assert call.entry is not None
    assert call(first, second, np.full(4, 2.0), 3.0) == 39.0  # taken directly: the same types
    assert call(Held(np.ones(3)), second, np.ones(4), 1.0) == 9.0  # a new NamedTuple: the dispatcher, taken again
    assert call.entry is not None and len(weighted.overloads) == 1
    assert call(first, second, np.arange(4), 1.0) == 11.0  # int64: a second version, not float64 bits
    assert call(first, Held(np.arange(2)), np.ones(4), 1.0) == 8.0
    assert len(weighted.overloads) == 3 and call.entry is None
    assert call(first, second, np.ones(4), 0.5) == 4.5
