"""The controller node: plays a schedule of parameter changes on the simulator, live.

It goes through the simulator's parameter services, the path `ros2 param set` uses, so the simulator
validates every change; a rejected change is logged with the simulator's reason. It waits for the
simulator when it starts first, and re-sends its current values whenever a new simulator instance
appears (its read-only `instance` parameter changes on every start), however fast the restart.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future

from ..core.params import MAX_CURVE_POINTS, short
from ..core.yaml_file import load_yaml
from .config import config_names, resolve_config
from .run import run_node

USAGE = """usage: ros2 run particle_sim controller [--ros-args -p schedule:=PATH_OR_NAME -p target:=simulator]
       .venv/bin/controller [--ros-args ...]        (a machine with ROS from PyPI, after `make venv`)

Plays a schedule (YAML) of parameter values at given times, and animations of the field curve,
on the target node through its parameter services. config/schedules/fountain.yaml shows the format:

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

Times are seconds of the node clock: with use_sim_time:=true, simulated seconds (the simulator's /clock).
Parameters the target does not have are reported once when it appears, and their steps skipped.

Parameters:
  schedule  schedule file path, or name in share/particle_sim/config/schedules/; default auto: the
            schedule named after the target's scene (fountain, gas, curve_flow, orbit)
  target    node whose parameters are driven (default simulator)"""

SCHEDULE_KEYS = {'loop', 'period', 'steps', 'curve_animation'}
ANIMATION_KEYS = {'points', 'axis', 'center', 'angular_speed', 'update_rate'}


MAX_UPDATE_RATE = 100.0  # [Hz] curve updates: more would outrun the simulator's frames and its parameter service


def load_schedule(path: Path) -> dict:
    """Read and check a schedule, every value at once; ValueError names the file, the key and the reason."""
    data = load_yaml(path, 'schedule') or {}
    if not isinstance(data, dict):
        raise ValueError(f'{path}: a schedule is a mapping of keys ({", ".join(sorted(SCHEDULE_KEYS))}), '
                         f'got {type(data).__name__}')
    if set(data) - SCHEDULE_KEYS:
        raise ValueError(f'{path}: unknown keys {sorted(map(str, set(data) - SCHEDULE_KEYS))} '
                         f'(known: {sorted(SCHEDULE_KEYS)})')
    steps = data.get('steps', [])
    if not isinstance(steps, list):
        raise ValueError(f'{path}: steps: expected a list of {{time: seconds, set: {{name: value}}}}')
    for index, step in enumerate(steps):
        if not isinstance(step, dict) or not isinstance(step.get('set'), dict) or \
                not all(isinstance(name, str) for name in step['set']):
            raise ValueError(f'{path}: steps[{index}]: expected {{time: seconds, set: {{name: value}}}}')
        _seconds(step.get('time'), f'{path}: steps[{index}].time', low=0.0)
    animation = data.get('curve_animation')
    if animation is not None:
        animation = _animation(animation, f'{path}: curve_animation')
    last = max([s['time'] for s in steps], default=0.0)
    period = _seconds(data.get('period', last if last > 0 else 10.0), f'{path}: period', low=0.0, open_low=True)
    if not isinstance(data.get('loop', False), bool):
        raise ValueError(f'{path}: loop: expected true or false')
    return {'loop': data.get('loop', False), 'period': period,
            'steps': sorted(steps, key=lambda s: s['time']), 'animation': animation}


def _seconds(value: Any, what: str, low: float, open_low: bool = False, high: float = math.inf) -> float:
    """A finite number within [low, high] ((low, high] with ``open_low``); ValueError names ``what``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or \
            value < low or (open_low and value == low) or value > high:
        bound = f"{'above' if open_low else 'at least'} {low:g}" + (f' and at most {high:g}' if high < math.inf else '')
        raise ValueError(f'{what}: expected a finite number {bound}, got {short(value)}')
    return float(value)


def _vector(value: Any, what: str, rows: int | None = None) -> np.ndarray:
    """Finite numbers of shape (3,) (``rows`` None) or (k, 3), k >= 2; ValueError names ``what``."""
    try:
        array = np.asarray(value, float)
    except (TypeError, ValueError):
        array = np.zeros(0)
    good = array.shape == (3,) if rows is None else array.ndim == 2 and array.shape[0] >= 2 and array.shape[1] == 3
    if not good or not np.isfinite(array).all():
        raise ValueError(f'{what}: expected {"[x, y, z]" if rows is None else "[[x, y, z], ...] (2 or more)"} '
                         'of finite numbers')
    return array


def _animation(animation: Any, what: str) -> dict:
    """The curve animation with its defaults filled in, each value checked."""
    if not isinstance(animation, dict) or set(animation) - ANIMATION_KEYS or 'points' not in animation:
        raise ValueError(f'{what}: needs points; known keys {sorted(ANIMATION_KEYS)}')
    points = _vector(animation['points'], f'{what}.points', rows=2)
    if len(points) > MAX_CURVE_POINTS:
        raise ValueError(f'{what}.points: {len(points)} points; at most {MAX_CURVE_POINTS}')
    axis = _vector(animation.get('axis', [0.0, 1.0, 0.0]), f'{what}.axis')
    if not np.linalg.norm(axis) > 0:
        raise ValueError(f'{what}.axis: must not be zero (the curve turns about it)')
    return {'points': points.tolist(), 'axis': axis.tolist(),
            'center': _vector(animation.get('center', [0.0, 0.0, 0.0]), f'{what}.center').tolist(),
            'angular_speed': _seconds(animation.get('angular_speed', 0.5), f'{what}.angular_speed', low=-1e3,
                                      high=1e3),
            'update_rate': _seconds(animation.get('update_rate', 5.0), f'{what}.update_rate', low=0.0, open_low=True,
                                    high=MAX_UPDATE_RATE)}


def rotated_curve(animation: dict, t: float) -> list[float]:
    """The animated control points at time t, flat x, y, z (Rodrigues' rotation about the axis)."""
    points = np.asarray(animation['points'], float)
    center = np.asarray(animation['center'], float)
    axis = np.asarray(animation['axis'], float)
    axis = axis / np.linalg.norm(axis)
    angle = animation['angular_speed'] * t
    p = points - center
    rotated = (p * math.cos(angle) + np.cross(axis, p) * math.sin(angle)
               + np.outer(p @ axis, axis) * (1.0 - math.cos(angle)))
    return [float(v) for v in (rotated + center).ravel()]


def ros_parameter(name: str, value: Any) -> Parameter:
    if isinstance(value, list):
        value = [float(v) for v in np.ravel(value)]
    return Parameter(name, value=value)


class ControllerNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('controller', **kwargs)
        self.declare_parameter('schedule', 'auto', ParameterDescriptor(
            description="schedule file or name; auto: the one named after the target's scene", read_only=True))
        self.declare_parameter('target', 'simulator', ParameterDescriptor(description='node to drive',
                                                                          read_only=True))
        self.schedule_name = self.get_parameter('schedule').value
        self.schedule: dict | None = None if self.schedule_name == 'auto' else self._load(self.schedule_name)
        self.target = self.get_parameter('target').value
        self.client = AsyncParameterClient(self, self.target)
        self.current: dict[str, object] = {}
        self.instance: str | None = None  # the target's `instance` value once it is known; None: not connected
        self.seen: str | None = None  # the latest `instance` value read, before its parameter list came back
        self.available: set[str] = set()
        self.probing = 0.0  # when the pending `instance` request went out; 0: none pending
        self.start = self.get_clock().now()
        self.last_elapsed = 0.0
        self.last_t = -1.0
        self.last_curve = -math.inf
        self.timer = self.create_timer(0.1, self.tick_callback)
        self.get_logger().info(f'controlling /{self.target} with schedule {self.schedule_name}')

    def _load(self, name: str) -> dict:
        path = resolve_config('schedules', name)
        schedule = load_schedule(path)
        self.get_logger().info(f'playing {path} ({len(schedule["steps"])} steps, '
                               f'{"loop every %g s" % schedule["period"] if schedule["loop"] else "once"}'
                               f'{", curve animation" if schedule["animation"] else ""})')
        return schedule

    def schedule_time(self, schedule: dict) -> tuple[float, float]:
        """(seconds since the start, time within the schedule's loop): simulated seconds under use_sim_time."""
        now = self.get_clock().now()
        sim_time = self.get_parameter('use_sim_time').value
        elapsed = now.nanoseconds * 1e-9 if sim_time else (now - self.start).nanoseconds * 1e-9
        if elapsed < self.last_elapsed:  # simulated time went back (a reset): the schedule starts again
            self.last_t = -1.0
            self.last_curve = -math.inf
        self.last_elapsed = elapsed
        period = schedule['period']
        return elapsed, (elapsed % period if schedule['loop'] else elapsed)

    def tick_callback(self) -> None:
        if not self.client.services_are_ready():
            if self.instance is not None:
                self.get_logger().warn(f'/{self.target} went away; waiting for it to come back')
            self.instance = self.seen = None
            return
        # Every tick: a restart between two ticks still shows as a new instance. A request that went to a
        # server killed a moment ago is never answered: after 2 s it is sent again.
        if not self.probing or time.monotonic() - self.probing > 2.0:
            self.probing = time.monotonic()
            self.client.get_parameters(['instance', 'scene']).add_done_callback(self.instance_callback)
        if self.instance is None or self.schedule is None:
            return
        elapsed, t = self.schedule_time(self.schedule)
        due = {}
        for step in self.schedule['steps']:
            if t >= self.last_t:
                passed = self.last_t < step['time'] <= t
            else:  # the loop started again since the last tick
                passed = step['time'] > self.last_t or step['time'] <= t
            if passed:
                due.update(step['set'])
        self.last_t = t
        animation = self.schedule['animation']
        if animation and elapsed - self.last_curve >= 1.0 / animation['update_rate']:
            self.last_curve = elapsed
            due['field_curve'] = rotated_curve(animation, elapsed)
        due = {name: value for name, value in due.items() if name in self.available}
        self.current.update(due)
        self.send(due)

    def instance_callback(self, future: Future) -> None:
        self.probing = 0.0
        response = future.result()
        if response is None or len(response.values) < 2:
            return
        # A target that is not a particle_sim simulator has no `instance`: one fixed name stands for it.
        instance = response.values[0].string_value or 'no instance parameter'
        scene = response.values[1].string_value
        if instance != self.seen:
            self.seen = instance
            if self.schedule_name == 'auto':
                self._choose_schedule(scene)
            self.client.list_parameters().add_done_callback(
                lambda f, new=instance: self.list_callback(f, new))

    def _choose_schedule(self, scene: str):
        stem = Path(scene).stem
        try:
            self.schedule = self._load(stem)
        except FileNotFoundError:
            self.schedule = None
            self.get_logger().warn(f"no schedule named after /{self.target}'s scene '{stem}' (shipped: "
                                   f"{', '.join(config_names('schedules'))}); pass -p schedule:=FILE")
        except ValueError as error:  # a broken schedule file: say why, keep running without one
            self.schedule = None
            self.get_logger().error(str(error))

    def list_callback(self, future: Future, instance: str) -> None:
        response = future.result()
        if response is None:
            return
        self.available = set(response.result.names)
        if self.schedule is not None:
            needed = {name for step in self.schedule['steps'] for name in step['set']}
            if self.schedule['animation']:
                needed.add('field_curve')
            lacking = sorted(needed - self.available)
            if lacking:
                self.get_logger().warn(f'the schedule sets {", ".join(sorted(needed))}; /{self.target} has no '
                                       f'{", ".join(lacking)}: those changes are skipped')
        first = self.instance is None and not self.current
        self.instance = instance
        if not first:
            self.get_logger().info(f'/{self.target} is a new instance: sending the current values')
            self.send({name: value for name, value in self.current.items() if name in self.available})

    def send(self, values: dict) -> None:
        if values:
            future = self.client.set_parameters([ros_parameter(k, v) for k, v in values.items()])
            future.add_done_callback(lambda f, names=list(values): self.result_callback(f, names))

    def result_callback(self, future: Future, names: list[str]) -> None:
        response = future.result()
        if response is None:
            return
        for name, result in zip(names, response.results):
            if not result.successful:
                self.get_logger().warn(f'/{self.target} rejected {name}: {result.reason}')

def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(ControllerNode, USAGE, args))


if __name__ == '__main__':
    main()
