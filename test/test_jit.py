"""Numba's cache goes somewhere writable when the package folder is not."""
import os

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


def test_an_explicit_cache_dir_wins(monkeypatch, tmp_path):
    monkeypatch.setenv('NUMBA_CACHE_DIR', str(tmp_path))
    assert jit._choose_cache_dir() == str(tmp_path)
