"""The world as visualization_msgs/MarkerArray: one description, two builders.

``describe`` turns a world into marker specs (plain numpy). ``to_cdr`` writes the CDR bytes of the
MarkerArray with numpy (the fast path, published as bytes) and ``from_cdr`` reads any MarkerArray's bytes back
into specs (the viewer's path); ``to_message`` builds the rclpy objects (the slow path, kept as the reference the
bytes are tested against).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from visualization_msgs.msg import Marker

from ..colors import speed_colors
from .cdr import CdrReader, CdrWriter

if TYPE_CHECKING:
    from visualization_msgs.msg import MarkerArray

    from ..core import World

SPHERE, LINE_STRIP, SPHERE_LIST = Marker.SPHERE, Marker.LINE_STRIP, Marker.SPHERE_LIST
ADD, DELETEALL = Marker.ADD, Marker.DELETEALL
CURVE_WIDTH = 0.02
MAX_CURVE_MARKER_POINTS = 2000  # a long curve is drawn through every k-th vertex: its marker stays small


@dataclass
class MarkerSpec:
    ns: str
    id: int
    type: int
    scale: tuple
    color: tuple
    position: tuple = (0.0, 0.0, 0.0)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    colors: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    action: int = ADD
    lifetime: tuple = (0, 0)  # (sec, nanosec); 0: forever


def describe(world: World, color_scale: float = 2.0, lifetime: float = 1.0, particles: bool = True) -> list[MarkerSpec]:
    """Marker specs: DELETEALL first (a radius that left leaves no SPHERE_LIST behind), one SPHERE_LIST per
    particle radius (unless ``particles`` is False: a PointCloud2 carries them), then obstacle, generator and
    curve if present; each lives ``lifetime`` seconds, so a simulator that died does not stay on screen."""
    n = world.particles.n
    pos, vel, radius = world.particles.pos[:n], world.particles.vel[:n], world.particles.radius[:n]
    colors = speed_colors(vel, color_scale) if particles else np.zeros((0, 4), np.float32)
    life = (int(lifetime), int(round((lifetime - int(lifetime)) * 1e9)))
    # The DELETEALL marker's id carries the frame number, so a recorder can tell a gap (see ``frame_of``).
    specs = [MarkerSpec('', world.frame % 2**31, SPHERE, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 0.0), action=DELETEALL)]
    if not particles:
        groups = []
    elif n == 0 or radius.min() == radius.max():  # one radius: no sort, no copies
        r = radius[0] if n else world.scene.get('particles.radius')
        groups = [(r, pos, colors)]
    else:
        groups = [(r, pos[radius == r], colors[radius == r]) for r in np.unique(radius)]
    for index, (r, points, point_colors) in enumerate(groups):
        specs.append(MarkerSpec('particles', index, SPHERE_LIST, (2 * float(r),) * 3, (1.0, 1.0, 1.0, 1.0),
                                points=points, colors=point_colors, lifetime=life))
    obstacle = world.scene.obstacle()
    if obstacle is not None:
        specs.append(MarkerSpec('obstacle', 0, SPHERE, (2 * obstacle[1],) * 3, (0.6, 0.6, 0.65, 1.0),
                                position=tuple(obstacle[0]), lifetime=life))
    generator: Any = world.effect('generator')  # Generator or None: its sphere
    field_effect: Any = world.effect('field')  # Field or None: its vertices
    if generator is not None:
        specs.append(MarkerSpec('generator', 0, SPHERE, (2 * generator.radius,) * 3, (1.0, 0.8, 0.2, 0.3),
                                position=tuple(generator.center), lifetime=life))
    if field_effect is not None:
        vertices = field_effect.vertices
        if len(vertices) > MAX_CURVE_MARKER_POINTS:
            step = -(-len(vertices) // MAX_CURVE_MARKER_POINTS)
            vertices = np.vstack([vertices[::step], vertices[-1:]])
        specs.append(MarkerSpec('field_curve', 0, LINE_STRIP, (CURVE_WIDTH, 0.0, 0.0), (0.2, 0.9, 1.0, 1.0),
                                points=vertices, lifetime=life))
    return specs


def to_cdr(specs: list[MarkerSpec], frame_id: str, sec: int, nanosec: int) -> bytes:
    """The serialized MarkerArray (CDR), which rclpy's deserialize_message reads as ``to_message`` builds it."""
    w = CdrWriter()
    w.pack('I', len(specs), alignment=4)
    for s in specs:
        w.header(sec, nanosec, frame_id)
        w.string(s.ns)
        w.pack('iii', s.id, s.type, s.action, alignment=4)
        w.pack('7d', *s.position, 0.0, 0.0, 0.0, 1.0, alignment=8)
        w.pack('3d', *s.scale, alignment=8)
        w.pack('4f', *s.color, alignment=4)
        w.pack('iI?', *s.lifetime, False, alignment=4)  # lifetime, frame_locked
        w.array(np.asarray(s.points, '<f8'), 8)
        w.array(np.asarray(s.colors, '<f4'), 4)
        w.string('')  # texture_resource
        w.header(0, 0, '')  # texture.header
        w.string('')  # texture.format
        w.array(np.zeros(0, np.uint8), 1)  # texture.data
        w.array(np.zeros((0, 2), '<f4'), 4)  # uv_coordinates
        w.string('')  # text
        w.string('')  # mesh_resource
        w.string('')  # mesh_file.filename
        w.array(np.zeros(0, np.uint8), 1)  # mesh_file.data
        w.pack('?', False, alignment=1)  # mesh_use_embedded_materials
    return w.bytes()


