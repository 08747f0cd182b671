"""The recorder node: raw (undeserialized) messages of chosen topics into a rosbag2 bag (MCAP, version 9)."""
from __future__ import annotations

import importlib
import time
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from .memory import keep_freed_memory
from .run import node_logger, run_node

RECORD_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100)

USAGE = """usage: ros2 run particle_sim recorder [--ros-args -p output:=PATH -p topics:="['/particles']"]

Records topics into a rosbag2 bag (MCAP storage, metadata version 9) from raw subscriptions; topics
that appear later are picked up when they do. Ctrl-C or SIGTERM closes the bag with every message.
Messages are stamped with the node clock's receive time: with use_sim_time:=true, simulated time.

Parameters:
  topics   topics to record (default ['/particles', '/diagnostics'])
  output   bag folder to create; refuses to overwrite (default bags/particle_sim_<date>_<time>)"""


def bag_qos(profile: QoSProfile) -> Qos:
    """The rosbags form of the QoS we subscribed with, for the bag's metadata."""
    zero = QosTime(sec=0, nsec=0)
    return Qos(history=QosHistory(profile.history.value), depth=profile.depth,
               reliability=QosReliability(profile.reliability.value),
               durability=QosDurability(profile.durability.value), deadline=zero, lifespan=zero,
               liveliness=QosLiveliness(profile.liveliness.value), liveliness_lease_duration=zero,
               avoid_ros_namespace_conventions=False)


def message_class(type_name: str):
    """'pkg/msg/Type' -> the rclpy message class."""
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class RecorderNode(Node):
    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        keep_freed_memory()
        self.declare_parameter('topics', ['/particles', '/diagnostics'],
                               ParameterDescriptor(description='topics to record', read_only=True))
        default_output = time.strftime('bags/particle_sim_%Y%m%d_%H%M%S')
        self.declare_parameter('output', default_output,
                               ParameterDescriptor(description='bag folder to create', read_only=True))
        self.output = Path(self.get_parameter('output').value)
        if self.output.exists():
            raise FileExistsError(f'output {self.output}: already exists; the recorder never overwrites a bag')
        self.output.parent.mkdir(parents=True, exist_ok=True)
        self.topics = [self.resolve_topic_name(t) for t in self.get_parameter('topics').value]
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(self.output, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections = {}
        self.subscriptions_by_topic = {}
        self.counts = {}
        self.discover_callback()
        self.discovery_timer = self.create_timer(0.5, self.discover_callback)
        self.get_logger().info(f'recording {", ".join(self.topics)} into {self.output}')

    def discover_callback(self):
        """Subscribe to each wanted topic once its type is known from the graph."""
        known = dict(self.get_topic_names_and_types())
        for topic in self.topics:
            if topic in self.subscriptions_by_topic or topic not in known:
                continue
            type_name = known[topic][0]
            self.connections[topic] = self.writer.add_connection(
                topic, type_name, typestore=self.typestore, offered_qos_profiles=[bag_qos(RECORD_QOS)])
            self.counts[topic] = 0
            self.subscriptions_by_topic[topic] = self.create_subscription(
                message_class(type_name), topic, lambda data, t=topic: self.message_callback(t, data), RECORD_QOS,
                raw=True)
            self.get_logger().info(f'subscribed to {topic} [{type_name}]')

    def message_callback(self, topic: str, data: bytes):
        # Receive time on the node clock: simulated time under use_sim_time, as `ros2 bag record --use-sim-time`.
        self.writer.write(self.connections[topic], self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1

    def close(self):
        """Finish the bag: every message received so far is in it."""
        self.writer.close()
        summary = ', '.join(f'{t}: {n}' for t, n in self.counts.items()) or 'no messages'
        node_logger(self).info(f'closed bag {self.output} ({summary})')


def main(args=None):
    raise SystemExit(run_node(RecorderNode, USAGE, args))


if __name__ == '__main__':
    main()
