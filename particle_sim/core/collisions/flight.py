"""Flight for the rest of a part: straight lines, and the collisions and walls the scene names."""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ..jit import DirectCall
from ..params import LISTS_FROM_PACKING, LONGEST_LISTS
from ..state import Particles, first_unfit, fly_straight
from .buffers import Buffers
from .cells import Grid, alive_volume, plan_grid
from .contact import (
    BOUNDS_CODES,
    BOUNDS_NONE,
    BOUNDS_WRAP,
    BUDGET_HITS,
    COUNTER_NAMES,
    EVENTS,
    PP,
    REMOVED,
    Box,
    Contacts,
)
from .discrete import discrete_flight
from .fast_cells import cell_flight, plan_cells
from .fast_lists import FIRST_CAPACITY, fly_lists, plan_lists
from .reference import reference_flight

if TYPE_CHECKING:
    from ..scene import Scene


class Neighbours(NamedTuple):
    """One way for the fast engine to find partners, as the few functions ``Flight`` calls (the shape of JAX-MD's
    ``NeighborListFns``): ``plan`` a grid and a fresh state for the particles, ``fly`` one call on the caller's
    rows (in place, or gathering them on a rebuild and scattering them after, into the engine's order when asked;
    checking them: the time flown and the first unfit row), ``overflowed``: whether a call stopped because a list
    was full; ``in_place``: whether it flies the caller's rows themselves (a sort then moves every column before
    the call) or copies of them in rows of its own (the sort moves the columns it does not carry)."""

    name: str  # 'cells', 'lists' or 'swept', as the scene's neighbours key names them
    plan: Callable[..., tuple[Grid, Any]]  # (pos, vel, alive, radius, box, list slots, duration, buffers)
    fly: Callable[..., tuple[float, int]]
    overflowed: Callable[[Any], bool]
    in_place: bool


CELLS = Neighbours('cells', lambda pos, vel, alive, radius, box, slots, duration, buffers:
                   plan_cells(pos, alive, radius, box, buffers), DirectCall(cell_flight), lambda state: False, True)
LISTS = Neighbours('lists', plan_lists, fly_lists, lambda state: bool(state.overflowed[0]), False)
SWEPT = Neighbours('swept', partial(plan_lists, swept=True), fly_lists, LISTS.overflowed, False)
BY_NAME = {neighbours.name: neighbours for neighbours in (CELLS, LISTS, SWEPT)}


class Flown(NamedTuple):
    """What a flight did: the time flown, which rows are still alive, how many it removed, and the first alive
    row with a non-finite position or velocity or a speed above the limit (-1: none)."""

    time: float
    alive: np.ndarray
    removed: int
    unfit: int


class Planned(NamedTuple):
    """What the fast engine carries between calls: the method, its grid and its state (CellState or ListState)."""

    neighbours: Neighbours
    grid: Grid
    state: Any


# Events per engine call when a flight has a deadline: about 0.1 s of the slowest events here, and the
# gather and scatter of 100 000 particles around each call (about 1 ms) stay under 1 % of it. Near the deadline
# a call gets only the events that fit in the time left at the last call's pace, MIN_DEADLINE_EVENTS at least:
# a whole last chunk overran it by up to 0.2 s (a fuzzed frame of 0.501 s against the 0.5 s guaranteed).
DEADLINE_EVENTS = 100_000
MIN_DEADLINE_EVENTS = 2_000
# From this many particles a plan of the fast engine leaves the caller's rows in the engine's order, sorted by
# cell (the lists write them back there and ``Particles.sort_for_flight`` moves the rest; for the cells, which fly
# the caller's rows in place, it moves them all before the call): the next gather and
# scatter, and the kicks between flights, then read rows in the order of space (the settled 96 000 fountain,
# alternating with rows in birth order: frames 0.85-0.88x, the field's kicks 0.67-0.78x, flights 0.85-0.90x; the
# same state bit for bit, particle by particle; settled at 10 000 / 20 000 alive, with the parallel kernels
# from 5 000 rows: 0.92x / 0.95x, at 5 000 no change). Row order is not part of a World's contract (ids are);
# pairs logged before a sort name the rows of then. PARTICLE_SIM_SORT_FROM changes it, a Flight's sort_from
# its own.
SORT_FROM = int(os.environ.get('PARTICLE_SIM_SORT_FROM', 10_000))


