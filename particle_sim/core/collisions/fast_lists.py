"""Event-driven molecular dynamics with neighbour lists: the exact engine for dense gases that fly on.

Each particle owns a bounding sphere, its position when it last registered (``center``) grown by a shell
delta, and lists the particles whose bounding spheres overlap its own (Donev, Torquato & Stillinger,
J. Comput. Phys. 202, 2005). Two particles can only touch while each is inside its sphere if they are listed,
so a prediction reads the list (10 partners at packing 0.45 against about 23 in the 27 cells around a
particle in the cell engine's grid), and a particle's one event besides collisions and walls is leaving its
sphere: it then registers again (new centre, new list from the 27 cells around it in a grid of cells
1 + 2 delta / sigma contact distances wide). There are no cell crossings. Lists are symmetric: a registration
takes the particle out of its old neighbours' lists and puts it into its new ones', so a partner that collides
later re-predicts with it. Leaving a sphere changes no velocity, so it stales no one's events.

In a periodic box a list names, with each partner, the image of it that is listed (in the entry's low bits,
found from the centres at registration; the shell keeps the listed range under half the box). A position wraps
only when its particle registers, so the engine's positions may lie up to delta outside the box; the caller's
are wrapped (``scatter_lists``). A list that would outgrow its capacity stops the call at that time
(``overflowed``); ``Flight`` then plans again with 1.5 times the capacity and flies the rest.

A particle's position, its time and its velocity are one row of ``motion``, so a partner costs one cache line
(measured 1.1x at N = 32 000 against three arrays). Heap and times work as in the cell engine (``fast_cells``), and
for the reason measured there (reference counting) the per-event path is written inline.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..jit import helper, kernel
from .cells import Grid, alive_extent, bucket_of, bucket_order, neighbour_along, plan_buckets, plan_grid
from .contact import (
    BOUNDS_REFLECT,
    BOUNDS_REMOVE,
    BOUNDS_WRAP,
    BUDGET_HITS,
    EVENT_EXIT,
    EVENT_NONE,
    EVENT_OBSTACLE,
    EVENT_PAIR,
    EVENT_REMOVE,
    EVENT_WALL,
    EVENTS,
    NEVER,
    PO,
    PP,
    REMOVED,
    WALL,
    Box,
    Contacts,
    face_time,
    logged_pairs_in_caller_rows,
    obstacle_response,
    pair_response,
    time_of_impact,
    wall_time,
)
from .queue import heapify, sift

# Shell delta in contact distances: thicker shells mean fewer registrations but longer lists.
SHELL = 0.2
# Listed when bounding spheres overlap to within this relative margin: rounding cannot lose a touching pair.
REACH_MARGIN = 1e-9
FIRST_CAPACITY = 16
IMAGE_BITS, IMAGE_MASK = 5, 31  # a list entry's low bits name the partner's image (27 codes); rows < 2**26


class ListState(NamedTuple):
    """What the neighbour-list engine keeps between calls for particles 0..n-1 (an array per field; ``motion``
    a row per particle)."""

    motion: np.ndarray  # (n, 8) each particle's x, y, z [m] at time t [s] (within the call), vx, vy, vz [m/s],
    # and the time of its last collision [s] (the TC model's memory, on the call's clock)
    collisions: np.ndarray  # (n,) int64 per-particle collision counter: events naming an old value are stale
    center: np.ndarray  # (n, 3) [m] centre of each bounding sphere: the position at its registration
    cell: np.ndarray  # (n, 3) int32 the cell of each centre
    next_in_cell: np.ndarray  # (n,) int32 doubly linked list of each bucket (-1: none)
    prev_in_cell: np.ndarray  # (n,) int32
    head: np.ndarray  # (buckets,) int32 first particle of each bucket
    bucket_mask: int  # a cell's bucket is its flat index & bucket_mask: buckets - 1, or -1 (a bucket per cell)
    shell: float  # [m] delta: bounding sphere radius minus particle radius
    neighbours: np.ndarray  # (n, capacity) int32 the listed partners, neighbour_count of them per row, each as
    # partner << IMAGE_BITS | which image of it: 9 (sx + 1) + 3 (sy + 1) + sz + 1 for a shift of s box lengths
    neighbour_count: np.ndarray  # (n,) int32
    overflowed: np.ndarray  # (1,) bool: a list outgrew its capacity, the call stopped there
    event_time: np.ndarray  # (n,) [s] each particle's predicted event
    event_kind: np.ndarray  # (n,) int8 EVENT_PAIR, EVENT_OBSTACLE, ...
    event_partner: np.ndarray  # (n,) int32 partner particle or wall axis
    event_partner_collisions: np.ndarray  # (n,) int64 the partner's collision counter when predicted
    heap: np.ndarray  # (n,) int32 particles in heap order of event_time
    heap_slot: np.ndarray  # (n,) int32 where each particle sits in the heap
    order: np.ndarray  # (n,) int64 the caller's row of each engine row: the engine works in bucket order
    radius: np.ndarray  # (n,) [m] the particles in engine order (``gather_lists`` / ``scatter_lists``)
    mass: np.ndarray  # (n,) [kg]
    alive: np.ndarray  # (n,) bool


def shell_fraction(largest: float, box: Box) -> float:
    """The shell in contact distances for particles of radius up to ``largest``: SHELL, less in a small periodic
    box, where the listed range (contact distance + 4 delta) must stay under half the box; at least 0.12 in the
    smallest box the world takes (3 diameters)."""
    if box.mode != BOUNDS_WRAP or largest == 0.0:
        return SHELL
    sigma = 2.0 * largest
    return min(SHELL, 0.99 * (float(np.min(box.high - box.low)) / 2.0 - sigma) / (4.0 * sigma))


def plan_lists(pos: np.ndarray, alive: np.ndarray, radius: np.ndarray, box: Box,
               capacity: int) -> tuple[Grid, ListState]:
    """The engine's grid (cells 1 + 2 ``shell_fraction`` contact distances wide) and fresh state with lists of
    ``capacity``."""
    n = pos.shape[0]
    _, _, _, largest = alive_extent(pos, alive, radius)
    fraction = shell_fraction(largest, box)
    grid, buckets, mask = plan_buckets(plan_grid(pos, alive, radius, box, cell_width=1.0 + 2.0 * fraction), n)
    state = ListState(
        motion=np.zeros((n, 8)), collisions=np.zeros(n, np.int64), center=np.zeros((n, 3)),
        cell=np.zeros((n, 3), np.int32), next_in_cell=np.full(n, -1, np.int32), prev_in_cell=np.full(n, -1, np.int32),
        head=np.full(buckets, -1, np.int32), bucket_mask=mask, shell=fraction * 2.0 * largest,
        neighbours=np.zeros((n, capacity), np.int32), neighbour_count=np.zeros(n, np.int32),
        overflowed=np.zeros(1, np.bool_), event_time=np.full(n, NEVER), event_kind=np.zeros(n, np.int8),
        event_partner=np.full(n, -1, np.int32), event_partner_collisions=np.zeros(n, np.int64),
        heap=np.arange(n, dtype=np.int32), heap_slot=np.arange(n, dtype=np.int32),
        order=bucket_order(pos, grid, mask, buckets), radius=np.empty(n), mass=np.empty(n),
        alive=np.empty(n, np.bool_))
    return grid, state


@kernel
def gather_lists(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray, alive: np.ndarray,
                  last_hit: np.ndarray, state: ListState) -> None:
    """Copy the caller's rows into the engine's, in engine order (on a rebuild: between calls the engine's
    positions may lie up to a shell outside a periodic box, where the caller's are wrapped)."""
    motion = state.motion
    for r in range(state.order.shape[0]):
        i = state.order[r]
        for axis in range(3):
            motion[r, axis] = pos[i, axis]
            motion[r, 4 + axis] = vel[i, axis]
        motion[r, 7] = last_hit[i]
        state.radius[r] = radius[i]
        state.mass[r] = mass[i]
        state.alive[r] = alive[i]


@kernel
def scatter_lists(state: ListState, box: Box, pos: np.ndarray, vel: np.ndarray, alive: np.ndarray,
                   last_hit: np.ndarray) -> None:
    """Copy what a call changed (positions, wrapped into a periodic box; velocities; removals; collision times)
    back into the caller's rows."""
    motion = state.motion
    for r in range(state.order.shape[0]):
        i = state.order[r]
        for axis in range(3):
            x = motion[r, axis]
            if box.mode == BOUNDS_WRAP:  # at most a shell outside: one box length brings it back
                length = box.high[axis] - box.low[axis]
                if x < box.low[axis]:
                    x += length
                if x >= box.high[axis]:
                    x = max(x - length, box.low[axis])
            pos[i, axis] = x
            vel[i, axis] = motion[r, 4 + axis]
        alive[i] = state.alive[r]
        last_hit[i] = motion[r, 7]


@helper
def _nearest(d: float, length: float, periodic: bool) -> tuple[float, int]:
    """(the nearest image of a separation d on one axis, which image: -1, 0, 1 box lengths); |d| < 1.5 box
    lengths here, as every position is within a shell of the box."""
    if periodic:
        if d > 0.5 * length:
            return d - length, -1
        if d < -0.5 * length:
            return d + length, 1
    return d, 0


@helper
def _cell_along(c: int, step: int, cells: int, periodic: bool) -> tuple[int, bool]:
    """(cell c + step on one axis, whether to scan it): the cell engine's ``neighbour_along``, but on a periodic axis
    of 1 or 2 cells each cell once (a list must not name a partner twice)."""
    if periodic and (cells == 1 and step != 0 or cells == 2 and step < 0):
        return c, False
    o, _, inside = neighbour_along(c, step, cells, 0.0, periodic)
    return o, inside


@kernel
def list_events(duration: float, rebuild: bool, contacts: Contacts, box: Box, grid: Grid, state: ListState,
                  budget: int, counters: np.ndarray, pair_log: np.ndarray) -> float:
    """Process events in time order until ``duration``, the budget or a full list; returns the time flown.

    With ``rebuild``, first register every particle (centre, cell, lists) and predict it from scratch. Moves
    the state's rows (``gather_lists`` fills them); clears ``alive`` on removal.
    """
    motion, radius, mass, alive = state.motion, state.radius, state.mass, state.alive
    last_hit = motion[:, 7]
    n = motion.shape[0]
    bounds_mode, low, high = box.mode, box.low, box.high
    collide_pairs, collide_obstacle = contacts.pairs, contacts.obstacle
    obstacle_c, obstacle_r = contacts.center, contacts.radius
    restitution, elastic_below, contact_time = contacts.restitution, contacts.elastic_below, contacts.contact_time
    grid_low, cell_width, dims = grid.low, grid.width, grid.dims
    collisions, center, cell = state.collisions, state.center, state.cell
    next_in_cell, prev_in_cell, head, mask = state.next_in_cell, state.prev_in_cell, state.head, state.bucket_mask
    neighbours, neighbour_count = state.neighbours, state.neighbour_count
    shell = state.shell
    capacity = neighbours.shape[1]
    event_time, event_kind, event_partner = state.event_time, state.event_kind, state.event_partner
    event_partner_collisions = state.event_partner_collisions
    heap, heap_slot = state.heap, state.heap_slot
    periodic = bounds_mode == BOUNDS_WRAP
    walls = bounds_mode == BOUNDS_REFLECT or bounds_mode == BOUNDS_REMOVE
    length = high - low
    image_shift = np.zeros((27, 3))  # [m] the shift of each image code
    if periodic:
        for code in range(27):
            image_shift[code, 0] = (code // 9 - 1) * length[0]
            image_shift[code, 1] = (code // 3 % 3 - 1) * length[1]
            image_shift[code, 2] = (code % 3 - 1) * length[2]
    queue = np.empty(max(n, 2), np.int64)
    queued = 0
    registering = 0  # queue[:registering] register before they are predicted
    state.overflowed[0] = False
    if rebuild:
        head[:] = -1
        for i in range(n):
            motion[i, 3] = 0.0
            neighbour_count[i] = 0
            queue[i] = i
        queued = registering = n
    t = 0.0
    events = 0
    flown = duration
    while True:
        # -- register the queued particles that left their spheres (on a rebuild: all, one by one) ------------
        full = False
        for q in range(registering):
            i = queue[q]
            if not alive[i]:
                continue
            for axis in range(3):
                x = motion[i, axis]
                if periodic:  # at most a shell outside: one box length brings it back
                    if x < low[axis]:
                        x += length[axis]
                    if x >= high[axis]:
                        x -= length[axis]
                    motion[i, axis] = x
                center[i, axis] = x
                c = int(math.floor((x - grid_low[axis]) / cell_width[axis]))
                cell[i, axis] = min(max(c, 0), dims[axis] - 1)
            b = bucket_of((cell[i, 0] * dims[1] + cell[i, 1]) * dims[2] + cell[i, 2], mask)
            next_in_cell[i] = head[b]
            prev_in_cell[i] = -1
            if head[b] >= 0:
                prev_in_cell[head[b]] = i
            head[b] = i
            # List every registered particle whose sphere overlaps i's, from the 27 cells around (each cell once
            # where a periodic axis has fewer than 3), and add i to their lists.
            for dx in range(-1, 2):
                cx, inside = _cell_along(cell[i, 0], dx, dims[0], periodic)
                if not inside:
                    continue
                for dy in range(-1, 2):
                    cy, inside = _cell_along(cell[i, 1], dy, dims[1], periodic)
                    if not inside:
                        continue
                    for dz in range(-1, 2):
                        cz, inside = _cell_along(cell[i, 2], dz, dims[2], periodic)
                        if not inside:
                            continue
                        j = head[bucket_of((cx * dims[1] + cy) * dims[2] + cz, mask)]
                        while j >= 0:
                            # A shared bucket holds other cells too: take j in the cell asked for only, once.
                            if j != i and (mask < 0 or (cell[j, 0] == cx and cell[j, 1] == cy and cell[j, 2] == cz)):
                                rx, sx = _nearest(center[j, 0] - center[i, 0], length[0], periodic)
                                ry, sy = _nearest(center[j, 1] - center[i, 1], length[1], periodic)
                                rz, sz = _nearest(center[j, 2] - center[i, 2], length[2], periodic)
                                reach = (radius[i] + radius[j] + 2.0 * shell) * (1.0 + REACH_MARGIN)
                                if rx * rx + ry * ry + rz * rz < reach * reach:
                                    if neighbour_count[i] == capacity or neighbour_count[j] == capacity:
                                        full = True  # the call stops after this scan; its lists are not kept
                                    else:
                                        code = 9 * (sx + 1) + 3 * (sy + 1) + sz + 1
                                        neighbours[i, neighbour_count[i]] = j << IMAGE_BITS | code
                                        neighbour_count[i] += 1
                                        neighbours[j, neighbour_count[j]] = i << IMAGE_BITS | (26 - code)
                                        neighbour_count[j] += 1
                            j = next_in_cell[j]
            if full:
                break
        if full:
            state.overflowed[0] = True
            flown = t
            break
        registering = 0
        # -- predict the queued particles at time t and put them in their place in the heap --------------------
        for q in range(queued):
            i = queue[q]
            best = NEVER
            kind = EVENT_NONE
            other = -1
            other_collisions = 0
            if alive[i]:
                # Leaving the sphere: |d + v s| = shell with |d| <= shell, by the cancellation-free root.
                rx = motion[i, 0] - center[i, 0]  # both move by a box length together, at a registration only
                ry = motion[i, 1] - center[i, 1]
                rz = motion[i, 2] - center[i, 2]
                vv = motion[i, 4] * motion[i, 4] + motion[i, 5] * motion[i, 5] + motion[i, 6] * motion[i, 6]
                if vv > 0.0:
                    b = rx * motion[i, 4] + ry * motion[i, 5] + rz * motion[i, 6]
                    c = min(rx * rx + ry * ry + rz * rz - shell * shell, 0.0)
                    root = math.sqrt(b * b - vv * c)
                    dt = -c / (b + root) if b > 0.0 else (root - b) / vv
                    best, kind = t + dt, EVENT_EXIT
                if walls:
                    for axis in range(3):
                        if bounds_mode == BOUNDS_REFLECT:
                            dt = wall_time(motion[i, axis], motion[i, 4 + axis], radius[i], low[axis], high[axis])
                        else:
                            dt = face_time(motion[i, axis], motion[i, 4 + axis], low[axis], high[axis])
                        if t + dt < best:
                            best, other = t + dt, axis
                            kind = EVENT_WALL if bounds_mode == BOUNDS_REFLECT else EVENT_REMOVE
                if collide_obstacle:
                    dt = time_of_impact(motion[i, 0] - obstacle_c[0], motion[i, 1] - obstacle_c[1],
                                        motion[i, 2] - obstacle_c[2], motion[i, 4], motion[i, 5], motion[i, 6],
                                        obstacle_r + radius[i])
                    if t + dt < best:
                        best, kind = t + dt, EVENT_OBSTACLE
                if collide_pairs:
                    for k in range(neighbour_count[i]):
                        j = neighbours[i, k] >> IMAGE_BITS
                        code = neighbours[i, k] & IMAGE_MASK
                        lag = t - motion[j, 3]
                        rx = motion[j, 0] + motion[j, 4] * lag + image_shift[code, 0] - motion[i, 0]
                        ry = motion[j, 1] + motion[j, 5] * lag + image_shift[code, 1] - motion[i, 1]
                        rz = motion[j, 2] + motion[j, 6] * lag + image_shift[code, 2] - motion[i, 2]
                        vx = motion[j, 4] - motion[i, 4]
                        vy = motion[j, 5] - motion[i, 5]
                        vz = motion[j, 6] - motion[i, 6]
                        b = rx * vx + ry * vy + rz * vz
                        sigma = radius[i] + radius[j]
                        # Receding, or its time c / (-b + sqrt(disc)) >= c / (-2 b) is no earlier: no root needed.
                        if b >= 0.0 or rx * rx + ry * ry + rz * rz - sigma * sigma >= (best - t) * (-2.0 * b):
                            continue
                        dt = time_of_impact(rx, ry, rz, vx, vy, vz, sigma)
                        if t + dt < best:
                            best, kind, other, other_collisions = t + dt, EVENT_PAIR, j, collisions[j]
            event_time[i] = best
            event_kind[i] = kind
            event_partner[i] = other
            event_partner_collisions[i] = other_collisions
            if not rebuild:
                sift(heap, heap_slot, event_time, i)
        queued = 0
        if rebuild:
            rebuild = False
            heapify(heap, heap_slot, event_time)
        # -- the next event -----------------------------------------------------------------------------------
        if n == 0:
            break
        i = heap[0]
        t = event_time[i]
        if t >= duration:
            break
        if events >= budget:
            counters[BUDGET_HITS] += 1
            flown = t
            break
        events += 1
        kind = event_kind[i]
        lag = t - motion[i, 3]
        for axis in range(3):
            motion[i, axis] += motion[i, 4 + axis] * lag
        motion[i, 3] = t
        queue[0] = i
        queued = 1
        if kind == EVENT_PAIR:
            j = event_partner[i]
            if alive[j] and collisions[j] == event_partner_collisions[i]:
                lag = t - motion[j, 3]
                for axis in range(3):
                    motion[j, axis] += motion[j, 4 + axis] * lag
                motion[j, 3] = t
                if pair_response(motion, mass, i, j, _nearest(motion[j, 0] - motion[i, 0], length[0], periodic)[0],
                                 _nearest(motion[j, 1] - motion[i, 1], length[1], periodic)[0],
                                 _nearest(motion[j, 2] - motion[i, 2], length[2], periodic)[0], restitution,
                                 elastic_below, contact_time, last_hit, t, 4):
                    if counters[PP] < pair_log.shape[0]:  # the pairs, in order, when asked for
                        pair_log[counters[PP], 0] = i
                        pair_log[counters[PP], 1] = j
                    counters[PP] += 1
                collisions[i] += 1
                collisions[j] += 1
                queue[0] = j  # j first, so that i's prediction sees j's new counter and velocity
                queue[1] = i
                queued = 2
        elif kind == EVENT_OBSTACLE:
            if obstacle_response(motion, i, motion[i, 0] - obstacle_c[0], motion[i, 1] - obstacle_c[1],
                                 motion[i, 2] - obstacle_c[2], restitution, elastic_below, contact_time, last_hit,
                                 t, 4):
                counters[PO] += 1
            collisions[i] += 1
        elif kind == EVENT_WALL:
            motion[i, 4 + event_partner[i]] = -motion[i, 4 + event_partner[i]]
            counters[WALL] += 1
            collisions[i] += 1
        elif kind == EVENT_REMOVE or kind == EVENT_EXIT:
            # Leave the neighbours' lists and the cell's (both kinds); an exit then registers again.
            for k in range(neighbour_count[i]):
                j = neighbours[i, k] >> IMAGE_BITS
                last = neighbour_count[j] - 1
                for m in range(last + 1):
                    if neighbours[j, m] >> IMAGE_BITS == i:
                        neighbours[j, m] = neighbours[j, last]
                        break
                neighbour_count[j] = last
            neighbour_count[i] = 0
            b = bucket_of((cell[i, 0] * dims[1] + cell[i, 1]) * dims[2] + cell[i, 2], mask)
            if prev_in_cell[i] >= 0:
                next_in_cell[prev_in_cell[i]] = next_in_cell[i]
            else:
                head[b] = next_in_cell[i]
            if next_in_cell[i] >= 0:
                prev_in_cell[next_in_cell[i]] = prev_in_cell[i]
            if kind == EVENT_REMOVE:
                alive[i] = False
                collisions[i] += 1
                counters[REMOVED] += 1
            else:
                registering = 1
    for i in range(n):  # everyone to the time flown, which becomes the next call's time 0
        if alive[i]:
            lag = flown - motion[i, 3]
            for axis in range(3):
                motion[i, axis] += motion[i, 4 + axis] * lag
        motion[i, 3] = 0.0
        event_time[i] -= flown
        last_hit[i] -= flown
    counters[EVENTS] += events
    return flown


@kernel
def list_flight(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray, alive: np.ndarray,
                last_hit: np.ndarray, duration: float, rebuild: bool, contacts: Contacts, box: Box, grid: Grid,
                state: ListState, budget: int, counters: np.ndarray, pair_log: np.ndarray) -> float:
    """``list_events`` on the caller's rows, as ``fast.cell_flight`` runs the cell engine: gathered on a rebuild
    only, what changed scattered back, logged pairs in the caller's rows, one call from Python."""
    if rebuild:
        gather_lists(pos, vel, radius, mass, alive, last_hit, state)
    logged = counters[PP]
    flown = list_events(duration, rebuild, contacts, box, grid, state, budget, counters, pair_log)
    scatter_lists(state, box, pos, vel, alive, last_hit)
    logged_pairs_in_caller_rows(pair_log, logged, counters, state.order)
    return flown
