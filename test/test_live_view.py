"""The Foxglove live view: a WebSocket client subscribes, as the Foxglove app does, and decodes a frame; the
app's clock follows the simulated time."""
import json
import socket
import struct
import threading

from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from visualization_msgs.msg import MarkerArray

from particle_sim.ros.simulator import SimulatorNode


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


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
    port = free_port()
    simulator = SimulatorNode(context=ros_context, parameter_overrides=[
        Parameter('scene', value='gas'), Parameter('foxglove_port', value=port)])
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(simulator)
    received = {}
    client = threading.Thread(target=foxglove_client, args=(port, '/particles', received), daemon=True)
    client.start()
    try:
        while client.is_alive():
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        simulator.destroy_node()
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
    port = free_port()
    simulator = SimulatorNode(context=ros_context, parameter_overrides=[
        Parameter('scene', value='gas'), Parameter('foxglove_port', value=port)])
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(simulator)
    received = {}
    client = threading.Thread(target=foxglove_time_client, args=(port, received), daemon=True)
    client.start()
    try:
        while client.is_alive():
            executor.spin_once(timeout_sec=0.05)
        frame_time = simulator.world.time
    finally:
        executor.shutdown()
        simulator.destroy_node()
    assert 'time' in received['capabilities']
    assert {'/particles', '/particles_cloud', '/clock', '/diagnostics'} <= received['topics']
    frames = round(received['time'] * 30 / 1e9)  # the time of a frame of the 30 Hz gas, one that had been made
    assert abs(received['time'] - frames * 1e9 / 30) <= 1 and 0 < received['time'] <= round(frame_time * 1e9)
