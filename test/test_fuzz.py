"""Hostile values: thousands of random `set` requests at a running simulator, and random scene files.

No accepted value may break the simulation: every refusal has a reason, the node keeps publishing finite
positions, and no frame takes longer than FRAME_BUDGET_S.
"""
import math
import random
import re
import time

import numpy as np
import pytest
import rclpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, get_parameter_value
from support import spin_until

from particle_sim import Scene, SceneError, World
from particle_sim.core.params import MAX_CURVE_POINTS, SECTION_KEYS, TABLE
from particle_sim.ros.simulator import SimulatorNode

# The largest curve (10 000 points over the whole allowed space) takes 0.2-0.3 s (measured). Frames are timed in
# the thread's CPU seconds: this virtual machine's wall clock also counts the time other work takes the core.
FRAME_BUDGET_S = 0.5
REQUESTS = 2000

# What `ros2 param set` users type (YAML-typed), hostile and ordinary alike.
TEXTS = ['.nan', '.inf', '-.inf', '1.0e+308', '-1.0e+308', '1e-3', '-5', '0', '5', '0.0', '-0.5', '2.5',
         '1000000', '9223372036854775807', 'true', 'false', 'hello', "''", '[]', '[1.0, 2.0]', '[1, 2, 3]',
         '[0, 0, 0, 1, 0, 0]', '[1.0, .nan, 0.0, 1.0, 0.0, 0.0]', '[.inf, 0.0, 0.0, 1.0, 0.0, 0.0]',
         '[1.0e+308, 0.0, 0.0, -1.0e+308, 0.0, 0.0]', '[0.0, 0.0, 1.0]', "['a', 'b']", '[true, false]',
         'fast', 'discrete', 'reference', 'uniform', 'seed_angles', 'map', '1.0e+7', '-1.0e-300', '1.0e-300']


def random_value(rng: random.Random) -> ParameterValue:
    roll = rng.random()
    if roll < 0.6:
        return get_parameter_value(string_value=rng.choice(TEXTS))
    if roll < 0.75:  # an in-range-looking double, or an int for a double
        number = rng.choice([rng.uniform(-10, 10), rng.uniform(0, 1), rng.randint(-3, 50)])
        return get_parameter_value(string_value=repr(number))
    if roll < 0.95:  # a random curve: odd lengths, few points, wild coordinates
        count = rng.choice([0, 1, 2, 3, 5, 6, 7, 9, 30, 300])
        scale = rng.choice([1.0, 1e3, 1e4, 2e4, 1e308])
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                              double_array_value=[rng.uniform(-scale, scale) for _ in range(count)])
    count = rng.choice([3 * MAX_CURVE_POINTS, 3 * MAX_CURVE_POINTS + 3, 99_999])  # the largest, and beyond
    scale = rng.choice([3.0, 1e4])
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                          double_array_value=np.random.default_rng(rng.randint(0, 2**31)).uniform(
                              -scale, scale, count).tolist())


@pytest.mark.slow
def test_random_set_requests_never_break_the_running_simulator(ros_context):
    simulator = SimulatorNode(context=ros_context)  # the fountain: every effect, 2 000 particles at most
    names = sorted(n for n in simulator._parameters if n not in ('scene', 'instance', 'use_sim_time'))
    assert len(names) >= 20
    frames = []
    original_advance = simulator.advance

    def timed_advance():
        started = time.thread_time()
        original_advance()
        frames.append(time.thread_time() - started)
        positions = simulator.world.positions
        assert np.isfinite(positions).all() and np.isfinite(simulator.world.velocities).all()

    simulator.advance = timed_advance
    probe = rclpy.create_node('fuzzer', context=ros_context)
    client = probe.create_client(SetParameters, '/simulator/set_parameters')
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(simulator)
    executor.add_node(probe)
    rng = random.Random(2026)
    refused = accepted = 0
    try:
        spin_until(executor, client.service_is_ready)
        for index in range(REQUESTS):
            name = rng.choice(names)
            request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=random_value(rng))])
            future = client.call_async(request)
            spin_until(executor, future.done, timeout=30.0)
            result = future.result().results[0]
            if result.successful:
                accepted += 1
            else:
                refused += 1
                assert result.reason, (name, request.parameters[0].value)
            if index % 20 == 0:  # let frames run between bursts
                count = len(frames)
                spin_until(executor, lambda count=count: len(frames) > count, timeout=30.0)
    finally:
        executor.shutdown()
        simulator.destroy_node()
        probe.destroy_node()
    assert accepted > 100 and refused > 500, (accepted, refused)
    assert len(frames) > REQUESTS // 20
    print(f"fuzz: {accepted} accepted, {refused} refused, {len(frames)} frames, slowest {max(frames):.3f} s")
    assert max(frames) < FRAME_BUDGET_S, sorted(frames)[-5:]