class Flight:
    """Moves particles for a duration with the scene's engine; holds the fast engine's carried state."""

    def __init__(self, scene: Scene) -> None:
        self.has_collisions = scene.has('effects.collisions')
        self.has_bounds = scene.has('effects.bounds')
        obstacle = scene.obstacle()
        if self.has_collisions:
            self.engine = scene.get('effects.collisions.engine')
            self.collide_pairs = scene.get('effects.collisions.particles')
            self.collide_obstacle = obstacle is not None and scene.get('effects.collisions.obstacle')
            self.neighbours = scene.get('effects.collisions.neighbours')
            self.kicked = scene.has('effects.gravity') or scene.has('effects.field')  # velocities change every part
        else:
            self.engine = 'fast'
            self.collide_pairs = self.collide_obstacle = False
            self.neighbours = 'cells'
            self.kicked = False
        self.list_capacity = FIRST_CAPACITY  # grows by half when a neighbour list outgrows it
        self.lists_outgrown = False  # a list needed more than LONGEST_LISTS slots: cells from then on
        self.obstacle_c: np.ndarray
        self.obstacle_r: float
        self.obstacle_c, self.obstacle_r = obstacle if obstacle is not None else (np.zeros(3), 0.0)
        if self.has_bounds:
            self.mode = BOUNDS_CODES[scene.get('effects.bounds.mode')]
            self.low = np.array(scene.get('effects.bounds.min'))
            self.high = np.array(scene.get('effects.bounds.max'))
        else:
            self.mode, self.low, self.high = BOUNDS_NONE, np.zeros(3), np.zeros(3)
        self.box = Box(mode=self.mode, low=self.low, high=self.high)
        self.timing_key = ('time.collisions' if self.has_collisions else
                           'time.bounds' if self.has_bounds else None)
        self.counters = np.zeros(len(COUNTER_NAMES), np.int64)
        self.pair_log = np.zeros((0, 2), np.int64)  # rows of particle indices, filled while there is room
        self.planned: Planned | None = None  # the fast engine's, carried between calls; None: plan again
        self.buffers = Buffers()  # the plans' arrays, the same memory from one plan to the next
        self.sort_from = SORT_FROM  # rows sorted at a plan from this many particles on
        self.configure(scene)

    def configure(self, scene: Scene) -> None:
        """Take the runtime values (restitution, budget, ...) from the scene."""
        if self.has_collisions:
            self.restitution = scene.get('effects.collisions.restitution')
            self.elastic_below = scene.get('effects.collisions.elastic_below')
            self.contact_time = scene.get('effects.collisions.contact_time')
            self.budget = scene.get('effects.collisions.max_events_per_frame')
            self.discrete_ticks = scene.get('effects.collisions.discrete_ticks')
        else:
            self.restitution, self.elastic_below, self.budget, self.discrete_ticks = 1.0, 0.0, 10**12, 1
            self.contact_time = 0.0
        self.contacts = Contacts(pairs=bool(self.collide_pairs), obstacle=bool(self.collide_obstacle),
                                 center=self.obstacle_c, radius=float(self.obstacle_r),
                                 restitution=float(self.restitution), elastic_below=float(self.elastic_below),
                                 contact_time=float(self.contact_time))

    @property
    def interacts(self) -> bool:
        """Whether anything but straight flight can happen."""
        return self.collide_pairs or self.collide_obstacle or self.mode != BOUNDS_NONE

    def invalidate(self) -> None:
        """Velocities or the population changed outside the engine: predictions must be rebuilt."""
        self.planned = None

    @property
    def neighbours_in_use(self) -> str | None:
        """'cells', 'lists' or 'swept': how the fast engine found partners in its last call (None: not planned)."""
        return self.planned.neighbours.name if self.planned is not None else None

    def fly(self, particles: Particles, duration: float, budget: int, speed_limit: float,
            deadline: float | None = None) -> Flown:
        """Fly particles 0..n-1 for ``duration`` within ``budget`` events and, with the fast engine, until the
        ``deadline`` (a time.perf_counter() value) at most, and find the first row left alive with a non-finite
        position or velocity or a speed above ``speed_limit`` (the engines in the pass that copies their rows
        back, rather than a pass of their own after it: 10-20 us a frame of 5 000 particles)."""
        n = particles.n
        pos, vel = particles.pos[:n], particles.vel[:n]
        alive = np.ones(n, dtype=np.bool_)
        if not self.interacts or n == 0:
            return Flown(duration, alive, 0, fly_straight(pos, vel, duration, speed_limit))
        radius, mass, last_hit = particles.radius[:n], particles.mass[:n], particles.last_hit[:n]
        removed = int(self.counters[REMOVED])
        if self.engine == 'fast':
            flown, unfit = self._fly_fast(particles, alive, duration, budget, deadline, speed_limit)
            removed = int(self.counters[REMOVED]) - removed
            if removed:
                self.invalidate()
            return Flown(flown, alive, removed, unfit)
        if self.engine == 'reference':
            flown = reference_flight(pos, vel, radius, mass, alive, last_hit, duration, self.contacts, self.box,
                                     budget, self.counters, self.pair_log)
        else:
            flown = discrete_flight(pos, vel, radius, mass, alive, last_hit, duration, self.discrete_ticks,
                                    self.contacts, self.box, plan_grid(pos, alive, radius, self.box), self.counters,
                                    self.pair_log)
        last_hit -= flown  # the next flight's clock starts where this one stopped
        rows = np.flatnonzero(alive)
        unfit = first_unfit(pos[rows], vel[rows], speed_limit)
        return Flown(flown, alive, int(self.counters[REMOVED]) - removed, int(rows[unfit]) if unfit >= 0 else -1)

    def _plan(self, pos: np.ndarray, vel: np.ndarray, alive: np.ndarray, radius: np.ndarray,
              duration: float) -> Planned:
        """The fast engine's grid and fresh state, with neighbour lists or cells (``neighbours_for``)."""
        neighbours = BY_NAME[self.neighbours_for(radius, alive)]
        return Planned(neighbours, *neighbours.plan(pos, vel, alive, radius, self.box, self.list_capacity, duration,
                                                    buffers=self.buffers))

    def neighbours_for(self, radius: np.ndarray, alive: np.ndarray) -> str:
        """'lists', 'swept' or 'cells': the scene's choice (swept spheres in a periodic box: lists), or for 'auto':
        lists where particles fill a box to at least LISTS_FROM_PACKING (the collisions benchmark, cells against
        lists at N = 4 000: lists 0.8x at packing 0.25, 0.9-1.0x at 0.30, 1.4x at 0.35, 1.9x at 0.45; kicks do not
        change that: 1.8x at 0.4 under gravity); else swept spheres where kicks change the velocities every part
        outside a periodic box (the settled 96 000-particle fountain: 25 000 events a frame instead of 153 000,
        flights 1.6-1.7x faster; the 1 000-particle fountain 1.2x; 2 000 spheres under gravity in a reflecting box,
        same state: 1.2x faster than cells at packing 0.05, 0.2 and 0.25, as fast at 0.15, 0.8x at 0.10); else
        cells."""
        if self.lists_outgrown:
            return 'cells'
        if self.neighbours == 'swept' and self.mode == BOUNDS_WRAP:
            return 'lists'
        if self.neighbours != 'auto':
            return self.neighbours
        if not self.collide_pairs:
            return 'cells'
        if self.mode != BOUNDS_NONE:
            packing = alive_volume(radius, alive) / float(np.prod(self.high - self.low))
            if packing >= LISTS_FROM_PACKING:
                return 'lists'
        return 'swept' if self.kicked and self.mode != BOUNDS_WRAP else 'cells'

    def _fly_fast(self, particles: Particles, alive: np.ndarray, duration: float, budget: int,
                  deadline: float | None, speed_limit: float) -> tuple[float, int]:
        """Fly with the fast engine, on rows sorted by cell (fast_cells.py's docstring); a neighbour list that
        outgrows its capacity stops a call, which then goes on with 1.5 times the capacity, or with cells from
        there on where that would pass LONGEST_LISTS (particles of very different sizes). With a ``deadline``
        the engine is called for DEADLINE_EVENTS events at a time, fewer as the deadline nears, and flight stops
        at the deadline as it does at the end of the budget, or at a call that left a row unfit. From
        ``sort_from`` particles a plan sorts the rows; (time flown, the first unfit row or -1)."""
        n = particles.n
        pos, vel, radius, mass = particles.pos[:n], particles.vel[:n], particles.radius[:n], particles.mass[:n]
        last_hit = particles.last_hit[:n]
        flown = 0.0
        chunk = DEADLINE_EVENTS
        while True:
            call_budget = min(budget, chunk) if deadline is not None else budget
            called = time.perf_counter()
            rebuild = self.planned is None
            sort_rows = rebuild and n >= self.sort_from
            if self.planned is None:
                self.planned = self._plan(pos, vel, alive, radius, duration - flown)
            neighbours, grid, state = self.planned
            if sort_rows:
                self._sort_rows(particles, state.order, every_column=neighbours.in_place)
            events = self.counters[EVENTS]
            called_flown, unfit = neighbours.fly(pos, vel, radius, mass, alive, last_hit, duration - flown, rebuild,
                                                 self.contacts, self.box, grid, state, call_budget, self.counters,
                                                 self.pair_log, sort_rows, speed_limit)
            flown += called_flown
            if unfit >= 0:
                break
            used = int(self.counters[EVENTS] - events)
            budget -= used
            chunk_ended = flown < duration and used >= call_budget and budget > 0
            now = time.perf_counter()
            if chunk_ended and deadline is not None and now < deadline:
                self.counters[BUDGET_HITS] -= 1  # the end of a chunk, not of the frame's budget
                fitting = (deadline - now) / max(now - called, 1e-9) * used
                chunk = int(min(DEADLINE_EVENTS, max(MIN_DEADLINE_EVENTS, fitting)))
                continue
            if not neighbours.overflowed(state):
                break
            self.list_capacity += self.list_capacity // 2
            self.lists_outgrown = self.list_capacity > LONGEST_LISTS
            self.planned = None
        return flown, unfit

    def _sort_rows(self, particles: Particles, order: np.ndarray, every_column: bool) -> None:
        """Before a call that leaves the rows in ``order`` (the old row of each new one): the columns the engine
        does not carry (``every_column``: all of them) go there now, and the pairs logged so far are renamed to
        the rows they will have."""
        particles.sort_for_flight(order, every_column)
        logged = self.pair_log[:min(int(self.counters[PP]), len(self.pair_log))]
        new_row = np.empty(len(order), np.int64)
        new_row[order] = np.arange(len(order))
        current = logged < len(order)  # rows that left since they were logged name no one now
        logged[current] = new_row[logged[current]]

    def stats(self) -> dict:
        return {name: int(value) for name, value in zip(COUNTER_NAMES, self.counters)}

    @property
    def periodic(self) -> bool:
        return self.mode == BOUNDS_WRAP
