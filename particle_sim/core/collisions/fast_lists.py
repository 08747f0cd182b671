"""Event-driven molecular dynamics with neighbour lists: the exact engine for dense gases that fly on.

Each particle owns a bounding sphere (``sphere``), its position when it last registered (swept spheres: further
along its flight) grown by a shell delta, and lists the particles whose bounding spheres overlap its own
(Donev, Torquato & Stillinger, J. Comput. Phys. 202, 2005). Two particles can only touch while each is inside
its sphere if they are listed, so a prediction reads the list (12 partners at packing 0.45 against about 23 in
the 27 cells around a particle in the cell engine's grid), and a particle's one event besides collisions and
walls is leaving its sphere: it then registers again (new centre, new list from the cells within reach around it
in a grid of cells 1 + 2 delta / sigma contact distances wide). There are no cell crossings. Lists are
symmetric: a registration takes the particle out of its old neighbours' lists and puts it into its new ones', so
a partner that collides later re-predicts with it. Leaving a sphere changes no velocity, so it stales no one's
events.

In a periodic box a list names, with each partner, the image of it that is listed (in the entry's low bits,
found from the centres at registration; the shell keeps the listed range under half the box). A position wraps
only when its particle registers, so the engine's positions may lie up to delta outside the box; the caller's
are wrapped (``scatter_lists``). A list that would outgrow its capacity stops the call at that time
(``overflowed``); ``Flight`` then plans again with 1.5 times the capacity and flies the rest.

Swept spheres (``plan_lists(swept=True)``, outside periodic boxes) are sized by motion: centred on the middle of
the particle's straight flight to the end of the call, with a shell of half its length plus SWEPT_FLOOR contact
distances, a sphere holds that flight, so that between kicks free flight costs no event; only a collision that
speeds a particle up can make it leave and register again (a kicked spray: 25 000 events a frame where cells
cross 150 000 times). Their sizes differ by far, so the grid has up to MAX_LEVELS levels, each with cells twice
as wide as the one below: a sphere registers in the lowest level whose cells are as wide as it is, and finds
partners on each level in the cells within its radius plus the largest radius registered there
(``level_reach``), skipping levels where no one registered yet. A rebuild registers the rows in their order,
coarsest first, so that each looks on its own level and those above only; a finer partner registers later and
finds it. Its pair predictions then time each listed pair once (``pair_events_by_list_halves``: the settled
fountain's frames 0.94-0.95x, same flight bit for bit). From PARALLEL_FROM rows a rebuild registers on all cores
(``register_all``) and leaves the lists the sequential order leaves, entry for entry.

A particle's position, its time, its velocity and its radius are one row of ``motion``, so a partner costs one
cache line (measured 1.1x at N = 32 000 against three arrays), and a registration reads a partner's ``sphere`` row and
cell key, in rows sorted by level and cell (the rebuild of the settled fountain took 3.2x the cell engine's
with separate centre, radius, shell, level and cell arrays in level-0 order; 1.9x so). Queue and times work as
in the cell engine (``fast_cells``), and for the reason measured there (reference counting) the per-event path
is written inline.

Once the state outgrows the caches an event mostly waits for memory, so it first asks for the rows it will read
(its partners' motion, its partner's list) and for those of the particle whose event likely comes next
(``likely_next``), without waiting for them (``prefetch_row``): the gas at packing 0.45, alternating five times,
medians 4.8e5 against 3.6e5 collisions/s at N = 32 000 and 2.3e5 against 2.0e5 at 256 000, the same flight; a
second stage (the next particle's partners, once its list has come) gave 4.7e5 and 1.8e5. The cell engine, asked
for the next particle's rows alike, gained nothing (packing 0.25 at N = 4 000 and 256 000, the 5 000-sphere gas).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..jit import (
    PARALLEL_FROM,
    DirectCall,
    get_num_threads,
    helper,
    hold,
    kernel,
    parallel_kernel,
    prange,
    prefetch_row,
)
from ..state import first_unfit_row
from .buffers import FRESH, Buffers
from .calendar import (
    Calendar,
    calendar_counters,
    earliest,
    fill_calendar,
    likely_next,
    move,
    new_calendar,
    store_counters,
)
from .cells import (
    NON_NEGATIVE,
    SAME_IMAGE,
    Grid,
    alive_extent,
    bucket_keys,
    bucket_of,
    cell_along_axis,
    image_shifts,
    neighbour_along,
    order_by_key,
    plan_buckets,
    plan_grid,
)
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
    obstacle_response,
    pair_response,
    time_of_impact,
    wall_time,
)

# Shell delta in contact distances: thicker shells mean fewer registrations but longer lists (bench.counts, packing
# 0.45, N = 4 000: 0.15 / 0.2 / 0.25 / 0.3 / 0.35 gave 4 525 / 4 077 / 3 949 / 4 012 / 4 184 instructions a collision).
SHELL = 0.25
# Listed when bounding spheres overlap to within this relative margin: rounding cannot lose a touching pair.
REACH_MARGIN = 1e-9
FIRST_CAPACITY = 16
# Swept spheres: a shell of half |v| times the time left in the call plus this floor, in contact distances, so
# that a particle flying freely never leaves its sphere; the grid has MAX_LEVELS levels of cells, each twice as wide.
SWEPT_FLOOR = 0.05
SWEPT_CELL = 1.5  # level 0's cell width in contact distances (the settled fountain's rebuild: 1.1 to 2.2 within 10 %)
MAX_LEVELS = 3
LEVEL_MARGIN = 1e-8  # a sphere's diameter stays this much under its level's cell width
IMAGE_BITS, IMAGE_MASK = 5, 31  # a list entry's low bits name the partner's image (27 codes); rows < 2**26
ROW_MASK = (1 << (31 - IMAGE_BITS)) - 1  # an entry's row bits


class ListState(NamedTuple):
    """What the neighbour-list engine keeps between calls for particles 0..n-1 (an array per field; ``motion``
    a row per particle)."""

    motion: np.ndarray  # (n, 8) each particle's x, y, z [m] at time t [s] (within the call), vx, vy, vz [m/s],
    # and its radius [m] (as ``radius``: a prediction reads its partner's in the cache line of its motion)
    last_hit: np.ndarray  # (n,) [s] the time of each particle's last collision (the TC model's memory, on the call's
    # clock)
    collisions: np.ndarray  # (n,) int64 per-particle collision counter: events naming an old value are stale
    sphere: np.ndarray  # (n, 4) [m] each bounding sphere: its centre (the position at registration; swept: ahead
    # along the flight) and radius (particle radius + shell), a cache line for what a registration reads of a partner
    cell_key: np.ndarray  # (n,) int64 the flat index of the cell each centre registered in, on its level
    next_in_cell: np.ndarray  # (n,) int32 doubly linked list of each bucket (-1: none)
    prev_in_cell: np.ndarray  # (n,) int32
    head: np.ndarray  # (buckets,) int32 first particle of each bucket
    bucket_mask: int  # a cell's bucket is its flat index & bucket_mask: buckets - 1, or -1 (a bucket per cell)
    level_width: np.ndarray  # (levels, 3) [m] the cell widths of each level: level 0's (the grid's) times 2**level
    level_dims: np.ndarray  # (levels, 3) int64 the cells of each level per axis
    level_offset: np.ndarray  # (levels,) int64 the flat index of each level's first cell
    level_reach: np.ndarray  # (levels,) [m] the largest radius + shell registered on each level since the rebuild
    swept: bool  # shells sized by motion (``shell_and_level``); False: every shell is shell_floor
    shell_floor: float  # [m] the shell of a particle at rest (the fixed shell when not swept)
    shell_cap: float  # [m] the thickest shell: a sphere that fits the top level's cells
    neighbours: np.ndarray  # (n, capacity) int32 the listed partners, neighbour_count of them per row, each as
    # partner << IMAGE_BITS | which image of it: 9 (sx + 1) + 3 (sy + 1) + sz + 1 for a shift of s box lengths
    neighbour_count: np.ndarray  # (n,) int32
    overflowed: np.ndarray  # (1,) bool: a list outgrew its capacity, the call stopped there
    event_time: np.ndarray  # (n,) [s] each particle's predicted event
    event_kind: np.ndarray  # (n,) int8 EVENT_PAIR, EVENT_OBSTACLE, ...
    event_partner: np.ndarray  # (n,) int32 partner particle or wall axis
    event_partner_collisions: np.ndarray  # (n,) int64 the partner's collision counter when predicted
    calendar: Calendar  # the event queue, by event_time
    order: np.ndarray  # (n,) int64 the caller's row of each engine row: the engine works in the rows sorted by
    # key, the level of each sphere at the plan, coarsest first, and then the bucket of its cell (a counting sort)
    key_end: np.ndarray  # (levels * buckets + 1,) int32 the end of each key's rows in that order: key k's rows
    # are key_end[k - 1] (0 for k = 0) to key_end[k], each bucket's on each level, which a rebuild reads in runs
    row_level: np.ndarray  # (n,) int8 ``register_all``'s rows: each row's level,
    reach_before: np.ndarray  # (n,) [m] the largest sphere on its level up to the row (what it registers with),
    found: np.ndarray  # (n,) int64 and the partners it found in the rows before it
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


def plan_lists(pos: np.ndarray, vel: np.ndarray, alive: np.ndarray, radius: np.ndarray, box: Box, capacity: int,
               duration: float, swept: bool = False, buffers: Buffers = FRESH) -> tuple[Grid, ListState]:
    """The engine's grid and fresh state with lists of ``capacity``: shells of ``shell_fraction`` in cells
    1 + 2 shell contact distances wide, or, ``swept`` outside periodic boxes, shells sized by motion over
    ``duration`` in up to MAX_LEVELS levels of cells (the lowest SWEPT_CELL contact distances wide, as many as the
    fastest particle needs); the arrays from ``buffers``."""
    n = pos.shape[0]
    alive_span = alive_extent(pos, alive, radius)
    largest = alive_span[3]
    swept = swept and box.mode != BOUNDS_WRAP
    fraction = SWEPT_FLOOR if swept else shell_fraction(largest, box)
    width = SWEPT_CELL if swept else 1.0 + 2.0 * fraction
    grid, buckets, mask = plan_buckets(plan_grid(pos, alive, radius, box, cell_width=width, alive_span=alive_span), n)
    floor = fraction * 2.0 * largest
    levels = 1
    if swept and largest > 0.0:
        fastest = fastest_speed(vel, alive)
        needed = 2.0 * (largest + 0.5 * fastest * duration + floor) * (1.0 + LEVEL_MARGIN)
        levels = min(MAX_LEVELS, 1 + max(math.ceil(math.log2(needed / float(np.min(grid.width)))), 0))
    scale = (1 << np.arange(levels))[:, None]
    level_width = grid.width[None, :] * scale
    level_dims = np.maximum(-(-grid.dims[None, :] // scale), 1)
    if mask >= 0:  # odd cells per row and plane on every level, as plan_buckets makes level 0's
        level_dims[1:, 1:] += (level_dims[1:, 1:] > 1) & (level_dims[1:, 1:] % 2 == 0)
    cells = np.prod(level_dims, axis=1)
    level_offset = np.concatenate(([0], np.cumsum(cells)[:-1]))
    if mask < 0:
        buckets = int(cells.sum())
    cap = float(np.min(level_width[-1])) / (2.0 * (1.0 + LEVEL_MARGIN)) - largest if swept else floor
    # Rows a rebuild fills (every row: a flight starts with all alive) are left as they were: zeroing and touching
    # them took 1.8-2.7 ms a plan at 96 000 rows, against 0.1-0.2.
    b = buffers
    state = ListState(
        motion=b.empty('motion', (n, 8)), last_hit=b.empty('last hit', n),
        collisions=b.zeros('collisions', n, np.int64),
        sphere=b.empty('sphere', (n, 4)), cell_key=b.empty('cell key', n, np.int64),
        next_in_cell=b.empty('next in cell', n, np.int32), prev_in_cell=b.empty('prev in cell', n, np.int32),
        head=b.empty('head', buckets, np.int32), bucket_mask=mask,
        level_width=level_width, level_dims=level_dims.astype(np.int64), level_offset=level_offset.astype(np.int64),
        level_reach=np.zeros(levels), swept=swept, shell_floor=floor, shell_cap=max(cap, floor),
        neighbours=b.empty('neighbours', (n, capacity), np.int32),
        neighbour_count=b.zeros('neighbour count', n, np.int32), overflowed=np.zeros(1, np.bool_),
        event_time=b.empty('event time', n), event_kind=b.empty('event kind', n, np.int8),
        event_partner=b.empty('event partner', n, np.int32),
        event_partner_collisions=b.empty('event partner collisions', n, np.int64), calendar=new_calendar(n, b),
        order=b.empty('order', n, np.int64), key_end=b.empty('key end', levels * buckets + 1, np.int32),
        row_level=b.empty('row level', n, np.int8), reach_before=b.empty('reach before', n),
        found=b.empty('found', n, np.int64),
        radius=b.empty('radius', n), mass=b.empty('mass', n), alive=b.empty('alive', n, np.bool_))
    key = b.empty('sort key', n, np.int64)
    if levels == 1:
        bucket_keys(key, pos, grid, mask)
    else:
        sphere_keys(key, pos, vel, radius, duration, grid.low, state.level_width, state.level_dims,
                    state.level_offset, swept, state.shell_floor, state.shell_cap, buckets, mask)
    order_by_key(key, state.key_end, state.order)
    return grid, state


@kernel
def fastest_speed(vel: np.ndarray, alive: np.ndarray) -> float:
    """[m/s] the largest speed of the alive particles (0 if none), in one pass without copies."""
    fastest2 = 0.0
    for i in range(vel.shape[0]):
        if alive[i]:
            fastest2 = max(fastest2, vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2])
    return math.sqrt(fastest2)


@parallel_kernel
def gather_lists(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray, alive: np.ndarray,
                  last_hit: np.ndarray, state: ListState) -> None:
    """Copy the caller's rows into the engine's, in engine order (on a rebuild: between calls the engine's
    positions may lie up to a shell outside a periodic box, where the caller's are wrapped)."""
    # One name a line: numba 0.68's parallel loops lose the writes through arrays unpacked from a tuple in one
    # assignment (``a, b = state.a, state.b``).
    motion = state.motion
    order = state.order
    engine_last_hit = state.last_hit
    engine_radius = state.radius
    engine_mass = state.mass
    engine_alive = state.alive
    for r in prange(order.shape[0]):
        i = order[r]
        for axis in range(3):
            motion[r, axis] = pos[i, axis]
            motion[r, 4 + axis] = vel[i, axis]
        motion[r, 7] = radius[i]
        engine_last_hit[r] = last_hit[i]
        engine_radius[r] = radius[i]
        engine_mass[r] = mass[i]
        engine_alive[r] = alive[i]


@kernel
def scatter_lists(state: ListState, box: Box, pos: np.ndarray, vel: np.ndarray, alive: np.ndarray,
                   last_hit: np.ndarray, speed_limit: float) -> int:
    """Copy what a call changed (positions, wrapped into a periodic box; velocities; removals; collision times)
    back into the caller's rows; returns the first caller row left alive and ``unfit``, -1 if none (the World's
    check of the flight, in the pass that copies the rows)."""
    motion = state.motion
    limit2 = speed_limit * speed_limit
    first = -1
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
        last_hit[i] = state.last_hit[r]
        if state.alive[r]:
            first = first_unfit_row(first, pos, vel, i, limit2)
    return first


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
def listed_row(entry: int) -> int:
    """The row a list entry names. Masked to its bits, so that the compiler knows it is not negative and leaves out
    numba's wrap-around of a negative index at each use (bench.counts: 5 339 -> 5 089 instructions a collision)."""
    return (entry >> IMAGE_BITS) & ROW_MASK


@helper
def _cell_along(c: int, step: int, cells: int, periodic: bool) -> tuple[int, int, bool]:
    """(cell c + step on one axis, which image of what it holds lies at that step: -1 past the low end of a periodic
    axis, 1 past the high end, else 0, whether to scan it): the cell engine's ``neighbour_along``, but on a periodic
    axis of 1 or 2 cells each cell once (a list must not name a partner twice)."""
    if periodic and (cells == 1 and step != 0 or cells == 2 and step < 0):
        return c, 0, False
    o, _, inside = neighbour_along(c, step, cells, 0.0, periodic)
    return o, (-1 if c + step < 0 else 1 if c + step >= cells else 0), inside


@helper
def list_if_overlapping(i: int, j: int, found: int, neighbours: np.ndarray, sphere: np.ndarray, cell_key: np.ndarray,
                        mask: int, first_cell: int, last_cell: int, x: float, y: float, z: float, own_radius: float,
                        code: int, nearest_each: bool, length_x: float, length_y: float, length_z: float) -> int:
    """Write row j (not i) into row i's list at ``found`` (while it fits) where j is a particle in the cells
    first_cell..last_cell whose sphere overlaps i's of ``own_radius`` at (x, y, z): the image of i's centre that the
    cells' image ``code`` names, or, where ``nearest_each`` (a periodic axis of under 3 cells), i's centre and the
    nearest image of j (a bucket shared by cells holds others too); returns how many are found with j."""
    if mask < 0 or first_cell <= cell_key[j] <= last_cell:
        rx, ry, rz = sphere[j, 0] - x, sphere[j, 1] - y, sphere[j, 2] - z
        if nearest_each:
            rx, sx = _nearest(rx, length_x, True)
            ry, sy = _nearest(ry, length_y, True)
            rz, sz = _nearest(rz, length_z, True)
            code = 9 * (sx + 1) + 3 * (sy + 1) + sz + 1
        reach = (own_radius + sphere[j, 3]) * (1.0 + REACH_MARGIN)
        if rx * rx + ry * ry + rz * rz < reach * reach:
            if found < neighbours.shape[1]:
                neighbours[i, found] = j << IMAGE_BITS | code
            found += 1
    hold(neighbours, sphere, cell_key, cell_key)  # as in lone_event
    return found


@helper
def scan_steps(x: float, reach: float, low: float, width: float, cells: int, home: int,
               periodic: bool) -> tuple[int, int]:
    """(first, last) step from cell ``home`` on one axis to the cells within ``reach`` of x: those that can hold a
    sphere overlapping the one at x (-1, 1 in a periodic box, where reach is under a cell width)."""
    if periodic:
        return -1, 1
    return cell_along_axis(x - reach, low, width, cells) - home, cell_along_axis(x + reach, low, width, cells) - home


@helper
def face_gaps(x: float, low: float, width: float, home: int) -> tuple[float, float]:
    """[m] (how far x lies above the low face of its cell ``home`` on one axis, below its high face)."""
    return x - (low + home * width), low + (home + 1) * width - x


@helper
def step_gap(step: int, gaps: tuple[float, float], width: float) -> float:
    """[m] how far x lies on one axis from the cells ``step`` from its own (``face_gaps``: 0 for its own)."""
    if step > 0:
        return max((step - 1) * width + gaps[1], 0.0)
    if step < 0:
        return max((-step - 1) * width + gaps[0], 0.0)
    return 0.0


@helper
def sphere_lead(speed: float, shell: float, floor: float) -> float:
    """[s] how far ahead along its flight a swept sphere's centre lies: the particle starts ``shell - floor`` from
    it (the middle of its flight to the end, or, for a shell held to the cap, as far ahead as stays inside)."""
    return (shell - floor) / speed if speed > 0.0 else 0.0


@parallel_kernel
def sphere_keys(key: np.ndarray, pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, duration: float,
                grid_low: np.ndarray, level_width: np.ndarray, level_dims: np.ndarray, level_offset: np.ndarray,
                swept: bool, shell_floor: float, shell_cap: float, buckets: int, mask: int) -> None:
    """Each row's key for the engine's order: (levels - 1 - its level) * buckets + the bucket of the cell its sphere
    registers in, as ``list_events`` registers it at a rebuild (the settled fountain, 96 000 rows: 1.4 ms on two
    cores, 2.1 on one)."""
    levels = level_dims.shape[0]
    base_width = min(level_width[0, 0], level_width[0, 1], level_width[0, 2])
    for i in prange(key.shape[0]):
        speed = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2)
        shell, own = shell_and_level(speed, duration, radius[i], swept, shell_floor, shell_cap, base_width, levels)
        lead = sphere_lead(speed, shell, shell_floor)
        flat = 0
        for axis in range(3):
            cells = level_dims[own, axis]
            flat = flat * cells + cell_along_axis(pos[i, axis] + vel[i, axis] * lead, grid_low[axis],
                                                  level_width[own, axis], cells)
        key[i] = (levels - 1 - own) * buckets + bucket_of(level_offset[own] + flat, mask)