def test_the_largest_curve_applies_within_the_frame_budget():
    world = World(Scene.from_dict({'effects': {'field': {}}}))
    curve = np.random.default_rng(0).uniform(-1e4, 1e4, (MAX_CURVE_POINTS, 3)).tolist()
    started = time.thread_time()
    world.set('effects.field.curve', curve)
    world.step(1)
    assert time.thread_time() - started < FRAME_BUDGET_S
    grid = world.effect('field').grid
    world.set('effects.field.blend', 0.5)
    world.step(1)
    assert world.effect('field').grid is grid  # an unrelated change does not rebuild the curve's grid


HOSTILE = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-2**70, 2**70), st.booleans(),
                    st.text(max_size=5), st.none(), st.lists(st.floats(-1e5, 1e5), max_size=4),
                    st.lists(st.lists(st.floats(allow_nan=True), min_size=0, max_size=4), max_size=4))
SMALL = {'particles.initial': st.integers(0, 50), 'particles.max_count': st.integers(1, 200)}
KNOWN_PATHS = {p.path for p in TABLE} | set(SECTION_KEYS) | {'effects', 'particles'}


@st.composite
def scene_dicts(draw):
    data = {}
    for param in draw(st.lists(st.sampled_from(TABLE), max_size=8)):
        value = draw(SMALL.get(param.path, HOSTILE))
        node = data
        parts = param.path.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {}) if isinstance(node.get(part, {}), dict) else {}
        node[parts[-1]] = value
    if draw(st.booleans()):
        data[draw(st.sampled_from(['colour', 'effects', 'obstacle']))] = draw(HOSTILE)
    return data


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene_dicts())
def test_random_scene_files_give_a_named_error_or_a_scene_that_runs(data):
    try:
        world = World(Scene.from_dict(data))
    except SceneError as error:
        text = str(error)
        assert text.startswith('<dict>: ')
        key = text.removeprefix('<dict>: ').split(':')[0].split('[')[0]
        assert key in KNOWN_PATHS | {'colour'}, text
        return
    world.step(2)
    assert np.isfinite(world.positions).all() and np.isfinite(world.velocities).all()


def test_scene_file_with_huge_values_names_the_key(tmp_path):
    for text, key in [('effects:\n  field: {influence: 1.0e+308}\n', 'effects.field.influence'),
                      ('effects:\n  field: {curve: [[1.0e+308, 0, 0], [0, 0, 0]]}\n', 'effects.field.curve[0]'),
                      ('effects:\n  field: {speed: 1.0e+308}\n', 'effects.field.speed'),
                      ('effects:\n  generator: {rate: 1.0e+7}\n', 'effects.generator.rate')]:
        path = tmp_path / 'scene.yaml'
        path.write_text(text)
        with pytest.raises(SceneError, match=rf'^{re.escape(str(path))}: {re.escape(key)}: .* is outside'):
            Scene.from_yaml(path)


def test_node_parameters_refuse_nan_and_non_positive_colour_scales(ros_context):
    simulator = SimulatorNode(context=ros_context)
    try:
        for value in (math.nan, math.inf, 0.0, -1.0):
            result = simulator.set_parameters([Parameter('color_scale', value=value)])[0]
            assert not result.successful and 'color_scale' in result.reason
        result = simulator.set_parameters([Parameter('frame_id', value='')])[0]
        assert not result.successful and 'frame_id' in result.reason
        assert simulator.set_parameters([Parameter('color_scale', value=3.0)])[0].successful
    finally:
        simulator.destroy_node()
