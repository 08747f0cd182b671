"""Times of impact and elastic responses shared by every collision engine.

Conventions: r is the position of the second body relative to the first, v its relative velocity,
sigma the contact distance. A time of 0 means "collide now"; inf means "never".
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..jit import helper, hold

NEVER = np.inf
# A response leaves its pair separating at least this many rounding units of their speeds (|vx| + |vy| + |vz|):
# with restitution near 0, or an approach at the rounding level, the velocity change is otherwise lost in
# rounding, the pair still approaches, and collides again at the same instant, forever.
SEPARATION_ULPS = 64.0
EPSILON = float(np.finfo(np.float64).eps)
# Below this squared speed [m^2/s^2] (|v| < 1.5e-154 m/s), v.v lost its digits to underflow: at rest in any flight.
AT_REST_SPEED2 = float(np.finfo(np.float64).tiny)

# Bounds modes as kernels see them.
BOUNDS_NONE, BOUNDS_REFLECT, BOUNDS_WRAP, BOUNDS_REMOVE = 0, 1, 2, 3
BOUNDS_CODES = {'reflect': BOUNDS_REFLECT, 'wrap': BOUNDS_WRAP, 'remove': BOUNDS_REMOVE}
# What a particle's next event is, one set for every engine (each predicts the kinds it has): a collision with
# a partner or the obstacle, a reflecting wall, the face of a removing box, and for the fast engine leaving its
# cell (cells) or its bounding sphere (neighbour lists).
EVENT_NONE, EVENT_PAIR, EVENT_OBSTACLE, EVENT_WALL, EVENT_REMOVE, EVENT_CROSS, EVENT_EXIT = range(7)


class Box(NamedTuple):
    """The scene's bounds, one value every engine takes: mode (BOUNDS_*) and corners; none: zero corners."""

    mode: int
    low: np.ndarray  # (3,) [m]
    high: np.ndarray  # (3,) [m]


class Contacts(NamedTuple):
    """What collides with what, and how it bounces; one value every engine takes."""

    pairs: bool  # particles collide with each other
    obstacle: bool  # particles collide with the obstacle
    center: np.ndarray  # (3,) the obstacle's centre [m]
    radius: float  # the obstacle's radius [m]
    restitution: float  # normal restitution of approaches faster than elastic_below
    elastic_below: float  # [m/s]
    contact_time: float  # [s] t_c of the TC model: a collision this soon after either body's last one is elastic

# Indices of the counters array every engine fills.
PP, PO, WALL, EVENTS, BUDGET_HITS, REMOVED = range(6)
COUNTER_NAMES = ('pp_collisions', 'po_collisions', 'wall_collisions', 'events', 'budget_hits', 'removed')


@helper
def time_of_impact(rx: float, ry: float, rz: float, vx: float, vy: float, vz: float, sigma: float) -> float:
    """Earliest s >= 0 with |r + s v| = sigma, by the cancellation-free root c / (-b + sqrt(disc)).

    Approaching and overlapping: 0. Receding, at rest (v.v under AT_REST_SPEED2), or grazing (disc <= 0): never.
    """
    b = rx * vx + ry * vy + rz * vz
    if b >= 0.0:
        return NEVER
    c = rx * rx + ry * ry + rz * rz - sigma * sigma
    vv = vx * vx + vy * vy + vz * vz
    disc = b * b - vv * c
    if disc <= 0.0 or vv < AT_REST_SPEED2:
        return NEVER
    t = c / (-b + math.sqrt(disc))
    return t if t > 0.0 else 0.0


@helper
def wall_time(x: float, v: float, radius: float, low: float, high: float) -> float:
    """Time until a particle's surface meets a reflecting wall on one axis (never if v = 0 or NaN), by selects
    rather than branches on v's sign (a coin to the branch predictor)."""
    t = ((high - radius if v > 0.0 else low + radius) - x) / v
    return (t if t > 0.0 else 0.0) if (v > 0.0) | (v < 0.0) else NEVER


@helper
def face_time(x: float, v: float, low: float, high: float) -> float:
    """Time until a particle's centre crosses a face of the box on one axis (wrap or remove; never if v = 0 or
    NaN), by selects as ``wall_time``."""
    t = ((high if v > 0.0 else low) - x) / v
    return (t if t > 0.0 else 0.0) if (v > 0.0) | (v < 0.0) else NEVER


