"""Event-driven molecular dynamics: the exact engine that scales.

A cell grid (cells at least one contact distance wide) limits each particle's partners to the 27
cells around it. Every particle holds one predicted event (pair, obstacle, wall, face, cell crossing)
in an indexed min-heap; an event naming a partner records the partner's collision counter, so an event
made stale by the partner's later collision is recognised when it is popped and re-predicted.
Positions are lazy: particle i is at ``pos[i] + vel[i] * (t - tloc[i])``.

The kernel is one function on purpose: numba reference-counts arrays handed to inlined helpers, and in
the event loop that cost about 40 % of the time, so prediction, heap and cell-list updates are written
inline, once each, over a small queue of particles to re-predict.

Times are local to one call of ``fast_flight``: the call starts at 0 and, at its end, every particle is
brought to the time flown and every pending event is shifted back by it, so predictions carry over to
the next call when nothing else changed the velocities.
"""
import math

import numpy as np

from ..jit import helper, kernel
from .contact import (
    BOUNDS_REFLECT,
    BOUNDS_REMOVE,
    BOUNDS_WRAP,
    BUDGET_HITS,
    EVENTS,
    NEVER,
    PO,
    PP,
    REMOVED,
    WALL,
    face_time,
    obstacle_response,
    pair_response,
    time_of_impact,
    wall_time,
)

_NONE, _PAIR, _OBSTACLE, _CROSS, _WALL, _REMOVE = 0, 1, 2, 3, 4, 5
# The cell itself, then the 13 neighbours that come after it: every neighbouring pair of cells once.
HALF_SHELL = np.array([(0, 0, 0)] + [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
                                     if (dx, dy, dz) > (0, 0, 0)], dtype=np.int64)


@helper
def _neighbour(c, step, cells, length, periodic):
    """Cell c + step on one axis: (index, image shift of what it holds, whether it exists)."""
    o = c + step
    if 0 <= o < cells:
        return o, 0.0, True
    if not periodic:
        return o, 0.0, False
    return o % cells, (-length if o < 0 else length), True


class FastArrays:
    """Everything the fast engine keeps between calls, for particles 0..n-1 (structure of arrays), on the
    grid of ``plan_grid``."""

    def __init__(self, glo, gw, gdim, n: int):
        self.tloc = np.zeros(n)
        self.count = np.zeros(n, np.int64)
        self.cell = np.zeros((n, 3), np.int64)
        self.next = np.full(n, -1, np.int64)
        self.prev = np.full(n, -1, np.int64)
        self.ev_t = np.full(n, NEVER)
        self.ev_kind = np.zeros(n, np.int64)
        self.ev_other = np.full(n, -1, np.int64)
        self.ev_count = np.zeros(n, np.int64)
        self.ev_shift = np.zeros((n, 3))
        self.heap = np.arange(n, dtype=np.int64)
        self.hpos = np.arange(n, dtype=np.int64)
        self.glo, self.gw, self.gdim = glo, gw, gdim
        self.head = np.full(int(np.prod(gdim)), -1, np.int64)


