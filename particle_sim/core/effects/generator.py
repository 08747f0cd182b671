"""The generator: a sphere that emits particles on its surface, moving outward, and retires old ones."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..jit import kernel
from ..state import first_unfit

if TYPE_CHECKING:
    from ..scene import Scene
    from ..world import World


@kernel
def near_surface(pos: np.ndarray, center: np.ndarray, radius: float, reach: float) -> np.ndarray:
    """Indices of particles whose centre is within ``reach`` of the sphere's surface, or by rounding a little
    farther (a relative 1e-9: only more candidates for the exact overlap test), compared in squares: no root per
    particle (the 96 000 of the settled fountain: 0.20-0.22 ms a part, against 0.32-0.33 with a root each)."""
    outer2 = ((radius + reach) * (1.0 + 1e-9)) ** 2
    inner2 = ((radius - reach) * (1.0 - 1e-9)) ** 2 if radius > reach else -1.0
    found = np.empty(pos.shape[0], np.int64)
    count = 0
    for i in range(pos.shape[0]):
        dx = pos[i, 0] - center[0]
        dy = pos[i, 1] - center[1]
        dz = pos[i, 2] - center[2]
        d2 = dx * dx + dy * dy + dz * dz
        if inner2 < d2 < outer2:
            found[count] = i
            count += 1
    return found[:count]


def sample_directions(rng: np.random.Generator, count: int, sampling: str) -> np.ndarray:
    """Unit vectors: area-uniform (normalised Gaussians), or two angles drawn uniformly (polar_angles)."""
    if sampling == 'polar_angles':
        alpha, beta = rng.uniform(0.0, 2.0 * np.pi, (2, count))
        return np.stack([np.cos(alpha) * np.cos(beta), np.sin(alpha), np.cos(alpha) * np.sin(beta)], axis=1)
    while True:
        g = rng.standard_normal((count, 3))
        norms = np.linalg.norm(g, axis=1)
        if np.all(norms > 1e-12):
            return g / norms[:, None]


@kernel
def place_on_sphere(directions: np.ndarray, retries: int, wanted: int, center: np.ndarray, radius: float, r: float,
                    others_pos: np.ndarray, others_sigma: np.ndarray, obstacle_c: np.ndarray,
                    obstacle_r: float) -> np.ndarray:
    """Indices into ``directions`` (``retries`` candidates per wanted particle) of the spawns that overlap no
    particle, no earlier spawn and not the obstacle (``obstacle_r`` 0: none). ``others_pos`` ascend in x: a
    candidate is tested against those within the largest ``others_sigma`` of it in x only (the settled 96 000
    fountain: 1 300 particles near its generator, each candidate against all of them took 2.2 ms a part)."""
    others_x = others_pos[:, 0].copy()
    widest = others_sigma.max() if others_sigma.shape[0] else 0.0
    chosen = np.empty(wanted, np.int64)
    placed = 0
    for w in range(wanted):
        for t in range(retries):
            d = w * retries + t
            px = center[0] + radius * directions[d, 0]
            py = center[1] + radius * directions[d, 1]
            pz = center[2] + radius * directions[d, 2]
            ok = True
            if obstacle_r > 0.0:
                ox, oy, oz = px - obstacle_c[0], py - obstacle_c[1], pz - obstacle_c[2]
                ok = ox * ox + oy * oy + oz * oz >= (obstacle_r + r) ** 2
            slab = widest + 1e-9 * (widest + abs(px))  # rounding of px -/+ widest cannot leave out an overlap
            for j in range(np.searchsorted(others_x, px - slab), others_x.shape[0]):
                if not ok or others_x[j] > px + slab:
                    break
                dx, dy, dz = others_pos[j, 0] - px, others_pos[j, 1] - py, others_pos[j, 2] - pz
                ok = dx * dx + dy * dy + dz * dz >= others_sigma[j] ** 2
            for k in range(placed):
                if not ok:
                    break
                q = chosen[k]
                dx = radius * (directions[q, 0] - directions[d, 0])
                dy = radius * (directions[q, 1] - directions[d, 1])
                dz = radius * (directions[q, 2] - directions[d, 2])
                ok = dx * dx + dy * dy + dz * dz >= 4.0 * r * r
            if ok:
                chosen[placed] = d
                placed += 1
                break
    return chosen[:placed]


def sphere_capacity(radius: float, r: float) -> int:
    """An upper bound on spheres of radius r, centred on a sphere of ``radius``, that do not overlap: each
    needs a disc of radius r of the surface, and discs pack no denser than hexagonally (pi / sqrt(12))."""
    return int(4.0 * math.pi * (radius + r) ** 2 / (math.sqrt(12.0) * r * r)) + 1


class Generator:
    """Emits particles on the surface of a sphere, moving outward at ``speed``, and retires those older than
    ``lifetime``. Spawns never overlap: each tries a few directions, then is skipped and counted."""

    name = 'generator'
    section = 'effects.generator'
    kicks = False  # emits once at the start of each part
    RETRIES = 8

    def __init__(self, scene: Scene) -> None:
        self.pending = 0.0
        self.obstacle = scene.obstacle()
        self.default_radius = scene.get('particles.radius')
        self.default_mass = scene.get('particles.mass')
        self.configure(scene)

    def configure(self, scene: Scene) -> None:
        self.center = np.array(scene.get('effects.generator.center'))
        self.radius = scene.get('effects.generator.radius')
        self.rate = scene.get('effects.generator.rate')
        self.speed = scene.get('effects.generator.speed')
        self.sampling = scene.get('effects.generator.sampling')
        self.lifetime = scene.get('effects.generator.lifetime')
        self.capacity = sphere_capacity(self.radius, self.default_radius)

    def apply(self, world: World, h: float) -> int | None:
        particles = world.particles
        nothing_added = None  # what to return where no spawn is added: 0 once some expired (all of them fit)
        if self.lifetime > 0.0 and particles.n:
            removed = particles.keep(world.time_now - particles.birth[:particles.n] < self.lifetime)
            world.count('expired', removed)
            nothing_added = 0 if removed else None
        if self.rate == 0.0:
            return nothing_added
        self.pending += self.rate * h
        wanted = int(self.pending)
        self.pending -= wanted
        room = particles.capacity - particles.n
        if wanted > room:
            world.count('spawn_capped', wanted - room)
            wanted = room
        if wanted > self.capacity:  # more than the sphere can hold: the rest could never be placed
            world.count('spawn_skipped', wanted - self.capacity)
            wanted = self.capacity
        if wanted == 0:
            return nothing_added
        r = self.default_radius
        directions = self._place(world, wanted, r)
        world.count('spawn_skipped', wanted - len(directions))
        if not len(directions):
            return nothing_added
        first = particles.n
        particles.append(self.center + self.radius * directions, self.speed * directions,
                         np.full(len(directions), r), np.full(len(directions), self.default_mass), world.time_now)
        world.count('spawned', len(directions))
        return 0 if first_unfit(particles.pos[first:particles.n], particles.vel[first:particles.n],
                                world.speed_limit) < 0 else 1

    def _place(self, world, wanted: int, r: float) -> np.ndarray:
        """(k, 3) unit directions whose spawn point overlaps no particle and not the obstacle."""
        particles = world.particles
        n = particles.n
        # Only particles near the emitting surface can overlap a spawn.
        reach = r + (particles.radius[:n].max() if n else r)
        near = near_surface(particles.pos[:n], self.center, self.radius, reach)
        near = near[np.argsort(particles.pos[near, 0], kind='stable')]  # place_on_sphere reads them by x
        candidates = sample_directions(world.rng, wanted * self.RETRIES, self.sampling)
        obstacle_c, obstacle_r = self.obstacle if self.obstacle is not None else (np.zeros(3), 0.0)
        chosen = place_on_sphere(candidates, self.RETRIES, wanted, self.center, self.radius, r,
                                 particles.pos[:n][near], particles.radius[:n][near] + r, obstacle_c, obstacle_r)
        return candidates[chosen]
