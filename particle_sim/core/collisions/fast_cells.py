"""Event-driven molecular dynamics: the exact engine that scales.

A cell grid (cells at least one contact distance wide) limits each particle's partners to the 27
cells around it. Every particle holds one predicted event (pair, obstacle, wall, face, cell crossing)
in the event calendar (``calendar``); an event naming a partner records the partner's collision counter, so
an event made stale by the partner's later collision is recognised when it is popped and re-predicted.
Positions are lazy: particle i is at ``pos[i] + vel[i] * (t - position_time[i])``.

Cells are about a contact distance wide wherever the particles are, so a grid spanning a sparse spray
and a dense pile has far more cells than particles: cell lists hang off a table of buckets (about two per
particle), a cell's bucket being the low bits of its flat index (a grid of at most CELLS_PER_PARTICLE cells per
particle, as a periodic gas has, gets a bucket per cell). A bucket may then hold particles of
several cells: such a partner is still a real particle (in a periodic box, a real image of one, shifted by
at most one box length per axis, as the reference engine's images), so scanning it costs work, not exactness.

``cell_events`` runs the event loop in one function on purpose: numba reference-counts arrays handed to
inlined helpers. With prediction as a helper that cost about 40 % of the time; a cell-list unlink + link
written as an ``inline='always'`` helper ran 3.4x slower than written out (281 against 84 ms for 5 million
moves, numba 0.68: 11 reference-count increments stay in each loop). So prediction and cell-list updates are
written inline, once each, over a small queue of particles to re-predict (the calendar's helpers and a bucket's
candidates, ``earliest_in_bucket``, keep no reference counting, as ``jit.hold`` explains). A scan around an inner
cell, whose 27 neighbours all exist in one image, reads their flat indices from a table (``scan_offsets``) instead
of looping over offsets per axis with a test of each: with the rows read masked to non-negative (no numba
wrap-around at each read), the 5 000-sphere gas ran 1 805 -> 1 387 instructions an event, the same flight
(cachegrind, as ``bench.counts`` runs it). What runs once per call (sorting into cells, the pair scan of a
rebuild, filling the calendar, bringing everyone to the end) is in kernels of its own. ``fast_lists`` follows
the same rule.

A cell crossing leaves the velocity as it was, so it re-predicts from the layer of cells it brings in and the
earliest pair of the particle's last scan (``pair_partner``, with its image in a periodic box: ``pair_image``),
unless that partner collided since; partners that collided re-predicted themselves, with this particle among
their neighbours. A crossing through a periodic face changes the images and scans all 27 cells, as does any
crossing in a periodic box fewer than 3 cells wide.

The engine flies the caller's rows in place, with no copy of its own to gather or scatter (a frame of the
5 000-sphere gas at 240 frames/s spent 50-60 us copying them back); from ``Flight.sort_from`` particles a plan
first sorts them by cell (``CellState.order``), so that the partners a scan reads sit close together in memory.
A motion row per particle as the lists keep (a partner's position, time, velocity and radius in one cache line,
gathered on a rebuild and copied back at the end of each call) took that gas from 45 to 33 first-level cache
misses an event, the same flight, yet ran 4-5 % slower (8 runs alternating; the gas at packing 0.10, N = 32 000,
alike): an event's time goes to misses farther out and to mispredicted branches (24 an event then, in
cachegrind's model), not to the lines a partner costs. The scan's gathering of filled buckets and the selects of
the crossing and wall times took 10 of those branches away: 0.34 -> 0.20 us an event at 240 frames/s.

Times are local to one call of ``cell_flight``: the call starts at 0 and, at its end, every particle is
brought to the time flown and every pending event is shifted back by it, so predictions carry over to
the next call when nothing else changed the velocities.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..jit import helper, hold, kernel
from ..state import first_unfit_row
from .buffers import FRESH, Buffers
from .calendar import Calendar, calendar_counters, earliest, fill_calendar, move, new_calendar, store_counters
from .cells import (
    NON_NEGATIVE,
    SAME_IMAGE,
    Grid,
    bucket_of,
    bucket_order,
    cell_along_axis,
    image_code,
    image_shifts,
    neighbour_along,
    plan_buckets,
    plan_grid,
)
from .contact import (
    BOUNDS_REFLECT,
    BOUNDS_REMOVE,
    BOUNDS_WRAP,
    BUDGET_HITS,
    EVENT_CROSS,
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
    obstacle_response,
    pair_response,
    time_of_impact,
    wall_time,
)

# The cell itself, then the 13 neighbours that come after it: every neighbouring pair of cells once.
HALF_SHELL = np.array([(0, 0, 0)] + [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
                                     if (dx, dy, dz) > (0, 0, 0)], dtype=np.int64)
# Cell width in contact distances: wider cells mean fewer crossing events but more partners to scan
# (measured on the settled 96 000-particle fountain and on the gas benchmark).
CELL_WIDTH = 1.0


# What an event reads and writes of the particle it moves, in one 64-byte line a particle: at
# N = 256 000 (packing 0.25, state far over the 32 MB L3) these fields in arrays of their own cost 29.7 misses
# of the last-level cache an event, in one line 21.9, +18 % collisions/s (cachegrind, timed alternating); at
# 4 000-5 000 rows no change. What a scan reads of each candidate stays in compact arrays of its own (its
# position time and the link to the next in its bucket): in the row as well, candidates cost a line each, and
# the misses came back (29.7). The partners' images go in the row as codes (``cells.image_code``, a byte each)
# instead of two shifts [m] of 24 bytes: 48 bytes a particle less in periodic boxes, cachegrind's misses 21.9 ->
# 12.2 an event there (mostly of stores, which the core does not wait for: collisions/s unchanged).
CELL_COLUMNS = ('event_time', 'collisions', 'event_partner_collisions', 'pair_collisions', 'event_partner',
                'pair_partner', 'prev_in_cell', 'cell', 'event_kind', 'event_image', 'pair_image')
CELL_ROW = np.dtype({
    'names': CELL_COLUMNS,
    'formats': [np.float64, np.int32, np.int32, np.int32, np.int32, np.int32, np.int32, (np.int32, (3,)), np.int8,
                np.int8, np.int8],
    'offsets': [0, 8, 12, 16, 20, 24, 28, 32, 44, 45, 46], 'itemsize': 64})
# What a plan starts each column of a row at, 0 where not named: no event, no one (-1), no image shift.
CELL_ROW_START = {'event_time': NEVER, 'event_partner': -1, 'pair_partner': -1, 'prev_in_cell': -1,
                  'event_image': SAME_IMAGE, 'pair_image': SAME_IMAGE}


class CellState(NamedTuple):
    """What the fast engine keeps between calls for particles 0..n-1: arrays, those of CELL_ROW its columns
    (strided views, one line a particle)."""

    position_time: np.ndarray  # (n,) [s] the time each row of pos refers to, within the call
    collisions: np.ndarray  # (n,) int32 per-particle collision counter: events naming an old value are stale (it
    # wraps around after 2**32 collisions: only equality is asked)
    cell: np.ndarray  # (n, 3) int32 cell coordinates
    next_in_cell: np.ndarray  # (n,) int32 doubly linked list of each bucket (-1: none)
    prev_in_cell: np.ndarray  # (n,) int32
    head: np.ndarray  # (buckets,) int32 first particle of each bucket
    bucket_mask: int  # a cell's bucket is its flat index & bucket_mask: buckets - 1, or -1 (a bucket per cell)
    event_time: np.ndarray  # (n,) [s] each particle's predicted event
    event_kind: np.ndarray  # (n,) int8 EVENT_PAIR, EVENT_OBSTACLE, ...
    event_partner: np.ndarray  # (n,) int32 partner particle, wall axis, or crossing face (2 axis + side)
    event_partner_collisions: np.ndarray  # (n,) int32 the partner's collision counter when predicted
    event_image: np.ndarray  # (n,) int8 the image code of the partner (``cells.image_code``; SAME_IMAGE outside
    # periodic boxes)
    pair_partner: np.ndarray  # (n,) int32 the earliest pair of the last scan, even when later than the event; -1
    pair_collisions: np.ndarray  # (n,) int32 that partner's collision counter then
    pair_image: np.ndarray  # (n,) int8 and the image code of it
    calendar: Calendar  # the event queue, by event_time
    order: np.ndarray  # (n,) int64 the rows in bucket order, for a plan that sorts the caller's rows by cell


def plan_cells(pos: np.ndarray, alive: np.ndarray, radius: np.ndarray, box: Box,
               buffers: Buffers = FRESH) -> tuple[Grid, CellState]:
    """The fast engine's grid (cells CELL_WIDTH contact distances wide) and fresh state for particles ``pos``, in
    arrays from ``buffers``."""
    n = pos.shape[0]
    grid, buckets, mask = plan_buckets(plan_grid(pos, alive, radius, box, cell_width=CELL_WIDTH), n)
    b = buffers
    row = b.empty('cell row', n, CELL_ROW)
    for column in CELL_COLUMNS:  # column by column: a structured array's fill(0) leaves it as it was
        row[column] = CELL_ROW_START.get(column, 0)
    state = CellState(
        position_time=b.zeros('position time', n), collisions=row['collisions'], cell=row['cell'],
        next_in_cell=b.full('next in cell', n, -1, np.int32), prev_in_cell=row['prev_in_cell'],
        head=b.full('head', buckets, -1, np.int32), bucket_mask=mask, event_time=row['event_time'],
        event_kind=row['event_kind'], event_partner=row['event_partner'],
        event_partner_collisions=row['event_partner_collisions'], event_image=row['event_image'],
        pair_partner=row['pair_partner'], pair_collisions=row['pair_collisions'],
        pair_image=row['pair_image'], calendar=new_calendar(n, b),
        order=bucket_order(pos, grid, mask, buckets, b))
    return grid, state


@kernel
def finish_call(pos: np.ndarray, vel: np.ndarray, alive: np.ndarray, last_hit: np.ndarray, state: CellState,
                flown: float, speed_limit: float) -> int:
    """End a call in one pass over the rows: every alive particle brought to the time flown, which becomes the
    next call's time 0 (positions, events, last collisions). Returns the first row left alive and ``unfit``,
    -1 if none: the World's check of the flight, in this pass."""
    limit2 = speed_limit * speed_limit
    first = -1
    for i in range(pos.shape[0]):
        if alive[i]:
            lag = flown - state.position_time[i]
            for axis in range(3):
                pos[i, axis] += vel[i, axis] * lag
            first = first_unfit_row(first, pos, vel, i, limit2)
        state.position_time[i] = 0.0
        state.event_time[i] -= flown
        last_hit[i] -= flown
    return first


