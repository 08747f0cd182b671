"""sensor_msgs/PointCloud2 for particles: the simulator's output cloud as CDR bytes, and the spawn cloud
other nodes send, read into numpy arrays."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from sensor_msgs.msg import PointCloud2, PointField

from ..core.jit import parallel_kernel, prange
from .markers import _Cdr, new_bytes

if TYPE_CHECKING:
    from ..core import World

# The output cloud: x y z, rgb packed as RViz reads it (0x00RRGGBB in a float32's bits), speed, id.
CLOUD_FIELDS = (('x', 0, PointField.FLOAT32), ('y', 4, PointField.FLOAT32), ('z', 8, PointField.FLOAT32),
                ('rgb', 12, PointField.FLOAT32), ('speed', 16, PointField.FLOAT32), ('id', 20, PointField.UINT32))
CLOUD_POINT_STEP = 24

SPAWN_FIELDS = ('x', 'y', 'z', 'vx', 'vy', 'vz')
OPTIONAL_FIELDS = ('radius', 'mass')
FLOAT_TYPES = {PointField.FLOAT32: '<f4', PointField.FLOAT64: '<f8'}


def spawn_cloud(positions: ArrayLike, velocities: ArrayLike, radii: ArrayLike | None = None,
                masses: ArrayLike | None = None, frame_id: str = 'world') -> PointCloud2:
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


@parallel_kernel
def fill_cloud(pos: np.ndarray, vel: np.ndarray, ids: np.ndarray, full_scale: float, words: np.ndarray,
               floats: np.ndarray) -> None:
    """Write each particle's 24-byte point into ``words`` (uint32, (n, 6)) and its float32 view ``floats``."""
    for i in prange(pos.shape[0]):
        speed = math.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2])
        s = min(speed / full_scale, 1.0)  # blue (slow) through green to red, as the markers
        red = int(255.0 * min(max(2.0 * s - 1.0, 0.0), 1.0) + 0.5)
        green = int(255.0 * (1.0 - abs(2.0 * s - 1.0)) + 0.5)
        blue = int(255.0 * min(max(1.0 - 2.0 * s, 0.0), 1.0) + 0.5)
        floats[i, 0] = pos[i, 0]
        floats[i, 1] = pos[i, 1]
        floats[i, 2] = pos[i, 2]
        words[i, 3] = (red << 16) | (green << 8) | blue
        floats[i, 4] = speed
        words[i, 5] = ids[i] & 0xFFFFFFFF


def cloud_cdr(world: World, frame_id: str, sec: int, nanosec: int, color_scale: float = 2.0) -> bytes:
    """The particles as the CDR bytes of a sensor_msgs/PointCloud2 (height 1, one 24-byte point each).

    The kernel writes the points straight into the message's bytes: 100 000 points are 2.4 MB, and every
    copy of them costs a few hundred microseconds.
    """
    n = world.particles.n
    w = _Cdr()
    w.header(sec, nanosec, frame_id)
    w.pack('II', 1, n, alignment=4)  # height, width
    w.pack('I', len(CLOUD_FIELDS), alignment=4)
    for name, offset, datatype in CLOUD_FIELDS:
        w.string(name)
        w.pack('I', offset, alignment=4)
        w.pack('B', datatype, alignment=1)
        w.pack('I', 1, alignment=4)  # count
    w.pack('?', False, alignment=1)  # is_bigendian
    w.pack('II', CLOUD_POINT_STEP, CLOUD_POINT_STEP * n, alignment=4)
    w.pack('I', CLOUD_POINT_STEP * n, alignment=4)  # data: a uint8 sequence, its points follow at once
    head = w.bytes()  # 4-byte aligned here: the points can be written as uint32 words in place
    out, view = new_bytes(len(head) + CLOUD_POINT_STEP * n + 1)
    view[:len(head)] = np.frombuffer(head, np.uint8)
    words = view[len(head):len(head) + CLOUD_POINT_STEP * n].view(np.uint32).reshape(n, 6)
    fill_cloud(world.particles.pos[:n], world.particles.vel[:n], world.particles.ids[:n], color_scale, words,
               words.view(np.float32))
    view[-1] = 1  # is_dense
    return out
