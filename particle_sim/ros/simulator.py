"""The simulator node: runs a World at the scene's rate, publishes MarkerArray, takes ROS parameters."""
from __future__ import annotations

import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from ..core import Scene, World
from ..core.jit import cache_location, compile_counts
from ..core.params import TABLE, coerce
from . import markers
from .memory import keep_freed_memory
from .parameters import ROS_TYPES, descriptor, from_ros, runtime_params, to_ros, widen
from .run import node_logger, run_node

POINT_PATHS = {p.path for p in TABLE if p.kind == 'points'}
PARTICLES_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=5)

USAGE = """usage: ros2 run particle_sim simulator [--ros-args -p scene:=NAME_OR_PATH ...]

Runs a particle_sim scene and publishes it as visualization_msgs/MarkerArray on `particles`,
with diagnostics on /diagnostics about once a second.

Node parameters:
  scene        scene file path, or the name of a file in share/particle_sim/config/scenes/ (default fountain)
  frame_id     header.frame_id of the markers (default world)
  color_scale  speed shown as full red [m/s] (default 2.0)

Runtime parameters come from the scene's effects (only those present are declared), e.g.
  blend, field_curve, field_speed   (effects.field)
  k, gravity_softening              (effects.gravity)
  generator_rate, lifetime          (effects.generator)
  restitution, max_events_per_frame (effects.collisions)
`ros2 param describe /simulator NAME` gives each one's unit and range; docs/parameters.md lists them all."""


def scene_directories() -> list[Path]:
    """Installed scenes first (ament index), then the source tree's."""
    folders = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            folders.append(Path(get_package_share_directory('particle_sim')) / 'config' / 'scenes')
        except (PackageNotFoundError, OSError):  # not installed, or no AMENT_PREFIX_PATH at all
            pass
    except ImportError:
        pass
    folders.append(Path(__file__).resolve().parents[2] / 'config' / 'scenes')
    return [f for f in folders if f.is_dir()]


def resolve_scene(name_or_path: str) -> Path:
    """A scene file from a path, or from a name (with or without .yaml) in the scene folders."""
    path = Path(name_or_path).expanduser()
    if path.is_file():
        return path
    stem = name_or_path[:-5] if name_or_path.endswith('.yaml') else name_or_path
    for folder in scene_directories():
        if (folder / f'{stem}.yaml').is_file():
            return folder / f'{stem}.yaml'
    names = sorted({p.stem for folder in scene_directories() for p in folder.glob('*.yaml')})
    raise FileNotFoundError(f"scene '{name_or_path}': no such file, and not one of the installed scenes "
                            f"({', '.join(names)})")