@kernel
def sort_into_cell_lists(pos: np.ndarray, alive: np.ndarray, grid: Grid, state: CellState) -> None:
    """Put every alive particle at the head of its cell's bucket list; every position refers to time 0."""
    dims = grid.dims
    head, next_in_cell, prev_in_cell, cell = state.head, state.next_in_cell, state.prev_in_cell, state.cell
    head[:] = -1
    for i in range(pos.shape[0]):
        state.position_time[i] = 0.0
        for axis in range(3):
            cell[i, axis] = cell_along_axis(pos[i, axis], grid.low[axis], grid.width[axis], dims[axis])
        if alive[i]:
            b = bucket_of((cell[i, 0] * dims[1] + cell[i, 1]) * dims[2] + cell[i, 2], state.bucket_mask)
            next_in_cell[i] = head[b]
            prev_in_cell[i] = -1
            if head[b] >= 0:
                prev_in_cell[head[b]] = i
            head[b] = i


@kernel
def pair_events_by_half_shell(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, alive: np.ndarray, box: Box,
                              grid: Grid, state: CellState) -> None:
    """Lower every alive particle's event to its earliest pair collision, each neighbouring pair scanned once;
    record that pair (``pair_partner``) even where the event stays earlier.

    Positions must all refer to time 0 (just after ``sort_into_cell_lists``); needs 3 cells per periodic axis.
    """
    dims = grid.dims
    periodic = box.mode == BOUNDS_WRAP
    length = box.high - box.low
    head, next_in_cell, cell, mask = state.head, state.next_in_cell, state.cell, state.bucket_mask
    event_time, event_kind, event_partner = state.event_time, state.event_kind, state.event_partner
    event_partner_collisions, event_image = state.event_partner_collisions, state.event_image
    collisions, pair_partner, pair_collisions = state.collisions, state.pair_partner, state.pair_collisions
    pair_image = state.pair_image
    n = pos.shape[0]
    pair_time = np.full(n, NEVER)
    pair_image[:] = SAME_IMAGE
    pair_partner[:] = -1
    for b in range(head.shape[0]):  # bucket by bucket: neighbours' rows are then mostly in the cache already
        i = head[b]
        while i >= 0:
            for o in range(14):
                ox, shift_x, inside_x = neighbour_along(cell[i, 0], HALF_SHELL[o, 0], dims[0], length[0], periodic)
                oy, shift_y, inside_y = neighbour_along(cell[i, 1], HALF_SHELL[o, 1], dims[1], length[1], periodic)
                oz, shift_z, inside_z = neighbour_along(cell[i, 2], HALF_SHELL[o, 2], dims[2], length[2], periodic)
                if not (inside_x and inside_y and inside_z):
                    continue
                wanted = (ox * dims[1] + oy) * dims[2] + oz
                j = next_in_cell[i] if o == 0 else head[bucket_of(wanted, mask)]  # in its own bucket, those after i
                while j >= 0:
                    dt = time_of_impact(pos[j, 0] + shift_x - pos[i, 0], pos[j, 1] + shift_y - pos[i, 1],
                                        pos[j, 2] + shift_z - pos[i, 2], vel[j, 0] - vel[i, 0],
                                        vel[j, 1] - vel[i, 1], vel[j, 2] - vel[i, 2], radius[i] + radius[j])
                    if dt < pair_time[i]:
                        pair_time[i], pair_partner[i], pair_collisions[i] = dt, j, collisions[j]
                        pair_image[i] = image_code(shift_x, shift_y, shift_z)
                    if dt < pair_time[j]:
                        pair_time[j], pair_partner[j], pair_collisions[j] = dt, i, collisions[i]
                        pair_image[j] = image_code(-shift_x, -shift_y, -shift_z)
                    j = next_in_cell[j]
            i = next_in_cell[i]
    for i in range(n):
        if pair_time[i] < event_time[i]:
            event_time[i], event_kind[i], event_partner[i] = pair_time[i], EVENT_PAIR, pair_partner[i]
            event_partner_collisions[i] = pair_collisions[i]
            event_image[i] = pair_image[i]


