"""The nodes without launch: in-process with a private context, and as separate processes."""
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from support import interrupt, ros2_param_get, ros2_param_set, spin_until, start_node
from visualization_msgs.msg import MarkerArray

from particle_sim.ros.qos import PARTICLES_QOS
from particle_sim.ros.simulator import SimulatorNode

LINE_SCENE = """
rate: 30.0
effects:
  field: {curve: [[-50.0, 0.0, 0.0], [50.0, 0.0, 0.0]], speed: 1.0, influence: 1.0, blend: 0.1}
  gravity: {k: 0.0}
"""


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

@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_a_bad_params_file_value_ends_with_one_clear_line(tmp_path):
    params = tmp_path / 'params.yaml'
    params.write_text('simulator:\n  ros__parameters:\n    k: -2.0\n')
    simulator = start_node('simulator', '--params-file', str(params))
    output, _ = simulator.communicate(timeout=60)
    assert simulator.returncode == 1
    assert 'Traceback' not in output and 'Parameter k out of range' in output, output


def wait_for_value(client_node, name, value, timeout=60.0):
    deadline = time.monotonic() + timeout
    while ros2_param_get(client_node, '/simulator', name) != value:
        assert time.monotonic() < deadline, f'{name} never became {value}'
        time.sleep(0.2)


@pytest.mark.slow
def test_controller_resends_after_immediate_restarts(client_node, tmp_path):
    schedule = tmp_path / 'schedule.yaml'
    schedule.write_text('steps:\n  - {time: 0.0, set: {k: 3.5, blend: 0.05}}\n')
    controller = start_node('controller', '-p', f'schedule:={schedule}')
    simulator = start_node('simulator')
    try:
        for _ in range(3):
            wait_for_value(client_node, 'k', 3.5)
            assert ros2_param_get(client_node, '/simulator', 'blend') == 0.05
            simulator.kill()  # no goodbye at all, and the next one starts at once: a fresh k = 2.0
            simulator.wait()
            simulator = start_node('simulator')
        wait_for_value(client_node, 'k', 3.5)
    finally:
        interrupt(simulator)
        code, output = interrupt(controller)
    assert code == 0, output
    assert output.count('is a new instance: sending the current values') >= 3, output


@pytest.mark.slow
def test_controller_resends_after_a_30_s_outage(client_node, tmp_path):
    schedule = tmp_path / 'schedule.yaml'
    schedule.write_text('steps:\n  - {time: 0.0, set: {k: 2.75}}\n')
    simulator = start_node('simulator')
    controller = start_node('controller', '-p', f'schedule:={schedule}')
    try:
        wait_for_value(client_node, 'k', 2.75)
        interrupt(simulator)
        time.sleep(30.0)
        simulator = start_node('simulator')
        wait_for_value(client_node, 'k', 2.75)
    finally:
        interrupt(simulator)
        code, output = interrupt(controller)
    assert code == 0 and 'went away' in output, output


@pytest.mark.slow
def test_controller_plays_each_shipped_scene_without_a_rejection():
    for scene in ('fountain', 'gas', 'curve_flow', 'orbit'):
        simulator = start_node('simulator', '-p', f'scene:={scene}')
        controller = start_node('controller')
        time.sleep(6.0)
        code, output = interrupt(controller)
        interrupt(simulator)
        assert code == 0, output
        assert f'schedules/{scene}.yaml' in output and 'rejected' not in output and 'has no' not in output, output


@pytest.mark.slow
def test_controller_reports_what_the_scene_lacks_once_and_plays_the_rest(client_node, tmp_path):
    schedule = tmp_path / 'mixed.yaml'
    schedule.write_text('loop: true\nperiod: 1.0\nsteps:\n  - {time: 0.0, set: {k: 1.25, blend: 0.3}}\n')
    simulator = start_node('simulator', '-p', 'scene:=orbit')
    controller = start_node('controller', '-p', f'schedule:={schedule}')
    try:
        wait_for_value(client_node, 'k', 1.25)
        time.sleep(2.5)  # more loops: still reported once
    finally:
        code, output = interrupt(controller)
        interrupt(simulator)
    assert code == 0
    assert output.count('has no blend: those changes are skipped') == 1 and 'rejected' not in output, output


def test_gravity_center_is_declared_only_without_an_obstacle(ros_context):
    made = [SimulatorNode(context=ros_context, parameter_overrides=[Parameter('scene', value=name)])
            for name in ('fountain', 'orbit')]
    try:
        assert 'k' in made[0]._parameters and 'gravity_center' not in made[0]._parameters
        assert 'gravity_center' in made[1]._parameters
    finally:
        for node in made:
            node.destroy_node()


@pytest.mark.slow
def test_controller_logs_the_simulators_reason_for_a_rejected_change(client_node, tmp_path):
    schedule = tmp_path / 'bad.yaml'
    schedule.write_text('steps:\n  - {time: 0.0, set: {blend: 2.0, k: 1.5}}\n')
    simulator = start_node('simulator')
    controller = start_node('controller', '-p', f'schedule:={schedule}')
    try:
        wait_for_value(client_node, 'k', 1.5)
        time.sleep(0.5)
    finally:
        code, output = interrupt(controller)
        interrupt(simulator)
    assert code == 0
    assert 'rejected blend' in output and 'out of range' in output, output


