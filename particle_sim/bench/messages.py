"""Messages per frame: MarkerArray objects against numpy CDR bytes, the PointCloud2 bytes (rclpy, Fast DDS),
and the size of a recorded bag with each chunk compression.

    python -m particle_sim.bench.messages
"""
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from ..bag import COMPRESSIONS, BagWriter
from ..core import Scene, World
from ..core.jit import PARALLEL_FROM, use_threads
from ..ros.cloud import cloud_cdr
from ..ros.markers import describe, to_cdr, to_message
from ..ros.memory import keep_freed_memory
from ..ros.qos import PARTICLES_QOS
from .common import on_one_thread_and_all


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
    cloud_publisher = node.create_publisher(PointCloud2, 'bench_particles_cloud', PARTICLES_QOS)
    cores = use_threads(0)
    print(f'(PointCloud2 bytes "1 / {cores}": filled on one thread / on {cores}, from {PARALLEL_FROM} particles)')
    print('| N | MarkerArray objects: build + publish ms | MarkerArray bytes | speed-up | PointCloud2 bytes |')
    print('|---|---|---|---|---|')
    worlds = {n: lattice_world(n) for n in (1_000, 10_000, 100_000)}
    # All byte-path timings first: the object path leaves millions of objects for the allocator to recycle.
    fast = {n: median_ms(lambda w=w: publisher.publish(to_cdr(describe(w), 'world', 0, 0)), 30)
            for n, w in worlds.items()}
    cloud = {n: on_one_thread_and_all(lambda w=w: median_ms(
        lambda: cloud_publisher.publish(cloud_cdr(w, 'world', 0, 0)), 30)) for n, w in worlds.items()}
    for n, world in worlds.items():
        slow = median_ms(lambda w=world: publisher.publish(to_message(describe(w), 'world', 0, 0)),
                         3 if n > 10_000 else 10)
        print(f'| {n} | {slow:.2f} | {fast[n]:.2f} | {slow / fast[n]:.0f}x | {cloud[n][0]:.2f} / {cloud[n][1]:.2f} |')
    node.destroy_node()
    rclpy.shutdown()
    bag_sizes()


def bag_sizes(frames: int = 90):
    """3 s of the fountain's MarkerArray (30 Hz, after 20 s of filling) in a bag with each compression."""
    world = World(Scene.from_yaml(Path(__file__).resolve().parents[2] / 'config' / 'scenes' / 'fountain.yaml'))
    world.step(600)
    messages = []
    for _ in range(frames):
        world.step(1)
        messages.append(to_cdr(describe(world), 'world', 0, 0))
    print(f'\nbag of {frames} fountain frames ({world.count_alive} particles):')
    print('| compression | MB | ratio | write ms per frame |')
    print('|---|---|---|---|')
    sizes = {}
    with tempfile.TemporaryDirectory() as folder:
        for name in COMPRESSIONS:
            writer = BagWriter(Path(folder) / name, name)
            channel = writer.add_topic('/particles', 'visualization_msgs/msg/MarkerArray', [])
            started = time.perf_counter()
            for index, data in enumerate(messages):
                writer.write(channel, index, data)
            writer.close()
            seconds = time.perf_counter() - started
            sizes[name] = sum(f.stat().st_size for f in (Path(folder) / name).iterdir())
            print(f'| {name} | {sizes[name] / 2**20:.2f} | {sizes["none"] / sizes[name]:.1f}x | '
                  f'{1e3 * seconds / frames:.2f} |')


if __name__ == '__main__':
    main()
