"""The one table of scene parameters: it feeds the scene loader, runtime changes, ROS descriptors and docs.

Each row names a key path in a scene (``effects.field.blend``), its type, range, default, unit and
meaning. ``runtime`` rows can be changed while a world runs (``World.set``, ``ros2 param set``);
``ros_name`` is the ROS parameter that carries them.
"""
from __future__ import annotations

import math
import reprlib
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

# Every coordinate and length is bounded: at |x| <= 1e4 m a float64 still resolves 2e-12 m, so contact
# tests stay exact, and nothing the kernels compute (grid sizes, speeds) can overflow.
MAX_COORDINATE = 1e4
MAX_SPEED = 1e4  # [m/s], for speeds a user sets
MAX_CURVE_POINTS = 10000  # control points of the field curve
MAX_CURVE_VERTICES = 100000  # after Catmull-Rom sampling (points x smooth)
# The fast engine's choice of neighbours (collisions/flight.py), stated here for the `neighbours` description:
LISTS_FROM_PACKING = 0.3  # `auto` takes neighbour lists in a box filled at least this much
# Slots a neighbour list may grow to (256 bytes a particle); a monodisperse gas at packing 0.45 needs 24, one
# large sphere in a crowd of small ones would need thousands.
LONGEST_LISTS = 64

# Sections a scene may contain; the optional ones build nothing when absent.
OPTIONAL_SECTIONS = ('obstacle', 'effects.collisions', 'effects.bounds', 'effects.field',
                     'effects.generator', 'effects.gravity')


@dataclass(frozen=True)
class Param:
    """One scene parameter: where it lives, what it may hold, and what it means."""

    path: str
    kind: str  # float | int | bool | choice | choices | string | vec3 | points (vec3/points: low, high per coordinate)
    default: Any
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple = ()
    runtime: bool = False
    ros_name: str | None = None
    meaningless_with: str | None = None  # a section whose presence makes this key do nothing: then refused
    zero_or_from: float | None = None  # 0 is allowed (it means something special), else at least this
    old_choices: dict | None = None  # old name -> choice: values users may have in their files, still taken

    @property
    def section(self) -> str:
        return self.path.rpartition('.')[0]

    @property
    def key(self) -> str:
        return self.path.rpartition('.')[2]

    def range_text(self) -> str:
        """The allowed values in words, for error messages and docs."""
        if self.kind == 'choice':
            return 'one of ' + ', '.join(self.choices)
        if self.kind == 'choices':
            return 'one or more of ' + ', '.join(self.choices)
        if self.kind == 'bool':
            return 'true or false'
        if self.kind == 'string':
            return 'a non-empty string'
        if self.kind == 'vec3':
            return f'3 numbers [x, y, z], each in {self._interval()}'
        if self.kind == 'points':
            return f'2 to {MAX_CURVE_POINTS} points [[x, y, z], ...], each coordinate in {self._interval()}'
        return self._interval()

    def _interval(self) -> str:
        if self.zero_or_from is not None:
            return f'0, or [{self.zero_or_from:g}, {self.high:g}]'
        if self.low is None and self.high is None:
            return 'any finite number'
        low = '-inf' if self.low is None else f'{self.low:g}'
        high = 'inf' if self.high is None else f'{self.high:g}'
        return f"{'(' if self.low_open else '['}{low}, {high}{')' if self.high is None else ']'}"