@helper
def shell_and_level(speed: float, remaining: float, radius: float, swept: bool, floor: float, cap: float,
                    base_width: float, levels: int) -> tuple[float, int]:
    """(shell, level) of a particle registering with ``remaining`` seconds of the call left: swept, a sphere around
    the middle of its straight flight to the end that holds it all (at most ``cap``: see ``sphere_lead``), in the
    lowest level whose cells it fits; else the fixed ``floor`` on level 0."""
    if not swept:
        return floor, 0
    shell = min(0.5 * speed * remaining * (1.0 + LEVEL_MARGIN) + floor, cap)
    level = 0
    while level < levels - 1 and 2.0 * (radius + shell) * (1.0 + LEVEL_MARGIN) > base_width * (1 << level):
        level += 1
    return shell, level


@helper
def place_sphere(i: int, remaining: float, motion: np.ndarray, sphere: np.ndarray, cell_key: np.ndarray,
                 swept: bool, shell_floor: float, shell_cap: float, level_width: np.ndarray, level_dims: np.ndarray,
                 level_offset: np.ndarray, low: np.ndarray, high: np.ndarray, grid_low: np.ndarray,
                 base_width: float, periodic: bool) -> int:
    """Register row i's bounding sphere (``shell_and_level`` with ``remaining`` seconds of the call left): its centre,
    radius (the particle's, from its motion row, and its shell) and cell key, the position wrapped into a periodic
    box first (arrays, not the ListState: numba's parallel loops do not write through a tuple's arrays); returns its
    level."""
    speed = math.sqrt(motion[i, 4] ** 2 + motion[i, 5] ** 2 + motion[i, 6] ** 2)
    shell, own = shell_and_level(speed, remaining, motion[i, 7], swept, shell_floor, shell_cap, base_width,
                                 level_dims.shape[0])
    sphere[i, 3] = motion[i, 7] + shell
    lead = sphere_lead(speed, shell, shell_floor) if swept else 0.0
    flat = 0
    for axis in range(3):
        x = motion[i, axis]
        if periodic:  # at most a shell outside: one box length brings it back
            if x < low[axis]:
                x += high[axis] - low[axis]
            if x >= high[axis]:
                x -= high[axis] - low[axis]
            motion[i, axis] = x
        x += motion[i, 4 + axis] * lead
        sphere[i, axis] = x
        cells = level_dims[own, axis]
        flat = flat * cells + cell_along_axis(x, grid_low[axis], level_width[own, axis], cells)
    cell_key[i] = level_offset[own] + flat
    hold(low, high, low, high)  # as in lone_event
    return own


