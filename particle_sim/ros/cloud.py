"""sensor_msgs/PointCloud2 for particles: the simulator's output cloud as CDR bytes, and the spawn cloud
other nodes send, read into numpy arrays."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from sensor_msgs.msg import PointCloud2, PointField

from ..colors import speed_color
from ..core.jit import parallel_kernel, prange
from .cdr import CdrReader, CdrWriter, new_bytes

if TYPE_CHECKING:
    from ..core import World

# The output cloud: x y z, rgb packed as RViz reads it (0x00RRGGBB in a float32's bits), speed, id, radius.
CLOUD_FIELDS = (('x', 0, PointField.FLOAT32), ('y', 4, PointField.FLOAT32), ('z', 8, PointField.FLOAT32),
                ('rgb', 12, PointField.FLOAT32), ('speed', 16, PointField.FLOAT32), ('id', 20, PointField.UINT32),
                ('radius', 24, PointField.FLOAT32))
CLOUD_POINT_STEP = 28
CLOUD_WORDS = CLOUD_POINT_STEP // 4
FLOAT32_MAX = float(np.finfo(np.float32).max)

SPAWN_FIELDS = ('x', 'y', 'z', 'vx', 'vy', 'vz')
OPTIONAL_FIELDS = ('radius', 'mass')
FLOAT_TYPES = {PointField.FLOAT32: '<f4', PointField.FLOAT64: '<f8'}
POINT_TYPES = {**FLOAT_TYPES, PointField.UINT32: '<u4'}
TYPE_NAMES = {PointField.FLOAT32: 'FLOAT32', PointField.FLOAT64: 'FLOAT64', PointField.UINT32: 'UINT32'}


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


@dataclass(frozen=True)
class FieldView:
    """A sensor_msgs/PointField as read from the bytes."""
    name: str
    offset: int
    datatype: int
    count: int


class CloudView(NamedTuple):
    """A serialized sensor_msgs/PointCloud2 read without building the message: ``data`` a view of the bytes."""
    frame_id: str
    height: int
    width: int
    fields: list
    is_bigendian: bool
    point_step: int
    row_step: int
    data: np.ndarray


def cloud_from_cdr(data: bytes) -> CloudView:
    """The cloud in a PointCloud2's CDR bytes (as a raw subscription gets them): 2.8 MB read in microseconds,
    where rclpy's deserialize_message takes 70 ms for 100 000 points. ValueError for bytes that are not one."""
    r = CdrReader(data)
    frame_id = r.header()[2]
    height, width = r.unpack('II', alignment=4)
    fields = []
    for _ in range(r.unpack('I', alignment=4)[0]):
        name = r.string()
        offset, = r.unpack('I', alignment=4)
        datatype, = r.unpack('B', alignment=1)
        count, = r.unpack('I', alignment=4)
        fields.append(FieldView(name, offset, datatype, count))
    is_bigendian, = r.unpack('?', alignment=1)
    point_step, row_step = r.unpack('II', alignment=4)
    return CloudView(frame_id, height, width, fields, is_bigendian, point_step, row_step, r.array('u1', 1))


