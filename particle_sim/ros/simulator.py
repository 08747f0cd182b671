"""The simulator node: runs a World at the scene's rate, publishes MarkerArray, takes ROS parameters."""
from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException, ParameterNotDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMessage
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from ..core import Scene, UnstableStep, World
from ..core.jit import cache_location, compile_counts
from ..core.params import NODE_TABLE, OLD_ROS_NAMES, TABLE, coerce
from . import markers
from .cloud import cloud_cdr, read_spawn_cloud
from .config import resolve_scene
from .descriptors import ROS_TYPES, descriptor, from_ros, runtime_params, to_ros, widen
from .live_view import LiveView
from .qos import CLOCK_QOS, particles_qos
from .run import node_logger, run_node
from .simulation_services import serve_simulation_interfaces

POINT_PATHS = {p.path for p in TABLE if p.kind == 'points'}
NODE_PARAMS = {p.ros_name: p for p in NODE_TABLE}


# [s] of wall time the flights of a frame may take: with kicks and both messages, no accepted value makes a frame
# of the shipped scenes take over 0.5 s (README, guarantees).
FLIGHT_TIME_LIMIT = 0.3
# [s] frames run back to back in one timer callback at real_time_factor 0: the hand-off of the multi-threaded
# executor costs about 1 ms a frame (a 1 000-particle gas: 14x real time with a callback a frame, 25x without)
FAST_SLICE = 0.05
PAUSED_PERIOD = 0.5  # [s]: while paused the current frame is published again this often, for late viewers

USAGE = """usage: ros2 run particle_sim simulator [--ros-args -p scene:=NAME_OR_PATH ...]
       .venv/bin/simulator [--ros-args ...]        (a machine with ROS from PyPI, after `make venv`)

Runs a particle_sim scene and publishes it as visualization_msgs/MarkerArray on `particles` and
sensor_msgs/PointCloud2 on `particles_cloud` (parameter outputs), the
simulated time on /clock (rosgraph_msgs/Clock; run other nodes with use_sim_time:=true), and
diagnostics on /diagnostics about once a second. Frames are paced by wall time, so the simulator runs
the same with use_sim_time true or false.

Services (std_srvs/Trigger): ~/pause, ~/resume, ~/step (one frame, while paused), ~/reset (the scene's
initial state, same seed, current parameters; simulated time starts again at 0), ~/clear (remove every
particle). Where the simulation_interfaces package is importable, also its standard services:
get_simulator_features, get_simulation_state, set_simulation_state (playing, paused, stopped = paused and
reset), step_simulation (N frames, while paused) and reset_simulation (SCOPE_ALL).

Topic ~/spawn (sensor_msgs/PointCloud2 in frame_id's frame, float fields x y z vx vy vz, optional radius
mass): particles added at the next frame; a cloud with any bad point is refused whole. What became of each
cloud (the count added, or the reason for the refusal) comes on ~/spawn_result (diagnostic_msgs/
DiagnosticArray stamped with the cloud's stamp), in the log and in the diagnostics' spawn counts.

Node parameters:
  scene             scene file path, or the name of a file in share/particle_sim/config/scenes/ (default fountain)
  frame_id          header.frame_id of everything published (default world)
  color_scale       speed shown as full red [m/s] (default 2.0)
  real_time_factor  simulated seconds per wall second; 0: as fast as the machine allows (default 1.0)
  outputs           ['markers', 'cloud'] (default both): cloud only leaves obstacle, generator, curve as markers
  particles_depth   queue depth of particles and particles_cloud, set at start (default 5)
  threads           cores for the parallel kernels, set at start (default -1: the scene's; 0: all)
  foxglove_port     Foxglove live view (WebSocket) on this port, 0: off (default 0); foxglove_host 127.0.0.1

Runtime parameters come from the scene's effects (only those present are declared), e.g.
  blend, field_curve, field_speed   (effects.field)
  k, gravity_softening              (effects.gravity)
  generator_rate, lifetime          (effects.generator)
  restitution, max_events_per_frame (effects.collisions)
`ros2 param describe /simulator NAME` (or `.venv/bin/param describe /simulator NAME`) gives each one's
unit and range; docs/parameters.md lists them all."""


