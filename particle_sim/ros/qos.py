"""The QoS profiles of the simulator's topics, shared by every node and tool that subscribes to them."""
from __future__ import annotations

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.params import NODE_TABLE


def particles_qos(depth: int) -> QoSProfile:
    """Reliable, keep the last ``depth`` frames: a viewer that falls behind gets the newest ones."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=depth)


PARTICLES_QOS = particles_qos(next(p.default for p in NODE_TABLE if p.ros_name == 'particles_depth'))
CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
