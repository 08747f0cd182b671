"""`make demo`: simulator, controller and recorder as separate processes on the default scene for about
10 s, stopped cleanly, then a picture of the last recorded frame, a video of the run and a short summary."""
from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from .core import Scene, World
from .render import read_bag, render, render_video
from .ros.config import resolve_scene

NODES = ('simulator', 'controller', 'recorder')


def start(node: str, ros_args: list[str], log: Path) -> subprocess.Popen:
    command = [sys.executable, '-m', f'particle_sim.ros.{node}', '--ros-args', *ros_args]
    env = dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_LOGGING_BUFFERED_STREAM='0')
    return subprocess.Popen(command, stdout=log.open('w'), stderr=subprocess.STDOUT, env=env)


def stop(process: subprocess.Popen, name: str) -> int:
    process.send_signal(signal.SIGINT)
    try:
        return process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        raise SystemExit(f'{name} did not stop within 20 s after SIGINT') from None


def local_run(out: Path, name: str) -> Path:
    """A new run folder out/NAME_<date>_<time>, with ROS kept on this machine in a domain of its own."""
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(1, 101)))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    run_dir = out / time.strftime(f'{name}_%Y%m%d_%H%M%S')
    run_dir.mkdir(parents=True)
    return run_dir


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='demo', description=__doc__)
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--scene', default='fountain')
    parser.add_argument('--out', type=Path, default=Path('out'))
    args = parser.parse_args(argv)
    run_dir = local_run(args.out, 'demo')
    bag = run_dir / 'bag'
    domain = os.environ['ROS_DOMAIN_ID']
    print(f'demo: {args.scene} for {args.seconds:g} s, logs in {run_dir}/ (ROS_DOMAIN_ID={domain})')
    started = time.perf_counter()
    World(Scene.from_yaml(resolve_scene(args.scene))).step(1)  # compile or load the kernels once, here
    print(f'demo: kernels ready in {time.perf_counter() - started:.1f} s')
    recorder = start('recorder', ['-p', f'output:={bag}'], run_dir / 'recorder.log')
    controller = start('controller', [], run_dir / 'controller.log')
    simulator = start('simulator', ['-p', f'scene:={args.scene}'], run_dir / 'simulator.log')
    time.sleep(args.seconds + 2.0)  # the nodes take about 2 s to start
    codes = {'simulator': stop(simulator, 'simulator'), 'controller': stop(controller, 'controller')}
    time.sleep(0.5)  # the last frames reach the recorder
    codes['recorder'] = stop(recorder, 'recorder')
    for name, code in codes.items():
        if code != 0:
            print(f'demo: {name} exited with {code}; see {run_dir}/{name}.log', file=sys.stderr)
            return 1
    frames, last, count, diagnostics, rate = read_bag(bag, every=2)
    scene, scale = diagnostics.get('scene', args.scene), float(diagnostics.get('color_scale', 2.0))
    picture, video = run_dir / 'last_frame.png', run_dir / 'demo.mp4'
    particles = render(last, picture, scene, scale)
    render_video(frames, video, rate / 2, scene, scale)
    print(f'frames recorded:  {count}')
    print(f'particles:        {particles} in the last frame')
    print(f'collisions/s:     {diagnostics.get("collisions_per_s", "?")} (last diagnostics)')
    print(f'mean frame time:  {diagnostics.get("frame_ms", "?")} ms, real-time factor '
          f'{diagnostics.get("real_time_factor", "?")}')
    print(f'bag:              {bag}')
    print(f'picture:          {picture}')
    print(f'video:            {video} (every other frame, {rate / 2:.0f} fps)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
