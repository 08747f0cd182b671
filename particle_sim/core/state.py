"""The particles as a structure of arrays, sized once to the scene's capacity."""
from __future__ import annotations

import weakref

import numpy as np

from .jit import helper, kernel


class Particles:
    """Alive particles occupy rows 0..n-1 of every array; removal compacts, keeping order."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.n = 0
        self.next_id = 0
        self.pos = np.zeros((capacity, 3))
        self.vel = np.zeros((capacity, 3))
        self.radius = np.zeros(capacity)
        self.mass = np.zeros(capacity)
        self.birth = np.zeros(capacity)
        self.ids = np.zeros(capacity, np.int64)
        # [s] each particle's last collision, on the clock of the flight that comes next (Flight keeps it so)
        self.last_hit = np.full(capacity, -np.inf)
        self._open: weakref.WeakSet[Snapshot] = weakref.WeakSet()  # snapshots alive, for ``keep`` and sorts

    def append(self, pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray,
               birth: float) -> np.ndarray:
        """Add rows (caller checked room and validity); returns the new ids."""
        count = len(pos)
        rows = slice(self.n, self.n + count)
        self.pos[rows], self.vel[rows] = pos, vel
        self.radius[rows], self.mass[rows], self.birth[rows] = radius, mass, birth
        ids = np.arange(self.next_id, self.next_id + count, dtype=np.int64)
        self.ids[rows] = ids
        self.last_hit[rows] = -np.inf
        self.next_id += count
        self.n += count
        return ids

    def keep(self, mask: np.ndarray) -> int:
        """Keep the rows of ``mask`` (length n), in order; returns how many were removed."""
        self._before_rows_move()
        kept = compact(mask, self.pos, self.vel, self.radius, self.mass, self.birth, self.ids, self.last_hit)
        removed, self.n = self.n - kept, kept
        return removed

    def sort_for_flight(self, order: np.ndarray, every_column: bool = False) -> None:
        """Before a flight that writes rows 0..n-1 back in ``order`` (the old row of each new one: the fast
        engine's, sorted by cell), put the columns it does not carry, birth times and ids, in that order too;
        ``every_column``: all of them, for an engine that flies the rows in place."""
        self._before_rows_move()
        n = self.n
        for array in self._arrays() if every_column else (self.birth, self.ids):
            array[:n] = array[:n][order]

    def _before_rows_move(self) -> None:
        """Give each open snapshot the columns rows only move in, as they are, before ``keep`` or a sort moves
        them."""
        for snapshot in self._open:
            if snapshot.fixed is None:
                snapshot.fixed = [array[:snapshot.n].copy() for array in self._fixed()]

    def snapshot(self, complete: bool = False) -> Snapshot:
        """The alive rows as they are, to put back with ``restore`` (a refused frame keeps the old state).
        Positions, velocities and collision times, which a frame changes in place, are copied now; the other
        columns only when ``keep`` reorders rows while the snapshot is alive (most frames remove nobody), or
        now with ``complete`` (a snapshot for another Particles)."""
        n = self.n
        snapshot = Snapshot(n, self.next_id, [array[:n].copy() for array in self._moving()])
        if complete:
            snapshot.fixed = [array[:n].copy() for array in self._fixed()]
        else:
            self._open.add(snapshot)
        return snapshot

    def restore(self, snapshot: Snapshot) -> None:
        if snapshot.fixed is None and snapshot not in self._open:
            raise ValueError('restore: a snapshot of other particles must be complete (snapshot(complete=True))')
        self.n, self.next_id = snapshot.n, snapshot.next_id
        for array, saved in zip(self._moving(), snapshot.moving):
            array[:self.n] = saved
        for array, saved in zip(self._fixed(), snapshot.fixed or ()):
            array[:self.n] = saved

    def _moving(self) -> tuple:
        return self.pos, self.vel, self.last_hit

    def _fixed(self) -> tuple:
        return self.radius, self.mass, self.birth, self.ids

    def _arrays(self) -> tuple:
        return self._moving() + self._fixed()


class Snapshot:
    """Rows 0..n-1 of a Particles as they were (``Particles.snapshot``)."""

    __slots__ = ('n', 'next_id', 'moving', 'fixed', '__weakref__')

    def __init__(self, n: int, next_id: int, moving: list) -> None:
        self.n, self.next_id, self.moving = n, next_id, moving
        self.fixed: list | None = None  # the columns rows only move in: copied before the first reordering


@kernel
def compact(mask: np.ndarray, pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, mass: np.ndarray,
            birth: np.ndarray, ids: np.ndarray, last_hit: np.ndarray) -> int:
    """Move the rows where ``mask`` (length n) holds to the front, in order, in one pass; returns how many."""
    kept = 0
    for i in range(mask.shape[0]):
        if mask[i]:
            if kept != i:
                for axis in range(3):
                    pos[kept, axis] = pos[i, axis]
                    vel[kept, axis] = vel[i, axis]
                radius[kept] = radius[i]
                mass[kept] = mass[i]
                birth[kept] = birth[i]
                ids[kept] = ids[i]
                last_hit[kept] = last_hit[i]
            kept += 1
    return kept


@helper
def too_fast(vel: np.ndarray, i: int, limit2: float) -> bool:
    """Whether row i's velocity is non-finite or its speed squared above ``limit2`` (NaN is not <=): the one test
    of a velocity, in the kicks and in ``unfit``."""
    return not (vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2] <= limit2)


@helper
def unfit(pos: np.ndarray, vel: np.ndarray, i: int, limit2: float) -> bool:
    """Whether row i's position is non-finite or its velocity ``too_fast``: what a frame refuses. x - x is 0 for
    a finite x and NaN otherwise; both arrays are read on every call, so numba's inlining counts no references."""
    finite = (pos[i, 0] - pos[i, 0]) + (pos[i, 1] - pos[i, 1]) + (pos[i, 2] - pos[i, 2]) == 0.0
    return too_fast(vel, i, limit2) or not finite


@helper
def first_unfit_row(first: int, pos: np.ndarray, vel: np.ndarray, i: int, limit2: float) -> int:
    """``first``, or row i where it is ``unfit`` and comes before ``first`` (-1: none yet): the first unfit row,
    from a pass over the rows in any order (the lists' scatter visits them in the engine's)."""
    return i if unfit(pos, vel, i, limit2) and (first < 0 or i < first) else first


@kernel
def first_unfit(pos: np.ndarray, vel: np.ndarray, speed_limit: float) -> int:
    """Index of the first particle with a non-finite position or velocity or a speed above the limit; -1."""
    limit2 = speed_limit * speed_limit
    for i in range(pos.shape[0]):
        if unfit(pos, vel, i, limit2):
            return i
    return -1


@kernel
def fly_straight(pos: np.ndarray, vel: np.ndarray, duration: float, speed_limit: float) -> int:
    """Move every row along its velocity for ``duration`` [s] (a flight where nothing collides) and return
    the first ``unfit`` one, -1 if none, in one pass."""
    limit2 = speed_limit * speed_limit
    first = -1
    for i in range(pos.shape[0]):
        for axis in range(3):
            pos[i, axis] += vel[i, axis] * duration
        first = first_unfit_row(first, pos, vel, i, limit2)
    return first
