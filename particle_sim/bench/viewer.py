"""The viewer: frames a page gets at 10 000 to 200 000 particles published 30 times a second.

    python -m particle_sim.bench.viewer [--seconds 10] [--sizes 10000 100000 200000] [--no-browser]

This process publishes the simulator's own cloud bytes (``cloud_cdr`` of a moving World, a second of frames
made beforehand and sent in a loop) at 30 Hz; the viewer runs as its own process, as a user starts it. A
websocket client speaking viser's protocol counts the particle frames it is sent (what reaches a page) and
reads the rate the viewer's status line says it sends; then the same beside headless Chromium, whose drawn
frames per second requestAnimationFrame counts (WebGL in software on a machine without a GPU: a browser with
a GPU draws more). All share this machine's cores.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import random
import re
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from sensor_msgs.msg import PointCloud2

from ..ros.cloud import cloud_cdr
from ..ros.qos import PARTICLES_QOS
from .browser import Browser, chromium_path
from .common import free_port
from .messages import lattice_world

RATE = 30.0
BIG_MESSAGE = 100_000  # [bytes]: a message this large carries a particle frame (10 000 float32 points: 120 kB)
ANIMATION_FRAMES = """new Promise(done => { let frames = 0; const start = performance.now();
    function tick() { frames++; if (performance.now() - start < SECONDS) requestAnimationFrame(tick);
                      else done(frames * 1000 / (performance.now() - start)); }
    requestAnimationFrame(tick); })"""


def count_frames(port: int, seconds: float, result: Any) -> None:
    """A page stand-in: connect as viser's client does and count the particle frames sent in ``seconds``
    (run in a process of its own: in this one it would share the interpreter with the publisher)."""
    import viser
    import zstandard
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    unpack = zstandard.ZstdDecompressor()
    pushed = []  # what the viewer's status line says it sent, every 2 s: 'page: 29.8 frames/s'

    protocol = Subprotocol(f'viser-v{viser.__version__}')  # viser refuses a client of another version
    with connect(f'ws://127.0.0.1:{port}', subprotocols=[protocol], max_size=None) as websocket:
        warm_until = time.monotonic() + 2.0
        while time.monotonic() < warm_until:
            websocket.recv(timeout=5.0)
        frames, start = 0, time.monotonic()
        while time.monotonic() - start < seconds:
            message = websocket.recv(timeout=5.0)
            assert isinstance(message, bytes)  # viser sends binary frames only
            if len(message) > BIG_MESSAGE:
                frames += 1
            size, packed = int.from_bytes(message[:8], 'little'), int.from_bytes(message[8:16], 'little')
            text = unpack.decompress(message[16:16 + packed], max_output_size=size)
            pushed += [float(x) for x in re.findall(rb'page: ([0-9.]+) frames/s', text)]
        result.put((frames / (time.monotonic() - start), float(np.median(pushed)) if pushed else float('nan')))


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def wait_for_page(port: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            urllib.request.urlopen(f'http://127.0.0.1:{port}', timeout=2.0).close()
            return
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f'the viewer never served http://127.0.0.1:{port}') from None
            time.sleep(0.2)


def measure(n: int, seconds: float, browser: bool, port: int) -> dict:
    """One size: published and sent frame rates, the viewer's cores, Chromium's drawn frame rate."""
    world = lattice_world(n)
    frames = []  # a second of frames made beforehand, published in a loop: the source costs only its sending
    for _ in range(int(RATE)):
        world.step(1)
        frames.append(cloud_cdr(world, 'world', 0, 0))
    node = rclpy.create_node('bench_viewer_source')
    publisher = node.create_publisher(PointCloud2, 'particles_cloud', PARTICLES_QOS)
    stop, published = threading.Event(), [0]

    def publish() -> None:
        next_time = time.monotonic()
        while not stop.is_set():
            publisher.publish(frames[published[0] % len(frames)])
            published[0] += 1
            next_time += 1.0 / RATE
            time.sleep(max(next_time - time.monotonic(), 0.0))

    viewer = subprocess.Popen([str(Path(sys.executable).with_name('viewer')), '--ros-args', '-p', f'port:={port}',
                               '-p', f'max_rate:={RATE}'], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    source = threading.Thread(target=publish, daemon=True)
    source.start()
    row: dict = {'n': n}
    try:
        wait_for_page(port)
        page = Browser(1280, 800) if browser else None
        try:
            if page is not None:
                page.open(f'http://127.0.0.1:{port}')
                page.wait_for("document.body.innerText.includes('frames/s')", timeout=60.0)
            spawn = multiprocessing.get_context('spawn')
            result = spawn.Queue()
            client = spawn.Process(target=count_frames, args=(port, seconds, result))
            cpu0, wall0, published0 = cpu_seconds(viewer.pid), time.monotonic(), published[0]
            client.start()
            if page is not None:
                time.sleep(2.0)  # as the client warms up
                row['drawn_per_s'] = page.evaluate(ANIMATION_FRAMES.replace('SECONDS', str(1000 * (seconds - 1))))
            row['frames_per_s'], row['pushed_per_s'] = result.get(timeout=seconds + 60.0)
            client.join()
            wall = time.monotonic() - wall0
            row['viewer_cores'] = (cpu_seconds(viewer.pid) - cpu0) / wall
            row['published_per_s'] = (published[0] - published0) / wall
        finally:
            if page is not None:
                page.close()
    finally:
        stop.set()
        source.join()
        viewer.terminate()
        viewer.wait(timeout=30)
        node.destroy_node()
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m particle_sim.bench.viewer', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seconds', type=float, default=10.0, help='measured seconds a size (default 10)')
    parser.add_argument('--sizes', type=int, nargs='+', default=[10_000, 100_000, 200_000])
    parser.add_argument('--no-browser', action='store_true', help='the websocket page only, no Chromium run')
    args = parser.parse_args(argv)
    browser = not args.no_browser and chromium_path() is not None
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.Random().randint(1, 101)))  # not another run's graph
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init()
    beside = ', then beside headless Chromium (WebGL in software)' if browser else ''
    print(f'(published at {RATE:g} Hz; the viewer at max_rate {RATE:g}; {args.seconds:g} s a size, 2 s warm-up; '
          f'each size with the websocket page alone{beside})')
    print('| particles | published frames/s | frames/s the viewer sends | frames/s a page gets | Chromium drawn '
          'frames/s | viewer cores |')
    print('|---|---|---|---|---|---|')
    runs = [(n, False) for n in args.sizes] + [(n, True) for n in args.sizes if browser]  # the viewer alone first
    for n, with_browser in runs:
        row = measure(n, args.seconds, with_browser, free_port())
        drawn = f'{row["drawn_per_s"]:.1f}' if 'drawn_per_s' in row else 'no browser'
        print(f'| {n:,} | {row["published_per_s"]:.1f} | {row["pushed_per_s"]:.1f} | {row["frames_per_s"]:.1f} | '
              f'{drawn} | '
              f'{row["viewer_cores"]:.2f} |'.replace(',', ' '), flush=True)
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
