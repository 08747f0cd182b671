"""The simulator as ROS tools drive it: /clock, real-time factor, pause/resume/step/reset/clear, spawn, rollback."""
import signal
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger
from support import call, interrupt, ros2_param_set, spin_until, start_node
from visualization_msgs.msg import MarkerArray

from particle_sim import Scene, World
from particle_sim.ros.cloud import spawn_cloud
from particle_sim.ros.qos import PARTICLES_QOS
from particle_sim.ros.simulator import SimulatorNode

GAS = """
rate: 30.0
seed: 3
particles: {radius: 0.05, max_count: 30, initial: 20, initial_speed: 1.0}
effects:
  collisions: {particles: true, obstacle: false}
  bounds: {min: [-1.0, -1.0, -1.0], max: [1.0, 1.0, 1.0], mode: reflect}
"""


class Harness:
    """A simulator and a probe node in one private context, spun by one executor."""

    def __init__(self, context, scene_text, tmp_path, *overrides):
        scene = tmp_path / 'scene.yaml'
        scene.write_text(scene_text)
        self.simulator = SimulatorNode(context=context, parameter_overrides=[
            Parameter('scene', value=str(scene)), *overrides])
        self.probe = rclpy.create_node('probe', context=context)
        self.markers, self.clocks, self.diagnostics = [], [], []
        self.probe.create_subscription(MarkerArray, 'particles', self.markers.append, PARTICLES_QOS)
        self.probe.create_subscription(Clock, '/clock', self.clocks.append, 10)
        self.probe.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append, 10)
        self.spawn = self.probe.create_publisher(PointCloud2, '/simulator/spawn', 10)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.simulator)
        self.executor.add_node(self.probe)
        self.clients = {}

    def trigger(self, verb):
        client = self.clients.get(verb) or self.probe.create_client(Trigger, f'/simulator/{verb}')
        self.clients[verb] = client
        spin_until(self.executor, client.service_is_ready)
        future = client.call_async(Trigger.Request())
        spin_until(self.executor, future.done)
        return future.result()

    def spin(self, condition, timeout=20.0):
        spin_until(self.executor, condition, timeout)

    def close(self):
        self.executor.shutdown()
        self.simulator.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def harness(ros_context, tmp_path):
    made = []

    def make(scene_text=GAS, *overrides):
        made.append(Harness(ros_context, scene_text, tmp_path, *overrides))
        return made[-1]

    yield make
    for h in made:
        h.close()


def stamp_seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def particle_points(message):
    return np.array([[p.x, p.y, p.z] for m in message.markers if m.ns == 'particles' for p in m.points])


def test_clock_and_stamps_carry_the_simulated_time(harness):
    h = harness()
    h.spin(lambda: len(h.markers) >= 5 and len(h.clocks) >= 5)
    frame = h.simulator.world.frame
    assert stamp_seconds(h.clocks[-1].clock) == pytest.approx(frame / 30.0, abs=1e-9)
    assert stamp_seconds(h.markers[-1].markers[0].header.stamp) == pytest.approx(frame / 30.0, abs=1e-9)
    clock_times = [stamp_seconds(c.clock) for c in h.clocks]
    np.testing.assert_allclose(np.diff(clock_times), 1 / 30.0, atol=1e-9)  # one /clock per frame


def test_pause_step_resume(harness):
    h = harness()
    h.spin(lambda: h.simulator.world.frame >= 2)
    refused = h.trigger('step')
    assert not refused.success and 'pause' in refused.message
    assert h.trigger('pause').success
    frame = h.simulator.world.frame
    h.markers.clear()
    started = time.monotonic()
    h.spin(lambda: len(h.markers) >= 2, timeout=5.0)  # a paused simulator still shows its frame, slowly
    assert h.simulator.world.frame == frame
    assert time.monotonic() - started > 0.4
    np.testing.assert_array_equal(particle_points(h.markers[-1]), h.simulator.world.positions)
    stepped = h.trigger('step')
    assert stepped.success and h.simulator.world.frame == frame + 1 and f'frame {frame + 1}' in stepped.message
    assert h.trigger('pause').message == 'already paused'
    assert h.trigger('resume').success
    h.spin(lambda: h.simulator.world.frame >= frame + 5)


