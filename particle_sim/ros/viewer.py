"""The viewer node: a web page (viser) that shows a simulator live and tunes it through its services.

A ROS node of its own, like foxglove_bridge: it subscribes to the target's ``particles_cloud`` and markers
and to /diagnostics and /parameter_events, and sets parameters and presses the Trigger controls through the
target's services, so it runs on any host of the graph and takes nothing from the simulator's frames.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from ..core.params import VIEWER_TABLE, coerce
from .cloud import cloud_from_cdr, read_points
from .descriptors import ROS_TYPES, descriptor, widen
from .markers import from_cdr
from .page import CONTROLS, FLOAT16_ABOVE, Page, marker_particles, scene_points
from .param import plain
from .qos import PARTICLES_QOS
from .run import node_logger, run_node

USAGE = """usage: ros2 run particle_sim viewer [--ros-args -p port:=8080 -p target:=/simulator ...]
       .venv/bin/viewer [--ros-args ...]        (a machine with ROS from PyPI, after `make venv`)

Serves a web page that shows a running simulator live and tunes it: open http://localhost:8080 (the port
in the log) in a browser. The page works offline (viser's client is in its wheel).

  the scene       particles at their radius in the simulator's speed colours (particles_cloud, or the
                  SPHERE_LIST markers of a simulator publishing markers only), obstacle, generator and field
                  curve; drag a curve point and release it to set the curve
  the panel       every parameter of the target from its descriptors: sliders or number fields within the
                  stated range, checkboxes, text for lists; read-only ones greyed; a refusal shown with its
                  reason; values follow changes made elsewhere (controller, param set) via /parameter_events
  the buttons     pause, resume, step, reset, clear (the target's std_srvs/Trigger services)
  the status      simulated time, frame time, real-time factor and particle count from /diagnostics; says
                  when the target is gone and rebuilds the panel when it comes back

Parameters (docs/parameters.md):
"""
USAGE += '\n'.join(f'  {p.path:<11} {p.description}; default {p.default}' for p in VIEWER_TABLE)

STALE_FRAMES = 3.0  # [s] without a frame from a running target before the page says so
CONNECT_PERIOD = 1.0  # [s] between looks for the target (gone, new instance)
REQUEST_TIMEOUT = 5.0  # [s] a parameter request may go unanswered before it is sent again
BURST = 2.0  # frames drawn at once after a gap, within max_rate on average
SET_PERIOD = 0.05  # [s] between parameter requests: a dragged slider sends its newest value, one at a time


class ViewerNode(Node):
    """The page and the ROS side of it: frames in, parameter and control requests out."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('viewer', **kwargs)
        # `-p max_rate:=20` is an INTEGER, as YAML types it: widened to the declared double first.
        declared = {p.path: ROS_TYPES[p.kind] for p in VIEWER_TABLE}
        self._parameter_overrides.update({p.name: p for p in widen(list(self._parameter_overrides.values()),
                                                                   declared)})
        values = {}
        for p in VIEWER_TABLE:
            value = self.declare_parameter(p.path, p.default, descriptor(p)).value
            try:
                values[p.path] = coerce(p, value)
            except ValueError as error:  # run_node ends with this one line
                raise ValueError(f'parameter {error}') from None
        target = values['target']
        self.target = target if target.startswith('/') else '/' + target
        namespace = self.target.rsplit('/', 1)[0]
        self.max_points = values['max_points']
        max_rate = values['max_rate']
        self.page = Page(values['host'], values['port'], f'particle_sim {self.target}', self._queue_set,
                         self._queue_control)
        self.lock = threading.Lock()  # the page's requests come from viser's threads
        self.pending_sets: dict[str, Any] = {}
        self.pending_controls: list[str] = []
        self.sets_in_flight: dict[str, Any] = {}
        self.sets_sent_at = 0.0
        self.cloud: bytes | None = None
        self.cloud_time = 0.0
        self.markers: bytes | None = None
        self.markers_shown: bytes | None = None
        self.specs: list = []  # the newest scene markers read
        self.shown_cloud: bytes | None = None
        self.frames_sent, self.rate_window = 0, (time.monotonic(), 0)
        self.sent_rate: float | None = None
        self.frame_note = ''  # how the frames are thinned or packed, said on the page
        self.frame_time = 0.0  # when the newest cloud or markers came
        self.diagnostics: dict[str, str] = {}
        self.instance: str | None = None
        self.present = False
        self.probing = 0.0
        self.parameters = AsyncParameterClient(self, self.target)
        self.triggers = {name: self.create_client(Trigger, f'{self.target}/{name}') for name in CONTROLS}
        self.create_subscription(PointCloud2, f'{namespace}/particles_cloud', self._cloud, PARTICLES_QOS, raw=True)
        self.create_subscription(MarkerArray, f'{namespace}/particles', self._markers, PARTICLES_QOS, raw=True)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 10)
        self.create_subscription(ParameterEvent, '/parameter_events', self._parameter_event, 100)
        self.period = 1.0 / max_rate
        self.allowance, self.allowance_at = BURST, time.monotonic()
        self.create_timer(self.period / 2, self._tick)
        self.create_timer(SET_PERIOD, self._send_requests)
        self.create_timer(CONNECT_PERIOD, self._look_for_target)
        self._show_status()
        self.get_logger().info(f'viewer of {self.target} on http://{values["host"]}:{self.page.port} '
                               '(open it in a browser)')

    # -- frames ----------------------------------------------------------------------------------------------

    def _cloud(self, data: bytes) -> None:
        self.cloud = data
        self.cloud_time = self.frame_time = time.monotonic()
        self._draw_if_due()

    def _markers(self, data: bytes) -> None:
        self.markers, self.frame_time = data, time.monotonic()

    def _tick(self) -> None:
        self._draw_if_due()
        self._show_status()

    def _draw_if_due(self) -> None:
        """Draw what is new as it comes while the rate allows: max_rate frames a second on average, BURST at
        once after a pause, so frames that come bunched are not lost; one held back goes at the next tick. (A
        timer alone at the simulator's rate beats against its frames and drops some.)"""
        now = time.monotonic()
        self.allowance = min(BURST, self.allowance + (now - self.allowance_at) / self.period)
        self.allowance_at = now
        new = self.cloud is not self.shown_cloud or self.markers is not self.markers_shown
        if new and self.allowance >= 1.0:
            self.allowance -= 1.0
            self._draw()

    def _draw(self) -> None:
        """The newest frame to the page, once: a page slower than the frames gets the newest of them."""
        if self.markers is not None and self.markers is not self.markers_shown:
            self.markers_shown = self.markers
            try:
                specs = from_cdr(self.markers)
            except ValueError as error:
                self.get_logger().warn(f'markers not read: {error}', throttle_duration_sec=10.0)
                specs = []
            self.page.show_markers(specs)
            self.specs = specs
            if time.monotonic() - self.cloud_time > 1.0:  # no cloud: the markers carry the particles, if any
                found = marker_particles(specs)
                if found is not None:
                    positions, colors, radii = found
                    every = self._every(len(positions))
                    self._show(positions[::every], colors[::every], radii[::every], len(positions))
        if self.cloud is not None and self.cloud is not self.shown_cloud:
            self.shown_cloud = self.cloud
            try:
                points = read_points(cloud_from_cdr(self.cloud), ('x', 'y', 'z'), ('rgb', 'radius'), 10**8)
            except ValueError as error:
                self.get_logger().warn(f'particles_cloud not read: {error}', throttle_duration_sec=10.0)
                return
            count = len(points)
            kept = points[::self._every(count)]
            positions, colors = frame_arrays(kept)
            self._show(positions, colors, kept['radius'] if 'radius' in (points.dtype.names or ()) else None, count)

    def _every(self, count: int) -> int:
        """Every how many-th of ``count`` particles is shown: max_points at most."""
        return max(1, math.ceil(count / self.max_points))

    def _show(self, positions: np.ndarray, colors: np.ndarray, radii: np.ndarray | None, count: int) -> None:
        """Particles to the page: ``positions`` those kept (every k-th) of the ``count`` in the frame."""
        every = self._every(count)
        self.page.show_particles(positions, colors, radii, default_radius=0.02)
        if not self.page.camera_set and (self.specs or count):
            self.page.aim(scene_points(self.specs, positions))
        self.frames_sent += 1
        notes = [f'1 in {every} of {count} particles shown (max_points {self.max_points})'] if every > 1 else []
        if len(positions) > FLOAT16_ABOVE:
            notes.append(f'positions as float16 beyond {FLOAT16_ABOVE} particles (about 1 mm in 1 m)')
        self.frame_note = '; '.join(notes)

    # -- the target: found, gone, restarted ------------------------------------------------------------------

    def _look_for_target(self) -> None:
        if not self.parameters.services_are_ready():
            if self.present:
                self.get_logger().warn(f'{self.target} went away; waiting for it to come back')
            self.present, self.instance = False, None
            self.page.enable(False)
            return
        if not self.probing or time.monotonic() - self.probing > 3.0:  # a request to a killed server: again
            self.probing = time.monotonic()
            self.parameters.get_parameters(['instance']).add_done_callback(self._instance)

    def _instance(self, future: Any) -> None:
        self.probing = 0.0
        response = answer(future)
        if response is None or not response.values:
            return
        instance = response.values[0].string_value or 'no instance parameter'
        if instance == self.instance:  # known, or its panel on the way
            return
        self.instance = instance
        self.parameters.list_parameters().add_done_callback(self._listed)

    # The panel comes from three answers in turn; one lost (the target went meanwhile) starts it again.

    def _listed(self, future: Any) -> None:
        if (response := answer(future)) is None:
            self.instance = None
            return
        names = sorted(response.result.names)
        described = self.parameters.describe_parameters(names)
        described.add_done_callback(lambda f: self._described(f, names))

    def _described(self, future: Any, names: list[str]) -> None:
        if (response := answer(future)) is None:
            self.instance = None
            return
        descriptors = response.descriptors
        self.parameters.get_parameters(names).add_done_callback(lambda f: self._build(f, names, descriptors))

    def _build(self, future: Any, names: list[str], descriptors: list) -> None:
        if (response := answer(future)) is None:
            self.instance = None
            return
        values = {name: plain(value) for name, value in zip(names, response.values)}
        self.page.build_panel(descriptors, values)
        came_back = not self.present
        self.present = True
        self.page.enable(True)
        self.page.show_message(f'{self.target}: {len(self.page.widgets)} parameters ({self.instance})')
        self.get_logger().info(f'{self.target} ({"new instance " if came_back else ""}{self.instance}): '
                               f'{len(self.page.widgets)} parameters on the panel')

    def _parameter_event(self, event: ParameterEvent) -> None:
        if event.node != self.target:
            return
        for parameter in list(event.new_parameters) + list(event.changed_parameters):
            self.page.show_value(parameter.name, plain(parameter.value))

    def _diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            if status.name == f'particle_sim: {self.target}':
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.diagnostics['message'] = status.message

    def _show_status(self) -> None:
        now = time.monotonic()
        start, sent = self.rate_window
        if now - start >= 2.0:
            self.sent_rate = (self.frames_sent - sent) / (now - start)
            self.rate_window = (now, self.frames_sent)
        if not self.present:
            text = f'**{self.target}: not found** — waiting for it (`ros2 run particle_sim simulator`)'
        else:
            d = self.diagnostics
            state = 'paused' if d.get('paused') == 'True' else 'running'
            text = f'**{self.target}** {state}'
            if d:
                text += (f' · t {float(d["simulated_s"]):.2f} s · frame {float(d["frame_ms"]):.1f} ms · '
                         f'real-time ×{float(d["real_time_factor"]):.2f} · {d["particles"]} particles')
            if state == 'running' and now - self.frame_time > STALE_FRAMES:
                text += f' · no frame for {now - self.frame_time:.0f} s'
        shown = f'page: {self.sent_rate:.1f} frames/s' if self.sent_rate is not None else ''
        self.page.show_status(text + '\n\n' + ' · '.join(x for x in (shown, self.frame_note) if x))

    # -- requests from the page ------------------------------------------------------------------------------

    def _queue_set(self, name: str, value: Any) -> None:
        with self.lock:
            self.pending_sets[name] = value

    def _queue_control(self, name: str) -> None:
        with self.lock:
            self.pending_controls.append(name)

    def _send_requests(self) -> None:
        """One request at a time, the newest value of each parameter: a dragged slider never queues up. A set
        unanswered for REQUEST_TIMEOUT (its target went) goes again with the next, unless a newer value came."""
        if not self.present:
            return
        if self.sets_in_flight:
            if time.monotonic() - self.sets_sent_at < REQUEST_TIMEOUT:
                return
            with self.lock:
                self.pending_sets = {**self.sets_in_flight, **self.pending_sets}
            self.sets_in_flight = {}
        with self.lock:
            controls, self.pending_controls = self.pending_controls, []
            sets, self.pending_sets = self.pending_sets, {}
        for name in controls:
            self.triggers[name].call_async(Trigger.Request()).add_done_callback(
                lambda f, name=name: self._controlled(f, name))
        if sets:
            self.sets_in_flight, self.sets_sent_at = sets, time.monotonic()
            parameters = [Parameter(name, value=value) for name, value in sets.items()]
            self.parameters.set_parameters(parameters).add_done_callback(lambda f: self._set(f, sets))

    def _controlled(self, future: Any, name: str) -> None:
        if (response := answer(future)) is not None:
            self.page.show_message(f'{name}: {response.message}', error=not response.success)

    def _set(self, future: Any, sets: dict) -> None:
        if sets is not self.sets_in_flight or (response := answer(future)) is None:
            return  # given up on already, or lost: sent again
        self.sets_in_flight = {}
        results = response.results
        refused = {name: result.reason for name, result in zip(sets, results) if not result.successful}
        for name, reason in refused.items():
            self.get_logger().info(f'{self.target} refused {name}: {reason}')
        if refused:
            self.page.show_message('; '.join(f'{name} refused: {reason}' for name, reason in refused.items()),
                                   error=True)
            self.parameters.get_parameters(list(refused)).add_done_callback(
                lambda f: self._show_values(list(refused), f))
        else:
            self.page.show_message('set: ' + ', '.join(
                f'{name} = {value:g}' if isinstance(value, float) else name for name, value in sets.items()))

    def _show_values(self, names: list[str], future: Any) -> None:
        """The target's values back on the panel (after a refusal the widget showed what was refused)."""
        response = answer(future)
        for name, value in zip(names, response.values if response is not None else []):
            self.page.show_value(name, plain(value))

    def destroy_node(self) -> None:
        self.page.close()
        node_logger(self).info('viewer stopped')
        super().destroy_node()


def answer(future: Any) -> Any:
    """A service call's response, or None when it failed (the server went while it was asked)."""
    try:
        return future.result()
    except Exception:  # rclpy sets the exception of a call that could not complete
        return None


def frame_arrays(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (float16 beyond FLOAT16_ABOVE points, as the page sends them: no second cast) and uint8
    colours from the packed rgb field (grey without one) of a cloud's structured points."""
    count = len(points)
    positions = np.empty((count, 3), np.float16 if count > FLOAT16_ABOVE else np.float32)
    for axis, name in enumerate('xyz'):
        positions[:, axis] = points[name]
    colors = np.full((count, 3), 200, np.uint8)
    fields: Mapping = points.dtype.fields or {}
    if 'rgb' in fields and fields['rgb'][0].itemsize == 4:
        rgb = points['rgb'].view(np.uint32)  # 0x00RRGGBB
        colors[:, 0], colors[:, 1], colors[:, 2] = rgb >> 16 & 255, rgb >> 8 & 255, rgb & 255
    return positions, colors


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(ViewerNode, USAGE, args))


if __name__ == '__main__':
    main()