@helper
def run_start(key: int, key_end: np.ndarray) -> int:
    """The first of key ``key``'s rows in the sorted order (its run ends at key_end[key])."""
    return key_end[key - 1] if key > 0 else 0


@helper
def in_own_run(i: int, own: int, bucket: int, key_end: np.ndarray, levels: int, buckets: int) -> bool:
    """Whether row i lies in the run of rows of its key (level ``own``, ``bucket``), where ``sphere_keys`` sorts it."""
    key = (levels - 1 - own) * buckets + bucket
    return run_start(key, key_end) <= i < key_end[key]


@helper
def list_overlaps(i: int, first_level: int, first_reach: float, sphere: np.ndarray, cell_key: np.ndarray,
                  key_end: np.ndarray, head: np.ndarray, next_in_cell: np.ndarray, neighbours: np.ndarray, mask: int,
                  level_reach: np.ndarray, level_width: np.ndarray, level_dims: np.ndarray, level_offset: np.ndarray,
                  grid_low: np.ndarray, length: np.ndarray, periodic: bool, in_runs: bool) -> int:
    """Write into row i's list (from its start) every other registered particle (from cell lists that do not hold i
    yet, or in runs the rows before i) whose sphere overlaps i's, from the cells
    of each level from ``first_level`` on within the reach of i's sphere and the largest on that level
    (``level_reach``; ``first_reach`` on the first level), each cell once where a periodic axis has fewer than 3;
    returns how many, which may pass the capacity (the rest is not written). A level where no one registered yet
    is left out: on a rebuild, in rows coarsest first (``key_end``), those are the levels below i's, the costly wide
    scans. ``in_runs`` (a rebuild, where every row is alive and the rows before i are registered, in their key's
    run) reads them in runs of the sorted rows: outside periodic boxes, the cells of a row of cells along z at once
    (their keys follow each other unless their buckets wrap around), the settled fountain's rebuild 0.77x the time
    of walking the lists of each cell."""
    levels, buckets = level_dims.shape[0], head.shape[0]
    # In locals, i's sphere and the box stay in registers through the scan; read from their arrays, they were read
    # again at every candidate (the list's stores might alias them): 5 724 -> 5 339 instructions a collision
    # (bench.counts, N = 4 000, packing 0.45).
    centre_x, centre_y, centre_z, own_radius = sphere[i, 0], sphere[i, 1], sphere[i, 2], sphere[i, 3]
    length_x, length_y, length_z = length[0], length[1], length[2]
    found = 0
    for lv in range(first_level, levels):
        largest = first_reach if lv == first_level else level_reach[lv]
        if largest == 0.0:
            continue
        scan_reach = (own_radius + largest) * (1.0 + REACH_MARGIN)
        dims_x, dims_y, dims_z = level_dims[lv, 0], level_dims[lv, 1], level_dims[lv, 2]
        # A cell's image of its partners follows from the cell (a step past an end of a periodic axis), so a
        # candidate costs no nearest-image test (but where an axis has under 3 cells, whose cells hold more than one
        # image that can overlap): with the loops of runs and of cell lists apart, 5 115 -> 4 723 instructions a
        # collision (bench.counts, N = 4 000, packing 0.45).
        nearest_each = periodic and min(dims_x, dims_y, dims_z) < 3
        home_x = cell_along_axis(centre_x, grid_low[0], level_width[lv, 0], dims_x)
        home_y = cell_along_axis(centre_y, grid_low[1], level_width[lv, 1], dims_y)
        home_z = cell_along_axis(centre_z, grid_low[2], level_width[lv, 2], dims_z)
        first_x, last_x = scan_steps(centre_x, scan_reach, grid_low[0], level_width[lv, 0], dims_x, home_x,
                                     periodic)
        first_y, last_y = scan_steps(centre_y, scan_reach, grid_low[1], level_width[lv, 1], dims_y, home_y,
                                     periodic)
        first_z, last_z = scan_steps(centre_z, scan_reach, grid_low[2], level_width[lv, 2], dims_z, home_z,
                                     periodic)
        # Cells farther from the centre than the reach hold no partner: a column of cells along z is skipped, or
        # cut to its cells within reach (no cut where a cell holds more than one image): a scan then reads 18 to 21
        # of the 27 cells around a sphere (cells 1.5 to 1 reach wide), 4 572 -> 4 237 instructions a collision
        # (bench.counts, N = 4 000, packing 0.45).
        reach2 = scan_reach * scan_reach
        no_cut = (-math.inf, -math.inf)
        gaps_x = no_cut if nearest_each else face_gaps(centre_x, grid_low[0], level_width[lv, 0], home_x)
        gaps_y = no_cut if nearest_each else face_gaps(centre_y, grid_low[1], level_width[lv, 1], home_y)
        gaps_z = no_cut if nearest_each else face_gaps(centre_z, grid_low[2], level_width[lv, 2], home_z)
        for dx in range(first_x, last_x + 1):
            cx, image_x, inside = _cell_along(home_x, dx, dims_x, periodic)
            if not inside:
                continue
            gap_x = step_gap(dx, gaps_x, level_width[lv, 0])
            for dy in range(first_y, last_y + 1):
                cy, image_y, inside = _cell_along(home_y, dy, dims_y, periodic)
                if not inside:
                    continue
                gap_y = step_gap(dy, gaps_y, level_width[lv, 1])
                rest = reach2 - gap_x * gap_x - gap_y * gap_y
                if rest <= 0.0:
                    continue
                low_z, high_z = first_z, last_z
                while low_z < 0 and step_gap(low_z, gaps_z, level_width[lv, 2]) ** 2 >= rest:
                    low_z += 1
                while high_z > 0 and step_gap(high_z, gaps_z, level_width[lv, 2]) ** 2 >= rest:
                    high_z -= 1
                row_of_cells = level_offset[lv] + (cx * dims_y + cy) * dims_z
                first_cell = row_of_cells + home_z + low_z
                last_cell = row_of_cells + home_z + high_z
                at_once = (in_runs and not periodic and
                           (mask < 0 or bucket_of(first_cell, mask) <= bucket_of(last_cell, mask)))
                for dz in range(low_z, low_z + 1 if at_once else high_z + 1):
                    cz, image_z, inside = _cell_along(home_z, dz, dims_z, periodic)
                    if not inside:
                        continue
                    if not at_once:
                        first_cell = last_cell = row_of_cells + cz
                    if nearest_each:
                        image_x = image_y = image_z = 0
                    # i's centre seen from the cells' partners: j's image is its centre plus the shift of the code.
                    x = centre_x - image_x * length_x
                    y = centre_y - image_y * length_y
                    z = centre_z - image_z * length_z
                    code = 9 * (image_x + 1) + 3 * (image_y + 1) + image_z + 1
                    if in_runs:  # the rows of the keys from the first cell's to the last's, from below i down
                        key = (levels - 1 - lv) * buckets
                        j = min(key_end[key + bucket_of(last_cell, mask)] - 1, i - 1)  # i - 1: an int64 in a prange too
                        key += bucket_of(first_cell, mask)
                        stop = run_start(key, key_end)
                        while j >= stop:
                            found = list_if_overlapping(i, j, found, neighbours, sphere, cell_key, mask, first_cell,
                                                        last_cell, x, y, z, own_radius, code, nearest_each, length_x,
                                                        length_y, length_z)
                            j -= 1
                    else:
                        j = head[bucket_of(first_cell, mask)]
                        while j >= 0:
                            found = list_if_overlapping(i, j, found, neighbours, sphere, cell_key, mask, first_cell,
                                                        last_cell, x, y, z, own_radius, code, nearest_each, length_x,
                                                        length_y, length_z)
                            j = next_in_cell[j]
    hold(head, key_end, next_in_cell, cell_key)  # as in lone_event
    hold(neighbours, level_reach, sphere, sphere)
    return found


