"""Per-frame cost of the kicks: field (200-point curve), gravity and the generator, on one thread and on all.

    python -m particle_sim.bench.kicks
"""

import numpy as np

from ..core import Scene, World
from ..core.jit import PARALLEL_FROM, use_threads
from .common import on_one_thread_and_all


def kick_world(n: int) -> World:
    t = np.linspace(0.0, 4.0 * np.pi, 200)
    curve = np.stack([3.0 * np.cos(t), 3.0 * np.sin(t), t / 2.0 - np.pi], axis=1).tolist()
    scene = Scene.from_dict({
        'rate': 30.0, 'particles': {'radius': 0.001, 'max_count': n + 10000},
        'obstacle': {'center': [0, 0, 0], 'radius': 0.5},
        'effects': {'field': {'curve': curve, 'influence': 0.8, 'blend': 0.2, 'speed': 1.0},
                    'gravity': {'k': 1.0}, 'generator': {'center': [0, 4.5, 0], 'radius': 0.3, 'rate': 300.0}}})
    world = World(scene)
    per_axis = int(np.ceil(n ** (1.0 / 3.0)))
    g = np.linspace(-4.0, 4.0, per_axis)
    positions = np.stack(np.meshgrid(g, g, g, indexing='ij'), axis=-1).reshape(-1, 3)[:n]
    positions = positions[np.linalg.norm(positions, axis=1) > 0.6]
    world.add_particles(positions, np.zeros_like(positions))
    return world


def kick_times(world: World) -> np.ndarray:
    """Median ms per frame of the field, gravity and generator over 10 frames."""
    samples = []
    for _ in range(10):
        world.step(1)
        samples.append([world.stats[f'time.{k}'] for k in ('field', 'gravity', 'generator')])
    return 1e3 * np.median(samples, axis=0)


def main():
    cores = use_threads(0)
    print('(N: a lattice of whole rows filling the box, less the sites inside the obstacle: 10 102, 99 939, ...;')
    print(f'"1 / {cores}": one thread / {cores} threads on the same world; parallel kernels from {PARALLEL_FROM} rows)')
    print('| N | field ms | gravity ms | generator ms | kicks total ms |')
    print('|---|---|---|---|---|')
    for n in (10_000, 100_000, 1_000_000):
        world = kick_world(n)
        world.step(1)
        one, every = on_one_thread_and_all(lambda world=world: kick_times(world))
        cells = ' | '.join(f'{a:.2f} / {b:.2f}' for a, b in zip(one, every))
        print(f'| {world.count_alive} | {cells} | {one.sum():.2f} / {every.sum():.2f} |', flush=True)


if __name__ == '__main__':
    main()