@kernel
def fast_flight(pos, vel, radius, mass, alive, duration, rebuild, collide_pairs, collide_obstacle, obstacle_c,
                obstacle_r, bounds_mode, low, high, restitution, elastic_below, budget, counters, pair_log, tloc,
                count, cell, nxt, prv, ev_t, ev_kind, ev_other, ev_count, ev_shift, heap, hpos, head, gdim, glo, gw):
    """Process events in time order until ``duration`` or the budget; returns the time flown.

    With ``rebuild``, first assign cells and predict every particle from scratch (O(N)).
    """
    n = pos.shape[0]
    periodic = bounds_mode == BOUNDS_WRAP
    walls = bounds_mode == BOUNDS_REFLECT or bounds_mode == BOUNDS_REMOVE
    queue = np.empty(max(n, 2), np.int64)
    queued = 0
    # A rebuild finds pair events cell pair by cell pair, each pair once (where the box is at least 3 cells
    # wide, so that no two offsets name the same neighbour); later predictions scan all 27 cells.
    half_shell = rebuild and collide_pairs and (not periodic or min(gdim[0], gdim[1], gdim[2]) >= 3)
    if rebuild:
        head[:] = -1
        for i in range(n):
            tloc[i] = 0.0
            for axis in range(3):
                c = int(math.floor((pos[i, axis] - glo[axis]) / gw[axis]))
                cell[i, axis] = min(max(c, 0), gdim[axis] - 1)
            if alive[i]:
                c = (cell[i, 0] * gdim[1] + cell[i, 1]) * gdim[2] + cell[i, 2]
                nxt[i] = head[c]
                prv[i] = -1
                if head[c] >= 0:
                    prv[head[c]] = i
                head[c] = i
            queue[i] = i
        queued = n
    t = 0.0
    events = 0
    flown = duration
    while True:
        # -- predict the queued particles at time t and put them in their place in the heap --------------------
        for q in range(queued):
            i = queue[q]
            best = NEVER
            kind = _NONE
            other = -1
            partner_count = 0
            sx = 0.0
            sy = 0.0
            sz = 0.0
            if alive[i]:
                for axis in range(3):
                    v = vel[i, axis]
                    c = cell[i, axis]
                    if v > 0.0 and (periodic or c < gdim[axis] - 1):
                        edge = high[axis] if c == gdim[axis] - 1 else glo[axis] + (c + 1) * gw[axis]
                    elif v < 0.0 and (periodic or c > 0):
                        edge = low[axis] if c == 0 else glo[axis] + c * gw[axis]
                    else:
                        continue
                    dt = (edge - pos[i, axis]) / v
                    dt = dt if dt > 0.0 else 0.0
                    if t + dt < best:
                        best, kind, other = t + dt, _CROSS, 2 * axis + (1 if v > 0.0 else 0)
                if walls:
                    for axis in range(3):
                        if bounds_mode == BOUNDS_REFLECT:
                            dt = wall_time(pos[i, axis], vel[i, axis], radius[i], low[axis], high[axis])
                        else:
                            dt = face_time(pos[i, axis], vel[i, axis], low[axis], high[axis])
                        if t + dt < best:
                            best, kind, other = t + dt, (_WALL if bounds_mode == BOUNDS_REFLECT else _REMOVE), axis
                if collide_obstacle:
                    dt = time_of_impact(pos[i, 0] - obstacle_c[0], pos[i, 1] - obstacle_c[1],
                                        pos[i, 2] - obstacle_c[2], vel[i, 0], vel[i, 1], vel[i, 2],
                                        obstacle_r + radius[i])
                    if t + dt < best:
                        best, kind = t + dt, _OBSTACLE
                if collide_pairs and not half_shell:
                    for dx in range(-1, 2):
                        cx, shift_x, inside_x = _neighbour(cell[i, 0], dx, gdim[0], high[0] - low[0], periodic)
                        if not inside_x:
                            continue
                        for dy in range(-1, 2):
                            cy, shift_y, inside_y = _neighbour(cell[i, 1], dy, gdim[1], high[1] - low[1], periodic)
                            if not inside_y:
                                continue
                            for dz in range(-1, 2):
                                cz, shift_z, inside_z = _neighbour(cell[i, 2], dz, gdim[2], high[2] - low[2],
                                                                   periodic)
                                if not inside_z:
                                    continue
                                j = head[(cx * gdim[1] + cy) * gdim[2] + cz]
                                while j >= 0:
                                    if j != i:
                                        lag = t - tloc[j]
                                        dt = time_of_impact(
                                            pos[j, 0] + vel[j, 0] * lag + shift_x - pos[i, 0],
                                            pos[j, 1] + vel[j, 1] * lag + shift_y - pos[i, 1],
                                            pos[j, 2] + vel[j, 2] * lag + shift_z - pos[i, 2],
                                            vel[j, 0] - vel[i, 0], vel[j, 1] - vel[i, 1], vel[j, 2] - vel[i, 2],
                                            radius[i] + radius[j])
                                        if t + dt < best:
                                            best, kind, other, partner_count = t + dt, _PAIR, j, count[j]
                                            sx, sy, sz = shift_x, shift_y, shift_z
                                    j = nxt[j]
            ev_t[i] = best
            ev_kind[i] = kind
            ev_other[i] = other
            ev_count[i] = partner_count
            ev_shift[i, 0] = sx
            ev_shift[i, 1] = sy
            ev_shift[i, 2] = sz
            if rebuild:
                continue
            # sift i up, then down
            k = hpos[i]
            while k > 0:
                parent = (k - 1) >> 1
                if ev_t[heap[parent]] <= best:
                    break
                heap[k] = heap[parent]
                hpos[heap[k]] = k
                k = parent
            while True:
                child = 2 * k + 1
                if child >= n:
                    break
                if child + 1 < n and ev_t[heap[child + 1]] < ev_t[heap[child]]:
                    child += 1
                if ev_t[heap[child]] >= best:
                    break
                heap[k] = heap[child]
                hpos[heap[k]] = k
                k = child
            heap[k] = i
            hpos[i] = k
        queued = 0
        if half_shell:
            half_shell = False
            for c in range(gdim[0] * gdim[1] * gdim[2]):
                cx = c // (gdim[1] * gdim[2])
                cy = (c // gdim[2]) % gdim[1]
                cz = c % gdim[2]
                i = head[c]
                while i >= 0:
                    for o in range(14):
                        dx, dy, dz = HALF_SHELL[o, 0], HALF_SHELL[o, 1], HALF_SHELL[o, 2]
                        ox, shift_x, inside_x = _neighbour(cx, dx, gdim[0], high[0] - low[0], periodic)
                        oy, shift_y, inside_y = _neighbour(cy, dy, gdim[1], high[1] - low[1], periodic)
                        oz, shift_z, inside_z = _neighbour(cz, dz, gdim[2], high[2] - low[2], periodic)
                        if not (inside_x and inside_y and inside_z):
                            continue
                        j = nxt[i] if o == 0 else head[(ox * gdim[1] + oy) * gdim[2] + oz]
                        while j >= 0:
                            dt = time_of_impact(pos[j, 0] + shift_x - pos[i, 0], pos[j, 1] + shift_y - pos[i, 1],
                                                pos[j, 2] + shift_z - pos[i, 2], vel[j, 0] - vel[i, 0],
                                                vel[j, 1] - vel[i, 1], vel[j, 2] - vel[i, 2], radius[i] + radius[j])
                            if dt < ev_t[i]:
                                ev_t[i], ev_kind[i], ev_other[i], ev_count[i] = dt, _PAIR, j, count[j]
                                ev_shift[i, 0], ev_shift[i, 1], ev_shift[i, 2] = shift_x, shift_y, shift_z
                            if dt < ev_t[j]:
                                ev_t[j], ev_kind[j], ev_other[j], ev_count[j] = dt, _PAIR, i, count[i]
                                ev_shift[j, 0], ev_shift[j, 1], ev_shift[j, 2] = -shift_x, -shift_y, -shift_z
                            j = nxt[j]
                    i = nxt[i]
        if rebuild:
            rebuild = False
            for i in range(n):
                heap[i] = i
                hpos[i] = i
            for start in range(n // 2 - 1, -1, -1):
                k = start
                item = heap[k]
                while True:
                    child = 2 * k + 1
                    if child >= n:
                        break
                    if child + 1 < n and ev_t[heap[child + 1]] < ev_t[heap[child]]:
                        child += 1
                    if ev_t[heap[child]] >= ev_t[item]:
                        break
                    heap[k] = heap[child]
                    hpos[heap[k]] = k
                    k = child
                heap[k] = item
                hpos[item] = k
        # -- the next event -----------------------------------------------------------------------------------
        if n == 0:
            break
        i = heap[0]
        t = ev_t[i]
        if t >= duration:
            break
        if events >= budget:
            counters[BUDGET_HITS] += 1
            flown = t
            break
        events += 1
        kind = ev_kind[i]
        lag = t - tloc[i]
        for axis in range(3):
            pos[i, axis] += vel[i, axis] * lag
        tloc[i] = t
        queue[0] = i
        queued = 1
        if kind == _PAIR:
            j = ev_other[i]
            if alive[j] and count[j] == ev_count[i]:
                lag = t - tloc[j]
                for axis in range(3):
                    pos[j, axis] += vel[j, axis] * lag
                tloc[j] = t
                if pair_response(vel, mass, i, j, pos[j, 0] + ev_shift[i, 0] - pos[i, 0],
                                 pos[j, 1] + ev_shift[i, 1] - pos[i, 1], pos[j, 2] + ev_shift[i, 2] - pos[i, 2],
                                 restitution, elastic_below):
                    if counters[PP] < pair_log.shape[0]:  # the pairs, in order, when asked for
                        pair_log[counters[PP], 0] = i
                        pair_log[counters[PP], 1] = j
                    counters[PP] += 1
                count[i] += 1
                count[j] += 1
                queue[0] = j  # j first, so that i's prediction sees j's new counter and velocity
                queue[1] = i
                queued = 2
        elif kind == _OBSTACLE:
            if obstacle_response(vel, i, pos[i, 0] - obstacle_c[0], pos[i, 1] - obstacle_c[1],
                                 pos[i, 2] - obstacle_c[2], restitution, elastic_below):
                counters[PO] += 1
            count[i] += 1
        elif kind == _WALL:
            vel[i, ev_other[i]] = -vel[i, ev_other[i]]
            counters[WALL] += 1
            count[i] += 1
        elif kind == _REMOVE or kind == _CROSS:
            c = (cell[i, 0] * gdim[1] + cell[i, 1]) * gdim[2] + cell[i, 2]
            if prv[i] >= 0:
                nxt[prv[i]] = nxt[i]
            else:
                head[c] = nxt[i]
            if nxt[i] >= 0:
                prv[nxt[i]] = prv[i]
            if kind == _REMOVE:
                alive[i] = False
                count[i] += 1
                counters[REMOVED] += 1
                continue
            axis = ev_other[i] >> 1
            step = 1 if ev_other[i] & 1 else -1
            c = cell[i, axis] + step
            if c < 0 or c >= gdim[axis]:
                # A periodic face: re-enter through the opposite one. Partners' recorded images change.
                pos[i, axis] = low[axis] if step > 0 else high[axis]
                c = c % gdim[axis]
                count[i] += 1
            cell[i, axis] = c
            c = (cell[i, 0] * gdim[1] + cell[i, 1]) * gdim[2] + cell[i, 2]
            nxt[i] = head[c]
            prv[i] = -1
            if head[c] >= 0:
                prv[head[c]] = i
            head[c] = i
    for i in range(n):
        if alive[i]:
            lag = flown - tloc[i]
            for axis in range(3):
                pos[i, axis] += vel[i, axis] * lag
        tloc[i] = 0.0
        ev_t[i] -= flown
    counters[EVENTS] += events
    return flown
