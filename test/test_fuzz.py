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
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, get_parameter_value
from sensor_msgs.msg import PointCloud2
from support import spin_until

from particle_sim import Scene, SceneError, World
from particle_sim.core.jit import COMPILE_SECONDS, compile_counts
from particle_sim.core.params import MAX_CURVE_POINTS, NODE_TABLE, SECTION_KEYS, TABLE
from particle_sim.ros.cloud import spawn_cloud
from particle_sim.ros.descriptors import to_ros
from particle_sim.ros.simulator import SimulatorNode

# The largest curve (10 000 points over the whole allowed space) takes 0.2-0.3 s (measured). Frames are timed in
# the thread's CPU seconds: this virtual machine's wall clock also counts the time other work takes the core.
FRAME_BUDGET_S = 0.5
REQUESTS = 10000

# What `ros2 param set` users type (YAML-typed), hostile and ordinary alike.
TEXTS = ['.nan', '.inf', '-.inf', '1.0e+308', '-1.0e+308', '1e-3', '-5', '0', '5', '0.0', '-0.5', '2.5',
         '1000000', '9223372036854775807', 'true', 'false', 'hello', "''", '[]', '[1.0, 2.0]', '[1, 2, 3]',
         '[0, 0, 0, 1, 0, 0]', '[1.0, .nan, 0.0, 1.0, 0.0, 0.0]', '[.inf, 0.0, 0.0, 1.0, 0.0, 0.0]',
         '[1.0e+308, 0.0, 0.0, -1.0e+308, 0.0, 0.0]', '[0.0, 0.0, 1.0]', "['a', 'b']", '[true, false]',
         'fast', 'discrete', 'reference', 'uniform', 'polar_angles', 'seed_angles', 'map', '1.0e+7', '-1.0e-300',
         '1.0e-300']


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


def bound_values(param) -> list:
    """Values at and just past each bound of a parameter, as a user probing its range would type them."""
    if param.kind == 'bool':
        return [True, False, 0, 1]
    if param.kind in ('choice', 'choices'):
        return list(param.choices) + [''] + ([list(param.choices)] if param.kind == 'choices' else [])
    values: list = [0, 0.0, -0.0]
    for bound in (param.low, param.high, param.zero_or_from):
        if bound is None:
            continue
        if param.kind == 'int':
            values += [int(bound), int(bound) - 1, int(bound) + 1]
        else:
            values += [float(bound), math.nextafter(float(bound), -math.inf), math.nextafter(float(bound), math.inf)]
    if param.kind in ('vec3', 'points'):
        edge = [v for v in values if isinstance(v, float)]
        return [[v, 0.0, 0.0] for v in edge] + [[v, 0.0, 0.0, 1.0, 1.0, 1.0] for v in edge]
    return values + [5e-324, -5e-324, 1e-300]


def ros_value(value) -> ParameterValue:
    """A Python value as the ParameterValue rclpy would send for it."""
    if isinstance(value, list) and value and all(isinstance(v, float) for v in value):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
    return Parameter('x', value=value).get_parameter_value()