def test_reset_restores_the_initial_state_with_the_current_parameters(harness):
    h = harness()
    initial = World(Scene.from_yaml(h.simulator.get_parameter('scene').value)).positions
    future = AsyncParameterClient(h.probe, 'simulator').set_parameters([Parameter('restitution', value=0.5)])
    h.spin(future.done)
    h.spin(lambda: h.simulator.world.frame >= 10)
    assert h.trigger('pause').success  # else a frame may run before the answer comes back
    answer = h.trigger('reset')
    assert answer.success and '20 particles' in answer.message
    assert h.simulator.world.frame == 0
    np.testing.assert_array_equal(h.simulator.world.positions, initial)  # same seed, same start
    assert h.simulator.world.scene.get('effects.collisions.restitution') == 0.5


def test_cloud_output_carries_the_particles_and_markers_keep_the_rest(harness):
    h = harness(GAS + 'obstacle: {center: [0.0, 0.0, 0.0], radius: 0.2}\n')
    clouds = []
    h.probe.create_subscription(PointCloud2, 'particles_cloud', clouds.append, PARTICLES_QOS)
    h.spin(lambda: len(clouds) >= 2)
    assert clouds[-1].width == h.simulator.world.count_alive or clouds[-2].width == h.simulator.world.count_alive
    future = AsyncParameterClient(h.probe, 'simulator').set_parameters([Parameter('outputs', value=['cloud'])])
    h.spin(future.done)
    assert future.result().results[0].successful
    h.markers.clear()
    h.spin(lambda: len(h.markers) >= 2)
    assert {m.ns for m in h.markers[-1].markers} == {'', 'obstacle'}
    future = AsyncParameterClient(h.probe, 'simulator').set_parameters([Parameter('outputs', value=['cloud', 'x'])])
    h.spin(future.done)
    assert not future.result().results[0].successful and 'outputs' in future.result().results[0].reason


def test_clear_removes_every_particle(harness):
    h = harness()
    answer = h.trigger('clear')
    assert answer.success and answer.message == 'removed 20 particles'
    h.markers.clear()
    h.spin(lambda: len(h.markers) >= 2)
    assert h.simulator.world.count_alive == 0 and len(particle_points(h.markers[-1])) == 0


def test_spawn_adds_a_valid_cloud_and_refuses_a_bad_one_whole(harness):
    h = harness(GAS.replace('initial: 20', 'initial: 0'))
    h.spin(lambda: h.spawn.get_subscription_count() > 0)
    h.spawn.publish(spawn_cloud([[0.5, 0, 0], [-0.5, 0, 0]], [[-1, 0, 0], [1, 0, 0]], radii=[0.05, 0.1]))
    h.spin(lambda: h.simulator.world.count_alive == 2)
    np.testing.assert_allclose(sorted(h.simulator.world.radii), [0.05, 0.1], rtol=1e-6)
    # Overlapping its own second point, outside the box, too many: each refused whole, the world unchanged.
    bad_clouds = [spawn_cloud([[0.0, 0.5, 0], [0.0, 0.55, 0]], np.zeros((2, 3))),
                  spawn_cloud([[0.0, -0.5, 0], [5.0, 0, 0]], np.zeros((2, 3))),
                  spawn_cloud(np.column_stack([np.linspace(-0.9, 0.9, 29), np.full(29, 0.8), np.zeros(29)]),
                              np.zeros((29, 3)))]
    for cloud in bad_clouds:
        h.spawn.publish(cloud)
    bad_fields = spawn_cloud([[0.0, 0.0, 0.5]], [[0, 0, 0]])
    bad_fields.fields = bad_fields.fields[:3]
    bad_fields.point_step, bad_fields.row_step = 12, 12
    h.spawn.publish(bad_fields)
    frame = h.simulator.world.frame
    h.spin(lambda: h.simulator.world.frame >= frame + 10)
    assert h.simulator.world.count_alive == 2