@helper
def entry_in_partner_list(i: int, entry: int) -> int:
    """Row i as it stands in the list of the partner that ``entry`` of i's list names: the opposite image."""
    return i << IMAGE_BITS | (26 - (entry & IMAGE_MASK))


@helper
def add_to_partners(i: int, found: int, neighbours: np.ndarray, neighbour_count: np.ndarray) -> bool:
    """Add i to the lists of the ``found`` partners its list starts with (the image seen from them, the opposite
    code); False where one of those lists is full."""
    capacity = neighbours.shape[1]
    for k in range(found):
        j = listed_row(neighbours[i, k])
        if neighbour_count[j] == capacity:
            return False
        neighbours[j, neighbour_count[j]] = entry_in_partner_list(i, neighbours[i, k])
        neighbour_count[j] += 1
    return True


@helper
def lone_event(i: int, t: float, motion: np.ndarray, sphere: np.ndarray, bounds_mode: int, low: np.ndarray,
               high: np.ndarray, collide_obstacle: bool, obstacle_c: np.ndarray,
               obstacle_r: float) -> tuple[float, int, int]:
    """Row i's earliest event at time t that involves no other particle: leaving its sphere, a wall or a face of
    the box, the obstacle (time, kind, the wall's axis or -1); its radius from its motion row, as its shell."""
    best, kind, other = NEVER, EVENT_NONE, -1
    # Leaving the sphere: |d + v s| = shell with |d| <= shell, by the cancellation-free root.
    rx = motion[i, 0] - sphere[i, 0]  # both move by a box length together, at a registration only
    ry = motion[i, 1] - sphere[i, 1]
    rz = motion[i, 2] - sphere[i, 2]
    vv = motion[i, 4] * motion[i, 4] + motion[i, 5] * motion[i, 5] + motion[i, 6] * motion[i, 6]
    if vv > 0.0:
        b = rx * motion[i, 4] + ry * motion[i, 5] + rz * motion[i, 6]
        shell = sphere[i, 3] - motion[i, 7]  # from the lines read anyway (D1 misses 86 -> 84 a collision, 32 000)
        c = min(rx * rx + ry * ry + rz * rz - shell * shell, 0.0)
        root = math.sqrt(b * b - vv * c)
        dt = -c / (b + root) if b > 0.0 else (root - b) / vv
        best, kind = t + dt, EVENT_EXIT
    if bounds_mode == BOUNDS_REFLECT or bounds_mode == BOUNDS_REMOVE:
        for axis in range(3):
            if bounds_mode == BOUNDS_REFLECT:
                dt = wall_time(motion[i, axis], motion[i, 4 + axis], motion[i, 7], low[axis], high[axis])
            else:
                dt = face_time(motion[i, axis], motion[i, 4 + axis], low[axis], high[axis])
            if t + dt < best:
                best, other = t + dt, axis
                kind = EVENT_WALL if bounds_mode == BOUNDS_REFLECT else EVENT_REMOVE
    if collide_obstacle:
        dt = time_of_impact(motion[i, 0] - obstacle_c[0], motion[i, 1] - obstacle_c[1], motion[i, 2] - obstacle_c[2],
                            motion[i, 4], motion[i, 5], motion[i, 6], obstacle_r + motion[i, 7])
        if t + dt < best:
            best, kind = t + dt, EVENT_OBSTACLE
    hold(motion, sphere, motion, sphere)  # every array used on the one exit: no reference counts per call (13 calls a
    hold(low, high, obstacle_c, obstacle_c)  # prediction without: 2.2 % of the gas' instructions at packing 0.45)
    return best, kind, other


