"""Scene files: defaults, and bad input named by file, key path and reason."""
from pathlib import Path

import pytest

from particle_sim import Scene, SceneError
from particle_sim.core.params import BY_ROS_NAME, TABLE

SCENES = Path(__file__).resolve().parents[1] / 'config' / 'scenes'


@pytest.mark.parametrize('name', ['fountain', 'curve_flow', 'gas', 'orbit'])
def test_shipped_scenes_load(name):
    scene = Scene.from_yaml(SCENES / f'{name}.yaml')
    assert scene.get('rate') > 0


def test_defaults_fill_what_a_section_leaves_out():
    scene = Scene.from_dict({'effects': {'gravity': {}}})
    assert scene.get('effects.gravity.k') == 1.0
    assert scene.has('effects.gravity') and not scene.has('effects.field')


BAD = [
    ({'effects': {'field': {'blend': 0.5, 'colour': 1}}}, r'effects.field.colour: unknown key'),
    ({'effects': {'gravty': {}}}, r'effects.gravty: unknown key'),
    ({'rate': 'fast'}, r'rate: expected a number'),
    ({'effects': {'gravity': {'k': float('nan')}}}, r'effects.gravity.k: must be finite'),
    ({'particles': {'radius': -0.1}}, r'particles.radius: -0.1 is outside \(0, 100\]'),
    ({'effects': {'field': {'curve': [[0, 0, 0]]}}}, r'effects.field.curve: expected 2 to 10000 points'),
    ({'effects': {'field': {'curve': [[1, 1, 1], [1, 1, 1]]}}}, r'effects.field.curve: all points coincide'),
    ({'obstacle': {'radius': 2.0}, 'effects': {'generator': {'center': [0, 0, 0], 'radius': 0.5}}},
     r'effects.generator: the generator sphere lies inside the obstacle'),
    ({'effects': {'bounds': {'min': [0, 0, 0], 'max': [1, 0, 1]}}}, r'effects.bounds: min .* must be below max'),
    ({'effects': {'collisions': {'engine': 'magic'}}}, r"effects.collisions.engine: 'magic' is not one of"),
    ({'substeps': 2.5}, r'substeps: expected an integer'),
    ({'effects': {'collisions': {'substeps': 2}}},
     r'effects.collisions.substeps: renamed to effects.collisions.discrete_ticks'),
    ({'obstacle': {}, 'effects': {'gravity': {'center': [1, 0, 0]}}},
     r'effects.gravity.center: refused in a scene with obstacle'),
    ({'effts': {}}, r'effts: unknown key \(known here: effects, integrator, obstacle, particles, '),
    ({'particles': {'initial': 2, 'max_count': 1}}, r'particles.initial: 2 is more than particles.max_count = 1'),
]


@pytest.mark.parametrize('data, message', BAD)
def test_bad_scenes_name_the_key_and_the_reason(data, message):
    with pytest.raises(SceneError, match=r'^<dict>: ' + message):
        Scene.from_dict(data)


def test_bad_file_errors_name_the_file(tmp_path):
    path = tmp_path / 'broken.yaml'
    path.write_text('effects:\n  gravity: {k: -1}\n')
    with pytest.raises(SceneError, match=rf'^{path}: effects.gravity.k: -1 is outside'):
        Scene.from_yaml(path)
    path.write_text('rate: [1\n')
    with pytest.raises(SceneError, match=rf'^{path}: not valid YAML'):
        Scene.from_yaml(path)
    with pytest.raises(SceneError, match='cannot read scene'):
        Scene.from_yaml(tmp_path / 'missing.yaml')


def test_the_three_mission_parameters_exist_in_the_table():
    assert BY_ROS_NAME['blend'].path == 'effects.field.blend'
    assert BY_ROS_NAME['k'].path == 'effects.gravity.k'
    assert BY_ROS_NAME['field_curve'].path == 'effects.field.curve'
    assert all(p.description for p in TABLE)


def test_parameter_docs_match_the_table():
    from particle_sim.core.params import markdown_reference

    docs = Path(__file__).resolve().parents[1] / 'docs' / 'parameters.md'
    assert docs.read_text() == markdown_reference(), 'run: python -m particle_sim.core.params > docs/parameters.md'


def test_the_fountain_does_what_its_comment_says():
    """At 9 s nearly every particle is on the jet, the arch or the obstacle it falls back onto; a few circle round
    below it, none far (2 m below its bottom: the lowest of such orbits, chaotic, reached 1.0 to 1.6 m over seeds
    and neighbour methods)."""
    import numpy as np

    from particle_sim import World
    from particle_sim.core.effects.field import curve_vertices

    world = World(Scene.from_yaml(SCENES / 'fountain.yaml'))
    world.step(seconds=9.0)
    positions = world.positions
    vertices = curve_vertices(world.scene.get('effects.field.curve'), False, world.scene.get('effects.field.smooth'))
    to_curve = np.min(np.linalg.norm(positions[:, None, :] - vertices[None, :, :], axis=2), axis=1)
    on_obstacle = np.linalg.norm(positions, axis=1) < 1.3  # the obstacle's radius 1 and a few layers of coat
    on_field = to_curve < world.scene.get('effects.field.influence')
    assert world.count_alive > 400
    assert np.mean(on_obstacle | on_field) > 0.9 and np.mean(on_obstacle) > 0.2
    below = positions[:, 1] < -1.3  # under the obstacle and its coat
    assert np.mean(below) < 0.02 and positions[:, 1].min() > -3.0


def test_the_old_name_of_discrete_ticks_is_taken_with_a_note():
    data = {'particles': {'radius': 0.05}, 'effects': {'collisions': {'engine': 'discrete', 'discrete_steps': 4}}}
    with pytest.warns(FutureWarning, match='effects.collisions.discrete_steps is now called '
                                           'effects.collisions.discrete_ticks'):
        scene = Scene.from_dict(data)
    assert scene.get('effects.collisions.discrete_ticks') == 4


def test_the_simulator_names_the_new_name_of_an_old_parameter(ros_context, tmp_path):
    from rclpy.exceptions import ParameterNotDeclaredException
    from rclpy.parameter import Parameter

    from particle_sim.ros.simulator import SimulatorNode

    scene = tmp_path / 'discrete.yaml'
    scene.write_text('particles: {radius: 0.05, initial: 10}\neffects: {collisions: {engine: discrete}}\n')
    node = SimulatorNode(context=ros_context, parameter_overrides=[Parameter('scene', value=str(scene))])
    try:
        with pytest.raises(ParameterNotDeclaredException, match='discrete_steps is now discrete_ticks'):
            node.set_parameters([Parameter('discrete_steps', value=4)])
        assert node.set_parameters([Parameter('discrete_ticks', value=4)])[0].successful
    finally:
        node.destroy_node()
