"""The generator: a sphere that emits particles on its surface, moving outward, and retires old ones."""
import math

import numpy as np

from ..jit import kernel


@kernel
def near_surface(pos, center, radius, reach):
    """Indices of particles whose centre is within ``reach`` of the sphere's surface."""
    found = np.empty(pos.shape[0], np.int64)
    count = 0
    for i in range(pos.shape[0]):
        dx = pos[i, 0] - center[0]
        dy = pos[i, 1] - center[1]
        dz = pos[i, 2] - center[2]
        if abs(math.sqrt(dx * dx + dy * dy + dz * dz) - radius) < reach:
            found[count] = i
            count += 1
    return found[:count]


def sample_directions(rng, count: int, sampling: str) -> np.ndarray:
    """Unit vectors: area-uniform (normalised Gaussians), or the seed's two uniform angles."""
    if sampling == 'seed_angles':
        alpha, beta = rng.uniform(0.0, 2.0 * np.pi, (2, count))
        return np.stack([np.cos(alpha) * np.cos(beta), np.sin(alpha), np.cos(alpha) * np.sin(beta)], axis=1)
    while True:
        g = rng.standard_normal((count, 3))
        norms = np.linalg.norm(g, axis=1)
        if np.all(norms > 1e-12):
            return g / norms[:, None]


class Generator:
    name = 'generator'
    RETRIES = 8

    def __init__(self, scene, particles):
        self.pending = 0.0
        self.obstacle = scene.obstacle()
        self.default_radius = scene.get('particles.radius')
        self.default_mass = scene.get('particles.mass')
        self.configure(scene)

    def configure(self, scene):
        self.center = np.array(scene.get('effects.generator.center'))
        self.radius = scene.get('effects.generator.radius')
        self.rate = scene.get('effects.generator.rate')
        self.speed = scene.get('effects.generator.speed')
        self.sampling = scene.get('effects.generator.sampling')
        self.lifetime = scene.get('effects.generator.lifetime')

    def apply(self, world, h: float) -> bool:
        particles = world.particles
        changed = False
        if self.lifetime > 0.0 and particles.n:
            removed = particles.keep(world.time_now - particles.birth[:particles.n] < self.lifetime)
            world.count('expired', removed)
            changed = removed > 0
        if self.rate == 0.0:
            return changed
        self.pending += self.rate * h
        wanted = int(self.pending)
        self.pending -= wanted
        room = particles.capacity - particles.n
        if wanted > room:
            world.count('spawn_capped', wanted - room)
            wanted = room
        if wanted == 0:
            return changed
        r = self.default_radius
        spawned = self._place(world, wanted, r)
        world.count('spawn_skipped', wanted - len(spawned))
        if spawned:
            directions = np.array(spawned)
            particles.append(self.center + self.radius * directions, self.speed * directions,
                             np.full(len(spawned), r), np.full(len(spawned), self.default_mass), world.time_now)
            world.count('spawned', len(spawned))
            changed = True
        return changed

    def _place(self, world, wanted: int, r: float) -> list:
        """Directions whose spawn point overlaps no particle and not the obstacle (a few tries each)."""
        particles = world.particles
        n = particles.n
        # Only particles near the emitting surface can overlap a spawn.
        reach = r + (particles.radius[:n].max() if n else r)
        near = near_surface(particles.pos[:n], self.center, self.radius, reach)
        others_pos = particles.pos[:n][near]
        others_sigma = particles.radius[:n][near] + r
        placed = []
        for _ in range(wanted):
            for direction in sample_directions(world.rng, self.RETRIES, self.sampling):
                point = self.center + self.radius * direction
                if self.obstacle is not None and np.linalg.norm(point - self.obstacle[0]) < self.obstacle[1] + r:
                    continue
                if len(others_pos) and np.any(((others_pos - point) ** 2).sum(axis=1) < others_sigma ** 2):
                    continue
                if placed and np.any(np.linalg.norm(self.center + self.radius * np.array(placed) - point,
                                                    axis=1) < 2 * r):
                    continue
                placed.append(direction)
                break
        return placed