@helper
def link_in_runs(i: int, own: int, bucket: int, key_end: np.ndarray, levels: int, next_in_cell: np.ndarray,
                 prev_in_cell: np.ndarray, head: np.ndarray) -> None:
    """Row i's links in its bucket's list as the sequential registration leaves them, from the runs alone (every
    row in its key's run): it pushes rows in row order, so a bucket's list runs down its rows on every level."""
    buckets = head.shape[0]
    prefix = levels - 1 - own
    key = prefix * buckets + bucket
    below, above = -1, -1
    if i > run_start(key, key_end):
        below = i - 1
    else:
        for lower in range(prefix - 1, -1, -1):
            k = lower * buckets + bucket
            if key_end[k] > run_start(k, key_end):
                below = key_end[k] - 1
                break
    if i < key_end[key] - 1:
        above = i + 1
    else:
        for higher in range(prefix + 1, levels):
            k = higher * buckets + bucket
            if key_end[k] > run_start(k, key_end):
                above = run_start(k, key_end)
                break
    next_in_cell[i] = below
    prev_in_cell[i] = above
    if above < 0:
        head[bucket] = i


@helper
def interleaved_row(r: int, share: int, threads: int) -> int:
    """The row that iteration r of a parallel loop over ``share * threads`` iterations takes, so that the block of
    ``share`` iterations each thread runs holds every threads-th row (rows past the last are skipped)."""
    return (r % share) * threads + r // share


