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
        '.venv', '.build', '.git', 'build', 'install', 'log', 'out', '.numba_cache', '__pycache__', '*.egg-info',
        'bags', '.pytest_cache', '.ruff_cache', '.hypothesis'))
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
    viewer = Path(prefix) / 'lib' / 'particle_sim' / 'viewer'  # `ros2 run particle_sim viewer`
    result = subprocess.run(['sh', '-c', f'. install/setup.sh && {viewer} --help'], cwd=workspace, env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.startswith('usage: ros2 run particle_sim viewer'), result


# Every key package.xml may name: the ROS packages of the Jazzy distribution file, and the keys of rosdistro's
# rosdep/python.yaml and base.yaml that exist for this project's Python dependencies (August 2026).
ROS_PACKAGES = {'rclpy', 'rcl_interfaces', 'std_msgs', 'geometry_msgs', 'visualization_msgs', 'diagnostic_msgs',
                'builtin_interfaces', 'sensor_msgs', 'std_srvs', 'rosgraph_msgs', 'ament_index_python', 'ros2launch',
                'launch_ros', 'simulation_interfaces'}
ROSDEP_INDEX = {'python3-numpy', 'python3-numba', 'python3-yaml', 'python3-matplotlib', 'python3-pil',
                'python3-imageio', 'python3-tqdm', 'python3-websockets', 'python3-hypothesis', 'python3-pytest',
                'python3-rosbags-pip', 'mcap-ros2-support'}
# Imports with no rosdep key: requirements-pip.txt names them, by their PyPI name.
PIP_ONLY = {'mcap': 'mcap', 'zstandard': 'zstandard', 'lz4': 'lz4', 'imageio_ffmpeg': 'imageio-ffmpeg',
            'foxglove': 'foxglove-sdk', 'distributed': 'distributed', 'viser': 'viser'}
# Imports whose rosdep key is not the module's own name.
# llvmlite is numba's own dependency (numba imports it): the python3-numba key brings it.
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'numba': 'python3-numba', 'llvmlite': 'python3-numba', 'yaml': 'python3-yaml',
               'matplotlib': 'python3-matplotlib', 'rosbags': 'python3-rosbags-pip', 'pytest': 'python3-pytest',
               'hypothesis': 'python3-hypothesis', 'mcap_ros2': 'mcap-ros2-support', 'launch': 'ros2launch',
               'websockets': 'python3-websockets', 'PIL': 'python3-pil', 'tqdm': 'python3-tqdm',
               **{module: f'pip:{name}' for module, name in PIP_ONLY.items()}}


def imported_keys(folder: Path) -> set:
    """The rosdep keys of every third-party module imported under ``folder``."""
    import ast

    ours = {'particle_sim', 'support'} | {p.stem for folder in ('test', 'tools') for p in (ROOT / folder).glob('*.py')}
    keys = set()
    for path in folder.rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top not in sys.stdlib_module_names and top not in ours:
                    keys.add(ROSDEP_KEYS.get(top, top))
    return keys


def test_package_xml_declares_every_import_as_a_rosdep_key():
    import xml.etree.ElementTree as ElementTree

    manifest = ElementTree.parse(ROOT / 'package.xml').getroot()
    declared = {tag: {e.text for e in manifest.findall(tag)} for tag in ('depend', 'exec_depend', 'test_depend')}
    runtime = declared['depend'] | declared['exec_depend']
    pip = {f'pip:{line.split(">")[0].split("=")[0].strip()}' for line in
           (ROOT / 'requirements-pip.txt').read_text().splitlines() if line.strip() and not line.startswith('#')}
    missing_runtime = (imported_keys(ROOT / 'particle_sim') | imported_keys(ROOT / 'launch')) - runtime - pip
    assert not missing_runtime, sorted(missing_runtime)
    missing_test = imported_keys(ROOT / 'test') - runtime - declared['test_depend'] - pip
    assert not missing_test, sorted(missing_test)
    assert manifest.find('license').text == 'Apache-2.0'
    assert 'Apache License' in (ROOT / 'LICENSE').read_text() and 'Version 2.0' in (ROOT / 'LICENSE').read_text()


def test_the_package_imports_from_the_parent_folder_of_a_clone_named_particle_sim(tmp_path):
    """A user runs the README snippet next to the clone: the clone's folder must not shadow the package."""
    (tmp_path / 'particle_sim').symlink_to(ROOT)
    result = subprocess.run([sys.executable, '-c', 'from particle_sim import Scene, World; print(World)'],
                            cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


def test_every_package_xml_key_resolves_in_the_rosdep_index():
    """`rosdep install --from-paths src` stops at the first key it does not know."""
    import xml.etree.ElementTree as ElementTree

    manifest = ElementTree.parse(ROOT / 'package.xml').getroot()
    keys = {e.text for tag in ('depend', 'exec_depend', 'build_depend', 'test_depend') for e in manifest.findall(tag)}
    unknown = keys - ROS_PACKAGES - ROSDEP_INDEX
    assert not unknown, sorted(unknown)


def test_the_pip_only_requirements_are_install_requires_too():
    import re

    listed = {re.split(r'[<>=]', line)[0].strip() for line in (ROOT / 'requirements-pip.txt').read_text().splitlines()
              if line.strip() and not line.startswith('#')}
    setup_text = (ROOT / 'setup.py').read_text()
    assert listed == set(PIP_ONLY.values())
    assert all(f"'{name}" in setup_text for name in listed), listed
