"""Point gravity toward the obstacle's centre: a = k (c - p) / (|c - p|^2 + eps^2)^(3/2)."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..jit import parallel_kernel, prange
from ..state import too_fast

if TYPE_CHECKING:
    from ..scene import Scene
    from ..world import World


@parallel_kernel
def gravity_kick(pos: np.ndarray, vel: np.ndarray, center: np.ndarray, k: float, softening: float, h: float,
                 speed_limit: float) -> int:
    """v += a h for every particle (the softening keeps a finite at p = c); returns how many velocities it left
    non-finite or faster than ``speed_limit``, checked while each row is at hand."""
    eps2 = softening * softening
    limit2 = speed_limit * speed_limit
    unfit = 0
    for i in prange(pos.shape[0]):
        dx = center[0] - pos[i, 0]
        dy = center[1] - pos[i, 1]
        dz = center[2] - pos[i, 2]
        r2 = dx * dx + dy * dy + dz * dz + eps2
        if r2 == 0.0:
            continue
        scale = k * h / (r2 * np.sqrt(r2))
        vel[i, 0] += scale * dx
        vel[i, 1] += scale * dy
        vel[i, 2] += scale * dz
        unfit += 1 if too_fast(vel, i, limit2) else 0
    return unfit


def acceleration(pos: np.ndarray, center: np.ndarray, k: float, softening: float) -> np.ndarray:
    """The field a(p) in numpy, for tests and reports: (n, 3) [m/s^2]."""
    d = np.asarray(center) - np.asarray(pos, float)
    r2 = (d * d).sum(axis=-1, keepdims=True) + softening ** 2
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(r2 > 0, k * d / r2 ** 1.5, 0.0)


class Gravity:
    """Pulls every particle toward the obstacle's centre (or ``center``) with a = k / r^2, softened by eps."""

    name = 'gravity'
    section = 'effects.gravity'
    kicks = True  # a velocity kick of duration h: the integrator may split it around the flight

    def __init__(self, scene: Scene) -> None:
        self.configure(scene)

    def configure(self, scene: Scene) -> None:
        obstacle = scene.obstacle()
        self.center = obstacle[0] if obstacle is not None else np.array(scene.get('effects.gravity.center'))
        self.k = scene.get('effects.gravity.k')
        self.softening = scene.get('effects.gravity.softening')

    def apply(self, world: World, h: float) -> int | None:
        particles = world.particles
        if self.k == 0.0 or particles.n == 0:
            return None
        return gravity_kick(particles.pos[:particles.n], particles.vel[:particles.n], self.center, self.k,
                            self.softening, h, world.speed_limit)