def from_cdr(data: bytes) -> list[MarkerSpec]:
    """The markers of a serialized MarkerArray as specs, points and colors as numpy views of ``data`` (the pose's
    orientation, frame_locked, text, texture and mesh are read past). ValueError for bytes that are not one."""
    r = CdrReader(data)
    specs = []
    for _ in range(r.unpack('I', alignment=4)[0]):
        r.header()
        ns = r.string()
        marker_id, marker_type, action = r.unpack('iii', alignment=4)
        position = r.unpack('7d', alignment=8)[:3]
        scale = r.unpack('3d', alignment=8)
        color = r.unpack('4f', alignment=4)
        lifetime = r.unpack('iI?', alignment=4)[:2]
        points, colors = r.array('<f8', 8, 3), r.array('<f4', 4, 4)
        r.string()  # texture_resource
        r.header()  # texture.header
        r.string()  # texture.format
        r.array('u1', 1)  # texture.data
        r.array('<f4', 4, 2)  # uv_coordinates
        r.string(), r.string(), r.string()  # text, mesh_resource, mesh_file.filename
        r.array('u1', 1)  # mesh_file.data
        r.unpack('?', alignment=1)  # mesh_use_embedded_materials
        specs.append(MarkerSpec(ns, marker_id, marker_type, scale, color, position, points.reshape(-1, 3),
                                colors.reshape(-1, 4), action, lifetime))
    return specs


def frame_of(data: bytes) -> int | None:
    """The frame number in the CDR bytes of a MarkerArray from ``to_cdr`` (its first marker's id), or None."""
    if len(data) < 24 or struct.unpack_from('<I', data, 4)[0] == 0:
        return None
    position = 16  # after the encapsulation header, the marker count and header.stamp
    for _ in range(2):  # header.frame_id, then ns: a uint32 length and the bytes, aligned to 4 after
        position += 4 + struct.unpack_from('<I', data, position)[0]
        position += -(position - 4) % 4
    return struct.unpack_from('<i', data, position)[0]


def to_message(specs: list[MarkerSpec], frame_id: str, sec: int, nanosec: int) -> MarkerArray:
    """The same MarkerArray built from rclpy message objects (slow; the reference for ``to_cdr``)."""
    from builtin_interfaces.msg import Duration, Time
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import MarkerArray

    array = MarkerArray()
    for s in specs:
        m = Marker()
        m.header.stamp = Time(sec=sec, nanosec=nanosec)
        m.header.frame_id = frame_id
        m.ns, m.id, m.type, m.action = s.ns, int(s.id), s.type, s.action
        m.lifetime = Duration(sec=s.lifetime[0], nanosec=s.lifetime[1])
        m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, s.position)
        m.pose.orientation.w = 1.0
        m.scale.x, m.scale.y, m.scale.z = map(float, s.scale)
        m.color = _rgba(ColorRGBA, np.asarray(s.color, np.float32))
        m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in s.points]
        m.colors = [_rgba(ColorRGBA, c) for c in np.asarray(s.colors, np.float32)]
        array.markers.append(m)
    return array


def _rgba(color_type, c):
    """A ColorRGBA holding the float32 values the wire carries."""
    return color_type(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=float(c[3]))