def test_real_time_factor_zero_runs_as_fast_as_it_can_and_diagnostics_say_so(harness):
    h = harness()
    future = AsyncParameterClient(h.probe, 'simulator').set_parameters([Parameter('real_time_factor', value=0)])
    h.spin(future.done)
    assert future.result().results[0].successful
    h.diagnostics.clear()
    h.spin(lambda: len(h.diagnostics) >= 2)
    values = {kv.key: kv.value for kv in h.diagnostics[-1].status[0].values}
    assert float(values['real_time_factor']) > 3.0, values  # 20 particles: far above 1x real time
    assert h.diagnostics[-1].status[0].name == 'particle_sim: /simulator'


def test_a_change_that_makes_the_state_unstable_is_rolled_back(harness):
    h = harness("""
rate: 30.0
effects:
  field: {curve: [[-5.0, 0.0, 0.0], [5.0, 0.0, 0.0]], speed: 1.0, influence: 1.0, blend: 1.0}
""")
    h.simulator.world.add_particles([[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    h.simulator.world.speed_limit = 50.0  # a low limit stands in for an absurd speed
    client = AsyncParameterClient(h.probe, 'simulator')
    future = client.set_parameters([Parameter('field_speed', value=100.0)])
    h.spin(future.done)
    assert future.result().results[0].successful  # in range: only the physics can tell
    frame = h.simulator.world.frame
    h.spin(lambda: h.simulator.world.frame >= frame + 3)
    assert h.simulator.get_parameter('field_speed').value == 1.0
    assert h.simulator.world.scene.get('effects.field.speed') == 1.0
    assert np.all(np.isfinite(h.simulator.world.velocities))
    assert np.abs(h.simulator.world.velocities).max() <= 1.0 + 1e-9


def test_a_new_curve_is_checked_once_and_two_changes_in_a_row_both_arrive(harness, monkeypatch):
    h = harness("""
rate: 30.0
effects:
  field: {curve: [[-5.0, 0.0, 0.0], [5.0, 0.0, 0.0]], speed: 1.0, influence: 1.0, blend: 1.0}
""")
    checks = []
    with_values = Scene.with_values
    monkeypatch.setattr(Scene, 'with_values', lambda self, values: checks.append(list(values)) or
                        with_values(self, values))
    curve = np.column_stack([np.linspace(-5, 5, 2000), np.zeros(2000), np.zeros(2000)])
    assert h.simulator.set_parameters([Parameter('field_curve', value=curve.reshape(-1).tolist())])[0].successful
    assert checks == [['effects.field.curve']]  # validated once: the queue takes the checked scene
    assert h.simulator.set_parameters([Parameter('blend', value=0.5)])[0].successful  # on top of the waiting curve
    assert h.simulator.pending_scene.get('effects.field.blend') == 0.5
    assert len(h.simulator.pending_scene.get('effects.field.curve')) == 2000
    frame = h.simulator.world.frame
    h.spin(lambda: h.simulator.world.frame > frame)
    assert h.simulator.world.scene.get('effects.field.blend') == 0.5
    np.testing.assert_array_equal(h.simulator.world.scene.get('effects.field.curve'), curve)


@pytest.mark.slow
def test_sim_time_recording_faster_than_real_time_follows_the_clock(client_node, tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / 'bag'
    # 5x real time: 150 frames and /clock messages a second. At real_time_factor 0 (as fast as this machine
    # allows, about 10x) the recorder, on the other core, fell seconds behind on a busy machine.
    simulator = start_node('simulator', '-p', 'scene:=gas', '-p', 'use_sim_time:=true', '-p', 'real_time_factor:=5.0')
    recorder = start_node('recorder', '-p', f'output:={bag}', '-p', 'use_sim_time:=true',
                          '-p', "topics:=['/clock', 'particles']")
    seen: list = []  # the 4 s start once the simulator runs: its start-up took up to half of them
    client_node.create_subscription(Clock, '/clock', seen.append, 10)
    executor = SingleThreadedExecutor(context=client_node.context)
    executor.add_node(client_node)
    try:
        spin_until(executor, lambda: seen and ((bag / 'metadata.yaml').exists() or list(bag.glob('*.mcap'))), 60.0)
        time.sleep(4.0)
    finally:  # the recorder first, as a user stops a recording of a running simulation
        code, output = interrupt(recorder, signal.SIGTERM)
        sim_code, sim_output = interrupt(simulator)
    assert sim_code == 0 and code == 0, sim_output + output
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        clocks = [(t, reader.deserialize(raw, c.msgtype).clock) for c, t, raw in reader.messages()
                  if c.topic == '/clock']
        wall = reader.duration * 1e-9
    received, sim = np.array([t for t, _ in clocks]) * 1e-9, np.array([stamp_seconds(s) for _, s in clocks])
    # At least 2x real time for the 4 s recorded (5x asked; a clean-clone run in one of this machine's slow
    # spells reached 2.6x): far more frames per wall second than the 30 Hz rate, and stamps that followed the
    # wall clock would lag by half the span, against the 5 % allowed below.
    assert sim[-1] - sim[0] > 8.0, sim[-1] - sim[0]
    # Receive stamps are simulated time: they follow /clock (to the frames a batch of queued callbacks takes
    # at the start), not the wall clock, which moved only about 4 s.
    lag = np.abs(received - sim)
    assert np.median(lag) < 0.5 and lag.max() < 0.05 * (sim[-1] - sim[0]), (np.median(lag), lag.max())
    assert abs(wall - (sim[-1] - sim[0])) < 0.05 * (sim[-1] - sim[0])  # the bag spans simulated time


@pytest.mark.slow
def test_every_verb_across_processes(client_node):
    simulator = start_node('simulator', '-p', 'scene:=gas')
    try:
        verbs = ('step', 'pause', 'step', 'clear', 'reset', 'resume', 'step')
        answers = [call(client_node, Trigger, f'/simulator/{verb}', Trigger.Request()) for verb in verbs]
        assert [a.success for a in answers] == [False, True, True, True, True, True, False]
        assert answers[2].message.startswith('frame ') and answers[3].message == 'removed 1000 particles'
        assert answers[4].message == 'reset to t = 0 with 1000 particles'
        result = ros2_param_set(client_node, '/simulator', 'real_time_factor', '2')
        assert result.successful, result.reason
        result = ros2_param_set(client_node, '/simulator', 'real_time_factor', '-1.0')
        assert not result.successful
    finally:
        code, output = interrupt(simulator)
    assert code == 0, output
    assert 'removed 1000 particles' in output and 'Traceback' not in output


def test_the_threads_parameter_overrides_the_scene(ros_context):
    simulator = SimulatorNode(context=ros_context, parameter_overrides=[Parameter('scene', value='gas'),
                                                                        Parameter('threads', value=2)])
    try:
        assert simulator.world.scene.get('threads') == 2 and simulator.world.threads >= 1
        assert simulator.describe_parameter('threads').read_only
    finally:
        simulator.destroy_node()


def test_each_spawn_gets_its_result_back_stamped_with_the_cloud(harness):
    h = harness(GAS.replace('initial: 20', 'initial: 0'))
    results = []
    h.probe.create_subscription(DiagnosticArray, '/simulator/spawn_result', results.append, 10)
    h.spin(lambda: h.spawn.get_subscription_count() > 0)
    good = spawn_cloud([[0.5, 0, 0], [-0.5, 0, 0]], np.zeros((2, 3)))
    good.header.stamp.sec = 7
    elsewhere = spawn_cloud([[0.0, 0.5, 0]], np.zeros((1, 3)), frame_id='map')
    elsewhere.header.stamp.sec = 8
    overlapping = spawn_cloud([[0.0, -0.5, 0], [0.0, -0.45, 0]], np.zeros((2, 3)))
    overlapping.header.stamp.sec = 9
    for cloud in (good, elsewhere, overlapping):
        h.spawn.publish(cloud)
    h.spin(lambda: len(results) >= 3)
    by_stamp = {r.header.stamp.sec: r.status[0] for r in results}
    assert by_stamp[7].level == by_stamp[7].OK and by_stamp[7].message.startswith('spawned 2 particles')
    assert by_stamp[8].level == by_stamp[8].ERROR and "frame 'map', the simulator's is 'world'" in by_stamp[8].message
    assert by_stamp[9].level == by_stamp[9].ERROR and 'overlaps' in by_stamp[9].message
    assert h.simulator.world.count_alive == 2
    h.diagnostics.clear()
    h.spin(lambda: len(h.diagnostics) >= 1)
    values = {kv.key: kv.value for kv in h.diagnostics[-1].status[0].values}
    assert values['spawns_accepted'] == '1' and values['spawns_refused'] == '2'
