"""What most engines do, kept for the accuracy study: in each of ``discrete_ticks`` steps of a flight move
everyone, then resolve the pairs
that overlap and approach. Cheap, and wrong in known ways: it misses collisions, tunnels, and leaves
overlaps.
"""
from __future__ import annotations

import numpy as np

from ..jit import kernel
from .cells import Grid, neighbour_cells, separation, sort_into_cells
from .contact import (
    BOUNDS_REFLECT,
    BOUNDS_REMOVE,
    BOUNDS_WRAP,
    EVENTS,
    PO,
    PP,
    REMOVED,
    WALL,
    Box,
    Contacts,
    obstacle_response,
    pair_response,
)


@kernel
def discrete_flight(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray, alive: np.ndarray,
                    last_hit: np.ndarray, duration: float, steps: int, contacts: Contacts, box: Box, grid: Grid,
                    counters: np.ndarray, pair_log: np.ndarray) -> float:
    """``steps`` rounds of move, then bounce what overlaps and approaches; returns the time flown."""
    bounds_mode, low, high = box.mode, box.low, box.high
    collide_pairs, collide_obstacle = contacts.pairs, contacts.obstacle
    obstacle_c, obstacle_r = contacts.center, contacts.radius
    restitution, elastic_below, contact_time = contacts.restitution, contacts.elastic_below, contacts.contact_time
    n = pos.shape[0]
    h = duration / steps
    length = high - low
    periodic = bounds_mode == BOUNDS_WRAP
    r = np.empty(3)
    cells = np.empty(27, np.int64)
    for step in range(steps):
        now = (step + 1) * h  # the call's clock, as last_hit's: the step's end
        for i in range(n):
            if not alive[i]:
                continue
            for axis in range(3):
                pos[i, axis] += vel[i, axis] * h
                if bounds_mode == BOUNDS_REFLECT:
                    if (pos[i, axis] + radius[i] > high[axis] and vel[i, axis] > 0.0) or (
                            pos[i, axis] - radius[i] < low[axis] and vel[i, axis] < 0.0):
                        vel[i, axis] = -vel[i, axis]
                        counters[WALL] += 1
                elif periodic:
                    pos[i, axis] = low[axis] + (pos[i, axis] - low[axis]) % length[axis]
                elif bounds_mode == BOUNDS_REMOVE and (pos[i, axis] < low[axis] or pos[i, axis] > high[axis]):
                    alive[i] = False
                    counters[REMOVED] += 1
                    break
            if alive[i] and collide_obstacle:
                rx = pos[i, 0] - obstacle_c[0]
                ry = pos[i, 1] - obstacle_c[1]
                rz = pos[i, 2] - obstacle_c[2]
                reach = obstacle_r + radius[i]
                if rx * rx + ry * ry + rz * rz < reach * reach:
                    if obstacle_response(vel, i, rx, ry, rz, restitution, elastic_below, contact_time, last_hit,
                                         now):
                        counters[PO] += 1
        counters[EVENTS] += 1
        if not collide_pairs:
            continue
        cell_of, start, order = sort_into_cells(pos, alive, grid)
        for i in range(n):
            c = cell_of[i]
            if c < 0:
                continue
            for m in range(neighbour_cells(c, grid.dims, periodic, cells)):
                other = cells[m]
                for k in range(start[other], start[other + 1]):
                    j = order[k]
                    if j <= i:
                        continue
                    separation(pos, i, j, periodic, length, r)
                    sigma = radius[i] + radius[j]
                    if r[0] * r[0] + r[1] * r[1] + r[2] * r[2] < sigma * sigma:
                        if pair_response(vel, mass, i, j, r[0], r[1], r[2], restitution, elastic_below,
                                         contact_time, last_hit, now):
                            if counters[PP] < pair_log.shape[0]:  # the pairs, in order, when asked for
                                pair_log[counters[PP], 0] = i
                                pair_log[counters[PP], 1] = j
                            counters[PP] += 1
    return duration
