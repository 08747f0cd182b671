"""Numba's cache goes somewhere writable when the package folder is not."""
import os

import pytest

from particle_sim.core import jit


def test_cache_moves_to_the_user_cache_when_the_package_is_read_only(monkeypatch, tmp_path):
    package_dir = os.path.dirname(jit.__file__)
    real_access = os.access
    monkeypatch.setattr(os, 'access', lambda path, mode: False if str(path) == package_dir else real_access(path, mode))
    monkeypatch.delenv('NUMBA_CACHE_DIR', raising=False)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    chosen = jit._choose_cache_dir()
    assert chosen == str(tmp_path / 'particle_sim' / 'numba')
    assert os.environ['NUMBA_CACHE_DIR'] == chosen and os.path.isdir(chosen)


def test_without_a_setting_the_cache_is_per_user(monkeypatch, tmp_path):
    monkeypatch.delenv('NUMBA_CACHE_DIR', raising=False)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert jit._choose_cache_dir() == str(tmp_path / 'particle_sim' / 'numba')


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
