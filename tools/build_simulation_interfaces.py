"""Generate the simulation_interfaces package (ROS Jazzy's 1.5.1, kept in third_party/) on a machine whose ROS
comes from PyPI wheels, where it is not on PyPI: colcon + CMake + the rosidl generators of the wheels in
requirements-interfaces.txt, into .build/simulation_interfaces. Then `. .build/simulation_interfaces/install/setup.sh`
makes it importable and the simulator serves its services. On a ROS install use the released package instead
(`apt install ros-jazzy-simulation-interfaces`).

The wheels were built in a manylinux image: the CMake exports of their Python type support name that image's
Python and numpy headers (/opt/python/cp311-cp311/...), and CMake refuses paths that do not exist. The exports
in this environment are pointed at this interpreter's headers first (the only files changed outside .build).
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / 'third_party' / 'simulation_interfaces'
WORKSPACE = ROOT / '.build' / 'simulation_interfaces'
BUILD_PYTHON_INCLUDE = re.compile(r'/opt/python/cp3\d+-cp3\d+/include/python3\.\d+')
BUILD_NUMPY_INCLUDE = re.compile(r'/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/_core/include')


def point_exports_here(prefix: Path) -> int:
    """Rewrite the wheels' CMake exports to name this interpreter's Python and numpy headers; how many changed."""
    import numpy

    python_include, numpy_include = sysconfig.get_paths()['include'], numpy.get_include()
    if not (Path(python_include) / 'Python.h').is_file():
        raise SystemExit(f'error: no Python.h in {python_include}: install the headers (Debian: apt install '
                         f'python3-dev)')
    changed = 0
    for export in (prefix / 'share').glob('*/cmake/*Export.cmake'):
        text = export.read_text()
        fixed = BUILD_NUMPY_INCLUDE.sub(numpy_include, BUILD_PYTHON_INCLUDE.sub(python_include, text))
        if fixed != text:
            export.write_text(fixed)
            changed += 1
    return changed


def build(prefix: Path) -> Path:
    """colcon build of third_party/simulation_interfaces in .build; the install folder."""
    for tool in ('cmake', 'make', 'c++'):
        if shutil.which(tool) is None:
            raise SystemExit(f'error: {tool} not found (Debian: apt install cmake build-essential)')
    source = WORKSPACE / 'src' / 'simulation_interfaces'
    shutil.rmtree(source, ignore_errors=True)
    shutil.copytree(SOURCE, source)
    env = dict(os.environ, PATH=f'{prefix / "bin"}:{os.environ["PATH"]}', AMENT_PREFIX_PATH=str(prefix),
               CMAKE_PREFIX_PATH=str(prefix))
    command = [str(prefix / 'bin' / 'colcon'), 'build', '--cmake-args', f'-DPython3_EXECUTABLE={sys.executable}',
               '-DBUILD_TESTING=OFF']
    print(f'build_simulation_interfaces: {" ".join(command)} in {WORKSPACE} (about 2 min on 2 cores)', flush=True)
    result = subprocess.run(command, cwd=WORKSPACE, env=env)
    if result.returncode:
        raise SystemExit(f'error: colcon build failed ({result.returncode}); its log: {WORKSPACE / "log" / "latest"}')
    return WORKSPACE / 'install'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='build_simulation_interfaces', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.parse_args(argv)
    prefix = Path(sys.prefix)
    changed = point_exports_here(prefix)
    print(f'build_simulation_interfaces: {changed} CMake exports now name this Python\'s headers')
    install = build(prefix)
    print(f'build_simulation_interfaces: done; `. {install / "setup.sh"}` makes it importable')
    return 0


if __name__ == '__main__':
    sys.exit(main())