class SimulatorNode(Node):
    """The simulation as a ROS node: a World stepped on a wall-clock timer, its parameters and controls as ROS
    parameters and services, its particles published every frame."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('simulator', **kwargs)
        # Frames run in a group of their own; the services that change the world take world_lock, which a frame
        # holds, and a frame run back to back (real_time_factor 0) gives way as soon as one waits. One group
        # for all of them would starve every other callback of it behind a timer of period 0.
        self.world_lock = threading.Lock()
        self.stopping = False  # destroy_node has begun: no frame starts
        self.live_view: LiveView | None = None
        if self.get_parameter('use_sim_time').value:
            # The simulator is the clock: it publishes /clock and paces frames by the wall clock. Under
            # use_sim_time rclpy would subscribe it to its own /clock (a thousand messages a second at
            # real_time_factor 0, which cost its executor half a core), so its node clock stays the wall's.
            self._time_source.ros_time_is_active = False
            self._time_source.detach_node()
            self.get_logger().info('use_sim_time: this node publishes /clock; it keeps the wall clock itself')
        self.declare_parameter('scene', 'fountain', ParameterDescriptor(
            description='scene file path, or name in share/particle_sim/config/scenes/', read_only=True))
        self.declare_parameter('instance', f'{os.getpid()}-{time.time_ns()}', ParameterDescriptor(
            description='this run of the simulator (changes on every start: clients re-send their values)',
            read_only=True))
        scene_path = resolve_scene(self.get_parameter('scene').value)
        self.scene_name = scene_path.stem
        started = time.perf_counter()
        scene = Scene.from_yaml(scene_path)
        # `-p k:=5` and a params file's `k: 5` are INTEGERs, as `param set` values are: widen them before the
        # declarations type-check them, exactly as the pre-set callback does at run time.
        self.declared_types = {name: ROS_TYPES[p.kind] for name, p in
                               {**{p.ros_name: p for p in runtime_params(scene)}, **NODE_PARAMS}.items()}
        self._parameter_overrides.update({p.name: p for p in widen(list(self._parameter_overrides.values()),
                                                                   self.declared_types)})
        self.declare_parameter('threads', NODE_PARAMS['threads'].default, descriptor(NODE_PARAMS['threads']))
        threads = self._check_start_value('threads', NODE_PARAMS['threads'], self.get_parameter('threads').value)
        if threads >= 0:
            scene = scene.with_values({'threads': threads})
        # A frame of a copy of the world compiles (or loads) the kernels this scene uses before the first frame;
        # the world itself starts untouched (a snapshot would not hold the effects' own state, as the
        # generator's fraction of a particle still to emit).
        World(scene).step(1)
        self.world = World(scene, FLIGHT_TIME_LIMIT)
        self.pending: dict[str, object] = {}
        # The world's scene with the pending changes, validated once as they come: a request is checked against
        # it, so that a waiting 10 000-point curve is not checked again with every request (25 ms each).
        self.pending_scene: Scene | None = None
        # (the request, the scene it was checked against, its values read, the scene checked): validate_callback's
        self.validated: tuple = ((), None, {}, None)
        self.spawns: list[dict] = []
        # Parameter requests are answered on a thread of their own (run_node's executor has three), so that they
        # never wait for a frame; what they and the frames share is taken under this lock.
        self.pending_lock = threading.Lock()
        self.waiting_for_world = 0
        self.frame_group = MutuallyExclusiveCallbackGroup()
        self.control_group = ReentrantCallbackGroup()
        self.reverting = False
        self._declare_parameters()
        self._log_start(scene_path, time.perf_counter() - started)

        self.paused = False
        qos = particles_qos(self.get_parameter('particles_depth').value)
        self.publisher = self.create_publisher(MarkerArray, 'particles', qos)
        self.cloud_publisher = self.create_publisher(PointCloud2, 'particles_cloud', qos)
        self.clock_publisher = self.create_publisher(ClockMessage, '/clock', CLOCK_QOS)
        self.diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        controls = {'pause': self.pause, 'resume': self.resume, 'step': self.step, 'reset': self.reset,
                    'clear': self.clear}
        for name, control in controls.items():
            self.create_service(Trigger, f'~/{name}', self._trigger(control), callback_group=self.control_group)
        self.standard_services = serve_simulation_interfaces(self)
        self.get_logger().info('simulation_interfaces services: get_simulator_features, get/set_simulation_state, '
                               'step_simulation, reset_simulation' if self.standard_services else
                               'simulation_interfaces not importable: its services are not served (README: '
                               '"The standard simulation services")')
        self.create_subscription(PointCloud2, '~/spawn', self.spawn_callback, 10, callback_group=self.control_group)
        self.spawn_results = self.create_publisher(DiagnosticArray, '~/spawn_result', 10)
        self.spawn_counts: dict[str, Any] = {'accepted': 0, 'refused': 0, 'last': ''}
        self.frame_spawns: list = []  # the stamps of the clouds spawned at the frame being made
        self.frame_seconds: list[float] = []
        self._start_window()
        wall = Clock(clock_type=ClockType.STEADY_TIME)  # never the ROS clock: under use_sim_time it is ours
        self.timer = self.create_timer(self.world.scene.dt, self.frame_callback, clock=wall,
                                       callback_group=self.frame_group)
        self._pace()
        self.diagnostics_timer = self.create_timer(1.0, self.diagnostics_callback, clock=wall,
                                                   callback_group=self.control_group)
        if self.get_parameter('foxglove_port').value:
            self.live_view = LiveView(self.get_parameter('foxglove_host').value,
                                      self.get_parameter('foxglove_port').value, self.get_namespace(),
                                      self._parameter_values, self._set_from_foxglove,
                                      {f'{self.get_fully_qualified_name()}/{name}': control
                                       for name, control in controls.items()})
            self.get_logger().info(f'Foxglove live view on ws://{self.get_parameter("foxglove_host").value}:'
                                   f'{self.live_view.port} (open a connection to it in the Foxglove app)')

    # -- parameters ------------------------------------------------------------------------------------------

    def _declare_parameters(self):
        self.by_ros_name = {p.ros_name: p for p in runtime_params(self.world.scene)}
        self.add_pre_set_parameters_callback(self.widen_callback)
        for name, param in NODE_PARAMS.items():
            if self.has_parameter(name):  # threads: declared before the world was made
                continue
            value = self.declare_parameter(name, param.default, descriptor(param)).value
            self._check_start_value(name, param, value)
        start_values = {}
        for name, param in self.by_ros_name.items():
            value = self.declare_parameter(name, to_ros(param, self.world.scene.get(param.path)),
                                           descriptor(param)).value
            start_values[param.path] = self._check_start_value(name, param, from_ros(param, value))
        self.world.set_many(start_values)  # together, as one file: the effects are configured once
        self.add_on_set_parameters_callback(self.validate_callback)
        self.add_post_set_parameters_callback(self.queue_callback)

    def widen_callback(self, parameters: list[Parameter]) -> list[Parameter]:
        """Pre-set: names the undeclared ones (rclpy's own refusal lists none), then widens integers for doubles."""
        undeclared = [p.name for p in parameters if not self.has_parameter(p.name)]
        renamed = [f'{name} is now {OLD_ROS_NAMES[name]}' for name in undeclared if name in OLD_ROS_NAMES]
        if renamed:
            raise ParameterNotDeclaredException(f'{", ".join(undeclared)} ({"; ".join(renamed)})')
        if undeclared:
            raise ParameterNotDeclaredException(f'{", ".join(undeclared)} (`param list '
                                                f'{self.get_fully_qualified_name()}` shows the ones this scene '
                                                'declares)')
        return widen(parameters, self.declared_types)

    @staticmethod
    def _check_start_value(name: str, param, value):
        """A value from a params file, checked like the scene; ValueError names the parameter."""
        try:
            return coerce(param, value)
        except ValueError as error:
            raise ValueError(f'parameter {name}: {error}') from None

    def validate_callback(self, parameters: list[Parameter]) -> SetParametersResult:
        """Only validates: against the scene with the changes already waiting, as one file would be. The scene
        it checked and the values it read wait for ``queue_callback`` (a 10 000-point curve: 25 ms a check)."""
        with self.pending_lock:
            base = scene = self.pending_scene or self.world.scene
        values = {}
        for p in parameters:
            try:
                if p.name in NODE_PARAMS:
                    coerce(NODE_PARAMS[p.name], p.value)
                elif p.name in self.by_ros_name:
                    param = self.by_ros_name[p.name]
                    values[p.name] = from_ros(param, p.value)
                    scene = scene.with_value(param.path, values[p.name])
            except ValueError as error:
                reason = str(error).removeprefix(f'{scene.source}: ')
                reason = reason if reason.startswith(f'{p.name}: ') else f'{p.name}: {reason}'  # said once
                return SetParametersResult(successful=False, reason=reason)
        self.validated = (parameters, base, values, scene)
        return SetParametersResult(successful=True)

    def queue_callback(self, parameters: list[Parameter]) -> None:
        """After a successful set: scene changes wait for the next frame; the pace changes now. The request's
        scene is the one ``validate_callback`` checked, unless another change came in between."""
        validated, base, values, scene = self.validated
        checked = validated is parameters
        with self.pending_lock:
            reuse = checked and (self.pending_scene or self.world.scene) is base
            for p in parameters:
                if p.name in self.by_ros_name and not self.reverting:
                    param = self.by_ros_name[p.name]
                    value = values[p.name] if checked else from_ros(param, p.value)
                    self.pending[param.path] = value
                    if not reuse:
                        self.pending_scene = (self.pending_scene or self.world.scene).with_value(param.path, value)
            if reuse and values and not self.reverting:
                self.pending_scene = scene
        for p in parameters:
            if p.name == 'real_time_factor':
                self._pace()
        if self.live_view is not None:
            self.live_view.parameters_changed({p.name: p.value for p in parameters})

    def _parameter_values(self, names: list[str]) -> dict:
        """{name: value} of the declared parameters among ``names`` (all of them for none), for the live view."""
        names = names or sorted(self._parameters)
        return {name: self.get_parameter(name).value for name in names if self.has_parameter(name)}

    def _set_from_foxglove(self, values: dict) -> list[str]:
        """Set parameters as ``param set`` does, one by one, through the same callbacks; the refusal reasons."""
        reasons = []
        for name, value in values.items():
            try:
                result = self.set_parameters([Parameter(name, value=value)])[0]
            except (ParameterException, TypeError, ValueError) as error:
                reasons.append(f'{name}: not set: {error}')
                continue
            if not result.successful:
                reasons.append(f'{name}: not set: {result.reason}')
        return reasons

    def _apply_pending(self) -> tuple[tuple | None, dict, int]:
        """Apply the waiting parameter changes and spawn clouds; returns the world's snapshot from before them
        (None when nothing waited: a frame with nothing to take back copies no state), the old values of what
        changed, and how many particles were spawned."""
        with self.pending_lock:
            pending, self.pending = self.pending, {}
            spawns, self.spawns = self.spawns, []
        saved = self.world.snapshot() if pending or spawns else None
        old = {}
        if pending:
            old = {path: self.world.scene.get(path) for path in pending}
            try:
                self.world.set_many(pending)
            except ValueError as error:  # valid alone, not with a reset's or a rollback's values: keep the old
                self._revert_parameters(old)
                self.get_logger().warn(f'not applied, the old values are back: {error}')
                old = {}
            self._rebase_pending()
            scalars = [f'{path} = {value}' for path, value in pending.items() if path not in POINT_PATHS]
            if old and scalars:
                self.get_logger().info('applied ' + ', '.join(scalars))
            if old and POINT_PATHS & pending.keys():
                # The controller animates the curve several times a second: say so once in 10 s.
                self.get_logger().info('applied a new field curve', throttle_duration_sec=10.0)
        spawned = 0
        self.frame_spawns = []
        for cloud in spawns:
            try:
                ids = self.world.add_particles(cloud['positions'], cloud['velocities'], cloud.get('radii'),
                                               cloud.get('masses'))
                spawned += len(ids)
                self.frame_spawns.append(cloud['stamp'])
                self._spawn_result(cloud['stamp'], f'spawned {len(ids)} particles (ids {ids[0]}..{ids[-1]})'
                                   if len(ids) else 'spawn: an empty cloud', len(ids))
            except ValueError as error:
                self._spawn_result(cloud['stamp'], f'spawn refused, nothing added: {error}')
        return saved, old, spawned

    def _spawn_result(self, stamp: Any, text: str, accepted: int | None = None) -> None:
        """Say what became of a spawn cloud: in the log, on ~/spawn_result (stamped with the cloud's stamp) and in
        the diagnostics' counts; ``accepted`` None means refused."""
        if accepted is None:
            self.spawn_counts['refused'] += 1
            self.get_logger().warn(text)
        else:
            self.spawn_counts['accepted'] += 1
            self.get_logger().info(text)
        self.spawn_counts['last'] = text
        status = DiagnosticStatus(level=DiagnosticStatus.OK if accepted is not None else DiagnosticStatus.ERROR,
                                  name=f'particle_sim: {self.get_fully_qualified_name()} spawn',
                                  hardware_id='particle_sim', message=text,
                                  values=[KeyValue(key='accepted', value=str(accepted or 0))])
        result = DiagnosticArray(status=[status])
        result.header.stamp = stamp
        result.header.frame_id = self.get_parameter('frame_id').value
        self.spawn_results.publish(result)

    def _rebase_pending(self) -> None:
        """The changes that came while the world's scene changed, validated against it as it is now."""
        with self.pending_lock:
            try:
                self.pending_scene = self.world.scene.with_values(self.pending) if self.pending else None
            except ValueError:  # valid against the old values only: they wait, and apply or refuse as a whole
                self.pending_scene = None

    def _recover(self, saved: tuple | None, old: dict, spawned: int, error: UnstableStep) -> None:
        """A refused frame never repeats: what came with it (parameter changes, spawns) is taken back, or, when
        nothing did, the particle that went bad is removed; the log names the cause either way."""
        if saved is not None and (old or spawned):
            self.world.restore(saved)  # before this frame's spawns
            if old:
                self.world.set_many(old)
                self._revert_parameters(old)
                self._rebase_pending()
            by_path = {p.path: name for name, p in self.by_ros_name.items()}
            undone = [by_path[path] for path in old] + ([f'the spawn of {spawned} particles'] if spawned else [])
            for stamp in self.frame_spawns:
                self.spawn_counts['accepted'] -= 1  # counted when it was added: now it is refused instead
                self._spawn_result(stamp, f'spawn taken back with its frame, nothing added: {error}')
            self.get_logger().warn(f'rolled back {", ".join(undone)}: {error}; the simulation goes on from the '
                                   'state before them')
            return
        self.world.remove([error.particle_id])
        self.get_logger().warn(f'removed particle id {error.particle_id}: {error}; the simulation goes on without '
                               'it (if this repeats, change the parameters of that effect or call ~/reset)',
                               throttle_duration_sec=5.0)

    def _revert_parameters(self, old: dict) -> None:
        """Set the ROS parameters of these scene paths back to ``old``'s values, without queueing them again."""
        by_path = {p.path: name for name, p in self.by_ros_name.items()}
        self.reverting = True
        try:
            self.set_parameters([Parameter(by_path[path], value=to_ros(self.by_ros_name[by_path[path]], value))
                                 for path, value in old.items()])
        finally:
            self.reverting = False

    # -- time and control ------------------------------------------------------------------------------------

    def _pace(self):
        """Frame period on the wall clock: dt / real_time_factor, as fast as possible at 0, slow when paused."""
        factor = self.get_parameter('real_time_factor').value
        period = PAUSED_PERIOD if self.paused else (self.world.scene.dt / factor if factor > 0 else 0.0)
        self.timer.timer_period_ns = int(period * 1e9)
        self.timer.reset()

    def frame_callback(self) -> None:
        if self.stopping or self.waiting_for_world or not self.world_lock.acquire(blocking=False):
            return  # a service has the world: this frame comes at the next tick
        try:
            if self.paused:
                self._apply_pending()
                self.publish_frame()
                return
            self.advance()
            if self.timer.timer_period_ns == 0:  # as fast as it can: frames back to back for a slice, each one
                started = time.perf_counter()   # published, sparing the executor a hand-off per frame
                while not (self.paused or self.waiting_for_world) and self.timer.timer_period_ns == 0 and \
                        time.perf_counter() - started < FAST_SLICE:
                    self.advance()
        finally:
            self.world_lock.release()

    @contextlib.contextmanager
    def holding_world(self) -> Iterator[None]:
        """The world to a service alone: the running frame finishes first (frames give way while one waits)."""
        with self.pending_lock:
            self.waiting_for_world += 1
        try:
            if not self.world_lock.acquire(timeout=5.0):
                raise RuntimeError('the simulator is stopping')
            try:
                yield
            finally:
                self.world_lock.release()
        finally:
            with self.pending_lock:
                self.waiting_for_world -= 1

    def advance(self) -> None:
        """One frame: waiting changes, the physics, then /clock and the markers."""
        started = time.perf_counter()
        saved, old, spawned = self._apply_pending()
        try:
            self.world.step(1)
        except UnstableStep as error:
            self._recover(saved, old, spawned, error)
        self.publish_frame()
        self.frame_seconds.append(time.perf_counter() - started)

    def publish_frame(self) -> None:
        stamp_ns = round(self.world.time * 1e9)
        stamp = Time(nanoseconds=stamp_ns).to_msg()
        clock = ClockMessage(clock=stamp)
        self.clock_publisher.publish(clock)
        # Markers outlive three frame periods (at least 1 s), so they vanish soon after the simulator dies.
        lifetime = max(1.0, 3e-9 * self.timer.timer_period_ns)
        outputs, frame_id = self.get_parameter('outputs').value, self.get_parameter('frame_id').value
        color_scale = self.get_parameter('color_scale').value
        specs = markers.describe(self.world, color_scale, lifetime, particles='markers' in outputs)
        marker_bytes = markers.to_cdr(specs, frame_id, stamp.sec, stamp.nanosec)
        self.publisher.publish(marker_bytes)
        cloud_bytes = cloud_cdr(self.world, frame_id, stamp.sec, stamp.nanosec, color_scale) \
            if 'cloud' in outputs else None
        if cloud_bytes is not None:
            self.cloud_publisher.publish(cloud_bytes)
        if self.live_view is not None:
            self.live_view.log('particles', marker_bytes, stamp_ns)
            if cloud_bytes is not None:
                self.live_view.log('particles_cloud', cloud_bytes, stamp_ns)
            self.live_view.log('clock', serialize_message(clock), stamp_ns)
            self.live_view.time(stamp_ns)

    # The controls, each under the world: the Trigger services below and the simulation_interfaces services
    # (simulation_services.py) call them. Each returns (success, message).

    def pause(self) -> tuple[bool, str]:
        with self.holding_world():
            message = 'already paused' if self.paused else 'paused'
            self.paused = True
            self._pace()
            return True, message

    def resume(self) -> tuple[bool, str]:
        with self.holding_world():
            message = 'resumed' if self.paused else 'already running'
            self.paused = False
            self._start_window()
            self._pace()
            return True, message

    def step(self, frames: int = 1) -> tuple[bool, str]:
        with self.holding_world():
            if not self.paused:
                return False, 'running: call ~/pause first; ~/step advances a paused one'
            for _ in range(frames):
                self.advance()
            return True, f'frame {self.world.frame}, t = {self.world.time:.6f} s'

    def reset(self) -> tuple[bool, str]:
        with self.holding_world():
            self.world = World(self.world.scene, FLIGHT_TIME_LIMIT)  # the scene as it is now: the current values
            self._start_window()
            self.publish_frame()
            message = f'reset to t = 0 with {self.world.count_alive} particles'
            self.get_logger().info(message)
            return True, message

    def clear(self) -> tuple[bool, str]:
        with self.holding_world():
            message = f'removed {self.world.clear()} particles'
            self.publish_frame()
            self.get_logger().info(message)
            return True, message

    def _trigger(self, control: Callable[[], tuple[bool, str]]) -> Callable:
        """A std_srvs/Trigger callback that runs ``control``."""
        def callback(request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            response.success, response.message = control()
            return response
        return callback

    def spawn_callback(self, cloud: PointCloud2) -> None:
        frame_id = self.get_parameter('frame_id').value
        try:
            if cloud.header.frame_id not in ('', frame_id):
                raise ValueError(f"the cloud is in frame '{cloud.header.frame_id}', the simulator's is '{frame_id}' "
                                 '(there is no TF here to transform it)')
            table = read_spawn_cloud(cloud, self.world.particles.capacity)
        except ValueError as error:
            self._spawn_result(cloud.header.stamp, f'spawn refused, nothing added: {error}')
            return
        table['stamp'] = cloud.header.stamp
        with self.pending_lock:
            self.spawns.append(table)

    # -- diagnostics -----------------------------------------------------------------------------------------

    def _start_window(self):
        self.window_start = (time.perf_counter(), self.world.time, self.world.stats['pp_collisions'])

    def diagnostics_callback(self) -> None:
        with self.holding_world():
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        now = time.perf_counter()
        wall0, sim0, collisions0 = self.window_start
        stats = self.world.stats
        wall = max(now - wall0, 1e-9)
        rtf = (self.world.time - sim0) / wall
        collisions = stats['pp_collisions']
        self._start_window()
        frame_ms = 1e3 * sum(self.frame_seconds) / max(len(self.frame_seconds), 1)
        self.frame_seconds = []
        wanted = self.get_parameter('real_time_factor').value
        values = {'particles': self.world.count_alive, 'frame': self.world.frame, 'frame_ms': round(frame_ms, 3),
                  'real_time_factor': round(rtf, 3), 'real_time_factor_wanted': wanted, 'paused': self.paused,
                  'collisions_per_s': round((collisions - collisions0) / wall, 1),
                  'budget_hits': stats['budget_hits'], 'simulated_s': round(self.world.time, 3),
                  'scene': self.scene_name, 'color_scale': self.get_parameter('color_scale').value,
                  'spawns_accepted': self.spawn_counts['accepted'], 'spawns_refused': self.spawn_counts['refused'],
                  'last_spawn': self.spawn_counts['last']}
        values.update({f'{k}_ms': round(1e3 * v, 3) for k, v in stats.items() if k.startswith('time.')})
        slow = not self.paused and wanted > 0 and rtf < 0.9 * wanted
        message = 'paused' if self.paused else f'real-time factor {rtf:.2f}' + (
            f' of {wanted:g} wanted (frames take longer than the period)' if slow else '')
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if slow else DiagnosticStatus.OK,
            name=f'particle_sim: {self.get_fully_qualified_name()}', hardware_id='particle_sim', message=message,
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = Time(nanoseconds=round(self.world.time * 1e9)).to_msg()
        self.diagnostics.publish(msg)
        if self.live_view is not None:
            self.live_view.log('diagnostics', serialize_message(msg), round(self.world.time * 1e9))

    def _log_start(self, scene_path: Path, seconds: float):
        compiled, cached = compile_counts()
        if compiled:
            self.get_logger().info(f'numba: compiled {compiled} kernels in {seconds:.1f} s (first start; cached in '
                                   f'{cache_location()})')
        else:
            self.get_logger().info(f'numba: {cached} kernels loaded from the cache in {seconds:.1f} s')
        effects = sorted(s for s in self.world.scene.sections if s.startswith('effects.'))
        self.get_logger().info(f'scene {scene_path}: {", ".join(e[8:] for e in effects) or "no effects"}; '
                               f'{self.world.count_alive} particles, {1 / self.world.scene.dt:g} Hz; '
                               f'parameters: {", ".join(sorted(self.by_ros_name)) or "none"}')

    def destroy_node(self) -> None:
        """Let a frame or service in flight finish (rclpy's multi-threaded executor does not wait for them:
        publishing from a destroyed node crashed the process), stop the live view and say how far it got,
        then destroy the node."""
        self.stopping = True
        self.world_lock.acquire(timeout=5.0)
        if self.live_view is not None:
            self.live_view.close()
            self.live_view = None
        node_logger(self).info(f'stopping after {self.world.frame} frames ({self.world.time:.2f} s simulated)')
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(SimulatorNode, USAGE, args, threads=3))  # parameters and services beside the frames


if __name__ == '__main__':
    main()
