"""Whole scenes as users run them: the generator fills them, and timing starts once the alive count has
levelled (at least 10 s simulated). Frame = kicks + flight (prediction rebuilds and events) + messages.

    python -m particle_sim.bench.scale [--threads N] [--scenes fountain gas ...]

Prints per scene: alive N, each effect's ms, flight ms, events per frame, MarkerArray + PointCloud2 build
and publish ms, frame ms; then fountain_large's settled state flown with cells and with swept spheres, and with
its rows sorted at each plan and left in birth order, the largest fountain holding 30 Hz, memory per particle,
and the time from start to the first `particles` message of the simulator process for each shipped scene.
"""
import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from ..core import Scene, World
from ..core.collisions.contact import EVENTS
from ..core.collisions.flight import BY_NAME, SORT_FROM
from ..core.jit import PARALLEL_FROM, use_threads
from ..sweep import nested
from .common import on_one_thread_and_all

SCENES = Path(__file__).resolve().parents[2] / 'config' / 'scenes'
SHIPPED = ('fountain', 'gas', 'curve_flow', 'orbit', 'fountain_large')
PERIOD_MS = 1e3 / 30.0


def settle(world: World, min_seconds: float = 10.0, cap_seconds: float = 40.0):
    """Step until at least ``min_seconds`` simulated and the alive count changed by < 2 % over the last 2 s."""
    history = []
    while world.time < cap_seconds:
        world.step(seconds=1.0)
        history.append(world.count_alive)
        if world.time >= min_seconds and len(history) >= 3 and \
                abs(history[-1] - history[-3]) <= 0.02 * max(history[-1], 1):
            return


def measure(world: World, publishers, frames: int = 45) -> dict:
    from ..ros.cloud import cloud_cdr
    from ..ros.markers import describe, to_cdr

    markers_publisher, cloud_publisher = publishers
    totals: dict = {}
    frame_times, message_times, event_counts = [], [], []
    for _ in range(frames):
        before = int(world.flight.counters[EVENTS])
        started = time.perf_counter()
        world.step(1)
        stepped = time.perf_counter()
        markers_publisher.publish(to_cdr(describe(world), 'world', 0, 0))
        cloud_publisher.publish(cloud_cdr(world, 'world', 0, 0))
        done = time.perf_counter()
        for key, value in world.stats.items():
            if key.startswith('time.'):
                totals[key] = totals.get(key, 0.0) + value
        frame_times.append(done - started)
        message_times.append(done - stepped)
        event_counts.append(int(world.flight.counters[EVENTS]) - before)
    row = {key[5:]: 1e3 * value / frames for key, value in totals.items()}
    row.update(alive=world.count_alive, events=float(np.mean(event_counts)), messages=1e3 * np.mean(message_times),
               frame=1e3 * np.median(frame_times))
    return row


def portable_snapshot(world: World) -> tuple:
    """``world.snapshot()`` with its particles complete, for ``restore`` into another World of the scene."""
    saved = list(world.snapshot())
    saved[1] = world.particles.snapshot(complete=True)
    return tuple(saved)


def sorting_side_by_side(world: World, publishers, rounds: int = 3) -> dict:
    """Frame, field and flight ms of ``world``'s settled state put in birth order (by id), then flown with its rows
    sorted at each plan (as from SORT_FROM particles) and with them left in that order, alternating ``rounds``
    times, each after a frame to settle in."""
    saved = portable_snapshot(world)
    by_birth = np.argsort(world.ids, kind='stable')
    particles = saved[1]
    particles.moving = [array[by_birth] for array in particles.moving]
    particles.fixed = [array[by_birth] for array in particles.fixed]
    rows: dict = {'sorted': [], 'birth order': []}
    for _ in range(rounds):
        for order in rows:
            flown = World(world.scene)
            flown.restore(saved)
            if order == 'birth order':
                flown.flight.sort_from = flown.particles.capacity + 1
            flown.step(1)
            rows[order].append(measure(flown, publishers, frames=10))
    return rows