class SimulatorNode(Node):
    def __init__(self, **kwargs):
        super().__init__('simulator', **kwargs)
        keep_freed_memory()
        self.declare_parameter('scene', 'fountain', ParameterDescriptor(
            description='scene file path, or name in share/particle_sim/config/scenes/', read_only=True))
        self.declare_parameter('frame_id', 'world', ParameterDescriptor(description='header.frame_id of markers'))
        self.declare_parameter('color_scale', 2.0, ParameterDescriptor(
            description='speed drawn as full red [m/s]'))
        scene_path = resolve_scene(self.get_parameter('scene').value)
        started = time.perf_counter()
        scene = Scene.from_yaml(scene_path)
        World(scene).step(1)  # compiles (or loads) the kernels this scene uses before the first frame
        self.world = World(scene)
        self._declare_scene_parameters()
        self._log_start(scene_path, time.perf_counter() - started)

        self.pending: dict[str, object] = {}
        self.publisher = self.create_publisher(MarkerArray, 'particles', PARTICLES_QOS)
        self.diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.frame_seconds = []
        self.window_start = (time.perf_counter(), self.world.time, self.world.stats['pp_collisions'])
        self.timer = self.create_timer(self.world.scene.dt, self.frame_callback)
        self.diagnostics_timer = self.create_timer(1.0, self.diagnostics_callback)

    # -- parameters ------------------------------------------------------------------------------------------

    def _declare_scene_parameters(self):
        self.by_ros_name = {p.ros_name: p for p in runtime_params(self.world.scene)}
        self.declared_types = {name: ROS_TYPES[p.kind] for name, p in self.by_ros_name.items()}
        self.add_pre_set_parameters_callback(lambda params: widen(params, self.declared_types))
        start_values = {}
        for name, param in self.by_ros_name.items():
            value = self.declare_parameter(name, to_ros(param, self.world.scene.get(param.path)),
                                           descriptor(param)).value
            try:  # the value may come from a params file: check it like the scene
                start_values[param.path] = coerce(param, from_ros(param, value))
            except ValueError as error:
                raise ValueError(f'parameter {name}: {error}') from None
        self.world.set_many(start_values)  # together, as one file: the effects are configured once
        self.add_on_set_parameters_callback(self.parameters_callback)

    def parameters_callback(self, parameters) -> SetParametersResult:
        """Validate the request against the scene with the changes already waiting; they apply next frame."""
        scene = self.world.scene.with_values(self.pending)
        accepted = {}
        for p in parameters:
            param = self.by_ros_name.get(p.name)
            if param is None:
                continue  # node parameters (frame_id, color_scale)
            try:
                value = from_ros(param, p.value)
                scene = scene.with_value(param.path, value)
            except ValueError as error:
                reason = str(error).removeprefix(f'{scene.source}: ')
                return SetParametersResult(successful=False, reason=f'{p.name}: {reason}')
            accepted[param.path] = value
        self.pending.update(accepted)
        return SetParametersResult(successful=True)

    # -- frames ----------------------------------------------------------------------------------------------

    def frame_callback(self):
        started = time.perf_counter()
        if self.pending:
            self.world.set_many(self.pending)
            scalars = [f'{path} = {value}' for path, value in self.pending.items() if path not in POINT_PATHS]
            if scalars:
                self.get_logger().info('applied ' + ', '.join(scalars))
            if POINT_PATHS & self.pending.keys():
                # The controller animates the curve several times a second: say so once in 10 s.
                self.get_logger().info('applied a new field curve', throttle_duration_sec=10.0)
            self.pending.clear()
        self.world.step(1)
        specs = markers.describe(self.world, self.get_parameter('color_scale').value)
        stamp = self.get_clock().now().seconds_nanoseconds()
        self.publisher.publish(markers.to_cdr(specs, self.get_parameter('frame_id').value, *stamp))
        self.frame_seconds.append(time.perf_counter() - started)

    def diagnostics_callback(self):
        now = time.perf_counter()
        wall0, sim0, collisions0 = self.window_start
        stats = self.world.stats
        wall = max(now - wall0, 1e-9)
        rtf = (self.world.time - sim0) / wall
        collisions = stats['pp_collisions']
        self.window_start = (now, self.world.time, collisions)
        frame_ms = 1e3 * sum(self.frame_seconds) / max(len(self.frame_seconds), 1)
        self.frame_seconds = []
        values = {'particles': self.world.count_alive, 'frame_ms': round(frame_ms, 3),
                  'real_time_factor': round(rtf, 3), 'collisions_per_s': round((collisions - collisions0) / wall, 1),
                  'budget_hits': stats['budget_hits'], 'simulated_s': round(self.world.time, 3)}
        values.update({f'{k}_ms': round(1e3 * v, 3) for k, v in stats.items() if k.startswith('time.')})
        slow = rtf < 0.9
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if slow else DiagnosticStatus.OK, name='particle_sim: simulator',
            hardware_id='particle_sim',
            message=f'real-time factor {rtf:.2f}' + (' (frames take longer than the period)' if slow else ''),
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics.publish(msg)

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

    def close(self):
        node_logger(self).info(f'stopping after {self.world.frame} frames ({self.world.time:.2f} s simulated)')


def main(args=None):
    raise SystemExit(run_node(SimulatorNode, USAGE, args))


if __name__ == '__main__':
    main()