def random_cloud(rng: random.Random) -> PointCloud2:
    """A spawn cloud: valid, out of the limits, hostile in its header, or short of data."""
    count = rng.choice([0, 1, 3, 50])
    scale = rng.choice([0.5, 3.0, 1e4, 2e4, 1e30])
    speed = rng.choice([0.0, 1.0, 1e4, 2e6])
    rows = np.random.default_rng(rng.randint(0, 2**31))
    cloud = spawn_cloud(rows.uniform(-scale, scale, (count, 3)), rows.uniform(-speed, speed, (count, 3)))
    roll = rng.random()
    if roll < 0.2:
        cloud.height, cloud.row_step = rng.choice([10**6, 2**32 - 1]), 0
    elif roll < 0.3:
        cloud.data = cloud.data[:len(cloud.data) // 2]
    elif roll < 0.4:
        cloud.point_step = rng.choice([0, 4, 2**31])
    return cloud


@pytest.mark.slow
def test_random_set_requests_never_break_the_running_simulator(ros_context):
    """REQUESTS requests: random values, every bound and just past it, several parameters in one request,
    bursts sent without waiting, and spawn clouds among them; every one answered, every refusal with a reason,
    every frame finite and within the budget, but for the few that compile a kernel a value first calls for."""
    simulator = SimulatorNode(context=ros_context)  # the fountain: every effect, 2 000 particles at most
    names = sorted(n for n in simulator._parameters if n not in ('scene', 'instance', 'use_sim_time'))
    assert len(names) >= 20
    by_name = {**{p.ros_name: p for p in TABLE if p.ros_name}, **{p.ros_name: p for p in NODE_TABLE}}
    edges = [(name, value) for name in names if name in by_name for value in bound_values(by_name[name])]
    frames = []
    compiling = []  # frames that compiled a kernel first needed then (fast particles: the lists' sphere keys)
    compiled = [compile_counts()[0]]  # kernels compiled in this process so far
    original_advance = simulator.advance

    def timed_advance():
        started = time.thread_time()
        original_advance()
        spent = time.thread_time() - started
        # A frame under COMPILE_SECONDS compiled nothing; one that compiled is a first start's pause, once per
        # install, not a frame of the budget.
        if spent >= COMPILE_SECONDS and compile_counts()[0] > compiled[0]:
            compiled[0] = compile_counts()[0]
            compiling.append(spent)
        else:
            frames.append(spent)
        positions = simulator.world.positions
        assert np.isfinite(positions).all() and np.isfinite(simulator.world.velocities).all()

    simulator.advance = timed_advance
    probe = rclpy.create_node('fuzzer', context=ros_context)
    client = probe.create_client(SetParameters, '/simulator/set_parameters')
    spawn = probe.create_publisher(PointCloud2, '/simulator/spawn', 10)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(simulator)
    executor.add_node(probe)
    rng = random.Random(2026)
    counts = {'accepted': 0, 'refused': 0, 'bursts': 0, 'combined': 0, 'edges': 0, 'clouds': 0}

    def send(parameters):
        return client.call_async(SetParameters.Request(parameters=parameters))

    def check(future, parameters):
        spin_until(executor, future.done, timeout=30.0)
        for result, parameter in zip(future.result().results, parameters):
            counts['accepted' if result.successful else 'refused'] += 1
            assert result.successful or result.reason, (parameter.name, parameter.value)

    sent = 0
    try:
        spin_until(executor, client.service_is_ready)
        while sent < REQUESTS:
            roll = rng.random()
            if roll < 0.01:  # a burst: 50 requests in flight at once
                batch = [[ParameterMsg(name=rng.choice(names), value=random_value(rng))] for _ in range(50)]
                futures = [send(parameters) for parameters in batch]
                for future, parameters in zip(futures, batch):
                    check(future, parameters)
                sent += len(batch)
                counts['bursts'] += 1
                continue
            if roll < 0.15:  # several parameters set together, checked as one
                parameters = [ParameterMsg(name=name, value=random_value(rng))
                              for name in rng.sample(names, rng.randint(2, 4))]
                counts['combined'] += 1
            elif roll < 0.5:  # a bound, or just past it
                name, value = rng.choice(edges)
                parameters = [ParameterMsg(name=name, value=ros_value(value))]
                counts['edges'] += 1
            else:
                parameters = [ParameterMsg(name=rng.choice(names), value=random_value(rng))]
            check(send(parameters), parameters)
            sent += 1
            if sent % 20 == 0:  # let frames run between requests, and spawn now and then
                if rng.random() < 0.3:
                    spawn.publish(random_cloud(rng))
                    counts['clouds'] += 1
                count, waited = len(frames), time.monotonic() + 0.2  # a real_time_factor of 0.01 may be set
                spin_until(executor, lambda count=count, waited=waited: len(frames) > count or
                           time.monotonic() > waited, timeout=30.0)
    finally:
        executor.shutdown()
        simulator.destroy_node()
        probe.destroy_node()
    assert counts['accepted'] > 1000 and counts['refused'] > 2000, counts
    assert len(frames) > REQUESTS // 100
    print(f"fuzz: {sent} requests ({counts}), {len(frames)} frames, slowest {max(frames):.3f} s; "
          f"{len(compiling)} compiled kernels first needed ({sum(compiling):.1f} s)")
    assert len(compiling) <= 10, compiling  # a few kernels at most, each compiled once
    # On a loaded machine a frame now and then goes past the budget (0.50 and 0.59 s in two clean-clone runs, the
    # next slowest 0.39): at most one in 10 000, and none past twice the budget (README, guarantees).
    over = [f for f in frames if f >= FRAME_BUDGET_S]
    assert len(over) <= len(frames) // 10_000 and max(frames) < 2 * FRAME_BUDGET_S, sorted(frames)[-5:]


def test_the_largest_curve_applies_within_the_frame_budget():
    """The work is bounded (at most MAX_CELLS_PER_AXIS cells a side; a segment takes the cells of its walk's
    samples, at most 8 each where a sample's box is narrower than a cell), and so is the time: under the budget
    as a rule (0.06-0.3 s of CPU here), under twice it in this machine's slow spells, as the fuzz allows (0.67 s
    once in a clean-clone run on a day the machine ran 2-3.6x slower throughout)."""
    world = World(Scene.from_dict({'effects': {'field': {}}}))
    curve = np.random.default_rng(0).uniform(-1e4, 1e4, (MAX_CURVE_POINTS, 3)).tolist()
    started = time.thread_time()
    world.set('effects.field.curve', curve)
    world.step(1)
    spent = time.thread_time() - started
    grid = world.effect('field').grid
    assert grid.dims.max() <= grid.MAX_CELLS_PER_AXIS
    step = 0.5 * grid.width.min()
    assert 2.0 * world.scene.get('effects.field.influence') + step < grid.width.min()  # boxes of 2 cells a side
    samples = np.ceil(np.linalg.norm(grid.direction, axis=1) / step) + 1
    assert len(grid.items) <= 8 * samples.sum()
    assert spent < 2 * FRAME_BUDGET_S, spent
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


def random_yaml_value(rng: random.Random, depth: int = 0) -> str:
    """A YAML value as a hostile file would hold it: numbers at the edges, wrong types, nesting, aliases."""
    roll = rng.random()
    if roll < 0.5 or depth > 3:
        return rng.choice(TEXTS + ['1e-9', '5.9e-133', '1e39', '-1e39', '1e4', '10000.0001', '{}', 'null', '~'])
    if roll < 0.7:
        return '[' + ', '.join(random_yaml_value(rng, depth + 1) for _ in range(rng.randint(0, 4))) + ']'
    if roll < 0.8:
        return '[' * rng.choice([10, 63, 64, 65, 1000]) + ']' * 0 + '1'  # unbalanced or deep: either way refused
    if roll < 0.9:
        width, levels = rng.choice([(3, 3), (9, 5), (9, 9)])
        text = f'&a0 [{", ".join(["1.0"] * width)}]'
        for k in range(1, levels):
            text = f'&a{k} [{", ".join([text] + [f"*a{k - 1}"] * (width - 1))}]'
        return text
    return '{' + ', '.join(f'k{i}: {random_yaml_value(rng, depth + 1)}' for i in range(rng.randint(0, 3))) + '}'


def test_random_scene_and_schedule_files_load_or_give_one_line(tmp_path):
    """300 seeded files of each kind: a scene loads and runs two frames within the budget, or it is refused in
    one line that names the file; a schedule loads whole, or the same."""
    from particle_sim.ros.controller import load_schedule

    rng = random.Random(21)
    outcomes = {'scene': [0, 0], 'schedule': [0, 0]}
    for index in range(300):
        lines = []
        for param in rng.sample(TABLE, rng.randint(1, 6)):
            *sections, key = param.path.split('.')
            indent = ''
            for section in sections:
                lines.append(f'{indent}{section}:')
                indent += '  '
            default = yaml.safe_dump(to_ros(param, param.default) if param.kind == 'vec3' else
                                     [list(p) for p in param.default] if param.kind == 'points' else param.default,
                                     default_flow_style=True).strip().removesuffix('...').strip()
            lines.append(f'{indent}{key}: {default if rng.random() < 0.5 else random_yaml_value(rng)}')
        scene_file = tmp_path / f'scene{index}.yaml'
        scene_file.write_text('\n'.join(lines) + '\n')
        started = time.thread_time()
        try:
            world = World(Scene.from_yaml(scene_file))
            world.step(2)
            assert np.isfinite(world.positions).all()
            outcomes['scene'][0] += 1
        except SceneError as error:
            text = str(error)
            assert text.startswith(f'{scene_file}: ') and '\n' not in text and len(text) < 400, text
            outcomes['scene'][1] += 1
        assert time.thread_time() - started < FRAME_BUDGET_S + 1.0, scene_file.read_text()[:300]
        schedule_file = tmp_path / f'schedule{index}.yaml'
        schedule_file.write_text(
            f'loop: {random_yaml_value(rng)}\nperiod: {random_yaml_value(rng)}\n'
            f'steps: [{{time: {random_yaml_value(rng)}, set: {{k: {random_yaml_value(rng)}}}}}]\n'
            f'curve_animation: {{points: {random_yaml_value(rng)}, update_rate: {random_yaml_value(rng)}, '
            f'axis: {random_yaml_value(rng)}}}\n' if rng.random() < 0.8 else 'steps: []\n')
        try:
            load_schedule(schedule_file)
            outcomes['schedule'][0] += 1
        except ValueError as error:
            text = str(error)
            assert text.startswith(f'{schedule_file}: ') and '\n' not in text and len(text) < 400, text
            outcomes['schedule'][1] += 1
    print(f'files: {outcomes} (loaded, refused)')
    assert all(loaded > 10 and refused > 50 for loaded, refused in outcomes.values()), outcomes
