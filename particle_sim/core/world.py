"""A running simulation of one scene: particles, the effects the scene names, and exact flight."""
from __future__ import annotations

import math
import time as clock
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .collisions import Flight
from .collisions.cells import deepest_overlap, plan_grid
from .collisions.contact import BOUNDS_NONE, BOUNDS_REFLECT, BOUNDS_WRAP, COUNTER_NAMES, EVENTS, PP
from .effects import REGISTRY, Effect
from .jit import CompileNotice, use_threads
from .params import BY_PATH, MAX_COORDINATE, MAX_SPEED, Param
from .scene import Scene, SceneError
from .state import Particles, first_unfit

OVERLAP_TOLERANCE = 1e-9  # relative to the contact distance


class UnstableStep(ValueError):
    """A frame would have left a non-finite or absurd state; the world is back at the frame's start."""

    def __init__(self, section: str, particle_id: int, what: str) -> None:
        super().__init__(f'{section} {what} (particle id {particle_id}); the frame was refused')
        self.section = section
        self.particle_id = particle_id


class World:
    """Steps a scene frame by frame. Each of ``substeps`` parts emits, then (``integrator: strang``) kicks
    for half the part, flies and collides exactly for the whole part, and kicks for the other half; with
    ``first_order`` it kicks for the whole part before the flight.

    Each kick checks the velocities it changes, and after every flight the whole state is checked: a non-finite
    value or a speed above ``speed_limit`` refuses the frame (``UnstableStep``) and puts the state back as it was
    before it.
    """

    speed_limit = 1e6  # [m/s]: 100x the fastest speed a parameter can ask for

    def __init__(self, scene: Scene, flight_time_limit: float | None = None) -> None:
        """``flight_time_limit`` [s]: wall time the flights of one frame may take (None: no limit); past it,
        flight stops for the rest of the frame, as at the end of the event budget (the simulator sets one so
        that no value makes a frame endless)."""
        self.scene = scene
        self.flight_time_limit = flight_time_limit
        self.threads = use_threads(scene.get('threads'))  # numba's thread count is per process
        self.rng = np.random.default_rng(scene.get('seed'))
        self.particles = Particles(scene.get('particles.max_count'))
        self.flight = Flight(scene)
        self.effects: list[Effect] = [make(scene) for section, make in REGISTRY.items() if scene.has(section)]
        self.emitters = [effect for effect in self.effects if not effect.kicks]
        self.kickers = [effect for effect in self.effects if effect.kicks]
        self.frame = 0
        self.time_now = 0.0
        self._stats: dict[str, float] = {name: 0 for name in COUNTER_NAMES}
        self._stats.update(spawned=0, spawn_skipped=0, spawn_capped=0, expired=0, flight_cut=0.0)
        self._timings: dict[str, float] = {}
        if scene.get('particles.initial'):
            self.add_particles(*initial_particles(scene, self.rng))

    # -- the API -------------------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulated seconds."""
        return self.frame * self.scene.dt

    @property
    def positions(self) -> np.ndarray:
        """(n, 3) [m] centres of the alive particles: a read-only copy (use ``add_particles`` to change them)."""
        return _read_only(self.particles.pos[:self.particles.n])

    @property
    def velocities(self) -> np.ndarray:
        """(n, 3) [m/s] velocities of the alive particles: a read-only copy."""
        return _read_only(self.particles.vel[:self.particles.n])

    @property
    def radii(self) -> np.ndarray:
        """(n,) [m] radii: a read-only copy."""
        return _read_only(self.particles.radius[:self.particles.n])

    @property
    def masses(self) -> np.ndarray:
        """(n,) [kg] masses: a read-only copy."""
        return _read_only(self.particles.mass[:self.particles.n])

    @property
    def ids(self) -> np.ndarray:
        """(n,) ids, unique for the life of the world, in the order of the other arrays: a read-only copy."""
        return _read_only(self.particles.ids[:self.particles.n])

    @property
    def count_alive(self) -> int:
        """How many particles are alive now."""
        return self.particles.n

    @property
    def stats(self) -> dict:
        """Cumulative counters, plus ``time.<effect>``: the last frame's wall time of each present effect."""
        stats = dict(self._stats)
        for name, value in self.flight.stats().items():
            stats[name] = stats.get(name, 0) + value
        stats.update(self._timings)
        return stats

    def record_pairs(self, capacity: int) -> None:
        """From now on, note the ids of the first ``capacity`` colliding pairs (for accuracy studies).

        Pairs are noted by position in the arrays, so it suits worlds whose population does not change.
        """
        self._pairs_from = int(self.flight.counters[PP])
        self.flight.pair_log = np.zeros((self._pairs_from + capacity, 2), np.int64)  # indexed by the counter

    @property
    def recorded_pairs(self) -> np.ndarray:
        """(k, 2) ids of the pairs collided since ``record_pairs``, each row sorted."""
        count = int(self.flight.counters[PP])
        rows = self.flight.pair_log[self._pairs_from:min(count, len(self.flight.pair_log))]
        return np.sort(self.particles.ids[rows], axis=1)

    def count(self, name: str, amount: int) -> None:
        """Add ``amount`` to the counter ``name`` of ``stats`` (effects report spawns, skips, expiries)."""
        self._stats[name] += amount

    def add_particles(self, positions: ArrayLike, velocities: ArrayLike, radii: ArrayLike | None = None,
                      masses: ArrayLike | None = None) -> np.ndarray:
        """Add particles (n, 3) [m] moving at (n, 3) [m/s]; returns their ids.

        Refuses, naming the index, non-finite values, wrong shapes, values beyond the scene's limits (coordinates
        +-1e4 m, speeds 1e4 m/s, the ranges of particles.radius and particles.mass), and particles that overlap
        each other, the obstacle, or lie outside the bounds.
        """
        pos = _rows(positions, 'positions')
        vel = _rows(velocities, 'velocities')
        n = len(pos)
        if len(vel) != n:
            raise ValueError(f'velocities: {len(vel)} rows for {n} positions')
        radius = _per_particle(radii, n, BY_PATH['particles.radius'], self.scene.get('particles.radius'), 'radii')
        mass = _per_particle(masses, n, BY_PATH['particles.mass'], self.scene.get('particles.mass'), 'masses')
        far = np.abs(pos).max(axis=1, initial=0.0) > MAX_COORDINATE
        if far.any():
            raise ValueError(f'positions[{int(np.argmax(far))}]: a coordinate beyond +-{MAX_COORDINATE:g} m '
                             '(the limit of every scene length)')
        fast = np.linalg.norm(vel, axis=1) > MAX_SPEED
        if fast.any():
            raise ValueError(f'velocities[{int(np.argmax(fast))}]: faster than {MAX_SPEED:g} m/s (the limit of every '
                             'speed a scene sets)')
        if self.particles.n + n > self.particles.capacity:
            raise ValueError(f'add_particles: {n} more would exceed particles.max_count = '
                             f'{self.particles.capacity} ({self.particles.n} alive)')
        self._check_placement(pos, radius)
        ids = self.particles.append(pos, vel, radius, mass, self.time)
        self.flight.invalidate()
        return ids

    def step(self, frames: int = 1, seconds: float | None = None) -> None:
        """Advance ``frames`` frames of dt = 1/rate each, or as many whole frames as fit in ``seconds``.

        Raises ``UnstableStep`` (naming the effect) if a frame would go non-finite; the world then stays at
        the start of that frame.
        """
        if seconds is not None:
            frames = int(round(seconds / self.scene.dt))
        with CompileNotice():
            self._step(frames)
        self.time_now = self.time

    def _step(self, frames: int):
        for _ in range(frames):
            saved = self.snapshot()
            try:
                self._frame()
            except UnstableStep:
                self.restore(saved)
                raise
            self.frame += 1

    def snapshot(self) -> tuple:
        """The state as it is now (particles, counters, random generator), for ``restore``: a caller that adds
        particles before a frame can take them back with the frame, as ``step`` does with its own changes."""
        return (self.frame, self.particles.snapshot(), self.flight.counters.copy(), dict(self._stats),
                self.rng.bit_generator.state)

    def restore(self, saved: tuple) -> None:
        """Put back the state of a ``snapshot`` of this world (the parameters stay as they are)."""
        self.frame, particles, counters, stats, rng_state = saved
        self.particles.restore(particles)
        self.flight.counters[:] = counters
        self._stats = stats
        self.rng.bit_generator.state = rng_state
        self.flight.invalidate()
        self.time_now = self.time

    def remove(self, ids: ArrayLike) -> int:
        """Remove the alive particles with these ids; returns how many were removed."""
        removed = self.particles.keep(~np.isin(self.particles.ids[:self.particles.n], np.asarray(ids)))
        if removed:
            self.flight.invalidate()
        return removed

    def _frame(self):
        substeps = self.scene.get('substeps')
        h = self.scene.dt / substeps
        strang = self.scene.get('integrator') == 'strang'
        timings = {f'time.{effect.name}': 0.0 for effect in self.effects}
        if self.flight.timing_key:
            timings[self.flight.timing_key] = 0.0
        events_before = int(self.flight.counters[EVENTS])
        deadline = None if self.flight_time_limit is None else clock.perf_counter() + self.flight_time_limit
        # Leapfrog: the closing half kick of a part and the opening half kick of the next are one kick of h,
        # so strang costs one kick a frame more than first_order. A particle emitted at a part boundary gets
        # that whole kick (half a part too much, once); the frame ends on the synchronised state.
        self.time_now = self.time
        self._apply(self.emitters, h, timings)
        self._apply(self.kickers, h / 2 if strang else h, timings)
        for part_index in range(substeps):
            started = clock.perf_counter()
            used = int(self.flight.counters[EVENTS]) - events_before
            flown = self.flight.fly(self.particles, h, max(self.flight.budget - used, 0), self.speed_limit, deadline)
            if flown.unfit >= 0:
                self._refuse('effects.collisions' if self.flight.has_collisions else 'flight', flown.unfit,
                             'made a state')
            if flown.time < h:
                self._stats['flight_cut'] += h - flown.time
            if flown.removed:
                self.particles.keep(flown.alive)
            if self.flight.timing_key:
                timings[self.flight.timing_key] += clock.perf_counter() - started
            self.time_now = self.time + (part_index + 1) * h
            if part_index < substeps - 1:
                self._apply(self.emitters, h, timings)
                self._apply(self.kickers, h, timings)
            elif strang:
                self._apply(self.kickers, h / 2, timings)
        self._timings = timings

    def _apply(self, effects: list, h: float, timings: dict):
        for effect in effects:
            started = clock.perf_counter()
            unfit = effect.apply(self, h)
            if unfit is not None:
                self.flight.invalidate()
                if unfit:  # too_fast, as in _check's pass, which names the first unfit particle
                    self._check(effect.section, 'made a velocity')
            timings[f'time.{effect.name}'] += clock.perf_counter() - started

    def _check(self, section: str, what: str):
        """Refuse the frame (UnstableStep) if a position or velocity is non-finite or a speed above the limit."""
        n = self.particles.n
        bad = first_unfit(self.particles.pos[:n], self.particles.vel[:n], self.speed_limit)
        if bad >= 0:
            self._refuse(section, bad, what)

    def _refuse(self, section: str, row: int, what: str):
        """Raise UnstableStep for the particle in ``row``, which ``section`` left unfit."""
        raise UnstableStep(section, int(self.particles.ids[row]), f'{what} non-finite or faster than '
                           f'{self.speed_limit:g} m/s')

    def deepest_overlap(self) -> float:
        """The deepest overlap of any two alive particles, as a fraction of their contact distance (0: none)."""
        n = self.particles.n
        return self._overlap(self.particles.pos[:n], self.particles.radius[:n], 0)[0] if n else 0.0

    def _overlap(self, pos, radius, first_new: int) -> tuple[float, int, int]:
        """(depth / contact distance, i, j) of the deepest overlapping pair with j >= first_new, in this
        world's bounds."""
        flight, alive = self.flight, np.ones(len(pos), np.bool_)
        depth, i, j = deepest_overlap(pos, radius, alive, first_new, flight.box,
                                      plan_grid(pos, alive, radius, flight.box))
        return float(depth), int(i), int(j)

    def effect(self, name: str) -> Effect | None:
        """The scene's effect called ``name`` ('field', 'gravity', 'generator'), or None if it has none."""
        return next((effect for effect in self.effects if effect.name == name), None)

    def clear(self) -> int:
        """Remove every particle; returns how many there were."""
        removed = self.particles.keep(np.zeros(self.particles.n, np.bool_))
        self.flight.invalidate()
        return removed

    def set(self, path: str, value: Any) -> None:
        """Change a runtime parameter, validated like the loader; it applies from the next frame.

        A bad value raises ValueError and changes nothing.
        """
        self.set_many({path: value})

    def set_many(self, changes: dict) -> None:
        """Change several runtime parameters at once: checked together, applied together, or not at all."""
        for path in changes:
            param = BY_PATH.get(path)
            if param is None:
                raise ValueError(f'{path}: no such parameter')
            if not param.runtime:
                raise ValueError(f'{path}: fixed when the scene is loaded; it cannot change while running')
        scene = self.scene.with_values(changes)
        self.scene = scene
        sections = {BY_PATH[path].section for path in changes}
        for effect in self.effects:  # only what changed: a new k must not rebuild the field's grid
            if effect.section in sections:
                effect.configure(scene)
        if 'effects.collisions' in sections:
            self.flight.configure(scene)

    # -- checks --------------------------------------------------------------------------------------------

    def _check_placement(self, pos, radius):
        obstacle = self.scene.obstacle()
        if obstacle is not None:
            gap = np.linalg.norm(pos - obstacle[0], axis=1) - (obstacle[1] + radius)
            bad = gap < -OVERLAP_TOLERANCE * (obstacle[1] + radius)
            if bad.any():
                raise ValueError(f'positions[{int(np.argmax(bad))}]: overlaps the obstacle')
        flight = self.flight
        if flight.mode != BOUNDS_NONE:
            margin = radius[:, None] if flight.mode == BOUNDS_REFLECT else 0.0
            bad = np.any((pos - margin < flight.low) | (pos + margin > flight.high), axis=1)
            if bad.any():
                raise ValueError(f'positions[{int(np.argmax(bad))}]: lies outside the bounds')
            if flight.mode == BOUNDS_WRAP:
                too_big = 6.0 * radius > (flight.high - flight.low).min()
                if too_big.any():
                    raise ValueError(f'radii[{int(np.argmax(too_big))}]: a wrap box side must be at least '
                                     '3 diameters')
        old = self.particles.n
        depth, i, j = self._overlap(np.vstack([self.particles.pos[:old], pos]),
                                    np.concatenate([self.particles.radius[:old], radius]), old)
        if depth > OVERLAP_TOLERANCE:
            first = f'existing particle {i}' if i < old else f'positions[{i - old}]'
            raise ValueError(f'positions[{j - old}]: overlaps {first} by {depth:.3g} of the contact distance')