@helper
def pair_response(vel: np.ndarray, mass: np.ndarray, i: int, j: int, rx: float, ry: float, rz: float,
                  restitution: float, elastic_below: float, contact_time: float, last_hit: np.ndarray, now: float,
                  first: int = 0) -> bool:
    """Exchange normal momentum between i and j along r (position of j relative to i, any length) at time
    ``now``; ``last_hit`` holds each row's last collision time on the same clock, and is updated.

    Velocities are columns first..first + 2 of ``vel``'s rows. The approach speed comes from the same b = r.v
    as ``time_of_impact``, so an event predicted as approaching is always resolved. Returns False, changing
    nothing, when the pair does not approach. Restitution applies to approaches faster than ``elastic_below``
    and, by the TC model (Luding and McNamara, Granular Matter 1, 1998), only when neither body collided in
    the last ``contact_time``: the geometric series of ever closer collisions of inelastic collapse then
    cannot start. The pair leaves separating at least SEPARATION_ULPS rounding units of its speeds.
    """
    norm = math.sqrt(rx * rx + ry * ry + rz * rz)
    b = (rx * (vel[j, first] - vel[i, first]) + ry * (vel[j, first + 1] - vel[i, first + 1])
         + rz * (vel[j, first + 2] - vel[i, first + 2]))
    approaching = not (b >= 0.0 or norm == 0.0)
    if approaching:
        approach = -b / norm
        recent = now - last_hit[i] < contact_time or now - last_hit[j] < contact_time
        e = restitution if approach > elastic_below and not recent else 1.0
        last_hit[i] = now
        last_hit[j] = now
        mi, mj = mass[i], mass[j]
        impulse = (1.0 + e) * mi * mj / (mi + mj) * approach / norm
        floor = SEPARATION_ULPS * EPSILON * (abs(vel[i, first]) + abs(vel[i, first + 1]) + abs(vel[i, first + 2])
                                             + abs(vel[j, first]) + abs(vel[j, first + 1]) + abs(vel[j, first + 2]))
        if e * approach < floor:  # a separation lost in the rounding of the velocities would collide again at once
            impulse = mi * mj / (mi + mj) * (approach + floor) / norm
        vel[i, first] -= impulse / mi * rx
        vel[i, first + 1] -= impulse / mi * ry
        vel[i, first + 2] -= impulse / mi * rz
        vel[j, first] += impulse / mj * rx
        vel[j, first + 1] += impulse / mj * ry
        vel[j, first + 2] += impulse / mj * rz
    hold(vel, mass, last_hit, last_hit)  # one exit, every array used on it: no reference counts per call
    return approaching


@helper
def obstacle_response(vel: np.ndarray, i: int, rx: float, ry: float, rz: float, restitution: float,
                      elastic_below: float, contact_time: float, last_hit: np.ndarray, now: float,
                      first: int = 0) -> bool:
    """Reflect i off the infinitely heavy obstacle at time ``now``; r points from the obstacle's centre to i;
    velocities are columns first..first + 2 of ``vel``'s rows; restitution as in ``pair_response``."""
    norm = math.sqrt(rx * rx + ry * ry + rz * rz)
    b = rx * vel[i, first] + ry * vel[i, first + 1] + rz * vel[i, first + 2]
    approaching = not (b >= 0.0 or norm == 0.0)
    if approaching:
        vn = b / norm
        e = restitution if -vn > elastic_below and not now - last_hit[i] < contact_time else 1.0
        last_hit[i] = now
        scale = (1.0 + e) * vn / norm
        floor = SEPARATION_ULPS * EPSILON * (abs(vel[i, first]) + abs(vel[i, first + 1]) + abs(vel[i, first + 2]))
        if -e * vn < floor:  # as in pair_response
            scale = (vn - floor) / norm
        vel[i, first] -= scale * rx
        vel[i, first + 1] -= scale * ry
        vel[i, first + 2] -= scale * rz
    hold(vel, last_hit, last_hit, last_hit)  # as in pair_response
    return approaching
