"""The largest fountain that holds 30 Hz: frame time (step + MarkerArray build + publish) against N.

    python -m particle_sim.bench.fountain

The fountain scene (generator, gravity, field, all collisions, remove box) is pre-filled with N particles
on a lattice moving at 1 m/s in random directions, so the count is there from the first frame.
"""
import time
from pathlib import Path

import numpy as np
import rclpy
import yaml
from visualization_msgs.msg import MarkerArray

from ..core import Scene, World
from ..ros.markers import describe, to_cdr
from ..ros.memory import keep_freed_memory
from ..ros.simulator import PARTICLES_QOS

FOUNTAIN = Path(__file__).resolve().parents[2] / 'config' / 'scenes' / 'fountain.yaml'


def fountain(n: int) -> World:
    data = yaml.safe_load(FOUNTAIN.read_text())
    data['particles'].update(max_count=n + 2000, initial=n, initial_speed=1.0)
    return World(Scene.from_dict(data, source=str(FOUNTAIN)))


def main():
    keep_freed_memory()  # as the simulator node does
    rclpy.init()
    node = rclpy.create_node('bench_fountain')
    publisher = node.create_publisher(MarkerArray, 'bench_particles', PARTICLES_QOS)
    period_ms = 1e3 / 30.0
    print('| N | step ms | build + publish ms | frame ms | real-time factor |')
    print('|---|---|---|---|---|')
    largest = 0
    for n in (1000, 2000, 5000, 10000, 20000, 30000, 40000):
        world = fountain(n)
        world.step(2)
        steps, messages = [], []
        for _ in range(30):
            started = time.perf_counter()
            world.step(1)
            stepped = time.perf_counter()
            publisher.publish(to_cdr(describe(world), 'world', 0, 0))
            steps.append(stepped - started)
            messages.append(time.perf_counter() - stepped)
        step_ms, message_ms = 1e3 * np.mean(steps), 1e3 * np.mean(messages)
        frame_ms = step_ms + message_ms
        rtf = min(period_ms / frame_ms, 1.0)
        largest = n if frame_ms <= period_ms else largest
        print(f'| {n} | {step_ms:.1f} | {message_ms:.2f} | {frame_ms:.1f} | {rtf:.2f} |')
    print(f'\nlargest fountain holding 30 Hz (real-time factor 1): {largest} particles')
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