P = Param
TABLE: tuple[Param, ...] = (
    P('rate', 'float', 30.0, 'frames per second; dt = 1/rate', 'Hz', 0.0, 10000.0, low_open=True),
    P('substeps', 'int', 1, 'equal parts per frame; each part emits, kicks, then flies and collides',
      '', 1, 4096),
    P('integrator', 'choice', 'strang',
      'strang: half kick, exact flight, half kick in each part (second order); first_order: kick, then flight',
      choices=('strang', 'first_order')),
    P('threads', 'int', 0, 'cores for the parallel kernels (kicks, clouds, rebuilds of neighbour lists; for 5 000 '
      'particles and more; 0: all); results do not depend on it', '', 0, 1024),
    P('seed', 'int', 0, 'seed of the random generator (emission directions)', '', 0, 2**63 - 1),
    P('particles.radius', 'float', 0.05, 'radius of particles added without one', 'm', 0.0, 100.0,
      low_open=True),
    P('particles.mass', 'float', 1.0, 'mass of particles added without one', 'kg', 0.0, 1e9, low_open=True),
    P('particles.max_count', 'int', 100000, 'capacity: emission stops at this population', '', 1, 10**7),
    P('particles.initial', 'int', 0, 'particles placed when the world starts', '', 0, 10**7),
    P('particles.initial_layout', 'choice', 'lattice',
      'lattice: a shuffled grid filling the bounds (or a 4 m cube), random directions at initial_speed; '
      'orbits: circular orbits in the xy plane around the gravity centre, radii 1.5 to 3 m',
      choices=('lattice', 'orbits')),
    P('particles.initial_speed', 'float', 1.0, 'speed of the initial particles (lattice layout)', 'm/s',
      0.0, MAX_SPEED),
    P('obstacle.center', 'vec3', (0.0, 0.0, 0.0), 'centre of the static spherical obstacle', 'm',
      -MAX_COORDINATE, MAX_COORDINATE),
    P('obstacle.radius', 'float', 1.0, 'radius of the obstacle', 'm', 0.0, MAX_COORDINATE, low_open=True),
    P('effects.collisions.particles', 'bool', True, 'particles collide with each other'),
    P('effects.collisions.obstacle', 'bool', True, 'particles collide with the obstacle'),
    P('effects.collisions.engine', 'choice', 'fast',
      'fast: exact event-driven (an event queue, partners from cells or neighbour lists: see neighbours); '
      'reference: exact O(N^2) per event; discrete: overlap tests at discrete_ticks ticks a flight (inexact, '
      'for comparison)',
      choices=('fast', 'reference', 'discrete')),
    P('effects.collisions.neighbours', 'choice', 'auto',
      'fast engine only: how it finds partners. lists: neighbour lists in bounding spheres (fewest partners, '
      f'for dense gases; cells instead once a list would need over {LONGEST_LISTS} slots, as with very unequal '
      f'radii); cells: the 27 cells around each particle, with cell crossings (faster below packing '
      f'{LISTS_FROM_PACKING:g}); swept: neighbour lists in spheres that hold each particle\'s flight to the next '
      'kick, so that free flight costs no event (for kicked sprays; lists in a periodic box); auto: lists in a box '
      f'filled to packing {LISTS_FROM_PACKING:g} or more, else swept where gravity or the field kicks, else cells',
      choices=('auto', 'lists', 'cells', 'swept')),
    P('effects.collisions.restitution', 'float', 1.0, 'coefficient of restitution e (1 = elastic, 0 = perfectly '
      'inelastic)', '', 0.0, 1.0, runtime=True, ros_name='restitution'),
    P('effects.collisions.elastic_below', 'float', 1e-6,
      'normal speeds below this collide elastically (guards against inelastic collapse when e < 1)',
      'm/s', 0.0, MAX_SPEED, runtime=True, ros_name='elastic_below'),
    P('effects.collisions.contact_time', 'float', 1e-4,
      'TC model (Luding and McNamara 1998): a collision within this time of either body\'s previous collision is '
      'elastic, so restitution < 1 cannot collapse into infinitely many collisions (0: off)', 's', 0.0, 1.0,
      runtime=True, ros_name='contact_time'),
    P('effects.collisions.max_events_per_frame', 'int', 1000000,
      'event budget per frame; when hit, flight stops for the rest of the frame (no overlap)', '',
      1, 10**12, runtime=True, ros_name='max_events_per_frame'),
    P('effects.collisions.discrete_ticks', 'int', 1, 'discrete engine only: move-then-resolve ticks per part '
      '(not the kick substeps, nor frames; discrete_steps, its old name, is taken too)', '', 1, 1024, runtime=True,
      ros_name='discrete_ticks'),
    P('effects.bounds.min', 'vec3', (-5.0, -5.0, -5.0), 'lower corner of the box', 'm', -MAX_COORDINATE,
      MAX_COORDINATE),
    P('effects.bounds.max', 'vec3', (5.0, 5.0, 5.0), 'upper corner of the box', 'm', -MAX_COORDINATE,
      MAX_COORDINATE),
    P('effects.bounds.mode', 'choice', 'reflect',
      'reflect: elastic walls; wrap: periodic box; remove: particles leaving the box are removed',
      choices=('reflect', 'wrap', 'remove')),
    P('effects.field.curve', 'points', ((-2.0, 2.0, 0.0), (0.0, 2.5, 0.0), (2.0, 2.0, 0.0)),
      'control points of the field curve (flat x, y, z triples in ROS)', 'm', -MAX_COORDINATE, MAX_COORDINATE,
      runtime=True, ros_name='field_curve'),
    P('effects.field.closed', 'bool', False, 'the curve returns from its last point to its first',
      runtime=True, ros_name='field_closed'),
    P('effects.field.smooth', 'int', 0,
      'Catmull-Rom samples per span (0: the polyline through the control points; points x smooth at most '
      f'{MAX_CURVE_VERTICES})', '', 0, 64,
      runtime=True, ros_name='field_smooth'),
    P('effects.field.speed', 'float', 1.0, 'speed of the field along the curve tangent', 'm/s', -MAX_SPEED, MAX_SPEED,
      runtime=True, ros_name='field_speed'),
    P('effects.field.influence', 'float', 0.5, 'influence distance L: w(d) = cos^2(pi d / 2L) for d < L',
      'm', 0.0, MAX_COORDINATE, low_open=True, runtime=True, ros_name='field_influence'),
    P('effects.field.blend', 'float', 0.1, 'fraction f of the gap to the field velocity closed per frame '
      'on the curve (scaled by w(d))', '', 0.0, 1.0, runtime=True, ros_name='blend'),
    P('effects.generator.center', 'vec3', (0.0, 3.0, 0.0), 'centre of the emitting sphere', 'm',
      -MAX_COORDINATE, MAX_COORDINATE, runtime=True, ros_name='generator_center'),
    P('effects.generator.radius', 'float', 0.3, 'radius of the emitting sphere', 'm', 0.0, MAX_COORDINATE,
      low_open=True, runtime=True, ros_name='generator_radius'),
    P('effects.generator.rate', 'float', 60.0, 'particles emitted per second (fractions accumulate; no more '
      'per part than fit on the sphere, the rest count as skipped)', '1/s', 0.0, 1e5, runtime=True,
      ros_name='generator_rate'),
    P('effects.generator.speed', 'float', 1.0, 'outward speed of emitted particles', 'm/s', 0.0, MAX_SPEED,
      runtime=True, ros_name='generator_speed'),
    P('effects.generator.sampling', 'choice', 'uniform',
      'uniform: area-uniform on the sphere; polar_angles: two angles drawn uniformly (they bunch at the poles; '
      'seed_angles, its old name, is taken too)',
      choices=('uniform', 'polar_angles'), runtime=True, ros_name='generator_sampling',
      old_choices={'seed_angles': 'polar_angles'}),
    P('effects.generator.lifetime', 'float', 0.0, 'age at which particles are removed (0: never)', 's',
      0.0, 1e9, runtime=True, ros_name='lifetime'),
    P('effects.gravity.k', 'float', 1.0, 'strength: a = k / r^2 toward the centre', 'm^3/s^2', 0.0, 1e6,
      runtime=True, ros_name='k'),
    P('effects.gravity.softening', 'float', 1e-3, 'softening length eps: a = k (c-p) / (r^2+eps^2)^1.5',
      'm', 0.0, MAX_COORDINATE, runtime=True, ros_name='gravity_softening'),
    P('effects.gravity.center', 'vec3', (0.0, 0.0, 0.0), "attracting point; with an obstacle gravity pulls "
      "toward the obstacle's centre, so a scene with one refuses this key", 'm', -MAX_COORDINATE,
      MAX_COORDINATE, runtime=True, ros_name='gravity_center', meaningless_with='obstacle'),
)