def read_points(cloud: PointCloud2 | CloudView, required: tuple, optional: tuple, max_points: int,
                types: dict = POINT_TYPES) -> np.ndarray:
    """The cloud's points as a structured array of the ``required`` fields and those of ``optional`` it has,
    each one value of one of ``types`` (PointField datatype: numpy format).

    ValueError says what is missing or malformed (fields, types, sizes). The header is checked against the
    data's length and ``max_points`` before any point is read, so a hostile header costs nothing.
    """
    fields = {f.name: f for f in cloud.fields}
    missing = [name for name in required if name not in fields]
    if missing:
        raise ValueError(f'the cloud lacks the fields {", ".join(missing)} (needs {" ".join(required)}, '
                         f'optionally {" ".join(optional)})')
    if cloud.is_bigendian:
        raise ValueError('big-endian clouds are not supported')
    wanted = [name for name in required + optional if name in fields]
    for name in wanted:
        if fields[name].datatype not in types or fields[name].count != 1:
            kinds = [TYPE_NAMES[datatype] for datatype in types]
            raise ValueError(f'field {name}: expected one {", ".join(kinds[:-1])} or {kinds[-1]} value per point')
    width, height, point_step, row_step = cloud.width, cloud.height, cloud.point_step, cloud.row_step
    count = width * height
    if count > max_points:
        raise ValueError(f'{width} x {height} points: more than the {max_points} the simulator has room for')
    end = max(fields[n].offset + np.dtype(types[fields[n].datatype]).itemsize for n in wanted)
    if point_step < end:
        raise ValueError(f'point_step {point_step}: the fields need {end} bytes a point')
    if height > 1 and row_step < point_step * width:
        raise ValueError(f'row_step {row_step}: a row of {width} points of {point_step} bytes needs '
                         f'{point_step * width}')
    data = np.frombuffer(cloud.data, np.uint8)
    needed = row_step * (height - 1) + point_step * width if count else 0
    if len(data) < needed:
        raise ValueError(f'{len(data)} data bytes are too few for {count} points of {point_step} bytes '
                         f'({height} rows of {row_step} bytes)')
    dtype = np.dtype({'names': wanted, 'formats': [types[fields[n].datatype] for n in wanted],
                      'offsets': [fields[n].offset for n in wanted], 'itemsize': point_step})
    if not count:
        return np.zeros(0, dtype)
    if height == 1:  # one row: a view of the data, copied only by the caller's use of it
        return data[:point_step * width].view(dtype)
    rows = np.lib.stride_tricks.as_strided(data, (height, point_step * width), (row_step, 1))
    return np.ascontiguousarray(rows).reshape(-1).view(dtype)  # every row at once (rows may be padded)


def read_spawn_cloud(cloud: PointCloud2, max_points: int) -> dict:
    """{'positions', 'velocities', and 'radii', 'masses' when present} as float64 arrays; ValueError as
    ``read_points`` gives it (every field a float)."""
    points = read_points(cloud, SPAWN_FIELDS, OPTIONAL_FIELDS, max_points, FLOAT_TYPES)
    table = {'positions': np.column_stack([points[n] for n in 'xyz']).astype(float),
             'velocities': np.column_stack([points[n] for n in ('vx', 'vy', 'vz')]).astype(float)}
    for name, key in (('radius', 'radii'), ('mass', 'masses')):
        if name in (points.dtype.names or ()):
            table[key] = points[name].astype(float)
    return table


@parallel_kernel
def fill_cloud(pos: np.ndarray, vel: np.ndarray, ids: np.ndarray, radius: np.ndarray, full_scale: float,
               words: np.ndarray, floats: np.ndarray) -> None:
    """Write each particle's 28-byte point into ``words`` (uint32, (n, 7)) and its float32 view ``floats``."""
    for i in prange(pos.shape[0]):
        speed = math.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2])
        r, g, b = speed_color(speed, full_scale)  # as the markers and the pictures
        red, green, blue = int(255.0 * r + 0.5), int(255.0 * g + 0.5), int(255.0 * b + 0.5)
        for axis in range(3):  # a particle past float32's range (1e38 m, an unbounded scene) stays finite
            floats[i, axis] = min(max(pos[i, axis], -FLOAT32_MAX), FLOAT32_MAX)
        words[i, 3] = (red << 16) | (green << 8) | blue
        floats[i, 4] = min(speed, FLOAT32_MAX)
        words[i, 5] = ids[i] & 0xFFFFFFFF
        floats[i, 6] = radius[i]


def cloud_cdr(world: World, frame_id: str, sec: int, nanosec: int, color_scale: float = 2.0) -> bytes:
    """The particles as the CDR bytes of a sensor_msgs/PointCloud2 (height 1, one 28-byte point each).

    The kernel writes the points straight into the message's bytes: 100 000 points are 2.8 MB, and every
    copy of them costs a few hundred microseconds.
    """
    n = world.particles.n
    w = CdrWriter()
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
    words = view[len(head):len(head) + CLOUD_POINT_STEP * n].view(np.uint32).reshape(n, CLOUD_WORDS)
    particles = world.particles
    fill_cloud(particles.pos[:n], particles.vel[:n], particles.ids[:n], particles.radius[:n], color_scale, words,
               words.view(np.float32))
    view[-1] = 1  # is_dense
    return out