@pytest.mark.slow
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
        points = next(m for m in message.markers if m.ns == 'particles').points
        np.testing.assert_array_equal([[p.x, p.y, p.z] for p in points], positions)
    assert qos and qos[0].reliability.name == 'RELIABLE'  # what the publisher offers, from the graph
    mcap_file = next(bag.glob('*.mcap'))
    assert sum(1 for _ in read_ros2_messages(str(mcap_file))) == len(sent)


@pytest.mark.slow
def test_recorder_refuses_to_overwrite(tmp_path):
    (tmp_path / 'taken').mkdir()
    recorder = start_node('recorder', '-p', f'output:={tmp_path / "taken"}')
    output, _ = recorder.communicate(timeout=30)
    assert recorder.returncode == 1 and 'already exists' in output and 'Traceback' not in output


@pytest.mark.slow
def test_console_scripts_print_help_without_ros():
    for executable in ('simulator', 'controller', 'recorder', 'viewer'):
        result = subprocess.run([str(Path(sys.executable).with_name(executable)), '--help'], capture_output=True,
                                text=True, timeout=30)
        assert result.returncode == 0 and result.stdout.startswith('usage:'), executable


def param(*args):
    command = [str(Path(sys.executable).with_name('param')), *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=60)


@pytest.mark.slow
def test_param_command_prints_what_ros2_param_prints(tmp_path):
    """Line by line the formats of ros2cli's ros2param verbs (Jazzy): set, get, list, describe, dump, load."""
    simulator = start_node('simulator', '-p', 'scene:=orbit')
    try:
        result = param('set', '/simulator', 'k', '5')  # an INTEGER for a double, as ros2 param set sends it
        assert result.returncode == 0 and result.stdout == 'Set parameter successful\n', result
        assert param('get', '/simulator', 'k').stdout == 'Double value is: 5.0\n'
        result = param('set', '/simulator', 'k', '-1.0')
        assert result.returncode == 1 and result.stdout == '' and result.stderr == \
            'Setting parameter failed: Parameter k out of range Min: 0.0, Max: 1000000.0, value: -1.0\n', result
        result = param('set', '/simulator', 'real_time_factor', '0.005')
        assert result.stderr == 'Setting parameter failed: real_time_factor: 0.005 is outside 0, or [0.01, 1000]\n'
        result = param('set', '/simulator', 'nope', '1')
        assert result.stderr.startswith('Setting parameter failed: Invalid access to undeclared parameter(s): nope ')
        assert param('set', '/simulator', 'gravity_center', '[0, 0, 1]').returncode == 0
        assert param('get', '/simulator', 'gravity_center').stdout == "Double values are: array('d', [0.0, 0.0, 1.0])\n"
        assert param('get', '/simulator', 'frame_id').stdout == 'String value is: world\n'
        unset = param('get', '/simulator', 'nope')
        assert unset.stderr == 'Parameter not set\n' and unset.returncode == 1
        listed = param('list', '/simulator').stdout.splitlines()
        assert listed == sorted(listed) and {'  k', '  gravity_center', '  real_time_factor'} <= set(listed)
        described = param('describe', '/simulator', 'k').stdout.splitlines()
        assert described[0] == 'Parameter name: k' and described[1] == '  Type: double'
        assert described[2].startswith('  Description: strength: a = k / r^2 toward the centre [m^3/s^2]')
        assert described[3:] == ['  Constraints:', '    Min value: 0.0', '    Max value: 1000000.0']
        scene = param('describe', '/simulator', 'scene').stdout.splitlines()
        assert scene[-2:] == ['  Constraints:', '    Read only: true']
        dumped = tmp_path / 'dump.yaml'
        dumped.write_text(param('dump', '/simulator').stdout)
        dump_lines = dumped.read_text().splitlines()
        assert dump_lines[:2] == ['/simulator:', '  ros__parameters:'] and '    gravity_center:' in dump_lines
        assert param('set', '/simulator', 'k', '0.5').returncode == 0
        loaded = param('load', '/simulator', str(dumped))
        assert loaded.returncode == 0 and 'Set parameter k successful' in loaded.stdout.splitlines(), loaded
        assert param('get', '/simulator', 'k').stdout == 'Double value is: 5.0\n'
    finally:
        interrupt(simulator)
    restarted = start_node('simulator', '--params-file', str(dumped))  # the dump is a valid params file
    try:
        assert param('get', '/simulator', 'k', 'gravity_center').stdout.split('\n')[:2] == [
            'k: Double value is: 5.0', "gravity_center: Double values are: array('d', [0.0, 0.0, 1.0])"]
    finally:
        code, output = interrupt(restarted)
    assert code == 0, output
    missing = param('--timeout', '1', 'get', '/nobody', 'k')
    assert missing.returncode == 1 and 'service not available' in missing.stderr
