"""ament_python package: the core (numpy + numba) and the ROS 2 nodes of particle_sim."""
import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'particle_sim'


def config_files():
    """Every file under config/, installed under share/particle_sim/ with its folder kept."""
    pairs = {}
    for path in glob('config/**/*', recursive=True):
        if os.path.isfile(path):
            pairs.setdefault(os.path.join('share', PACKAGE, os.path.dirname(path)), []).append(path)
    return sorted(pairs.items())


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/launch', sorted(glob('launch/*.launch.py'))),
        *config_files(),
    ],
    # Only non-ROS dependencies: rclpy and the messages come from the ROS install
    # (or from requirements-ros.txt on a machine without ROS).
    # mcap writes the bags (zstandard, lz4: its chunk compressions); rosbags reads them.
    # imageio-ffmpeg: the ffmpeg binary for `render --video x.mp4`; foxglove-sdk: the live view;
    # distributed, tqdm: the sweep's runs on Dask and its progress bar; viser: the viewer's page (its client bundled);
    # websockets: the DevTools client of bench.browser (headless Chromium).
    # numba is bounded: the kernels' design (inlined helpers, no per-call reference counting) was measured on
    # 0.60-0.68; constraints.txt pins what `make` installs.
    install_requires=['numpy', 'numba>=0.60,<0.69', 'pyyaml', 'rosbags>=0.10.11', 'mcap>=1.2', 'zstandard', 'lz4',
                      'matplotlib>=3.9', 'imageio-ffmpeg', 'foxglove-sdk', 'distributed', 'tqdm', 'viser>=1.1,<2',
                      'websockets'],
    zip_safe=True,
    maintainer='particle_sim maintainers',
    maintainer_email='maintainers@particle-sim.dev',
    description='Exact event-driven 3D particle simulator for ROS 2',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'simulator = particle_sim.ros.simulator:main',
            'controller = particle_sim.ros.controller:main',
            'recorder = particle_sim.ros.recorder:main',
            'render = particle_sim.render:main',
            'param = particle_sim.ros.param:main',
            'reindex = particle_sim.bag:main',
            'play = particle_sim.ros.player:main',
            'sweep = particle_sim.sweep:main',
            'viewer = particle_sim.ros.viewer:main',
        ],
    },
)