def initial_particles(scene: Scene, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of the scene's ``particles.initial`` particles."""
    count, radius = scene.get('particles.initial'), scene.get('particles.radius')
    if scene.get('particles.initial_layout') == 'orbits':
        if not scene.has('effects.gravity'):
            raise SceneError(f'{scene.source}: particles.initial_layout: orbits needs effects.gravity')
        obstacle = scene.obstacle()
        center = obstacle[0] if obstacle is not None else np.array(scene.get('effects.gravity.center'))
        rho = np.linspace(1.5, 3.0, count)
        angle = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
        offset = np.stack([np.cos(angle), np.sin(angle), np.zeros(count)], axis=1)
        tangent = np.stack([-np.sin(angle), np.cos(angle), np.zeros(count)], axis=1)
        speed = np.sqrt(scene.get('effects.gravity.k') / rho)
        return center + rho[:, None] * offset, speed[:, None] * tangent
    if scene.has('effects.bounds'):
        low = np.array(scene.get('effects.bounds.min')) + radius
        high = np.array(scene.get('effects.bounds.max')) - radius
    else:
        low, high = np.full(3, -2.0), np.full(3, 2.0)
    positions = lattice_sites(low, high, 2.0 * radius * 1.05, count, scene.obstacle(), rng)
    if len(positions) < count:
        raise SceneError(f'{scene.source}: particles.initial: room for only {len(positions)} particles')
    directions = rng.standard_normal((count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return positions, scene.get('particles.initial_speed') * directions


ENUMERATED_SITES = 2_000_000  # lattices up to this many sites are listed whole (48 MB), larger ones sampled


def lattice_sites(low: np.ndarray, high: np.ndarray, spacing: float, count: int, obstacle: tuple | None,
                  rng: np.random.Generator) -> np.ndarray:
    """``count`` random sites (or as many as there are) of the lattice of ``spacing`` [m] from ``low`` to
    ``high``, clear of the obstacle. A lattice of up to ENUMERATED_SITES sites is listed and shuffled; a larger
    one is sampled site by site, so the cost follows ``count``, not the box (one particle in a box 80 m wide
    once allocated 3.8 GB)."""
    # Sites per axis, at most 2^62 (a radius of 1e-300 m): numpy draws indices below 2^63.
    per_axis = [min(int((hi - lo + 1e-12) // spacing) + 1, 2**62) if hi >= lo else 0 for lo, hi in zip(low, high)]
    total = math.prod(per_axis)

    def clear(sites: np.ndarray) -> np.ndarray:
        """Which sites leave the obstacle room."""
        if obstacle is None:
            return np.ones(len(sites), np.bool_)
        return np.linalg.norm(sites - obstacle[0], axis=1) >= obstacle[1] + spacing / 2

    if total <= max(ENUMERATED_SITES, 4 * count):
        axes = [lo + spacing * np.arange(k) for lo, k in zip(low, per_axis)]
        grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)
        grid = grid[clear(grid)]
        return grid[rng.permutation(len(grid))[:count]]
    chosen: dict[tuple, None] = {}  # a site drawn twice counts once; insertion order keeps runs reproducible
    for _ in range(64):  # total > 4 count: each round finds most of what is missing, unless the obstacle fills the box
        missing = count - len(chosen)
        if missing <= 0:
            break
        index = np.column_stack([rng.integers(0, k, 2 * missing) for k in per_axis])
        chosen.update(dict.fromkeys(map(tuple, index[clear(low + spacing * index)].tolist())))
    return (low + spacing * np.array(list(chosen), float).reshape(-1, 3))[:count]


def _read_only(rows: np.ndarray) -> np.ndarray:
    copy = rows.copy()
    copy.flags.writeable = False
    return copy


def _rows(values, what: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f'{what}: expected shape (n, 3), got {array.shape}')
    bad = ~np.isfinite(array).all(axis=1)
    if bad.any():
        raise ValueError(f'{what}[{int(np.argmax(bad))}]: non-finite value')
    return array


def _per_particle(values, n: int, param: Param, default: float, what: str) -> np.ndarray:
    if values is None:
        return np.full(n, default)
    array = np.full(n, values, dtype=float) if np.ndim(values) == 0 else np.asarray(values, dtype=float)
    if array.shape != (n,):
        raise ValueError(f'{what}: expected shape ({n},), got {array.shape}')
    bad = ~(np.isfinite(array) & (array > param.low) & (array <= param.high))
    if bad.any():
        raise ValueError(f'{what}[{int(np.argmax(bad))}]: {array[int(np.argmax(bad))]:g} is outside '
                         f'{param.range_text()} (the range of {param.path})')
    return array