@parallel_kernel
def register_all(motion: np.ndarray, state: ListState, grid_low: np.ndarray, box: Box, contacts: Contacts,
                 duration: float, threads: int) -> bool:
    """A rebuild's registration on all cores, the lists as the sequential one (``list_events``) leaves them, entry
    for entry: every row's sphere and links; then each row lists its partners in the rows before it, as it would
    when registering (on its own level with the largest sphere there so far), writing only its own list; then the
    rows join their partners' lists in row order; last, every row's ``lone_event``, the first prediction
    ``list_events`` then leaves to it. False where a row is not alive or out of its key's run, or a list would
    outgrow its capacity: nothing is kept, the sequential registration runs. ``threads``: how many threads the
    scan's rows are dealt out to (any count gives the same lists; the pool's own count balances them)."""
    n = motion.shape[0]
    # One name a line, as in gather_lists.
    alive = state.alive
    sphere = state.sphere
    cell_key = state.cell_key
    key_end = state.key_end
    head = state.head
    next_in_cell = state.next_in_cell
    prev_in_cell = state.prev_in_cell
    neighbours = state.neighbours
    neighbour_count = state.neighbour_count
    level_width = state.level_width
    level_dims = state.level_dims
    level_offset = state.level_offset
    level_reach = state.level_reach
    event_time = state.event_time
    event_kind = state.event_kind
    event_partner = state.event_partner
    event_partner_collisions = state.event_partner_collisions
    mask = state.bucket_mask
    swept = state.swept
    shell_floor = state.shell_floor
    shell_cap = state.shell_cap
    levels = level_dims.shape[0]
    buckets = head.shape[0]
    base_width = min(level_width[0, 0], level_width[0, 1], level_width[0, 2])
    mode = box.mode
    low = box.low
    high = box.high
    obstacle_c = contacts.center
    obstacle_r = contacts.radius
    collide_obstacle = contacts.obstacle
    periodic = mode == BOUNDS_WRAP
    row_level = state.row_level  # from the plan's buffers: fresh pages cost a rebuild about 2 ms at 96 000 rows
    reach_before = state.reach_before
    found = state.found
    misplaced = 0
    for i in prange(n):
        motion[i, 3] = 0.0
        if alive[i]:
            own = place_sphere(i, duration, motion, sphere, cell_key, swept, shell_floor, shell_cap, level_width,
                               level_dims, level_offset, low, high, grid_low, base_width, periodic)
            row_level[i] = own
            misplaced += 0 if in_own_run(i, own, bucket_of(cell_key[i], mask), key_end, levels, buckets) else 1
        else:
            misplaced += 1
    if misplaced > 0:
        return False
    level_reach[:] = 0.0
    for i in range(n):
        level_reach[row_level[i]] = max(level_reach[row_level[i]], sphere[i, 3])
        reach_before[i] = level_reach[row_level[i]]
    head[:] = -1
    for i in prange(n):
        link_in_runs(i, row_level[i], bucket_of(cell_key[i], mask), key_end, levels, next_in_cell, prev_in_cell, head)
    length = high - low
    # The rows' scans cost unlike amounts (a row of the finest level, last in the order, scans every level above
    # it), so each thread takes every threads-th row (``interleaved_row``) rather than a block of rows: the
    # settled fountain's scan 12.0 against 14.2 ms on two threads, whose halves took 8.5 and 13.9 ms apart; its
    # registrations 0.78x and frames 0.81x (medians of five pairs of processes, alternating; the same events).
    # ``threads`` comes from the caller: numba's get_num_threads inside a kernel is a pointer that bars caching.
    share = -(-n // threads)
    for r in prange(share * threads):
        i = interleaved_row(r, share, threads)
        if i < n:
            found[i] = list_overlaps(i, row_level[i], reach_before[i], sphere, cell_key, key_end, head, next_in_cell,
                                     neighbours, mask, level_reach, level_width, level_dims, level_offset, grid_low,
                                     length, periodic, True)
    capacity = neighbours.shape[1]
    for i in range(n):
        if found[i] > capacity:
            return False
        neighbour_count[i] = found[i]
        if not add_to_partners(i, found[i], neighbours, neighbour_count):
            return False
    for i in prange(n):
        event_time[i], event_kind[i], event_partner[i] = lone_event(i, 0.0, motion, sphere, mode, low, high,
                                                                    collide_obstacle, obstacle_c, obstacle_r)
        event_partner_collisions[i] = 0
    return True


@kernel
def list_events(duration: float, rebuild: bool, registered: bool, contacts: Contacts, box: Box, grid: Grid,
                state: ListState, budget: int, counters: np.ndarray, pair_log: np.ndarray) -> float:
    """Process events in time order until ``duration``, the budget or a full list; returns the time flown.

    With ``rebuild``, first register every particle (centre, cell, lists; ``registered``: ``register_all`` did)
    and predict it from scratch. Moves the state's rows (``gather_lists`` fills them); clears ``alive`` on removal.
    """
    motion, mass, alive = state.motion, state.mass, state.alive
    last_hit = state.last_hit
    n = motion.shape[0]
    bounds_mode, low, high = box.mode, box.low, box.high
    collide_pairs, collide_obstacle = contacts.pairs, contacts.obstacle
    obstacle_c, obstacle_r = contacts.center, contacts.radius
    restitution, elastic_below, contact_time = contacts.restitution, contacts.elastic_below, contacts.contact_time
    grid_low = grid.low
    level_width, level_dims, level_offset = state.level_width, state.level_dims, state.level_offset
    level_reach = state.level_reach
    levels = level_dims.shape[0]
    swept, shell_floor, shell_cap = state.swept, state.shell_floor, state.shell_cap
    base_width = min(level_width[0, 0], level_width[0, 1], level_width[0, 2])
    collisions, sphere, cell_key = state.collisions, state.sphere, state.cell_key
    next_in_cell, prev_in_cell, head, mask = state.next_in_cell, state.prev_in_cell, state.head, state.bucket_mask
    neighbours, neighbour_count = state.neighbours, state.neighbour_count
    capacity = neighbours.shape[1]
    event_time, event_kind, event_partner = state.event_time, state.event_kind, state.event_partner
    event_partner_collisions = state.event_partner_collisions
    heap, queue_rows, first_in_bin = state.calendar.heap, state.calendar.rows, state.calendar.first
    current_bin, heap_size, in_bins, offset, bin_width = calendar_counters(state.calendar)
    periodic = bounds_mode == BOUNDS_WRAP
    length = high - low
    image_shift = image_shifts(length, periodic)  # [m] the shift of each image code
    queue = np.empty(max(n, 2), np.int64)
    queued = 0
    registering = 0  # queue[:registering] register before they are predicted
    half_lists = rebuild and collide_pairs  # a rebuild times each listed pair once, after every other event
    in_runs = rebuild  # a rebuild reads the registered rows of cells in runs of rows (``key_end``)
    key_end, buckets = state.key_end, head.shape[0]
    state.overflowed[0] = False
    if rebuild:
        if not registered:  # else register_all did all but the pair predictions (``pair_events_by_list_halves``)
            head[:] = -1
            level_reach[:] = 0.0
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
            i = queue[q] & NON_NEGATIVE  # masked: no wrap-around of a negative index at each use
            if not alive[i]:
                in_runs = False  # the runs from here on would hold a row that is not registered
                continue
            own = place_sphere(i, duration - t, motion, sphere, cell_key, swept, shell_floor, shell_cap, level_width,
                               level_dims, level_offset, low, high, grid_low, base_width, periodic)
            level_reach[own] = max(level_reach[own], sphere[i, 3])
            b = bucket_of(cell_key[i], mask)
            if in_runs and not in_own_run(i, own, b, key_end, levels, buckets):
                in_runs = False  # not in its key's run, where sphere_keys puts it: the cell lists from here on
            found = list_overlaps(i, 0, level_reach[0], sphere, cell_key, key_end, head, next_in_cell, neighbours, mask,
                                  level_reach, level_width, level_dims, level_offset, grid_low, length, periodic,
                                  in_runs)
            next_in_cell[i] = head[b]  # linked after its scan, which then never meets i
            prev_in_cell[i] = -1
            if head[b] >= 0:
                prev_in_cell[head[b]] = i
            head[b] = i
            full = full or found > capacity  # the call stops after this scan; its lists are not kept
            if not full:
                full = not add_to_partners(i, found, neighbours, neighbour_count)
                neighbour_count[i] = found
            if full:
                break
        if full:
            state.overflowed[0] = True
            flown = t
            break
        registering = 0
        in_runs = False
        # -- predict the queued particles at time t and put them in their place in the calendar ----------------
        for q in range(queued):
            i = queue[q] & NON_NEGATIVE
            best = NEVER
            kind = EVENT_NONE
            other = -1
            other_collisions = 0
            if alive[i]:
                best, kind, other = lone_event(i, t, motion, sphere, bounds_mode, low, high, collide_obstacle,
                                               obstacle_c, obstacle_r)
                if collide_pairs and not half_lists:
                    for k in range(neighbour_count[i]):
                        j = listed_row(neighbours[i, k])
                        code = neighbours[i, k] & IMAGE_MASK
                        lag = t - motion[j, 3]
                        rx = motion[j, 0] + motion[j, 4] * lag
                        ry = motion[j, 1] + motion[j, 5] * lag
                        rz = motion[j, 2] + motion[j, 6] * lag
                        if code != SAME_IMAGE:  # across a periodic box's face (4 723 -> 4 678 a collision)
                            rx += image_shift[code, 0]
                            ry += image_shift[code, 1]
                            rz += image_shift[code, 2]
                        rx -= motion[i, 0]
                        ry -= motion[i, 1]
                        rz -= motion[i, 2]
                        vx = motion[j, 4] - motion[i, 4]
                        vy = motion[j, 5] - motion[i, 5]
                        vz = motion[j, 6] - motion[i, 6]
                        b = rx * vx + ry * vy + rz * vz
                        sigma = motion[i, 7] + motion[j, 7]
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
                heap_size, in_bins = move(heap, queue_rows, first_in_bin, event_time, i, current_bin, heap_size,
                                          in_bins, offset, bin_width)
        queued = 0
        if rebuild:
            rebuild = False
            if half_lists:
                half_lists = False
                pair_events_by_list_halves(state, image_shift)
            current_bin, heap_size, in_bins, offset, bin_width = fill_calendar(state.calendar, event_time)
        # -- the next event -----------------------------------------------------------------------------------
        i, current_bin, heap_size, in_bins, bin_width = earliest(heap, queue_rows, first_in_bin, event_time,
                                                                 current_bin, heap_size, in_bins, offset, bin_width)
        if i < 0:
            break
        i &= NON_NEGATIVE
        t = event_time[i]
        if t >= duration:
            break
        if events >= budget:
            counters[BUDGET_HITS] += 1
            flown = t
            break
        events += 1
        kind = event_kind[i]
        # Start loading what comes next while this event works (beyond the caches, memory latency is most of an
        # event's cost): the partners' rows its predictions read, and the rows of the likely next event's particle.
        for k in range(neighbour_count[i]):
            prefetch_row(motion, listed_row(neighbours[i, k]))
        if kind == EVENT_PAIR:
            prefetch_row(neighbours, event_partner[i])
        coming = likely_next(heap, first_in_bin, event_time, current_bin, heap_size)
        if coming >= 0:
            prefetch_row(motion, coming)
            prefetch_row(neighbours, coming)
            prefetch_row(event_partner, coming)
            prefetch_row(event_partner_collisions, coming)
            prefetch_row(queue_rows, coming)
        lag = t - motion[i, 3]
        for axis in range(3):
            motion[i, axis] += motion[i, 4 + axis] * lag
        motion[i, 3] = t
        queue[0] = i
        queued = 1
        if kind == EVENT_PAIR:
            j = event_partner[i] & NON_NEGATIVE  # a particle's row for a pair event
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
                j = listed_row(neighbours[i, k])
                entry = entry_in_partner_list(i, neighbours[i, k])  # a whole entry compared: no masks (bench.counts)
                last = neighbour_count[j] - 1
                for m in range(last + 1):
                    if neighbours[j, m] == entry:
                        neighbours[j, m] = neighbours[j, last]
                        break
                neighbour_count[j] = last
            neighbour_count[i] = 0
            b = bucket_of(cell_key[i], mask)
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
    store_counters(state.calendar, current_bin, heap_size, in_bins, offset + flown, bin_width)
    return flown


@kernel
def pair_events_by_list_halves(state: ListState, image_shift: np.ndarray) -> None:
    """Lower every particle's event to its earliest listed pair collision, each listed pair timed once, from its
    lower row: a rebuild's pair predictions (all at time 0) in half the work of each particle reading its whole
    list (``list_events`` predicts the other events first)."""
    motion, collisions = state.motion, state.collisions
    neighbours, neighbour_count = state.neighbours, state.neighbour_count
    event_time, event_kind, event_partner = state.event_time, state.event_kind, state.event_partner
    event_partner_collisions = state.event_partner_collisions
    for i in range(motion.shape[0]):  # rows that are not alive have empty lists
        for k in range(neighbour_count[i]):
            j = listed_row(neighbours[i, k])
            if j < i:
                continue
            code = neighbours[i, k] & IMAGE_MASK
            rx = motion[j, 0] + image_shift[code, 0] - motion[i, 0]
            ry = motion[j, 1] + image_shift[code, 1] - motion[i, 1]
            rz = motion[j, 2] + image_shift[code, 2] - motion[i, 2]
            vx = motion[j, 4] - motion[i, 4]
            vy = motion[j, 5] - motion[i, 5]
            vz = motion[j, 6] - motion[i, 6]
            b = rx * vx + ry * vy + rz * vz
            sigma = motion[i, 7] + motion[j, 7]
            # Receding, or its time c / (-b + sqrt(disc)) >= c / (-2 b) is no earlier than either event: no root.
            # (Against the sooner one only, exact too, each pair's event would sit with fewer particles, and events
            # of one time, as in a resting pile, would fall due in another order than a scan of whole lists gives.)
            later = max(event_time[i], event_time[j])
            if b >= 0.0 or rx * rx + ry * ry + rz * rz - sigma * sigma >= later * (-2.0 * b):
                continue
            dt = time_of_impact(rx, ry, rz, vx, vy, vz, sigma)
            if dt < event_time[i]:
                event_time[i], event_kind[i], event_partner[i] = dt, EVENT_PAIR, j
                event_partner_collisions[i] = collisions[j]
            if dt < event_time[j]:
                event_time[j], event_kind[j], event_partner[j] = dt, EVENT_PAIR, i
                event_partner_collisions[j] = collisions[i]


@helper
def take_engine_order(order: np.ndarray, engine_radius: np.ndarray, engine_mass: np.ndarray, radius: np.ndarray,
                      mass: np.ndarray) -> None:
    """Make the engine's rows the caller's from now on: radii and masses into the caller's rows in engine order,
    and ``order`` the identity, so that what the call changed goes back there too (``Flight`` sorts the other
    columns)."""
    for r in range(order.shape[0]):
        radius[r] = engine_radius[r]
        mass[r] = engine_mass[r]
        order[r] = r


@helper
def logged_pairs_in_caller_rows(pair_log: np.ndarray, logged: int, counters: np.ndarray, order: np.ndarray) -> None:
    """The pairs logged since ``logged`` named by the caller's rows: an engine logs its own rows (``order`` maps
    them back)."""
    for k in range(logged, min(counters[PP], pair_log.shape[0])):
        pair_log[k, 0] = order[pair_log[k, 0]]
        pair_log[k, 1] = order[pair_log[k, 1]]


@kernel
def list_flight(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray, alive: np.ndarray,
                last_hit: np.ndarray, duration: float, rebuild: bool, registered: bool, contacts: Contacts, box: Box,
                grid: Grid, state: ListState, budget: int, counters: np.ndarray, pair_log: np.ndarray,
                sort_rows: bool, speed_limit: float) -> tuple[float, int]:
    """``list_events`` on the caller's rows (gathered before a rebuild, ``fly_lists``), as ``fast.cell_flight`` runs
    the cell engine: what changed scattered back and checked, logged pairs in the caller's rows."""
    logged = counters[PP]
    flown = list_events(duration, rebuild, registered, contacts, box, grid, state, budget, counters, pair_log)
    if sort_rows:  # the engine's order becomes the caller's
        take_engine_order(state.order, state.radius, state.mass, radius, mass)
    unfit = scatter_lists(state, box, pos, vel, alive, last_hit, speed_limit)
    logged_pairs_in_caller_rows(pair_log, logged, counters, state.order)
    return flown, unfit


LIST_FLIGHT = DirectCall(list_flight)  # called at every part: without numba's typing of its 40 arrays


def fly_lists(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray, alive: np.ndarray,
              last_hit: np.ndarray, duration: float, rebuild: bool, contacts: Contacts, box: Box, grid: Grid,
              state: ListState, budget: int, counters: np.ndarray, pair_log: np.ndarray, sort_rows: bool,
              speed_limit: float) -> tuple[float, int]:
    """One call of the neighbour-list engine on the caller's rows: on a rebuild they are gathered, and from
    PARALLEL_FROM rows registered on all cores (``register_all``), then ``list_flight`` flies them. Below, the
    sequential registration in ``list_events`` leaves the same lists, and register_all's serial build, which
    would only repeat it, is never compiled (a cold start of the small fountain: 76 s with it, 60 without)."""
    registered = False
    if rebuild:
        gather_lists(pos, vel, radius, mass, alive, last_hit, state)
        if state.motion.shape[0] >= PARALLEL_FROM:
            registered = register_all.parallel(state.motion, state, grid.low, box, contacts, duration,
                                               get_num_threads())
    return LIST_FLIGHT(pos, vel, radius, mass, alive, last_hit, duration, rebuild, registered, contacts, box, grid,
                       state, budget, counters, pair_log, sort_rows, speed_limit)
