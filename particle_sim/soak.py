"""`make soak`: simulator + controller + recorder for a while, watched once a minute.

Prints each node's RSS, the simulator's frame time and real-time factor, and the bag's growth per minute;
fails (exit 1) on RSS growth over 5 % after the first minute's warm-up, or on any non-finite position in
the sampled frames (one a second).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .demo import local_run, start, stop

RSS_GROWTH_LIMIT = 0.05


def rss_mb(pid: int) -> float:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def folder_mb(path: Path) -> float:
    return sum(f.stat().st_size for f in path.rglob('*') if f.is_file()) / 2**20 if path.exists() else 0.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='soak', description=__doc__)
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--scene', default='fountain')
    parser.add_argument('--out', type=Path, default=Path('out'))
    args = parser.parse_args(argv)
    run_dir = local_run(args.out, 'soak')
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    from .ros.qos import PARTICLES_QOS

    bag = run_dir / 'bag'
    processes = {'simulator': start('simulator', ['-p', f'scene:={args.scene}'], run_dir / 'simulator.log'),
                 'controller': start('controller', [], run_dir / 'controller.log'),
                 'recorder': start('recorder', ['-p', f'output:={bag}'], run_dir / 'recorder.log')}
    rclpy.init()
    node = rclpy.create_node('soak_watch')
    latest: dict[str, Any] = {'diagnostics': {}, 'bad': 0, 'sampled': 0, 'last_sample': 0.0}

    def particles_callback(data: bytes):
        now = time.monotonic()
        if now - latest['last_sample'] < 1.0:
            return
        latest['last_sample'] = now
        message = deserialize_message(data, MarkerArray)
        points = [(p.x, p.y, p.z) for m in message.markers if m.ns == 'particles' for p in m.points]
        latest['sampled'] += 1
        latest['bad'] += int(not np.isfinite(np.array(points, float)).all()) if points else 0

    def diagnostics_callback(message):
        for status in message.status:
            if status.name.endswith('/simulator'):
                latest['diagnostics'] = {kv.key: kv.value for kv in status.values}

    node.create_subscription(MarkerArray, 'particles', particles_callback, PARTICLES_QOS, raw=True)
    node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics_callback, 10)
    print(f'soak: {args.scene} for {args.minutes:g} min, logs and bag in {run_dir}/')
    print('minute | RSS MB simulator / controller / recorder | frame ms | RTF | particles | bag MB (+/min) | '
          'frames sampled, non-finite')
    baseline, failures, last_bag = None, [], 0.0
    started = time.monotonic()
    try:
        for minute in range(1, int(np.ceil(args.minutes)) + 1):
            end = started + 60.0 * min(minute, args.minutes)
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.1)
            for name, process in processes.items():
                if process.poll() is not None:
                    raise SystemExit(f'soak: {name} exited with {process.returncode}; see {run_dir}/{name}.log')
            rss = {name: rss_mb(p.pid) for name, p in processes.items()}
            d = latest['diagnostics']
            size = folder_mb(bag)
            print(f'{minute:6d} | {rss["simulator"]:8.1f} / {rss["controller"]:6.1f} / {rss["recorder"]:6.1f}'
                  f' | {d.get("frame_ms", "?"):>8} | {d.get("real_time_factor", "?"):>4} | '
                  f'{d.get("particles", "?"):>9} | {size:7.1f} (+{size - last_bag:.1f}) | '
                  f'{latest["sampled"]}, {latest["bad"]}', flush=True)
            last_bag = size
            if minute == 1:
                baseline = rss
            elif baseline:
                for name, value in rss.items():
                    growth = value / baseline[name] - 1.0
                    if growth > RSS_GROWTH_LIMIT:
                        failures.append(f'{name} RSS grew {100 * growth:.1f} % since minute 1')
    finally:
        for name in ('simulator', 'controller', 'recorder'):
            stop(processes[name], name)
        node.destroy_node()
        rclpy.try_shutdown()
    if latest['bad']:
        failures.append(f'{latest["bad"]} sampled frames had non-finite positions')
    for failure in sorted(set(failures)):
        print(f'soak: FAIL: {failure}', file=sys.stderr)
    if not failures:
        print(f'soak: passed ({latest["sampled"]} frames sampled, all finite; RSS within '
              f'{100 * RSS_GROWTH_LIMIT:g} % of minute 1)')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
