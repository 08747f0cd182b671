"""The plain algorithm, kept obviously right: at every event scan all pairs, the obstacle and the walls
for the earliest time of impact, advance everyone, resolve that one event, repeat. O(N^2) per event.

It is the oracle of the tests and the baseline of the benchmarks.
"""
from __future__ import annotations

import numpy as np

from ..jit import kernel
from .contact import (
    BOUNDS_NONE,
    BOUNDS_REFLECT,
    BOUNDS_REMOVE,
    BOUNDS_WRAP,
    BUDGET_HITS,
    EVENT_NONE,
    EVENT_OBSTACLE,
    EVENT_PAIR,
    EVENT_REMOVE,
    EVENT_WALL,
    EVENTS,
    PO,
    PP,
    REMOVED,
    WALL,
    Box,
    Contacts,
    face_time,
    obstacle_response,
    pair_response,
    time_of_impact,
    wall_time,
)


@kernel
def reference_flight(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray, alive: np.ndarray,
                     last_hit: np.ndarray, duration: float, contacts: Contacts, box: Box, budget: int,
                     counters: np.ndarray, pair_log: np.ndarray) -> float:
    """Fly and collide all alive particles for ``duration`` seconds; returns the time actually flown.
    ``last_hit``: (n,) [s] each particle's last collision, on the call's clock (which starts at 0)."""
    bounds_mode, low, high = box.mode, box.low, box.high
    collide_pairs, collide_obstacle = contacts.pairs, contacts.obstacle
    obstacle_c, obstacle_r = contacts.center, contacts.radius
    restitution, elastic_below, contact_time = contacts.restitution, contacts.elastic_below, contacts.contact_time
    n = pos.shape[0]
    length = high - low
    images = 1 if bounds_mode == BOUNDS_WRAP else 0
    flown = 0.0
    events = 0
    while True:
        remaining = duration - flown
        best = remaining
        kind = EVENT_NONE
        a = -1
        b = -1
        image = np.zeros(3)
        for i in range(n):
            if not alive[i]:
                continue
            if collide_obstacle:
                t = time_of_impact(pos[i, 0] - obstacle_c[0], pos[i, 1] - obstacle_c[1],
                                   pos[i, 2] - obstacle_c[2], vel[i, 0], vel[i, 1], vel[i, 2],
                                   obstacle_r + radius[i])
                if t < best:
                    best, kind, a = t, EVENT_OBSTACLE, i
            if bounds_mode != BOUNDS_NONE:
                for axis in range(3):
                    if bounds_mode == BOUNDS_REFLECT:
                        t = wall_time(pos[i, axis], vel[i, axis], radius[i], low[axis], high[axis])
                        if t < best:
                            best, kind, a, b = t, EVENT_WALL, i, axis
                    else:
                        t = face_time(pos[i, axis], vel[i, axis], low[axis], high[axis])
                        if t < best:
                            best, kind, a, b = t, EVENT_REMOVE, i, axis
            if not collide_pairs:
                continue
            for j in range(i + 1, n):
                if not alive[j]:
                    continue
                sigma = radius[i] + radius[j]
                for sx in range(-images, images + 1):
                    for sy in range(-images, images + 1):
                        for sz in range(-images, images + 1):
                            t = time_of_impact(
                                pos[j, 0] + sx * length[0] - pos[i, 0], pos[j, 1] + sy * length[1] - pos[i, 1],
                                pos[j, 2] + sz * length[2] - pos[i, 2], vel[j, 0] - vel[i, 0],
                                vel[j, 1] - vel[i, 1], vel[j, 2] - vel[i, 2], sigma)
                            if t < best:
                                best, kind, a, b = t, EVENT_PAIR, i, j
                                image[0], image[1], image[2] = sx * length[0], sy * length[1], sz * length[2]
        if kind == EVENT_NONE:
            best = remaining
        elif events >= budget:
            counters[BUDGET_HITS] += 1
            break
        for i in range(n):
            if alive[i]:
                for axis in range(3):
                    pos[i, axis] += vel[i, axis] * best
        flown += best
        if kind == EVENT_NONE:
            break
        events += 1
        if kind == EVENT_PAIR:
            if pair_response(vel, mass, a, b, pos[b, 0] + image[0] - pos[a, 0], pos[b, 1] + image[1] - pos[a, 1],
                             pos[b, 2] + image[2] - pos[a, 2], restitution, elastic_below, contact_time, last_hit,
                             flown):
                if counters[PP] < pair_log.shape[0]:  # the pairs, in order, when asked for
                    pair_log[counters[PP], 0] = a
                    pair_log[counters[PP], 1] = b
                counters[PP] += 1
        elif kind == EVENT_OBSTACLE:
            if obstacle_response(vel, a, pos[a, 0] - obstacle_c[0], pos[a, 1] - obstacle_c[1],
                                 pos[a, 2] - obstacle_c[2], restitution, elastic_below, contact_time, last_hit, flown):
                counters[PO] += 1
        elif kind == EVENT_WALL:
            vel[a, b] = -vel[a, b]
            counters[WALL] += 1
        elif bounds_mode == BOUNDS_REMOVE:
            alive[a] = False
            counters[REMOVED] += 1
        else:
            # Wrap: the centre reached a face; re-enter through the opposite one.
            pos[a, b] = low[b] if vel[a, b] > 0.0 else high[b]
    counters[EVENTS] += events
    return flown