def neighbours_side_by_side(world: World, publishers, rounds: int = 3) -> dict:
    """Frame ms, flight ms and events per frame of ``world``'s settled state flown with cells and with swept spheres,
    alternating ``rounds`` times (this machine's speed drifts by tens of per cent: only a same-run ratio holds)."""
    saved = portable_snapshot(world)
    rows: dict = {'cells': [], 'swept': []}
    for _ in range(rounds):
        for neighbours in rows:
            flown = World(world.scene.with_values({'effects.collisions.neighbours': neighbours}))
            flown.restore(saved)
            flown.step(1)
            rows[neighbours].append(measure(flown, publishers, frames=10))
    return rows


def scene_with(name: str, **changes) -> Scene:
    """A shipped scene with dotted keys changed (the sweep's way of changing a scene)."""
    path = SCENES / f'{name}.yaml'
    return Scene.from_dict(nested(yaml.safe_load(path.read_text()), changes), source=str(path))


def first_message_seconds(scene: str, env: dict) -> float:
    """Wall seconds from starting a simulator process to its first `particles` message."""
    probe = ('import sys, time, rclpy\nfrom visualization_msgs.msg import MarkerArray\n'
             'from particle_sim.ros.qos import PARTICLES_QOS\nrclpy.init()\n'
             'node = rclpy.create_node("probe")\ngot = []\n'
             'node.create_subscription(MarkerArray, "particles", got.append, PARTICLES_QOS, raw=True)\n'
             'print("ready", flush=True)\nwhile not got:\n    rclpy.spin_once(node, timeout_sec=0.01)\n'
             'print(time.time(), flush=True)\n')
    watcher = subprocess.Popen([sys.executable, '-c', probe], stdout=subprocess.PIPE, text=True, env=env)
    assert watcher.stdout is not None and watcher.stdout.readline().strip() == 'ready'
    started = time.time()
    simulator = subprocess.Popen([str(Path(sys.executable).with_name('simulator')), '--ros-args', '-p',
                                  f'scene:={scene}'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        received = float(watcher.stdout.readline())
    finally:
        simulator.terminate()
        simulator.wait()
        watcher.wait()
    return received - started


def main(argv=None):
    parser = argparse.ArgumentParser(prog='scale', description=__doc__)
    parser.add_argument('--threads', type=int, default=0, help='cores for the parallel kernels (0: all, the default, '
                        'as the scenes)')
    parser.add_argument('--scenes', nargs='*', default=list(SHIPPED), help='scenes to time (none: start-up only)')
    args = parser.parse_args(argv)
    import rclpy
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import MarkerArray

    from ..ros.memory import keep_freed_memory
    from ..ros.qos import PARTICLES_QOS

    keep_freed_memory()
    rclpy.init()
    node = rclpy.create_node('bench_scale')
    publishers = (node.create_publisher(MarkerArray, 'bench_particles', PARTICLES_QOS),
                  node.create_publisher(PointCloud2, 'bench_particles_cloud', PARTICLES_QOS))
    cores = use_threads(args.threads)
    print(f'threads: 1 and {cores} (of {os.cpu_count()} cores; parallel kernels from {PARALLEL_FROM} particles): '
          f'"1 / {cores}" cells measure the same settled state on one thread, then on {cores}\n')
    print('| scene | alive N | field ms | gravity ms | generator ms | flight ms | events/frame | messages ms | '
          'frame ms | 30 Hz |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    settled = {}
    for name in args.scenes:
        world = settled[name] = World(scene_with(name, threads=args.threads))
        settle(world)
        one, every = on_one_thread_and_all(lambda world=world: measure(world, publishers), args.threads)
        cells = [f'{one.get(key, 0):.2f} / {every.get(key, 0):.2f}' for key in ('field', 'gravity', 'generator')]
        flight = [r.get('collisions', r.get('bounds', 0.0)) for r in (one, every)]
        print(f'| {name} | {every["alive"]} | {" | ".join(cells)} | {flight[0]:.2f} / {flight[1]:.2f} | '
              f'{every["events"]:.0f} | {one["messages"]:.2f} / {every["messages"]:.2f} | '
              f'{one["frame"]:.1f} / {every["frame"]:.1f} | {"yes" if every["frame"] <= PERIOD_MS else "no"} |',
              flush=True)
    if 'fountain_large' in args.scenes:
        rows = neighbours_side_by_side(settled['fountain_large'], publishers)
        print(f'\nfountain_large, one settled state ({settled["fountain_large"].count_alive} alive), flown with cells '
              f'and with swept spheres (what auto takes), alternating {len(rows["cells"])} times, {cores} threads:')
        print('| neighbours | frame ms | flight ms | events/frame |')
        print('|---|---|---|---|')
        for neighbours, runs in rows.items():
            frames, flights = sorted(r['frame'] for r in runs), sorted(r['collisions'] for r in runs)
            print(f'| {neighbours} | {frames[0]:.0f}-{frames[-1]:.0f} | {flights[0]:.0f}-{flights[-1]:.0f} | '
                  f'{np.mean([r["events"] for r in runs]):.0f} |')
        ratio = np.median([r['frame'] for r in rows['cells']]) / np.median([r['frame'] for r in rows['swept']])
        print(f'swept spheres: frames {ratio:.2f}x faster than cells (medians)')
        rows = sorting_side_by_side(settled['fountain_large'], publishers)
        print(f'\nfountain_large, the same state in birth order, flown with its rows sorted into the engine\'s order '
              f'at each plan (from {SORT_FROM} particles) and left in birth order, alternating {len(rows["sorted"])} '
              f'times, {cores} threads:')
        print('| rows | frame ms | field ms | flight ms |')
        print('|---|---|---|---|')
        for order, runs in rows.items():
            ranges = [sorted(r[key] for r in runs) for key in ('frame', 'field', 'collisions')]
            print(f'| {order} | ' + ' | '.join(f'{values[0]:.0f}-{values[-1]:.0f}' for values in ranges) + ' |')
        ratio = np.median([r['frame'] for r in rows['sorted']]) / np.median([r['frame'] for r in rows['birth order']])
        print(f'sorted rows: frames {ratio:.2f}x the time in birth order (medians)')
        print(f'\nfountain_large at steady state against its generator rate (lifetime 10 s), {cores} threads:')
        print('| rate /s | alive N | frame ms | 30 Hz |')
        print('|---|---|---|---|')
        largest = 0
        for rate in (1000, 2000, 3000, 3250, 3500, 4000, 7000, 10000):  # finer near 30 Hz
            world = World(scene_with('fountain_large', threads=args.threads, **{'effects.generator.rate': rate}))
            settle(world)
            r = measure(world, publishers, frames=30)
            largest = r['alive'] if r['frame'] <= PERIOD_MS else largest
            print(f'| {rate} | {r["alive"]} | {r["frame"]:.1f} | {"yes" if r["frame"] <= PERIOD_MS else "no"} |',
                  flush=True)
        print(f'\nlargest fountain holding 30 Hz end to end: {largest} alive particles')
        n = world.count_alive
        pos, vel, radius, alive = (world.particles.pos[:n], world.particles.vel[:n], world.particles.radius[:n],
                                   np.ones(n, np.bool_))
        neighbours = BY_NAME[world.flight.neighbours_for(radius, alive)]
        part = world.scene.dt / world.scene.get('substeps')
        _, engine = neighbours.plan(pos, vel, alive, radius, world.flight.box, world.flight.list_capacity, part)
        state = sum(a.nbytes for a in world.particles._arrays()) / world.particles.capacity
        held = sum(v.nbytes for v in engine if isinstance(v, np.ndarray)) / n
        print(f'memory: {state + held:.0f} bytes per particle at {n} alive (state {state:.0f} per slot of the '
              f'capacity, fast engine {held:.0f} with its {neighbours.name} neighbours)')
    node.destroy_node()
    rclpy.shutdown()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    print('\nstart-up, simulator process to its first particles message (warm cache), 3 tries each; the slow\n'
          'tries wait for DDS discovery (the simulator itself logs its scene about 0.7 s after start):')
    for name in ('fountain', 'gas', 'curve_flow', 'orbit'):
        tries = sorted(first_message_seconds(name, env) for _ in range(3))
        print(f'  {name}: {", ".join(f"{t:.2f}" for t in tries)} s', flush=True)
    with tempfile.TemporaryDirectory() as cold:
        seconds = first_message_seconds('fountain', dict(env, NUMBA_CACHE_DIR=cold))
    print(f'  fountain with a cold cache (compiling): {seconds:.2f} s')


if __name__ == '__main__':
    main()