# The simulator node's own parameters (not scene keys): validated by the same ``coerce``.
NODE_TABLE: tuple[Param, ...] = (
    P('frame_id', 'string', 'world', 'header.frame_id of everything published', runtime=True,
      ros_name='frame_id'),
    P('color_scale', 'float', 2.0, 'speed drawn as full red', 'm/s', 0.0, MAX_SPEED, low_open=True,
      runtime=True, ros_name='color_scale'),
    P('real_time_factor', 'float', 1.0, 'simulated seconds per wall second (0: as fast as the machine allows)',
      '', 0.0, 1000.0, runtime=True, ros_name='real_time_factor', zero_or_from=0.01),
    P('outputs', 'choices', ('markers', 'cloud'), 'what carries the particles: markers (MarkerArray on '
      '`particles`), cloud (PointCloud2 on `particles_cloud`); obstacle, generator and curve are always markers',
      choices=('markers', 'cloud'), runtime=True, ros_name='outputs'),
    P('foxglove_port', 'int', 0, 'port of the Foxglove live view (WebSocket; 0: off); set at start', '', 0,
      65535, ros_name='foxglove_port'),
    P('foxglove_host', 'string', '127.0.0.1', 'address the live view listens on (0.0.0.0: every interface); '
      'set at start', ros_name='foxglove_host'),
    P('threads', 'int', -1, "cores for the parallel kernels, overriding the scene's threads key (-1: the scene's; "
      '0: all); set at start', '', -1, 1024, ros_name='threads'),
    P('particles_depth', 'int', 5, 'queue depth of `particles` and `particles_cloud` (more: fewer frames lost by a '
      'slow subscriber, more memory); set at start', '', 1, 1000, ros_name='particles_depth'),
)

