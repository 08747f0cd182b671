"""The `ros2 run` path: colcon build in a temporary workspace, then what `ros2 run` does."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


@pytest.mark.slow
def test_colcon_build_installs_an_ament_python_package_that_ros2_run_finds(tmp_path):
    workspace = tmp_path / 'ws'
    source = workspace / 'src' / 'particle_sim'
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', 'out', '.numba_cache', '__pycache__', '*.egg-info', 'bags',
        '.pytest_cache', '.ruff_cache', '.hypothesis'))
    env = dict(os.environ, PATH=f'{BIN}:{os.environ["PATH"]}')
    listed = subprocess.run([str(BIN / 'colcon'), 'list'], cwd=workspace, env=env, capture_output=True, text=True,
                            check=True).stdout
    assert listed.split() == ['particle_sim', 'src/particle_sim', '(ros.ament_python)'], listed
    build = subprocess.run([str(BIN / 'colcon'), 'build'], cwd=workspace,
                           env=env, capture_output=True, text=True)
    assert build.returncode == 0, build.stdout + build.stderr
    script = (
        '. install/setup.sh && python -c "from ament_index_python.packages import get_package_prefix, '
        'get_package_share_directory as share; print(get_package_prefix(\'particle_sim\')); '
        'print(share(\'particle_sim\'))"')
    prefix, share = subprocess.run(['sh', '-c', script], cwd=workspace, env=env, capture_output=True, text=True,
                                   check=True).stdout.split()
    executable = Path(prefix) / 'lib' / 'particle_sim' / 'simulator'
    assert executable.is_file()
    result = subprocess.run(['sh', '-c', f'. install/setup.sh && {executable} --help'], cwd=workspace, env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.startswith('usage: ros2 run particle_sim simulator'), result
    for name in ('fountain', 'curve_flow', 'gas', 'orbit'):
        assert (Path(share) / 'config' / 'scenes' / f'{name}.yaml').is_file()
        assert (Path(share) / 'config' / 'schedules' / f'{name}.yaml').is_file()
    assert (Path(share) / 'package.xml').is_file()
    assert (Path(share) / 'launch' / 'demo.launch.py').read_text() == (ROOT / 'launch' / 'demo.launch.py').read_text()
    param = Path(prefix) / 'lib' / 'particle_sim' / 'param'
    result = subprocess.run(['sh', '-c', f'. install/setup.sh && {param} --help'], cwd=workspace, env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and 'ros2 run particle_sim param set /simulator k 5' in result.stdout, result
