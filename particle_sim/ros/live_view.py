"""The live view for Foxglove (desktop or web app): the simulator's own CDR bytes over the Foxglove
WebSocket protocol (foxglove-sdk), as channels with ros2msg schemas and cdr encoding: nothing is re-encoded.
It offers the time capability: the app's clock follows the simulated time (as /clock does for ROS nodes)."""
from __future__ import annotations

from rosbags.typesys import Stores, get_typestore

TOPICS = {'particles': 'visualization_msgs/msg/MarkerArray', 'particles_cloud': 'sensor_msgs/msg/PointCloud2',
          'clock': 'rosgraph_msgs/msg/Clock', 'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}
GLOBAL = ('clock', 'diagnostics')  # topics of the whole graph (/clock, /diagnostics), not in the node's namespace


class LiveView:
    """A Foxglove WebSocket server with one channel per simulator output; ``log`` sends a frame's bytes."""

    def __init__(self, host: str, port: int, namespace: str = '/') -> None:
        import foxglove
        from foxglove.websocket import Capability

        typestore = get_typestore(Stores.ROS2_JAZZY)
        self.server = foxglove.start_server(name='particle_sim', host=host, port=port, capabilities=[Capability.Time])
        prefix = namespace.rstrip('/')
        self.channels = {}
        for name, msgtype in TOPICS.items():
            definition, _ = typestore.generate_msgdef(msgtype, ros_version=2)
            schema = foxglove.Schema(name=msgtype, encoding='ros2msg', data=definition.encode())
            topic = f'/{name}' if name in GLOBAL else f'{prefix}/{name}'
            self.channels[name] = foxglove.Channel(topic, schema=schema, message_encoding='cdr')

    @property
    def port(self) -> int:
        return self.server.port

    def log(self, name: str, data: bytes, stamp_ns: int) -> None:
        channel = self.channels[name]
        if channel.has_sinks():  # nobody subscribed: nothing to send
            channel.log(data, log_time=stamp_ns)

    def time(self, stamp_ns: int) -> None:
        """The simulated time, for the app's clock (sent once a frame, with /clock)."""
        self.server.broadcast_time(stamp_ns)

    def close(self) -> None:
        self.server.stop()