@kernel
def scan_offsets(dims_y: int, dims_z: int) -> np.ndarray:
    """Flat index offsets of the cells a prediction scans around an inner cell (one whose 27 neighbours all
    exist): first all 27, then for each crossing face (2 axis + side) the 9 of the layer it brings in, in the
    order of the scan's loops over offsets (x, then y, then z), so that both scans find the same earliest pair."""
    offsets = np.empty(27 + 6 * 9, np.int64)
    k = 0
    for face in range(-1, 6):
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    if face < 0 or (dx, dy, dz)[face >> 1] == (1 if face & 1 else -1):
                        offsets[k] = (dx * dims_y + dy) * dims_z + dz
                        k += 1
    return offsets


@helper
def earliest_in_bucket(j: int, i: int, t: float, shift_x: float, shift_y: float, shift_z: float, pos: np.ndarray,
                       vel: np.ndarray, radius: np.ndarray, pos_time: np.ndarray, collisions: np.ndarray,
                       next_in_cell: np.ndarray, best: float, other: int, other_collisions: int, sx: float,
                       sy: float, sz: float) -> tuple[float, int, int, float, float, float]:
    """Particle i's earliest pair at time t so far (time, partner, its collision counter, its image shift), lowered
    by the particles of bucket list j (image ``shift``)."""
    while j >= 0:
        if j != i:
            lag = t - pos_time[j]
            rx = pos[j, 0] + vel[j, 0] * lag + shift_x - pos[i, 0]
            ry = pos[j, 1] + vel[j, 1] * lag + shift_y - pos[i, 1]
            rz = pos[j, 2] + vel[j, 2] * lag + shift_z - pos[i, 2]
            vx = vel[j, 0] - vel[i, 0]
            vy = vel[j, 1] - vel[i, 1]
            vz = vel[j, 2] - vel[i, 2]
            b = rx * vx + ry * vy + rz * vz
            sigma = radius[i] + radius[j]
            # Receding, or its time c / (-b + sqrt(disc)) >= c / (-2 b) is no earlier than the best: no root
            # needed (as in fast_lists).
            if b < 0.0 and rx * rx + ry * ry + rz * rz - sigma * sigma < (best - t) * (-2.0 * b):
                dt = time_of_impact(rx, ry, rz, vx, vy, vz, sigma)
                if t + dt < best:
                    best, other, other_collisions = t + dt, j, collisions[j]
                    sx, sy, sz = shift_x, shift_y, shift_z
        j = next_in_cell[j]
    hold(pos, vel, radius, pos_time)
    hold(collisions, next_in_cell, collisions, next_in_cell)
    return best, other, other_collisions, sx, sy, sz


