"""The Foxglove live view: a WebSocket client subscribes, as the Foxglove app does, and decodes a frame; the
app's clock follows the simulated time."""
import contextlib
import json
import struct
import threading

from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from visualization_msgs.msg import MarkerArray

from particle_sim.bench.common import free_port
from particle_sim.ros.simulator import SimulatorNode


@contextlib.contextmanager
def live_view_simulator(context, scene: str):
    """A simulator of ``scene`` serving the live view on a free port, spun by an executor of its own:
    (simulator, executor, port); both go at the end."""
    port = free_port()
    simulator = SimulatorNode(context=context, parameter_overrides=[
        Parameter('scene', value=scene), Parameter('foxglove_port', value=port)])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(simulator)
    try:
        yield simulator, executor, port
    finally:
        executor.shutdown()
        simulator.destroy_node()


def spin_beside(executor, client, *args, each=None) -> None:
    """Run ``client(*args)`` on a thread of its own and spin the executor until it ends (``each`` after every
    spin)."""
    thread = threading.Thread(target=client, args=args, daemon=True)
    thread.start()
    while thread.is_alive():
        executor.spin_once(timeout_sec=0.05)
        if each is not None:
            each()


def foxglove_client(port: int, topic: str, received: dict):
    """The app's side of the protocol: read the advertised channels, subscribe to one, take one message."""
    from websockets.sync.client import connect

    with connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'], open_timeout=20) as ws:
        channels = {}
        while topic not in channels:
            message = ws.recv(timeout=20)
            if isinstance(message, str) and json.loads(message)['op'] == 'advertise':
                channels.update({c['topic']: c for c in json.loads(message)['channels']})
        received['channel'] = channels[topic]
        ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 7, 'channelId': channels[topic]['id']}]}))
        while True:
            message = ws.recv(timeout=20)
            if isinstance(message, bytes) and message[0] == 0x01:  # opcode: message data
                received['subscription'], received['log_time'] = struct.unpack_from('<IQ', message, 1)
                received['payload'] = message[13:]
                return


def test_a_foxglove_client_receives_a_marker_array(ros_context):
    received = {}
    with live_view_simulator(ros_context, 'gas') as (_, executor, port):
        spin_beside(executor, foxglove_client, port, '/particles', received)
    assert received['channel']['encoding'] == 'cdr' and received['channel']['schemaEncoding'] == 'ros2msg'
    assert received['channel']['schemaName'] == 'visualization_msgs/msg/MarkerArray'
    message = deserialize_message(received['payload'], MarkerArray)
    particles = [m for m in message.markers if m.ns == 'particles']
    assert received['subscription'] == 7 and len(particles[0].points) == 1000  # the gas scene's 1 000


def foxglove_time_client(port: int, received: dict):
    """Read the server's info and channels, then the first time message (binary opcode 2: a uint64 in ns)."""
    from websockets.sync.client import connect

    with connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'], open_timeout=20) as ws:
        received['topics'] = set()
        while True:
            message = ws.recv(timeout=20)
            if isinstance(message, str):
                data = json.loads(message)
                if data['op'] == 'serverInfo':
                    received['capabilities'] = data['capabilities']
                elif data['op'] == 'advertise':
                    received['topics'] |= {c['topic'] for c in data['channels']}
            elif message[0] == 0x02 and 'capabilities' in received:
                received['time'] = struct.unpack_from('<Q', message, 1)[0]
                return


def test_the_foxglove_clock_follows_the_simulated_time_and_diagnostics_are_a_channel(ros_context):
    received = {}
    with live_view_simulator(ros_context, 'gas') as (simulator, executor, port):
        spin_beside(executor, foxglove_time_client, port, received)
        frame_time = simulator.world.time
    assert 'time' in received['capabilities']
    assert {'/particles', '/particles_cloud', '/clock', '/diagnostics'} <= received['topics']
    frames = round(received['time'] * 30 / 1e9)  # the time of a frame of the 30 Hz gas, one that had been made
    assert abs(received['time'] - frames * 1e9 / 30) <= 1 and 0 < received['time'] <= round(frame_time * 1e9)


