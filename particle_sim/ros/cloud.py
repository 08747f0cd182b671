"""sensor_msgs/PointCloud2 for particles: the spawn cloud other nodes send, read into numpy arrays."""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

SPAWN_FIELDS = ('x', 'y', 'z', 'vx', 'vy', 'vz')
OPTIONAL_FIELDS = ('radius', 'mass')
FLOAT_TYPES = {PointField.FLOAT32: '<f4', PointField.FLOAT64: '<f8'}


def spawn_cloud(positions, velocities, radii=None, masses=None, frame_id: str = 'world') -> PointCloud2:
    """A cloud for the simulator's ``~/spawn``: float32 fields x y z vx vy vz (+ radius, mass if given)."""
    positions, velocities = np.asarray(positions, np.float32), np.asarray(velocities, np.float32)
    names = list(SPAWN_FIELDS) + [name for name, values in (('radius', radii), ('mass', masses))
                                  if values is not None]
    table = np.column_stack([positions, velocities] + [np.asarray(v, np.float32).reshape(-1, 1)
                                                       for v in (radii, masses) if v is not None])
    cloud = PointCloud2(height=1, width=len(table), is_bigendian=False, is_dense=True,
                        point_step=4 * len(names), row_step=4 * len(names) * len(table))
    cloud.header.frame_id = frame_id
    cloud.fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                    for i, name in enumerate(names)]
    cloud.data = np.ascontiguousarray(table, '<f4').tobytes()
    return cloud


def read_spawn_cloud(cloud: PointCloud2) -> dict:
    """{'positions', 'velocities', and 'radii', 'masses' when present} as float64 arrays.

    ValueError says what is missing or malformed (fields, types, sizes).
    """
    fields = {f.name: f for f in cloud.fields}
    missing = [name for name in SPAWN_FIELDS if name not in fields]
    if missing:
        raise ValueError(f'the cloud lacks the fields {", ".join(missing)} (needs {" ".join(SPAWN_FIELDS)}, '
                         f'optionally {" ".join(OPTIONAL_FIELDS)})')
    if cloud.is_bigendian:
        raise ValueError('big-endian clouds are not supported')
    wanted = [name for name in SPAWN_FIELDS + OPTIONAL_FIELDS if name in fields]
    for name in wanted:
        if fields[name].datatype not in FLOAT_TYPES or fields[name].count != 1:
            raise ValueError(f'field {name}: expected one FLOAT32 or FLOAT64 value per point')
    count = cloud.width * cloud.height
    data = np.frombuffer(cloud.data, np.uint8)
    if cloud.height > 0 and len(data) < cloud.row_step * (cloud.height - 1) + cloud.point_step * cloud.width:
        raise ValueError(f'{len(data)} data bytes are too few for {count} points of {cloud.point_step} bytes')
    dtype = np.dtype({'names': wanted, 'formats': [FLOAT_TYPES[fields[n].datatype] for n in wanted],
                      'offsets': [fields[n].offset for n in wanted], 'itemsize': cloud.point_step})
    rows = [np.frombuffer(data[r * cloud.row_step:], dtype, count=cloud.width) for r in range(cloud.height)]
    points = np.concatenate(rows) if rows else np.zeros(0, dtype)
    table = {'positions': np.column_stack([points[n] for n in 'xyz']).astype(float),
             'velocities': np.column_stack([points[n] for n in ('vx', 'vy', 'vz')]).astype(float)}
    for name, key in (('radius', 'radii'), ('mass', 'masses')):
        if name in fields:
            table[key] = points[name].astype(float)
    return table
