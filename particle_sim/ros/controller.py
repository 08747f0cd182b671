"""The controller node: plays a schedule of parameter changes on the simulator, live.

It goes through the simulator's parameter services, the path `ros2 param set` uses, so the simulator
validates every change; a rejected change is logged with the simulator's reason. It waits for the
simulator when it starts first, and re-sends its current values when the simulator comes back.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from .run import run_node

USAGE = """usage: ros2 run particle_sim controller [--ros-args -p schedule:=PATH_OR_NAME -p target:=simulator]

Plays a schedule (YAML) of parameter values at given times, and animations of the field curve,
on the target node through its parameter services. config/schedules/demo.yaml shows the format:

  loop: true            # start again after `period` seconds
  period: 12.0
  steps:                # values at times [s] from the start (of each loop)
    - {time: 0.0, set: {blend: 0.2, k: 2.0}}
  curve_animation:      # optional: control points turned about `axis` through `center`
    points: [[-2.5, 1.5, 0.0], [0.0, 2.6, 0.0], [2.5, 1.5, 0.0]]
    axis: [0.0, 1.0, 0.0]
    center: [0.0, 0.0, 0.0]
    angular_speed: 0.5  # rad/s
    update_rate: 5.0    # Hz

Parameters:
  schedule  schedule file path, or name in share/particle_sim/config/schedules/ (default demo)
  target    node whose parameters are driven (default simulator)"""

SCHEDULE_KEYS = {'loop', 'period', 'steps', 'curve_animation'}
ANIMATION_KEYS = {'points', 'axis', 'center', 'angular_speed', 'update_rate'}


def load_schedule(path: Path) -> dict:
    """Read and check a schedule; ValueError names the file, the key and the reason."""
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as error:
        raise ValueError(f'{path}: cannot read schedule: {error}') from None
    if not isinstance(data, dict) or set(data) - SCHEDULE_KEYS:
        raise ValueError(f'{path}: unknown keys {sorted(set(data) - SCHEDULE_KEYS)} (known: {sorted(SCHEDULE_KEYS)})')
    steps = data.get('steps', [])
    for index, step in enumerate(steps):
        if not isinstance(step, dict) or not isinstance(step.get('time'), (int, float)) or \
                not isinstance(step.get('set'), dict):
            raise ValueError(f'{path}: steps[{index}]: expected {{time: seconds, set: {{name: value}}}}')
    animation = data.get('curve_animation')
    if animation is not None:
        if set(animation) - ANIMATION_KEYS or 'points' not in animation:
            raise ValueError(f'{path}: curve_animation: needs points; known keys {sorted(ANIMATION_KEYS)}')
        if np.asarray(animation['points'], float).ndim != 2 or np.asarray(animation['points']).shape[1] != 3:
            raise ValueError(f'{path}: curve_animation.points: expected [[x, y, z], ...]')
    last = max([s['time'] for s in steps], default=0.0)
    period = float(data.get('period', last if last > 0 else 10.0))
    if period <= 0 or not math.isfinite(period):
        raise ValueError(f'{path}: period: must be a positive number of seconds')
    return {'loop': bool(data.get('loop', False)), 'period': period,
            'steps': sorted(steps, key=lambda s: s['time']), 'animation': animation}


def rotated_curve(animation: dict, t: float) -> list[float]:
    """The animated control points at time t, flat x, y, z (Rodrigues' rotation about the axis)."""
    points = np.asarray(animation['points'], float)
    center = np.asarray(animation.get('center', [0.0, 0.0, 0.0]), float)
    axis = np.asarray(animation.get('axis', [0.0, 1.0, 0.0]), float)
    axis = axis / np.linalg.norm(axis)
    angle = float(animation.get('angular_speed', 0.5)) * t
    p = points - center
    rotated = (p * math.cos(angle) + np.cross(axis, p) * math.sin(angle)
               + np.outer(p @ axis, axis) * (1.0 - math.cos(angle)))
    return [float(v) for v in (rotated + center).ravel()]


def ros_parameter(name: str, value) -> Parameter:
    if isinstance(value, list):
        value = [float(v) for v in np.ravel(value)]
    return Parameter(name, value=value)


class ControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.declare_parameter('schedule', 'demo', ParameterDescriptor(description='schedule file or name',
                                                                       read_only=True))
        self.declare_parameter('target', 'simulator', ParameterDescriptor(description='node to drive',
                                                                          read_only=True))
        from .simulator import scene_directories

        name = self.get_parameter('schedule').value
        path = Path(name)
        if not path.is_file():
            stem = name[:-5] if name.endswith('.yaml') else name
            candidates = [folder.parent / 'schedules' / f'{stem}.yaml' for folder in scene_directories()]
            path = next((c for c in candidates if c.is_file()), path)
        if not path.is_file():
            raise FileNotFoundError(f"schedule '{name}': no such file")
        self.schedule = load_schedule(path)
        self.target = self.get_parameter('target').value
        self.client = AsyncParameterClient(self, self.target)
        self.current: dict[str, object] = {}
        self.connected = False
        self.start = self.get_clock().now()
        self.last_t = -1.0
        animation = self.schedule['animation']
        rate = float(animation.get('update_rate', 5.0)) if animation else 10.0
        self.timer = self.create_timer(1.0 / rate, self.tick_callback)
        self.get_logger().info(f'playing {path} on /{self.target} ({len(self.schedule["steps"])} steps, '
                               f'{"loop every %g s" % self.schedule["period"] if self.schedule["loop"] else "once"}'
                               f'{", curve animation" if animation else ""})')

    def tick_callback(self):
        elapsed = (self.get_clock().now() - self.start).nanoseconds * 1e-9
        period = self.schedule['period']
        t = elapsed % period if self.schedule['loop'] else elapsed
        due = {}
        for step in self.schedule['steps']:
            if t >= self.last_t:
                passed = self.last_t < step['time'] <= t
            else:  # the loop started again since the last tick
                passed = step['time'] > self.last_t or step['time'] <= t
            if passed:
                due.update(step['set'])
        self.last_t = t
        if self.schedule['animation']:
            due['field_curve'] = rotated_curve(self.schedule['animation'], elapsed)
        self.current.update(due)
        ready = self.client.services_are_ready()
        if not ready:
            if self.connected:
                self.get_logger().warn(f'/{self.target} went away; waiting for it to come back')
            self.connected = False
            return
        if not self.connected:
            self.get_logger().info(f'/{self.target} is up: sending the current values')
            self.connected = True
            due = dict(self.current)
        if due:
            future = self.client.set_parameters([ros_parameter(k, v) for k, v in due.items()])
            future.add_done_callback(lambda f, names=list(due): self.result_callback(f, names))

    def result_callback(self, future, names):
        response = future.result()
        if response is None:
            return
        for name, result in zip(names, response.results):
            if result.successful:
                continue
            if 'not declared' in result.reason.lower():
                # Still starting (or a scene without this effect): send everything again next tick.
                self.connected = False
                self.get_logger().info(f'/{self.target} has no parameter {name} yet', throttle_duration_sec=5.0)
            else:
                self.get_logger().warn(f'/{self.target} rejected {name}: {result.reason}')

    def close(self):
        pass


def main(args=None):
    raise SystemExit(run_node(ControllerNode, USAGE, args))


if __name__ == '__main__':
    main()
