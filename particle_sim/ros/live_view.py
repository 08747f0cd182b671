"""The live view for Foxglove (desktop or web app): the simulator's own CDR bytes over the Foxglove
WebSocket protocol (foxglove-sdk), as channels with ros2msg schemas and cdr encoding: nothing is re-encoded.

It offers the capabilities that make the app a control panel: parameters (get, set, subscribe: the
simulator's own parameters, through its own validation; a refusal comes back as an error status with the
reason), services (the five std_srvs/Trigger controls), and time (the app's clock follows the simulated time,
as /clock does for ROS nodes)."""
from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rosbags.typesys import Stores, get_typestore

if TYPE_CHECKING:  # foxglove-sdk is imported only when a live view starts: a ROS install may lack it
    from foxglove.websocket import Parameter, ServerListener

TOPICS = {'particles': 'visualization_msgs/msg/MarkerArray', 'particles_cloud': 'sensor_msgs/msg/PointCloud2',
          'clock': 'rosgraph_msgs/msg/Clock', 'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}
GLOBAL = ('clock', 'diagnostics')  # topics of the whole graph (/clock, /diagnostics), not in the node's namespace
TRIGGER = ('std_srvs/srv/Trigger', '', 'bool success\nstring message\n')  # name, request, response definitions


class LiveView:
    """A Foxglove WebSocket server with one channel per simulator output (``log`` sends a frame's bytes), the
    simulator's parameters and its controls.

    ``get_parameters(names)`` returns {name: value} (every parameter for no names); ``set_parameters(values)``
    sets them as a ``param set`` would and returns the refusal reasons; ``controls`` maps a service name
    (``/simulator/pause``) to a call returning (success, message)."""

    def __init__(self, host: str, port: int, namespace: str = '/',
                 get_parameters: Callable[[list[str]], dict] | None = None,
                 set_parameters: Callable[[dict], list[str]] | None = None,
                 controls: dict[str, Callable[[], tuple[bool, str]]] | None = None) -> None:
        import foxglove
        from foxglove.websocket import Capability

        typestore = get_typestore(Stores.ROS2_JAZZY)
        capabilities = [Capability.Time]
        if get_parameters is not None and set_parameters is not None:
            capabilities.append(Capability.Parameters)
        if controls:
            capabilities.append(Capability.Services)
        self.server = foxglove.start_server(
            name='particle_sim', host=host, port=port, capabilities=capabilities, supported_encodings=['cdr'],
            server_listener=_listener(self, get_parameters, set_parameters) if get_parameters else None,
            services=[_trigger_service(name, control) for name, control in (controls or {}).items()])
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

    def parameters_changed(self, values: dict) -> None:
        """New values, however they were set (the app, the controller, ``param set``): to the subscribed clients."""
        self.server.publish_parameter_values([foxglove_parameter(name, value) for name, value in values.items()])

    def refused(self, reasons: list[str]) -> None:
        from foxglove.websocket import StatusLevel

        for reason in reasons:
            self.server.publish_status(reason, StatusLevel.Error)

    def close(self) -> None:
        self.server.stop()


def foxglove_parameter(name: str, value: Any) -> Parameter:
    """A Foxglove parameter of a ROS parameter's value (arrays as lists)."""
    from foxglove.websocket import Parameter

    return Parameter(name, value=list(value) if hasattr(value, '__len__') and not isinstance(value, str) else value)


def _listener(view: LiveView, get_parameters: Callable[[list[str]], dict],
              set_parameters: Callable[[dict], list[str]] | None) -> ServerListener:
    """The server's calls for the parameters capability, answered by the simulator."""
    from foxglove.websocket import Client, ServerListener

    class Listener(ServerListener):
        def on_get_parameters(self, client: Client, param_names: list[str],
                              request_id: str | None = None) -> list[Parameter]:
            return [foxglove_parameter(name, value) for name, value in get_parameters(param_names).items()]

        def on_set_parameters(self, client: Client, parameters: list[Parameter],
                              request_id: str | None = None) -> list[Parameter]:
            assert set_parameters is not None
            view.refused(set_parameters({p.name: p.get_value() for p in parameters}))
            return [foxglove_parameter(name, value)
                    for name, value in get_parameters([p.name for p in parameters]).items()]

    return Listener()


def _trigger_service(name: str, control: Callable[[], tuple[bool, str]]):
    """A Foxglove service for one std_srvs/Trigger control: CDR request in, CDR response out."""
    import foxglove
    from foxglove.websocket import MessageSchema, Service, ServiceSchema
    from rclpy.serialization import serialize_message
    from std_srvs.srv import Trigger

    type_name, request, response = TRIGGER

    def schema(part: str, definition: str) -> MessageSchema:
        return MessageSchema(encoding='cdr', schema=foxglove.Schema(name=f'{type_name}_{part}', encoding='ros2msg',
                                                                   data=definition.encode()))

    def handler(call: Any) -> bytes:
        success, message = control()
        return serialize_message(Trigger.Response(success=success, message=message))

    return Service(name, schema=ServiceSchema(type_name, request=schema('Request', request),
                                              response=schema('Response', response)), handler=handler)