def foxglove_tuner(port: int, log: dict):
    """What the app does to tune: read the server's capabilities and services, get k, set k to 5 (an integer, as
    typed), set it to -1 (refused), call the pause service, then follow gravity_softening while the simulator
    changes it. Answers are collected in ``log``."""
    from websockets.sync.client import connect

    def until(test):
        while True:
            message = ws.recv(timeout=20)
            data = json.loads(message) if isinstance(message, str) else message
            if test(data):
                return data

    def is_op(op, **fields):
        return lambda d: isinstance(d, dict) and d.get('op') == op and all(d.get(k) == v for k, v in fields.items())

    with connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'], open_timeout=20) as ws:
        log['info'] = until(is_op('serverInfo'))
        services = until(is_op('advertiseServices'))['services']
        log['services'] = {s['name']: s for s in services}
        ws.send(json.dumps({'op': 'getParameters', 'parameterNames': ['k'], 'id': 'get'}))
        log['get'] = until(is_op('parameterValues', id='get'))['parameters']
        ws.send(json.dumps({'op': 'setParameters', 'parameters': [{'name': 'k', 'value': 5}], 'id': 'five'}))
        log['five'] = until(is_op('parameterValues', id='five'))['parameters']
        ws.send(json.dumps({'op': 'setParameters', 'parameters': [{'name': 'k', 'value': -1.0}], 'id': 'bad'}))
        log['refusal'] = until(is_op('status'))
        log['bad'] = until(is_op('parameterValues', id='bad'))['parameters']
        pause = log['services']['/simulator/pause']
        encoding = b'cdr'
        ws.send(struct.pack('<BIII', 0x02, pause['id'], 41, len(encoding)) + encoding + b'\x00\x01\x00\x00')
        answer = until(lambda d: isinstance(d, bytes) and d[0] == 0x03)
        service_id, call_id, length = struct.unpack_from('<III', answer, 1)
        log['pause'] = (service_id == pause['id'], call_id, answer[13 + length:])
        ws.send(json.dumps({'op': 'subscribeParameterUpdates', 'parameterNames': ['gravity_softening']}))
        log['subscribed'] = True  # the test now sets it in the simulator, as `param set` would
        log['update'] = until(lambda d: isinstance(d, dict) and d.get('op') == 'parameterValues' and
                              d['parameters'][0]['name'] == 'gravity_softening')['parameters']


def test_foxglove_tunes_parameters_and_calls_the_controls(ros_context):
    from rclpy.serialization import deserialize_message
    from std_srvs.srv import Trigger

    log = {}
    with live_view_simulator(ros_context, 'orbit') as (simulator, executor, port):
        def set_when_subscribed():  # as `param set` would, once the client follows the parameter
            if log.pop('subscribed', False):
                assert simulator.set_parameters([Parameter('gravity_softening', value=0.05)])[0].successful

        spin_beside(executor, foxglove_tuner, port, log, each=set_when_subscribed)
        k, paused, frame = simulator.get_parameter('k').value, simulator.paused, simulator.world.frame
        for _ in range(10):
            executor.spin_once(timeout_sec=0.05)
        frames_after = simulator.world.frame
    assert {'parameters', 'parametersSubscribe', 'services', 'time'} <= set(log['info']['capabilities'])
    assert set(log['services']) == {f'/simulator/{verb}' for verb in ('pause', 'resume', 'step', 'reset', 'clear')}
    assert log['get'] == [{'name': 'k', 'type': 'float64', 'value': 1.0}]
    assert log['five'][0]['value'] == 5.0 and k == 5.0  # the integer 5 taken for the double, as param set does
    assert log['refusal']['level'] == 2 and log['refusal']['message'] == (  # an error, with rclpy's own reason
        'k: not set: Parameter k out of range Min: 0.0, Max: 1000000.0, value: -1.0')
    assert log['bad'][0]['value'] == 5.0  # the refused value left the old one
    matched, call_id, payload = log['pause']
    response = deserialize_message(payload, Trigger.Response)
    assert matched and call_id == 41 and response.success and response.message == 'paused'
    assert paused and frames_after == frame  # paused: no frame advanced
    assert log['update'] == [{'name': 'gravity_softening', 'type': 'float64', 'value': 0.05}]  # set elsewhere
