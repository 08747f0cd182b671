"""The nodes without launch: in-process with a private context, and as separate processes."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, get_parameter_value, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from visualization_msgs.msg import MarkerArray

from particle_sim.ros.simulator import PARTICLES_QOS, SimulatorNode

LINE_SCENE = """
rate: 30.0
effects:
  field: {curve: [[-50.0, 0.0, 0.0], [50.0, 0.0, 0.0]], speed: 1.0, influence: 1.0, blend: 0.1}
  gravity: {k: 0.0}
"""


@pytest.fixture
def ros_context():
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


def spin_until(executor, condition, timeout=20.0):
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError('condition not met in time')
        executor.spin_once(timeout_sec=0.05)


def particle_x(message):
    lists = [m for m in message.markers if m.ns == 'particles' and m.points]
    return lists[0].points[0].x if lists else None


def test_parameters_change_the_published_markers_as_the_physics_says(ros_context, tmp_path):
    scene = tmp_path / 'line.yaml'
    scene.write_text(LINE_SCENE)
    simulator = SimulatorNode(context=ros_context, parameter_overrides=[Parameter('scene', value=str(scene))])
    simulator.world.add_particles([[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    probe = rclpy.create_node('probe', context=ros_context)
    received, diagnostics = [], []
    probe.create_subscription(MarkerArray, 'particles', received.append, PARTICLES_QOS)
    probe.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(simulator)
    executor.add_node(probe)
    try:
        client = AsyncParameterClient(probe, 'simulator')
        spin_until(executor, client.services_are_ready)
        future = client.set_parameters([Parameter('blend', value=1.0), Parameter('field_speed', value=2)])
        spin_until(executor, future.done)
        assert all(r.successful for r in future.result().results)
        future = client.set_parameters([Parameter('blend', value=2.0)])
        spin_until(executor, future.done)
        result = future.result().results[0]
        assert not result.successful and 'blend' in result.reason and '1' in result.reason
        # From the next frame on, the particle moves along the curve at the field speed, 2 m/s.
        spin_until(executor, lambda: len(received) > 3)
        received.clear()
        spin_until(executor, lambda: len(received) >= 10)
        x = np.array([particle_x(m) for m in received])
        np.testing.assert_allclose(np.diff(x), 2.0 / 30.0, rtol=1e-9)
        assert simulator.world.scene.get('effects.field.blend') == 1.0
        spin_until(executor, lambda: len(diagnostics) > 0)
        values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
        assert values['particles'] == '1'
        assert {'frame_ms', 'real_time_factor', 'collisions_per_s', 'budget_hits', 'time.field_ms'} <= set(values)
    finally:
        executor.shutdown()
        simulator.destroy_node()
        probe.destroy_node()


def test_an_absent_effect_declares_no_parameters(ros_context, tmp_path):
    scene = tmp_path / 'gravity_only.yaml'
    scene.write_text('effects:\n  gravity: {k: 1.0}\n')
    node = SimulatorNode(context=ros_context, parameter_overrides=[Parameter('scene', value=str(scene))])
    try:
        names = set(node._parameters)
        assert 'k' in names and 'blend' not in names and 'field_curve' not in names
    finally:
        node.destroy_node()


# -- separate processes ----------------------------------------------------------------------------------------

def start_node(executable, *ros_args):
    command = [str(Path(sys.executable).with_name(executable)), '--ros-args', *ros_args]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED='1'))


def interrupt(process, sig=signal.SIGINT):
    process.send_signal(sig)
    output, _ = process.communicate(timeout=30)
    return process.returncode, output


@pytest.fixture
def client_node():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('test_client', context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def call(node, srv_type, name, request, timeout=60.0):
    client = node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=timeout), f'{name} not available'
    future = client.call_async(request)
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    executor.remove_node(node)
    assert future.done()
    return future.result()


def ros2_param_set(node, target, name, text):
    """Exactly what `ros2 param set TARGET NAME TEXT` sends: the value typed by YAML."""
    request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=get_parameter_value(string_value=text))])
    return call(node, SetParameters, f'{target}/set_parameters', request).results[0]


def ros2_param_get(node, target, name):
    values = call(node, GetParameters, f'{target}/get_parameters', GetParameters.Request(names=[name])).values
    return parameter_value_to_python(values[0])


def test_simulator_process_takes_ros2_param_set_values_and_rejects_bad_ones(client_node):
    simulator = start_node('simulator')
    try:
        for name, text in [('k', '5'), ('blend', '0.1'), ('field_curve', '[0, 0, 0, 1, 0, 0]')]:
            result = ros2_param_set(client_node, '/simulator', name, text)
            assert result.successful, (name, result.reason)
        assert ros2_param_get(client_node, '/simulator', 'k') == 5.0
        for name, text, words in [('blend', '2.0', 'range'), ('k', '-1', 'range'),
                                  ('field_curve', '[1.0, 2.0]', 'multiple of 3'), ('blend', 'nan', 'type'),
                                  ('blend', '.nan', 'blend')]:
            result = ros2_param_set(client_node, '/simulator', name, text)
            assert not result.successful, (name, text)
            assert words in result.reason, result.reason
        assert ros2_param_get(client_node, '/simulator', 'blend') == 0.1
    finally:
        code, output = interrupt(simulator)
    assert code == 0, output
    assert 'Traceback' not in output


def test_simulator_process_reads_a_params_file(client_node, tmp_path):
    params = tmp_path / 'params.yaml'
    params.write_text('simulator:\n  ros__parameters:\n    k: 3.25\n    blend: 0.5\n')
    simulator = start_node('simulator', '--params-file', str(params))
    try:
        assert ros2_param_get(client_node, '/simulator', 'k') == 3.25
        assert ros2_param_get(client_node, '/simulator', 'blend') == 0.5
    finally:
        code, output = interrupt(simulator, signal.SIGTERM)
    assert code == 0, output


def test_a_bad_params_file_value_ends_with_one_clear_line(tmp_path):
    params = tmp_path / 'params.yaml'
    params.write_text('simulator:\n  ros__parameters:\n    k: -2.0\n')
    simulator = start_node('simulator', '--params-file', str(params))
    output, _ = simulator.communicate(timeout=60)
    assert simulator.returncode == 1
    assert 'Traceback' not in output and 'Parameter k out of range' in output, output


def test_controller_drives_the_simulator_and_survives_its_restart(client_node, tmp_path):
    schedule = tmp_path / 'schedule.yaml'
    schedule.write_text('steps:\n  - {time: 0.0, set: {k: 3.5, blend: 0.05}}\n')
    controller = start_node('controller', '-p', f'schedule:={schedule}')
    simulator = start_node('simulator')
    try:
        for _ in range(2):
            deadline = time.monotonic() + 60
            while ros2_param_get(client_node, '/simulator', 'k') != 3.5:
                assert time.monotonic() < deadline, 'controller did not set k'
                time.sleep(0.2)
            assert ros2_param_get(client_node, '/simulator', 'blend') == 0.05
            interrupt(simulator)
            simulator = start_node('simulator')  # a fresh simulator starts from the scene's k = 2.0
    finally:
        interrupt(simulator)
        code, output = interrupt(controller)
    assert code == 0, output


def test_controller_logs_the_simulators_reason_for_a_rejected_change(client_node, tmp_path):
    schedule = tmp_path / 'bad.yaml'
    schedule.write_text('steps:\n  - {time: 0.0, set: {blend: 2.0, k: 1.5}}\n')
    simulator = start_node('simulator')
    controller = start_node('controller', '-p', f'schedule:={schedule}')
    try:
        deadline = time.monotonic() + 60
        while ros2_param_get(client_node, '/simulator', 'k') != 1.5:
            assert time.monotonic() < deadline, 'controller did not set k'
            time.sleep(0.2)
        time.sleep(0.5)
    finally:
        code, output = interrupt(controller)
        interrupt(simulator)
    assert code == 0
    assert 'rejected blend' in output and 'out of range' in output, output


def test_recorder_bag_round_trip(client_node, tmp_path):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from particle_sim import Scene, World
    from particle_sim.ros.markers import describe, to_cdr

    bag = tmp_path / 'bag'
    recorder = start_node('recorder', '-p', f'output:={bag}', '-p', "topics:=['/recorded']")
    publisher = client_node.create_publisher(MarkerArray, '/recorded', PARTICLES_QOS)
    world = World(Scene.from_dict({'effects': {'gravity': {'k': 1.0}}}))
    world.add_particles(np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]]), np.zeros((3, 3)))
    deadline = time.monotonic() + 60
    while publisher.get_subscription_count() == 0:
        assert time.monotonic() < deadline, 'recorder did not subscribe'
        time.sleep(0.1)
    sent = []
    for _ in range(20):
        world.step(1)
        sent.append(world.positions)
        publisher.publish(to_cdr(describe(world), 'world', 0, 0))
        time.sleep(0.02)
    time.sleep(1.0)
    code, output = interrupt(recorder, signal.SIGTERM)
    assert code == 0, output
    assert (bag / 'metadata.yaml').is_file()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        messages = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]
        qos = reader.connections[0].ext.offered_qos_profiles
    assert len(messages) == len(sent)
    for message, positions in zip(messages, sent):
        points = message.markers[0].points
        np.testing.assert_array_equal([[p.x, p.y, p.z] for p in points], positions)
    assert qos and qos[0].depth == 100
    mcap_file = next(bag.glob('*.mcap'))
    assert sum(1 for _ in read_ros2_messages(str(mcap_file))) == len(sent)


def test_recorder_refuses_to_overwrite(tmp_path):
    (tmp_path / 'taken').mkdir()
    recorder = start_node('recorder', '-p', f'output:={tmp_path / "taken"}')
    output, _ = recorder.communicate(timeout=30)
    assert recorder.returncode == 1 and 'already exists' in output and 'Traceback' not in output


def test_console_scripts_print_help_without_ros():
    for executable in ('simulator', 'controller', 'recorder'):
        result = subprocess.run([str(Path(sys.executable).with_name(executable)), '--help'], capture_output=True,
                                text=True, timeout=30)
        assert result.returncode == 0 and result.stdout.startswith('usage:'), executable
