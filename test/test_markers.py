"""The hand-built CDR bytes deserialize to exactly the MarkerArray built the slow way, for 0, 1 and many particles."""
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import MarkerArray

from particle_sim import Scene, World
from particle_sim.ros.markers import SPHERE_LIST, describe, from_cdr, to_cdr, to_message

FOUNTAIN = Path(__file__).resolve().parents[1] / 'config' / 'scenes' / 'fountain.yaml'


def fountain_with(count):
    world = World(Scene.from_yaml(FOUNTAIN))
    rng = np.random.default_rng(0)
    if count:
        grid = np.stack(np.meshgrid(*[np.arange(10) * 0.11 + 1.5] * 3, indexing='ij'), -1).reshape(-1, 3)
        world.add_particles(grid[:count], rng.normal(size=(count, 3)),
                            radii=np.where(np.arange(count) % 3 == 0, 0.05, 0.03))
    return world


@pytest.mark.parametrize('count', [0, 1, 500])
def test_cdr_bytes_deserialize_to_the_message_built_the_slow_way(count):
    specs = describe(fountain_with(count))
    raw = to_cdr(specs, 'world', 12, 345)
    slow = to_message(specs, 'world', 12, 345)
    assert deserialize_message(raw, MarkerArray) == slow
    # rclpy leaves its padding bytes uninitialised, so compare sizes, not bytes.
    assert len(raw) == len(serialize_message(slow))


def same_specs(read, written):
    """Specs equal in what a viewer draws: kind, place, size, colour, points."""
    assert [(s.ns, s.id, s.type, s.action, s.lifetime) for s in read] == \
        [(s.ns, s.id, s.type, s.action, s.lifetime) for s in written]
    for a, b in zip(read, written):
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.scale, b.scale)
        np.testing.assert_array_equal(a.color, np.float32(b.color))
        np.testing.assert_array_equal(a.points, np.reshape(b.points, (-1, 3)))
        np.testing.assert_array_equal(a.colors, np.reshape(b.colors, (-1, 4)).astype(np.float32))


@pytest.mark.parametrize('count', [0, 1, 500])
def test_marker_bytes_read_back_to_the_specs_that_wrote_them(count):
    specs = describe(fountain_with(count))
    same_specs(from_cdr(to_cdr(specs, 'world', 1, 2)), specs)


def test_markers_of_another_publisher_read_with_text_mesh_and_texture_fields():
    """rclpy's serializer, with the fields the simulator leaves empty filled, reads to the same specs."""
    specs = describe(fountain_with(20))
    message = to_message(specs, 'map', 3, 4)
    for marker in message.markers:
        marker.text, marker.mesh_resource, marker.texture_resource = 'label', 'package://x/y.dae', 'file:///t.png'
        marker.mesh_file.data, marker.texture.data = [1, 2, 3], [9] * 5
        marker.texture.header.frame_id, marker.frame_locked = 'cam', True
    same_specs(from_cdr(serialize_message(message)), specs)


def test_marker_bytes_cut_short_are_refused_with_a_reason():
    raw = to_cdr(describe(fountain_with(50)), 'world', 0, 0)
    with pytest.raises(ValueError, match='runs past the end|ends at byte'):
        from_cdr(raw[:len(raw) // 2])
    with pytest.raises(ValueError, match='not a little-endian CDR'):
        from_cdr(b'\x00\x00')


def test_one_sphere_list_per_radius_with_diameter_scale_and_speed_colours():
    world = fountain_with(500)
    lists = [s for s in describe(world) if s.type == SPHERE_LIST]
    assert sorted(s.scale[0] for s in lists) == [0.06, 0.1]
    assert sum(len(s.points) for s in lists) == 500
    assert all(np.all(s.colors[:, 3] == 1.0) for s in lists)
    assert {s.ns for s in describe(world)} == {'', 'particles', 'obstacle', 'generator', 'field_curve'}


def test_every_frame_starts_with_deleteall_and_markers_expire():
    from visualization_msgs.msg import Marker

    message = deserialize_message(to_cdr(describe(fountain_with(10), lifetime=1.5), 'world', 0, 0), MarkerArray)
    assert message.markers[0].action == Marker.DELETEALL
    rest = message.markers[1:]
    assert rest and all(m.action == Marker.ADD for m in rest)
    assert all((m.lifetime.sec, m.lifetime.nanosec) == (1, 500_000_000) for m in rest)


def test_a_long_curve_is_drawn_through_at_most_2000_points():
    from particle_sim.ros.markers import MAX_CURVE_MARKER_POINTS

    world = World(Scene.from_dict({'effects': {'field': {
        'curve': np.column_stack([np.linspace(-5, 5, 9000), np.zeros(9000), np.zeros(9000)]).tolist()}}}))
    curve = next(s for s in describe(world) if s.ns == 'field_curve')
    assert len(curve.points) <= MAX_CURVE_MARKER_POINTS + 1
    np.testing.assert_array_equal(curve.points[[0, -1]], world.effect('field').vertices[[0, -1]])


def test_the_simulator_keeps_freed_memory_on_glibc():
    import platform

    from particle_sim.ros.memory import keep_freed_memory

    assert keep_freed_memory() == (platform.libc_ver()[0] == 'glibc')


def test_rviz_config_shows_the_published_topic_in_the_default_frame():
    import yaml

    from particle_sim.ros.qos import PARTICLES_QOS

    config = yaml.safe_load((Path(__file__).resolve().parents[1] / 'config' / 'particle_sim.rviz').read_text())
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'world'
    marker_displays = [d for d in manager['Displays'] if d['Class'] == 'rviz_default_plugins/MarkerArray']
    assert marker_displays and marker_displays[0]['Topic']['Value'] == '/particles'
    assert marker_displays[0]['Topic']['Reliability Policy'] == 'Reliable'
    assert marker_displays[0]['Topic']['Depth'] == PARTICLES_QOS.depth
    cloud = next(d for d in manager['Displays'] if d['Class'] == 'rviz_default_plugins/PointCloud2')
    assert cloud['Topic']['Value'] == '/particles_cloud' and cloud['Style'] == 'Spheres'
    assert cloud['Color Transformer'] == 'RGB8' and cloud['Size (m)'] == 0.1  # the fountain's diameter
