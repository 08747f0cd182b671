"""The recorder node: raw (undeserialized) messages of chosen topics into a rosbag2 bag (MCAP, version 9)."""
from __future__ import annotations

import functools
import importlib
import sys
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from ..bag import COMPRESSIONS, BagWriter
from .markers import frame_of
from .run import node_logger, run_node

USAGE = """usage: ros2 run particle_sim recorder [--ros-args -p output:=PATH -p topics:="['particles']" ...]
       ros2 run particle_sim recorder --reindex BAG      (repair a bag cut short; also: .venv/bin/reindex BAG)
       .venv/bin/recorder [...]                          (a machine with ROS from PyPI, after `make venv`)

Records topics into a rosbag2 bag (MCAP storage, metadata version 9) from raw subscriptions; topics
that appear later are picked up when they do. Each topic is recorded with the QoS its publishers offer
(reliability, durability), and that QoS is what the bag stores. Chunks go to disk at least once a
second, so a crash loses at most about 1 s; `--reindex` makes such a bag readable again. Ctrl-C or
SIGTERM closes the bag with every message. Messages are stamped with the node clock's receive time:
with use_sim_time:=true, simulated time. A gap in the simulator's frame numbers (a stalled recorder, a
lossy link) is logged with its length, and so is a particles topic that receives nothing for 2 s while
the simulator's diagnostics show its frames advancing.

Parameters:
  topics       topics to record; relative names follow the node's namespace
               (default ['particles', '/diagnostics'])
  output       bag folder to create; refuses to overwrite (default bags/particle_sim_<date>_<time>)
  compression  chunk compression: none, zstd or lz4 (default zstd)"""


FRAMES_SILENCE = 2.0  # [s] without particles while the simulator advances before the recorder warns
PARTICLE_TYPES = ('visualization_msgs/msg/MarkerArray', 'sensor_msgs/msg/PointCloud2')


