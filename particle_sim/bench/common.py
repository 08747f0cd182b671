"""Seeded scenes shared by benchmarks, the report and the tests, the one-thread / all-threads measurement, and a
free port for the servers they start."""
import socket
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from ..core import Scene, World
from ..core.jit import use_threads

Measured = TypeVar('Measured')


def on_one_thread_and_all(measure: Callable[[], Measured], threads: int = 0) -> tuple[Measured, Measured]:
    """``measure()`` on one thread, then on ``threads`` (0: all cores): the "1 / all" pairs the benchmarks print."""
    use_threads(1)
    one = measure()
    use_threads(threads)
    return one, measure()


def gas_box_side(n: int, packing: float, radius: float) -> float:
    """Side of the cube that holds n spheres of ``radius`` at packing fraction ``packing``."""
    return float((n * 4.0 / 3.0 * np.pi * radius ** 3 / packing) ** (1.0 / 3.0))


def gas_world(n: int, packing: float, engine: str = 'fast', mode: str = 'wrap', radius: float = 0.05,
              seed: int = 0, rate: float = 30.0, discrete_ticks: int = 1, budget: int = 10**9,
              neighbours: str = 'auto') -> World:
    """A hard-sphere gas on a shuffled lattice in a box, Gaussian velocities with zero total momentum."""
    side = gas_box_side(n, packing, radius)
    per_axis = int(np.ceil(n ** (1.0 / 3.0)))
    g = (np.arange(per_axis) + 0.5) * side / per_axis
    lattice = np.stack(np.meshgrid(g, g, g, indexing='ij'), axis=-1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    positions = lattice[rng.permutation(len(lattice))[:n]]
    velocities = rng.standard_normal((n, 3))
    velocities -= velocities.mean(axis=0)
    scene = Scene.from_dict({
        'rate': rate, 'seed': seed, 'particles': {'radius': radius, 'max_count': n},
        'effects': {'collisions': {'engine': engine, 'discrete_ticks': discrete_ticks,
                                   'max_events_per_frame': budget, 'neighbours': neighbours},
                    'bounds': {'min': [0.0, 0.0, 0.0], 'max': [side] * 3, 'mode': mode}}})
    world = World(scene)
    world.add_particles(positions, velocities)
    return world


def versions() -> str:
    """Python, numpy and numba versions, for the headers of measured pages (figures depend on all three)."""
    import platform

    import numba

    return f'Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}'


def kinetic_energy(world: World) -> float:
    return float(0.5 * (world.masses * (world.velocities ** 2).sum(axis=1)).sum())


def free_port() -> int:
    """A TCP port of this machine that nothing listens on now, the kernel's choice, for a server a benchmark or
    a test starts: on a fixed one a server the user runs, or another run's, could answer instead."""
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]
