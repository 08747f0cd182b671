"""Flight for the rest of a part: straight lines, and the collisions and walls the scene names."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .cells import Grid, plan_grid
from .contact import BOUNDS_CODES, BOUNDS_NONE, BOUNDS_WRAP, COUNTER_NAMES, PP, Box, Contacts
from .discrete import discrete_flight
from .fast import EventState, fast_flight, gather_rows, plan_events, scatter_rows
from .reference import reference_flight

if TYPE_CHECKING:
    from ..scene import Scene
    from ..state import Particles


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
        else:
            self.engine = 'fast'
            self.collide_pairs = self.collide_obstacle = False
        self.obstacle_c: np.ndarray
        self.obstacle_r: float
        self.obstacle_c, self.obstacle_r = obstacle if obstacle is not None else (np.zeros(3), 0.0)
        if self.has_bounds:
            self.mode = BOUNDS_CODES[scene.get('effects.bounds.mode')]
            self.low = np.array(scene.get('effects.bounds.min'))
            self.high = np.array(scene.get('effects.bounds.max'))
        else:
            self.mode, self.low, self.high = BOUNDS_NONE, np.zeros(3), np.zeros(3)
        self.box = Box(self.mode, self.low, self.high)
        self.timing_key = ('time.collisions' if self.has_collisions else
                           'time.bounds' if self.has_bounds else None)
        self.counters = np.zeros(len(COUNTER_NAMES), np.int64)
        self.pair_log = np.zeros((0, 2), np.int64)  # rows of particle indices, filled while there is room
        self.fast: tuple[Grid, EventState] | None = None  # the fast engine's, carried between calls; None: rebuild
        self.configure(scene)

    def configure(self, scene: Scene) -> None:
        """Take the runtime values (restitution, budget, ...) from the scene."""
        if self.has_collisions:
            self.restitution = scene.get('effects.collisions.restitution')
            self.elastic_below = scene.get('effects.collisions.elastic_below')
            self.budget = scene.get('effects.collisions.max_events_per_frame')
            self.discrete_steps = scene.get('effects.collisions.discrete_steps')
        else:
            self.restitution, self.elastic_below, self.budget, self.discrete_steps = 1.0, 0.0, 10**12, 1
        self.contacts = Contacts(bool(self.collide_pairs), bool(self.collide_obstacle), self.obstacle_c,
                                 float(self.obstacle_r), float(self.restitution), float(self.elastic_below))

    @property
    def interacts(self) -> bool:
        """Whether anything but straight flight can happen."""
        return self.collide_pairs or self.collide_obstacle or self.mode != BOUNDS_NONE

    def invalidate(self) -> None:
        """Velocities or the population changed outside the engine: predictions must be rebuilt."""
        self.fast = None

    def fly(self, particles: Particles, duration: float, budget: int) -> tuple[float, np.ndarray]:
        """Fly particles 0..n-1 for ``duration`` within ``budget`` events; (time flown, alive mask)."""
        n = particles.n
        pos, vel = particles.pos[:n], particles.vel[:n]
        alive = np.ones(n, dtype=np.bool_)
        if not self.interacts or n == 0:
            pos += vel * duration
            return duration, alive
        radius, mass = particles.radius[:n], particles.mass[:n]
        if self.engine == 'reference':
            flown = reference_flight(pos, vel, radius, mass, alive, duration, self.contacts, self.box, budget,
                                     self.counters, self.pair_log)
        elif self.engine == 'discrete':
            flown = discrete_flight(pos, vel, radius, mass, alive, duration, self.discrete_steps, self.contacts,
                                    self.box, plan_grid(pos, alive, radius, self.box), self.counters, self.pair_log)
        else:
            rebuild = self.fast is None
            if self.fast is None:
                self.fast = plan_events(pos, alive, radius, self.box)
            grid, state = self.fast
            gather_rows(pos, vel, radius, mass, alive, state)  # rows sorted by cell (the fast module's docstring)
            logged = self.counters[PP]
            flown = fast_flight(state.pos, state.vel, state.radius, state.mass, state.alive, duration, rebuild,
                                self.contacts, self.box, grid, state, budget, self.counters, self.pair_log)
            scatter_rows(state, pos, vel, alive)
            new_pairs = self.pair_log[logged:min(self.counters[PP], len(self.pair_log))]
            new_pairs[:] = state.order[new_pairs]
            if not alive.all():
                self.invalidate()
        return flown, alive

    def stats(self) -> dict:
        return {name: int(value) for name, value in zip(COUNTER_NAMES, self.counters)}

    @property
    def periodic(self) -> bool:
        return self.mode == BOUNDS_WRAP
