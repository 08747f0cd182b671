"""The output PointCloud2: hand-built CDR bytes against the message built field by field with numpy."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField

from particle_sim import Scene, World
from particle_sim.colors import SPEED_COLOR_STOPS
from particle_sim.ros.cloud import cloud_cdr, cloud_from_cdr, read_points, read_spawn_cloud, spawn_cloud


def gas(count):
    world = World(Scene.from_dict({'particles': {'max_count': 1000},
                                   'effects': {'bounds': {'min': [-2, -2, -2], 'max': [2, 2, 2]}}}))
    if count:
        g = np.arange(10) * 0.2 - 1.0
        grid = np.stack(np.meshgrid(g, g, g, indexing='ij'), -1).reshape(-1, 3)[:count]
        world.add_particles(grid, np.random.default_rng(1).normal(size=(count, 3)))
    return world


def reference_cloud(world, color_scale):
    """The same cloud packed the sensor_msgs_py way: a structured array, fields named by offset."""
    dtype = np.dtype({'names': ['x', 'y', 'z', 'rgb', 'speed', 'id', 'radius'],
                      'formats': ['<f4', '<f4', '<f4', '<u4', '<f4', '<u4', '<f4'],
                      'offsets': [0, 4, 8, 12, 16, 20, 24], 'itemsize': 28})
    speed = np.linalg.norm(world.velocities, axis=1)
    s = np.minimum(speed / color_scale, 1.0)  # viridis through its stops, interpolated by numpy
    grid = np.linspace(0.0, 1.0, len(SPEED_COLOR_STOPS))
    channels = [np.interp(s, grid, SPEED_COLOR_STOPS[:, channel]) for channel in range(3)]
    red, green, blue = [np.floor(255 * c + 0.5).astype(np.uint32) for c in channels]
    points = np.zeros(len(speed), dtype)
    for axis, name in enumerate('xyz'):
        points[name] = world.positions[:, axis]
    points['rgb'] = (red << 16) | (green << 8) | blue
    points['speed'], points['id'], points['radius'] = speed, world.ids, world.particles.radius[:world.particles.n]
    cloud = PointCloud2(height=1, width=len(points), is_bigendian=False, point_step=28, row_step=28 * len(points),
                        is_dense=True, data=points.tobytes())
    cloud.header.frame_id, cloud.header.stamp.sec, cloud.header.stamp.nanosec = 'world', 7, 8
    kinds = [PointField.FLOAT32] * 3 + [PointField.FLOAT32, PointField.FLOAT32, PointField.UINT32, PointField.FLOAT32]
    cloud.fields = [PointField(name=n, offset=4 * i, datatype=k, count=1)
                    for i, (n, k) in enumerate(zip(dtype.names, kinds))]
    return cloud


@pytest.mark.parametrize('count', [0, 1, 500])
def test_cloud_bytes_deserialize_to_the_reference_cloud(count):
    world = gas(count)
    assert deserialize_message(cloud_cdr(world, 'world', 7, 8, 2.0), PointCloud2) == reference_cloud(world, 2.0)


@pytest.mark.parametrize('count', [0, 1, 500])
def test_cloud_bytes_read_back_without_rclpy_to_the_points_written(count):
    world = gas(count)
    view = cloud_from_cdr(cloud_cdr(world, 'map', 7, 8, 2.0))
    reference = reference_cloud(world, 2.0)
    assert (view.frame_id, view.width, view.height, view.point_step) == ('map', count, 1, 28)
    def described(fields):
        return [(f.name, f.offset, f.datatype, f.count) for f in fields]

    assert described(view.fields) == described(reference.fields)
    points = read_points(view, ('x', 'y', 'z'), ('rgb', 'radius', 'absent'), 10**6)
    assert points.dtype.names == ('x', 'y', 'z', 'rgb', 'radius')
    np.testing.assert_array_equal(points['x'], np.float32(world.positions[:, 0]))
    np.testing.assert_array_equal(points['radius'], np.float32(world.particles.radius[:count]))
    assert points.tobytes() == np.frombuffer(bytes(reference.data), np.uint8).reshape(count, 28)[:, :28].view(
        points.dtype).tobytes()


def test_a_cloud_of_rows_from_another_publisher_reads_from_its_bytes():
    points = np.array([[1.5, 0, 0, 0, 0, 1]] * 4, '<f8')  # float64 fields, two rows of two points, rows padded
    padded = np.zeros((2, 100), np.uint8)
    padded[:, :96] = points.view(np.uint8).reshape(2, 96)
    cloud = PointCloud2(height=2, width=2, point_step=48, row_step=100, data=padded.tobytes(),
                        fields=[PointField(name=n, offset=8 * i, datatype=PointField.FLOAT64, count=1)
                                for i, n in enumerate(['x', 'y', 'z', 'vx', 'vy', 'vz'])])
    read = read_points(cloud_from_cdr(serialize_message(cloud)), ('x', 'y', 'z'), ('rgb',), 10)
    assert read.dtype.names == ('x', 'y', 'z') and np.all(read['x'] == 1.5) and len(read) == 4
    with pytest.raises(ValueError, match='lacks the fields rgb'):
        read_points(cloud_from_cdr(serialize_message(cloud)), ('rgb',), (), 10)
    with pytest.raises(ValueError, match='runs past the end|ends at byte'):
        cloud_from_cdr(serialize_message(cloud)[:150])


def test_a_field_of_another_type_is_refused_naming_the_types_taken():
    cloud = spawn_cloud([[1, 2, 3]], [[0, 0, 1]])
    cloud.fields[3].datatype = PointField.UINT32  # vx: spawn fields are floats
    with pytest.raises(ValueError, match=r'^field vx: expected one FLOAT32 or FLOAT64 value per point$'):
        read_spawn_cloud(cloud, 10)
    assert read_points(cloud, ('x', 'vx'), (), 10).dtype['vx'] == np.uint32  # taken where UINT32 is
    cloud.fields[0].count = 2
    with pytest.raises(ValueError, match=r'^field x: expected one FLOAT32, FLOAT64 or UINT32 value per point$'):
        read_points(cloud, ('x',), (), 10)


def test_spawn_cloud_round_trip_with_float64_fields_and_rows():
    cloud = spawn_cloud([[1, 2, 3], [4, 5, 6]], [[0, 0, 1], [0, 1, 0]], masses=[2.0, 3.0])
    table = read_spawn_cloud(cloud, 1000)
    np.testing.assert_array_equal(table['positions'], [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(table['masses'], [2.0, 3.0])
    assert 'radii' not in table
    points = np.array([[1.5, 0, 0, 0, 0, 1]] * 4, '<f8')  # float64 fields, two rows of two points
    wide = PointCloud2(height=2, width=2, point_step=48, row_step=96, data=points.tobytes(),
                       fields=[PointField(name=n, offset=8 * i, datatype=PointField.FLOAT64, count=1)
                               for i, n in enumerate(['x', 'y', 'z', 'vx', 'vy', 'vz'])])
    assert read_spawn_cloud(wide, 1000)['velocities'].shape == (4, 3)
    wide.data = wide.data[:100]
    with pytest.raises(ValueError, match='too few'):
        read_spawn_cloud(wide, 1000)