def bag_qos(profile: QoSProfile) -> Qos:
    """The rosbags form of a QoS profile, for the bag's metadata."""
    def duration(d: Any) -> QosTime:
        sec, nsec = divmod(d.nanoseconds, 10**9)
        return QosTime(sec=sec, nsec=nsec)

    return Qos(history=QosHistory(profile.history.value), depth=profile.depth,
               reliability=QosReliability(profile.reliability.value),
               durability=QosDurability(profile.durability.value), deadline=duration(profile.deadline),
               lifespan=duration(profile.lifespan), liveliness=QosLiveliness(profile.liveliness.value),
               liveliness_lease_duration=duration(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def subscription_qos(offered: list[QoSProfile]) -> QoSProfile:
    """What `ros2 bag record` subscribes with: reliable / transient local only if every publisher offers it."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def message_class(type_name: str) -> type:
    """'pkg/msg/Type' -> the rclpy message class."""
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class RecorderNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        self.declare_parameter('topics', ['particles', '/diagnostics'],
                               ParameterDescriptor(description='topics to record', read_only=True))
        default_output = time.strftime('bags/particle_sim_%Y%m%d_%H%M%S')
        self.declare_parameter('output', default_output,
                               ParameterDescriptor(description='bag folder to create', read_only=True))
        self.declare_parameter('compression', 'zstd', ParameterDescriptor(
            description='chunk compression: none, zstd or lz4', read_only=True))
        compression = self.get_parameter('compression').value
        if compression not in COMPRESSIONS:
            raise ValueError(f'parameter compression: {compression!r} is not one of {", ".join(COMPRESSIONS)}')
        self.output = Path(self.get_parameter('output').value)
        if self.output.exists():
            raise FileExistsError(f'output {self.output}: already exists; the recorder never overwrites a bag')
        try:
            self.output.parent.mkdir(parents=True, exist_ok=True)
            self.writer: BagWriter | None = BagWriter(self.output, compression)  # None once finished or failed
        except OSError as error:
            raise OSError(f'output {self.output}: cannot create the bag: {error.strerror}') from None
        self.topics = [self.resolve_topic_name(t) for t in self.get_parameter('topics').value]
        self.channels: dict[str, int] = {}  # topic -> the bag's channel id
        self.subscriptions_by_topic: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.frames: dict[str, int | None] = {}  # topic -> last frame number seen (MarkerArray from the simulator)
        # The watchdog: the simulator's diagnostics say which frame it is at; a particles topic that receives
        # nothing while they advance is a recording losing frames, and is said every FRAMES_SILENCE seconds.
        self.simulator_frames: dict[str, tuple[int, float]] = {}  # diagnostics name -> (frame, when it advanced)
        self.last_received: dict[str, float] = {}  # particles topic -> when a message last came
        self.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics_callback, 10)
        self.discover_callback()
        self.discovery_timer = self.create_timer(0.5, self.discover_callback)
        self.watchdog_timer = self.create_timer(1.0, self.watchdog_callback)
        self.get_logger().info(f'recording {", ".join(self.topics)} into {self.output} ({compression})')

    def discover_callback(self) -> None:
        """Subscribe to each wanted topic once its type and publishers are known from the graph."""
        known = dict(self.get_topic_names_and_types())
        for topic in self.topics:
            if topic in self.subscriptions_by_topic or topic not in known:
                continue
            if self.writer is None:
                return
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue
            type_name = known[topic][0]
            self.channels[topic] = self.writer.add_topic(topic, type_name, [bag_qos(p) for p in offered])
            self.counts[topic] = 0
            self.subscriptions_by_topic[topic] = self.create_subscription(
                message_class(type_name), topic, functools.partial(self.message_callback, topic),
                subscription_qos(offered), raw=True)
            if type_name == 'visualization_msgs/msg/MarkerArray':
                self.frames[topic] = None
            if type_name in PARTICLE_TYPES:
                self.last_received[topic] = time.monotonic()
            self.get_logger().info(f'subscribed to {topic} [{type_name}]')

    def message_callback(self, topic: str, data: bytes) -> None:
        # Receive time on the node clock: simulated time under use_sim_time, as `ros2 bag record --use-sim-time`.
        if self.writer is None:  # finished, or failed (and said so)
            return
        try:
            self.writer.write(self.channels[topic], self.get_clock().now().nanoseconds, data)
        except OSError as error:  # a full disk, a file-size limit: stop, keeping what is on disk
            self.writer = None
            raise OSError(f'bag {self.output}: cannot write ({error.strerror}); what was written is kept: '
                          f'ros2 run particle_sim recorder --reindex {self.output} (repairs in place, on a full disk '
                          'too; --output DIR writes a copy elsewhere)') from None
        self.counts[topic] += 1
        if topic in self.last_received:
            self.last_received[topic] = time.monotonic()
        if topic in self.frames:
            self._check_gap(topic, frame_of(data))

    def diagnostics_callback(self, message: DiagnosticArray) -> None:
        """Note when each simulator's frame number last advanced (its diagnostics, about once a second)."""
        now = time.monotonic()
        for status in message.status:
            if status.hardware_id != 'particle_sim':
                continue
            frame = next((int(v.value) for v in status.values if v.key == 'frame' and v.value.isdigit()), None)
            seen = self.simulator_frames.get(status.name)
            if frame is not None and (seen is None or frame != seen[0]):
                self.simulator_frames[status.name] = (frame, now)

    def watchdog_callback(self) -> None:
        """Warn when a simulator advances and a particles topic has received nothing for FRAMES_SILENCE s."""
        now = time.monotonic()
        advancing = [name for name, (_, when) in self.simulator_frames.items() if now - when < FRAMES_SILENCE]
        if not advancing or self.writer is None:
            return
        for topic, last in self.last_received.items():
            if now - last >= FRAMES_SILENCE:
                self.get_logger().warn(
                    f'{topic}: nothing received for {now - last:.1f} s while {advancing[0]} advances (frame '
                    f'{self.simulator_frames[advancing[0]][0]}): the link or this recorder is losing frames',
                    throttle_duration_sec=FRAMES_SILENCE)

    def _check_gap(self, topic: str, frame: int | None):
        last = self.frames[topic]
        if frame is not None and last is not None:
            if frame > last + 1:
                self.get_logger().warn(f'{topic}: {frame - last - 1} frames missing ({last + 1} to {frame - 1}); '
                                       'the recorder fell behind or the link lost them')
            elif frame <= last and frame <= 1:
                self.get_logger().info(f'{topic}: frame numbers start again at {frame} (simulator reset or restart)')
        if frame is not None:
            self.frames[topic] = frame

    def destroy_node(self) -> None:
        """Finish the bag (every message received so far is in it), then destroy the node."""
        self._finish_bag()
        super().destroy_node()

    def _finish_bag(self):
        summary = ', '.join(f'{t}: {n}' for t, n in self.counts.items()) or 'no messages'
        if getattr(self, 'writer', None) is None:  # writing failed: the error said so already
            return
        writer, self.writer = self.writer, None
        try:
            writer.close()
        except OSError as error:
            node_logger(self).error(f'bag {self.output} not finished ({error.strerror}); what was written is '
                                    f'kept: ros2 run particle_sim recorder --reindex {self.output}')
            return
        node_logger(self).info(f'closed bag {self.output} ({summary})')


def main(args: list[str] | None = None) -> None:
    argv = sys.argv[1:] if args is None else list(args)
    if argv[:1] == ['--reindex']:
        from ..bag import main as reindex_main

        raise SystemExit(reindex_main(argv[1:]))
    raise SystemExit(run_node(RecorderNode, USAGE, argv))


if __name__ == '__main__':
    main()