# The viewer node's parameters (the browser page), all read at start.
VIEWER_TABLE: tuple[Param, ...] = (
    P('port', 'int', 8080, 'port of the page (the next free one if taken)', '', 1, 65535, ros_name='port'),
    P('host', 'string', '127.0.0.1', 'address the page listens on (0.0.0.0: every interface)', ros_name='host'),
    P('target', 'string', '/simulator', 'the simulator node shown and tuned; its topics are those of its namespace',
      ros_name='target'),
    P('max_rate', 'float', 30.0, 'frames a second sent to the page at most', 'Hz', 0.0, 240.0, low_open=True,
      ros_name='max_rate'),
    P('max_points', 'int', 200_000, 'particles shown at most: beyond, 1 in k (said on the page)', '', 1, 10**8,
      ros_name='max_points'),
)
del P

BY_PATH: dict[str, Param] = {p.path: p for p in TABLE}
# Keys that were renamed: a scene that still uses one is refused with the new name.
RENAMED = {'effects.collisions.substeps': 'effects.collisions.discrete_ticks'}  # refused: it read as the kick substeps
OLD_KEYS = {'effects.collisions.discrete_steps': 'effects.collisions.discrete_ticks'}  # taken, with a note
OLD_ROS_NAMES = {'discrete_steps': 'discrete_ticks'}
BY_ROS_NAME: dict[str, Param] = {p.ros_name: p for p in TABLE if p.ros_name}
SECTION_KEYS: dict[str, set] = {}
for _p in TABLE:
    SECTION_KEYS.setdefault(_p.section, set()).add(_p.key)


def _number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{what}: expected a number, got {type(value).__name__} {short(value)}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{what}: must be finite, got {value}')
    return value


def coerce(param: Param, value: Any) -> Any:
    """Return ``value`` checked and normalised for ``param``; ValueError names the key and the reason."""
    what = param.path
    if param.kind == 'bool':
        if not isinstance(value, bool):
            raise ValueError(f'{what}: expected true or false, got {short(value)}')
        return value
    if param.kind == 'choice':
        if param.old_choices and isinstance(value, str) and value in param.old_choices:
            warnings.warn(f'{what}: {value!r} is now called {param.old_choices[value]!r}', FutureWarning,
                          stacklevel=2)
            value = param.old_choices[value]
        if value not in param.choices:
            raise ValueError(f'{what}: {short(value)} is not {param.range_text()}')
        return value
    if param.kind == 'choices':
        if not isinstance(value, (list, tuple)) or not value or len(set(value)) < len(value) or \
                any(item not in param.choices for item in value):
            raise ValueError(f'{what}: {short(value)} is not {param.range_text()} (each once)')
        return tuple(value)
    if param.kind == 'string':
        if not isinstance(value, str) or not value:
            raise ValueError(f'{what}: expected {param.range_text()}, got {short(value)}')
        return value
    if param.kind == 'vec3':
        if not isinstance(value, (list, tuple)) or len(value) != 3:
            raise ValueError(f'{what}: expected {param.range_text()}, got {short(value)}')
        return tuple(_bounded(param, _number(v, what), what) for v in value)
    if param.kind == 'points':
        if not isinstance(value, (list, tuple)) or not 2 <= len(value) <= MAX_CURVE_POINTS:
            raise ValueError(f'{what}: expected {param.range_text()}, got {short(value)}')
        fast = _points_at_once(param, value)
        if fast is not None:
            return fast
        points = []
        for i, point in enumerate(value):
            if not isinstance(point, (list, tuple)) or len(point) != 3:
                raise ValueError(f'{what}[{i}]: expected [x, y, z], got {short(point)}')
            points.append(tuple(_bounded(param, _number(v, f'{what}[{i}]'), f'{what}[{i}]') for v in point))
        return tuple(points)
    if param.kind == 'int':
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ValueError(f'{what}: expected an integer, got {short(value)}')
        number = value
    else:
        number = _number(value, what)
    return _bounded(param, number, what)


