"""MarkerArray build + publish per frame, object path against numpy CDR bytes (rclpy, Fast DDS).

    python -m particle_sim.bench.messages
"""
import time

import numpy as np
import rclpy
from visualization_msgs.msg import MarkerArray

from ..core import Scene, World
from ..ros.markers import describe, to_cdr, to_message
from ..ros.memory import keep_freed_memory
from ..ros.simulator import PARTICLES_QOS


def median_ms(function, repeat: int) -> float:
    samples = []
    for _ in range(repeat):
        started = time.perf_counter()
        function()
        samples.append(time.perf_counter() - started)
    return 1e3 * float(np.median(samples))


def lattice_world(n: int) -> World:
    world = World(Scene.from_dict({'particles': {'max_count': n}}))
    per_axis = int(np.ceil(n ** (1 / 3)))
    g = np.arange(per_axis) * 0.2
    positions = np.stack(np.meshgrid(g, g, g, indexing='ij'), -1).reshape(-1, 3)[:n]
    world.add_particles(positions, np.random.default_rng(0).normal(size=(n, 3)))
    return world


def main():
    keep_freed_memory()  # as the simulator node does
    rclpy.init()
    node = rclpy.create_node('bench_messages')
    publisher = node.create_publisher(MarkerArray, 'bench_particles', PARTICLES_QOS)
    print('| N | objects: build + publish ms | bytes: build + publish ms | speed-up |')
    print('|---|---|---|---|')
    worlds = {n: lattice_world(n) for n in (1_000, 10_000, 100_000)}
    # All byte-path timings first: the object path leaves millions of objects for the allocator to recycle.
    fast = {n: median_ms(lambda w=w: publisher.publish(to_cdr(describe(w), 'world', 0, 0)), 30)
            for n, w in worlds.items()}
    for n, world in worlds.items():
        slow = median_ms(lambda w=world: publisher.publish(to_message(describe(w), 'world', 0, 0)),
                         3 if n > 10_000 else 10)
        print(f'| {n} | {slow:.2f} | {fast[n]:.2f} | {slow / fast[n]:.0f}x |')
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