@kernel
def cell_flight(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray, alive: np.ndarray,
                last_hit: np.ndarray, duration: float, rebuild: bool, contacts: Contacts, box: Box, grid: Grid,
                state: CellState, budget: int, counters: np.ndarray, pair_log: np.ndarray,
                sort_rows: bool, speed_limit: float) -> tuple[float, int]:
    """``cell_events`` on the caller's rows, in place (``sort_rows``: ``Flight`` sorted them into ``state.order``
    before the call), then ``finish_call``; returns (the time flown, the first row left unfit or -1). One call from
    Python instead of two: numba unboxes the state's arrays at every call (about 10 us here)."""
    flown = cell_events(pos, vel, radius, mass, alive, last_hit, duration, rebuild, contacts, box, grid, state,
                        budget, counters, pair_log)
    return flown, finish_call(pos, vel, alive, last_hit, state, flown, speed_limit)


@kernel
def cell_events(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray, alive: np.ndarray,
                last_hit: np.ndarray, duration: float, rebuild: bool, contacts: Contacts, box: Box, grid: Grid,
                state: CellState, budget: int, counters: np.ndarray, pair_log: np.ndarray) -> float:
    """Process events in time order until ``duration`` or the budget; returns the time flown. Positions are
    left at each particle's last event (``position_time``): ``finish_call`` brings them to the end.

    With ``rebuild``, first sort into cells and predict every particle from scratch (O(N)). Moves the caller's
    rows: positions, velocities and collision times change in place, ``alive`` is cleared on removal.
    """
    n = pos.shape[0]
    bounds_mode, low, high = box.mode, box.low, box.high
    collide_pairs, collide_obstacle = contacts.pairs, contacts.obstacle
    obstacle_c, obstacle_r = contacts.center, contacts.radius
    restitution, elastic_below, contact_time = contacts.restitution, contacts.elastic_below, contacts.contact_time
    grid_low, cell_width, dims = grid.low, grid.width, grid.dims
    pos_time, collisions, cell = state.position_time, state.collisions, state.cell
    next_in_cell, prev_in_cell, head, mask = state.next_in_cell, state.prev_in_cell, state.head, state.bucket_mask
    event_time, event_kind, event_partner = state.event_time, state.event_kind, state.event_partner
    event_partner_collisions, event_image = state.event_partner_collisions, state.event_image
    heap, queue_rows, first_in_bin = state.calendar.heap, state.calendar.rows, state.calendar.first
    current_bin, heap_size, in_bins, offset, bin_width = calendar_counters(state.calendar)
    pair_partner, pair_collisions, pair_image = state.pair_partner, state.pair_collisions, state.pair_image
    periodic = bounds_mode == BOUNDS_WRAP
    image_shift = image_shifts(high - low, periodic)  # [m] the shift of each image code
    # The grid and the box in locals, which a scan reads from registers or the stack instead of its arrays.
    dims_x, dims_y, dims_z = dims[0], dims[1], dims[2]
    length_x, length_y, length_z = high[0] - low[0], high[1] - low[1], high[2] - low[2]
    # A crossing scans the layer it brings in only where offsets name distinct cells (3 or more per periodic axis).
    layer_scans = not periodic or min(dims[0], dims[1], dims[2]) >= 3
    flat_offsets = scan_offsets(dims_y, dims_z)
    walls = bounds_mode == BOUNDS_REFLECT or bounds_mode == BOUNDS_REMOVE
    wall_kind = EVENT_WALL if bounds_mode == BOUNDS_REFLECT else EVENT_REMOVE
    queue = np.empty(max(n, 2), np.int64)
    filled = np.empty(27, np.int64)  # the first particles of a table scan's buckets that hold any
    queued = 0
    # A rebuild finds pair events cell pair by cell pair, each pair once (where the box is at least 3 cells
    # wide, so that no two offsets name the same neighbour); later predictions scan all 27 cells.
    half_shell = rebuild and collide_pairs and (not periodic or min(dims[0], dims[1], dims[2]) >= 3)
    if rebuild:
        sort_into_cell_lists(pos, alive, grid, state)
        for i in range(n):
            queue[i] = i
        queued = n
    t = 0.0
    events = 0
    flown = duration
    crossed = -1  # a crossing face (2 axis + side) when the one queued particle only needs its new cells scanned
    while True:
        # -- predict the queued particles at time t and put them in their place in the calendar ----------------
        for q in range(queued):
            i = queue[q] & NON_NEGATIVE  # masked, as the lists do: no wrap-around at each of its rows' reads
            best = NEVER
            kind = EVENT_NONE
            other = -1
            other_collisions = 0
            sx = 0.0
            sy = 0.0
            sz = 0.0
            if alive[i]:
                pair_best = NEVER
                pair_other = -1
                pair_other_collisions = 0
                # Cell offsets to scan per axis: all 27 cells, or after a crossing only the layer it brought in.
                lo_x, hi_x, lo_y, hi_y, lo_z, hi_z = -1, 1, -1, 1, -1, 1
                if crossed >= 0:
                    step = 1 if crossed & 1 else -1
                    if crossed >> 1 == 0:
                        lo_x, hi_x = step, step
                    elif crossed >> 1 == 1:
                        lo_y, hi_y = step, step
                    else:
                        lo_z, hi_z = step, step
                    j = pair_partner[i]  # the earliest pair among the cells that stay, from the last scan
                    if j >= 0:
                        lag = t - pos_time[j]
                        if periodic:  # else no shift: images are never read nor written (see event_image)
                            code = pair_image[i] & NON_NEGATIVE
                            sx, sy, sz = image_shift[code, 0], image_shift[code, 1], image_shift[code, 2]
                        dt = time_of_impact(
                            pos[j, 0] + vel[j, 0] * lag + sx - pos[i, 0], pos[j, 1] + vel[j, 1] * lag + sy - pos[i, 1],
                            pos[j, 2] + vel[j, 2] * lag + sz - pos[i, 2], vel[j, 0] - vel[i, 0],
                            vel[j, 1] - vel[i, 1], vel[j, 2] - vel[i, 2], radius[i] + radius[j])
                        pair_best, pair_other, pair_other_collisions = t + dt, j, collisions[j]
                # Crossings and walls chosen by selects, not branches: a velocity's sign and which of an axis'
                # times comes first are coins the branch predictor cannot learn.
                for axis in range(3):
                    v = vel[i, axis]
                    c = cell[i, axis]
                    up = v > 0.0
                    end_cell = (dims[axis] - 1) * up  # the cell at the box's end ahead (arithmetic: no branch)
                    # Both faces read, then one chosen: a face read only under the test would be a branch.
                    box_face = high[axis] if up else low[axis]
                    cell_face = grid_low[axis] + (c + up) * cell_width[axis]
                    edge = box_face if c == end_cell else cell_face  # the face ahead
                    beyond = periodic | (c != end_cell)  # a cell beyond that face (else a wall)
                    dt = (edge - pos[i, axis]) / v
                    dt = dt if dt > 0.0 else 0.0
                    dt = dt if ((v > 0.0) | (v < 0.0)) & beyond else NEVER  # never at v = 0 (or NaN)
                    sooner = t + dt < best
                    best = t + dt if sooner else best
                    kind = EVENT_CROSS if sooner else kind
                    other = 2 * axis + up if sooner else other
                if walls:
                    for axis in range(3):
                        if bounds_mode == BOUNDS_REFLECT:
                            dt = wall_time(pos[i, axis], vel[i, axis], radius[i], low[axis], high[axis])
                        else:
                            dt = face_time(pos[i, axis], vel[i, axis], low[axis], high[axis])
                        sooner = t + dt < best
                        best = t + dt if sooner else best
                        kind = wall_kind if sooner else kind
                        other = axis if sooner else other
                if collide_obstacle:
                    dt = time_of_impact(pos[i, 0] - obstacle_c[0], pos[i, 1] - obstacle_c[1],
                                        pos[i, 2] - obstacle_c[2], vel[i, 0], vel[i, 1], vel[i, 2],
                                        obstacle_r + radius[i])
                    if t + dt < best:
                        best, kind = t + dt, EVENT_OBSTACLE
                if collide_pairs and not half_shell:
                    own_x, own_y, own_z = cell[i, 0], cell[i, 1], cell[i, 2]
                    if 0 < own_x < dims_x - 1 and 0 < own_y < dims_y - 1 and 0 < own_z < dims_z - 1:
                        # Every neighbouring cell exists, in this image: its flat index is an offset from the table.
                        own_flat = (own_x * dims_y + own_y) * dims_z + own_z
                        first_offset = 0 if crossed < 0 else 27 + 9 * crossed
                        # The buckets that hold anyone first, without a branch (count grows by the test), then their
                        # lists: whether a bucket is empty (4 in 5 at packing 0.10) is a coin the branch predictor
                        # cannot learn, a fifth of an event's mispredictions.
                        count = 0
                        for k in range(first_offset, first_offset + (27 if crossed < 0 else 9)):
                            flat = own_flat + flat_offsets[k & NON_NEGATIVE]  # masked: no wrap-around test
                            filled[count] = head[bucket_of(flat, mask)]
                            count += filled[count] >= 0
                        for k in range(count):
                            pair_best, pair_other, pair_other_collisions, sx, sy, sz = earliest_in_bucket(
                                filled[k], i, t, 0.0, 0.0, 0.0, pos, vel, radius, pos_time, collisions, next_in_cell,
                                pair_best, pair_other, pair_other_collisions, sx, sy, sz)
                    else:
                        for dx in range(lo_x, hi_x + 1):
                            cx, shift_x, inside_x = neighbour_along(own_x, dx, dims_x, length_x, periodic)
                            if not inside_x:
                                continue
                            for dy in range(lo_y, hi_y + 1):
                                cy, shift_y, inside_y = neighbour_along(own_y, dy, dims_y, length_y, periodic)
                                if not inside_y:
                                    continue
                                row_of_cells = (cx * dims_y + cy) * dims_z
                                for dz in range(lo_z, hi_z + 1):
                                    cz, shift_z, inside_z = neighbour_along(own_z, dz, dims_z, length_z, periodic)
                                    if not inside_z:
                                        continue
                                    pair_best, pair_other, pair_other_collisions, sx, sy, sz = earliest_in_bucket(
                                        head[bucket_of(row_of_cells + cz, mask)], i, t, shift_x, shift_y, shift_z,
                                        pos, vel, radius, pos_time, collisions, next_in_cell, pair_best, pair_other,
                                        pair_other_collisions, sx, sy, sz)
                    pair_partner[i] = pair_other
                    pair_collisions[i] = pair_other_collisions
                    if periodic:
                        pair_image[i] = image_code(sx, sy, sz)
                    if pair_best < best:
                        best, kind, other, other_collisions = pair_best, EVENT_PAIR, pair_other, pair_other_collisions
                    else:
                        sx, sy, sz = 0.0, 0.0, 0.0
            event_time[i] = best
            event_kind[i] = kind
            event_partner[i] = other
            event_partner_collisions[i] = other_collisions
            if periodic:  # outside periodic boxes every image stays SAME_IMAGE: no work a prediction
                event_image[i] = image_code(sx, sy, sz)
            if not rebuild:
                heap_size, in_bins = move(heap, queue_rows, first_in_bin, event_time, i, current_bin, heap_size,
                                          in_bins, offset, bin_width)
        queued = 0
        crossed = -1
        if rebuild:
            rebuild = False
            if half_shell:
                half_shell = False
                pair_events_by_half_shell(pos, vel, radius, alive, box, grid, state)
            current_bin, heap_size, in_bins, offset, bin_width = fill_calendar(state.calendar, event_time)
        # -- the next event -----------------------------------------------------------------------------------
        i, current_bin, heap_size, in_bins, bin_width = earliest(heap, queue_rows, first_in_bin, event_time,
                                                                 current_bin, heap_size, in_bins, offset, bin_width)
        if i < 0:
            break
        t = event_time[i]
        if t >= duration:
            break
        if events >= budget:
            counters[BUDGET_HITS] += 1
            flown = t
            break
        events += 1
        kind = event_kind[i]
        lag = t - pos_time[i]
        for axis in range(3):
            pos[i, axis] += vel[i, axis] * lag
        pos_time[i] = t
        queue[0] = i
        queued = 1
        if kind == EVENT_PAIR:
            j = event_partner[i] & NON_NEGATIVE
            if alive[j] and collisions[j] == event_partner_collisions[i]:
                lag = t - pos_time[j]
                for axis in range(3):
                    pos[j, axis] += vel[j, axis] * lag
                pos_time[j] = t
                sx, sy, sz = 0.0, 0.0, 0.0
                if periodic:
                    code = event_image[i] & NON_NEGATIVE
                    sx, sy, sz = image_shift[code, 0], image_shift[code, 1], image_shift[code, 2]
                if pair_response(vel, mass, i, j, pos[j, 0] + sx - pos[i, 0], pos[j, 1] + sy - pos[i, 1],
                                 pos[j, 2] + sz - pos[i, 2],
                                 restitution, elastic_below, contact_time, last_hit, t):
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
            if obstacle_response(vel, i, pos[i, 0] - obstacle_c[0], pos[i, 1] - obstacle_c[1],
                                 pos[i, 2] - obstacle_c[2], restitution, elastic_below, contact_time, last_hit, t):
                counters[PO] += 1
            collisions[i] += 1
        elif kind == EVENT_WALL:
            vel[i, event_partner[i]] = -vel[i, event_partner[i]]
            counters[WALL] += 1
            collisions[i] += 1
        elif kind == EVENT_REMOVE or kind == EVENT_CROSS:
            # Leave the cell's list (both kinds), then, for a crossing, join the next cell's.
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
                continue
            axis = event_partner[i] >> 1
            step = 1 if event_partner[i] & 1 else -1
            c = cell[i, axis] + step
            wrapped = c < 0 or c >= dims[axis]
            if wrapped:
                # A periodic face: re-enter through the opposite one. Partners' recorded images change.
                pos[i, axis] = low[axis] if step > 0 else high[axis]
                c = c % dims[axis]
                collisions[i] += 1
            cell[i, axis] = c
            # Its velocity is unchanged: the pairs of the cells that stay are known from its last scan, while
            # their earliest pair_partner has not collided since (the partners that did re-predicted themselves).
            j = pair_partner[i]
            if layer_scans and not wrapped and (j < 0 or (alive[j] and collisions[j] == pair_collisions[i])):
                crossed = event_partner[i]
            b = bucket_of((cell[i, 0] * dims[1] + cell[i, 1]) * dims[2] + cell[i, 2], mask)
            next_in_cell[i] = head[b]
            prev_in_cell[i] = -1
            if head[b] >= 0:
                prev_in_cell[head[b]] = i
            head[b] = i
    counters[EVENTS] += events
    # finish_call lowers every event time by the time flown: the calendar's clock moves on by it
    store_counters(state.calendar, current_bin, heap_size, in_bins, offset + flown, bin_width)
    return flown