def _points_at_once(param: Param, value: list | tuple) -> tuple | None:
    """The points of ``value`` checked with numpy (10 000 points in 10 ms, not 25), or None when any is not a
    valid triple of numbers: the loop of ``coerce`` then names the first bad one."""
    if not all(isinstance(point, (list, tuple)) and len(point) == 3 for point in value) or \
            not {type(c) for point in value for c in point} <= {float, int}:
        return None
    array = np.asarray(value, dtype=float)
    if not (np.isfinite(array).all() and array.min() >= param.low and array.max() <= param.high):
        return None
    return tuple(map(tuple, array.tolist()))


def _bounded(param: Param, number, what: str):
    if param.zero_or_from is not None and 0 < number < param.zero_or_from:
        raise ValueError(f'{what}: {number:g} is outside {param._interval()}')
    if param.low is not None and (number < param.low or (param.low_open and number == param.low)):
        raise ValueError(f'{what}: {number:g} is outside {param._interval()}')
    if param.high is not None and number > param.high:
        raise ValueError(f'{what}: {number:g} is outside {param._interval()}')
    return number


SHORT = reprlib.Repr()  # attributes, not keywords: Python 3.10 and 3.11 take none
SHORT.maxlevel, SHORT.maxlist, SHORT.maxtuple, SHORT.maxdict, SHORT.maxstring = 2, 6, 6, 4, 40


def short(value) -> str:
    """A value for an error message, cut to a readable length without formatting all of it (a curve may hold
    thousands of numbers; an alias tree read from YAML, millions)."""
    text = SHORT.repr(value)
    text = text if len(text) <= 80 else text[:70] + ' ...'
    return text if not isinstance(value, (list, tuple)) or len(value) <= 6 else f'{text} ({len(value)} items)'


def markdown_reference() -> str:
    """docs/parameters.md: the table as a page (regenerate with `python -m particle_sim.core.params`)."""
    lines = ['# Scene parameters', '',
             'Generated from `particle_sim/core/params.py` by',
             '`python -m particle_sim.core.params > docs/parameters.md`.',
             'A section absent from a scene builds nothing and declares no ROS parameters. *Runtime* parameters',
             'can change while the simulation runs (`World.set(path, value)`, `ros2 param set /simulator NAME VALUE`).',
             '', '| key | ROS parameter | type | default | allowed | unit | description |',
             '|---|---|---|---|---|---|---|']
    for p in TABLE:
        default = p.default if p.kind != 'points' else [list(point) for point in p.default]
        lines.append(f'| `{p.path}` | {f"`{p.ros_name}`" if p.ros_name else "(load time)"} | {p.kind} | '
                     f'`{default}` | {p.range_text()} | {p.unit} | {p.description} |')
    for title, text, table in (
            ('Simulator node parameters', 'Not scene keys: they change how the `simulator` node runs and publishes, '
             'never the physics.', NODE_TABLE),
            ('Viewer node parameters', 'The `viewer` node (the browser page, README "Watch and tune it in a '
             'browser"), read at start.', VIEWER_TABLE)):
        lines += ['', f'## {title}', '', text, '',
                  '| ROS parameter | type | default | allowed | unit | description |', '|---|---|---|---|---|---|']
        lines += [f'| `{p.ros_name}` | {p.kind} | `{p.default}` | {p.range_text()} | {p.unit} | {p.description} |'
                  for p in table]
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    print(markdown_reference(), end='')
