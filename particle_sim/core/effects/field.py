"""The velocity field curve: particles within L of the curve are pulled toward speed * tangent.

For a particle at distance d from the closest point q of the curve (exact, over the segments of the
polyline), with unit tangent t at q: w(d) = cos^2(pi d / 2L) for d < L, else 0, and per frame
v <- v + f (speed t - v) with f = blend w(d). A kick of a fraction h/dt of a frame uses
1 - (1 - f)^(h/dt) (1/substeps per part, half that for each half kick of the strang integrator), so a
frame's total pull does not depend on the number of substeps or on the integrator.

Read literally, a cos^2(pi d / L) fall-off is 1 at d = 0, 0 at L/2 and 1 again at L: it is not a decay, so w uses
pi d / 2L, which falls monotonically from 1 at the curve to 0 at L and stays continuous there.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..jit import helper, kernel, parallel_kernel, prange
from ..state import too_fast

if TYPE_CHECKING:
    from ..scene import Scene
    from ..world import World


def influence_weight(d: np.ndarray | float, influence: float) -> np.ndarray | float:
    """w(d) = cos^2(pi d / 2L) for d < L, else 0 (numpy; the kernel inlines the same formula)."""
    d = np.asarray(d, float)
    return np.where(d < influence, np.cos(np.pi * d / (2.0 * influence)) ** 2, 0.0)


def curve_vertices(control: ArrayLike, closed: bool, smooth: int) -> np.ndarray:
    """The polyline the field follows: the control points, or a Catmull-Rom spline sampled ``smooth``
    times per span (uniform parametrisation; its tangent is continuous across control points)."""
    points = np.asarray(control, float)
    if closed:
        points = np.vstack([points, points[:1]])
    if smooth <= 0 or len(points) < 3:
        return points
    if closed:
        padded = np.vstack([points[-2:-1], points, points[1:2]])
    else:
        padded = np.vstack([2 * points[:1] - points[1:2], points, 2 * points[-1:] - points[-2:-1]])
    s = (np.arange(smooth) / smooth)[None, :, None]  # (1, smooth, 1): every span at once
    p0, p1, p2, p3 = (padded[k:k + len(points) - 1][:, None, :] for k in range(4))
    pieces = 0.5 * (2 * p1 + (-p0 + p2) * s + (2 * p0 - 5 * p1 + 4 * p2 - p3) * s ** 2
                    + (-p0 + 3 * p1 - 3 * p2 + p3) * s ** 3)
    return np.vstack([pieces.reshape(-1, 3), points[-1:]])


@kernel
def segment_cells(start: np.ndarray, direction: np.ndarray, influence: float, low: np.ndarray, width: np.ndarray,
                  dims: np.ndarray, pairs: np.ndarray) -> int:
    """Write (cell, segment) for every cell each segment's capsule of radius L touches into ``pairs``, once per
    segment and in segment order; returns how many, or minus the rows needed where ``pairs`` is too short.

    Walks each segment in steps of half the smallest cell width and takes the cells of the box of half-width
    L + step/2 around each sample (a sample whose box spans the cells of the one before adds nothing): a long
    segment costs its length, not the volume of its bounding box.
    """
    step = 0.5 * min(width[0], min(width[1], width[2]))
    reach = influence + 0.5 * step  # the closest point of the segment is within step/2 of a sample
    last_seen = np.full(dims[0] * dims[1] * dims[2], -1, np.int32)
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    count = 0
    for s in range(start.shape[0]):
        length = math.sqrt(direction[s, 0] ** 2 + direction[s, 1] ** 2 + direction[s, 2] ** 2)
        samples = int(math.ceil(length / step)) + 1
        previous = (-1, -1, -1, -1, -1, -1)
        for k in range(samples):
            u = min(k * step / length, 1.0)
            for axis in range(3):
                p = start[s, axis] + u * direction[s, axis]
                lo[axis] = max(int(math.floor((p - reach - low[axis]) / width[axis])), 0)
                hi[axis] = min(int(math.floor((p + reach - low[axis]) / width[axis])), dims[axis] - 1)
            box = (lo[0], lo[1], lo[2], hi[0], hi[1], hi[2])
            if box == previous:
                continue
            previous = box
            for x in range(lo[0], hi[0] + 1):
                for y in range(lo[1], hi[1] + 1):
                    for z in range(lo[2], hi[2] + 1):
                        c = (x * dims[1] + y) * dims[2] + z
                        if last_seen[c] == s:
                            continue
                        last_seen[c] = s
                        if count < pairs.shape[0]:
                            pairs[count, 0] = c
                            pairs[count, 1] = s
                        count += 1
    return count if count <= pairs.shape[0] else -count


@kernel
def cell_lists(pairs: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(offsets, items): the segments of each cell c in items[offsets[c]:offsets[c + 1]], ascending (a counting
    sort of the (cell, segment) rows, which come in segment order)."""
    offsets = np.zeros(cells + 1, np.int64)
    for r in range(pairs.shape[0]):
        offsets[pairs[r, 0] + 1] += 1
    for c in range(cells):
        offsets[c + 1] += offsets[c]
    cursor = offsets[:-1].copy()
    items = np.empty(pairs.shape[0], np.int64)
    for r in range(pairs.shape[0]):
        c = pairs[r, 0]
        items[cursor[c]] = pairs[r, 1]
        cursor[c] += 1
    return offsets, items


@helper
def segment_distance2(px: float, py: float, pz: float, start: np.ndarray, direction: np.ndarray, inv_len2: np.ndarray,
                      s: int) -> float:
    """Squared distance from (px, py, pz) to segment s, through its closest point."""
    px -= start[s, 0]
    py -= start[s, 1]
    pz -= start[s, 2]
    u = (px * direction[s, 0] + py * direction[s, 1] + pz * direction[s, 2]) * inv_len2[s]
    u = min(max(u, 0.0), 1.0)
    qx = px - u * direction[s, 0]
    qy = py - u * direction[s, 1]
    qz = pz - u * direction[s, 2]
    return qx * qx + qy * qy + qz * qz


@kernel
def closest_candidates(offsets: np.ndarray, items: np.ndarray, start: np.ndarray, direction: np.ndarray,
                       inv_len2: np.ndarray, low: np.ndarray, width: np.ndarray, dims: np.ndarray,
                       influence: float, slack: float) -> tuple[np.ndarray, np.ndarray]:
    """Each cell's segments less those that cannot be the closest within L of any point of the cell: a segment
    farther from the cell's box than min(L, the distance from the cell's farthest corner to the segment closest to
    its centre) is farther than that one from every point of the cell (the same closest segment, fewer tests).

    The farthest corner's distance is the largest over the box (a segment's distance is convex). The distance to
    the box is bounded from below by the centre's less half the diagonal, and where that does not prune, by samples
    along the segment at most width / 8 apart less half their spacing (it changes no faster than the point).
    ``slack`` [m] and a relative margin keep rounding from pruning a tie."""
    cells = offsets.shape[0] - 1
    kept_offsets = np.zeros(cells + 1, np.int64)
    kept = np.empty(items.shape[0], np.int64)
    centre_d2 = np.empty(items.shape[0])
    half_diagonal = 0.5 * math.sqrt(width[0] ** 2 + width[1] ** 2 + width[2] ** 2)
    narrowest = min(width[0], min(width[1], width[2]))
    corner = np.empty(3)
    count = 0
    for c in range(cells):
        origin = ((c // (dims[1] * dims[2])) * width[0] + low[0], (c // dims[2] % dims[1]) * width[1] + low[1],
                  (c % dims[2]) * width[2] + low[2])
        nearest = -1
        for m in range(offsets[c], offsets[c + 1]):
            centre_d2[m] = segment_distance2(origin[0] + 0.5 * width[0], origin[1] + 0.5 * width[1],
                                             origin[2] + 0.5 * width[2], start, direction, inv_len2, items[m])
            if nearest < 0 or centre_d2[m] < centre_d2[nearest]:
                nearest = m
        if nearest < 0:
            kept_offsets[c + 1] = count
            continue
        farthest2 = 0.0
        for k in range(8):
            for axis in range(3):
                corner[axis] = origin[axis] + (k >> (2 - axis) & 1) * width[axis]
            farthest2 = max(farthest2, segment_distance2(corner[0], corner[1], corner[2], start, direction, inv_len2,
                                                         items[nearest]))
        bound = min(math.sqrt(farthest2), influence) * (1.0 + 1e-9) + slack
        for m in range(offsets[c], offsets[c + 1]):
            s = items[m]
            if math.sqrt(centre_d2[m]) - half_diagonal > bound:
                continue
            length = math.sqrt(1.0 / inv_len2[s])
            samples = min(int(math.ceil(8.0 * length / narrowest)), 64) + 1
            nearest2 = math.inf
            for k in range(samples):
                u = k / (samples - 1)
                gap2 = 0.0
                for axis in range(3):
                    p = start[s, axis] + u * direction[s, axis]
                    gap = max(origin[axis] - p, p - origin[axis] - width[axis], 0.0)
                    gap2 += gap * gap
                nearest2 = min(nearest2, gap2)
            if math.sqrt(nearest2) - 0.5 * length / (samples - 1) <= bound:
                kept[count] = s
                count += 1
        kept_offsets[c + 1] = count
    return kept_offsets, kept[:count].copy()


class SegmentGrid:
    """Segments of the curve, registered in the cells of a grid that they pass within L of."""

    MAX_CELLS_PER_AXIS = 64
    FINE_SEGMENTS = 2000

    def __init__(self, vertices: np.ndarray, influence: float) -> None:
        starts, ends = vertices[:-1], vertices[1:]
        keep = np.linalg.norm(ends - starts, axis=1) > 0.0  # zero-length segments have no tangent
        self.start, self.direction = starts[keep], (ends - starts)[keep]
        self.inv_len2 = 1.0 / (self.direction ** 2).sum(axis=1)
        low = np.minimum(self.start, self.start + self.direction).min(axis=0) - influence
        high = np.maximum(self.start, self.start + self.direction).max(axis=0) + influence
        # Cells of L/4 for curves of up to FINE_SEGMENTS segments, keeping in each only the segments that can be
        # the closest (``closest_candidates``): the settled 96 000 fountain's particles test 6.4 segments where
        # cells of L/2 gave them 12.5 (9.4 pruned), a kick 3.2 ms on two threads against 5.1 (1 thread: 5.3 against
        # 8.0, its exponent's root included). Each segment then registers in about 64x the cells of L, and pruning
        # costs about 0.2 us an entry: a grid of 2 000 segments takes 10-25 ms for L = 0.7-1.2 (2-11 ms in cells of
        # L/2 unpruned), which the largest curves cannot afford (100 000 segments in cells of L/2: 2 s, 29 M entries).
        # Cells are never narrower than the curve's largest extent / MAX_CELLS_PER_AXIS, on every axis: a flat
        # curve's thin axis would otherwise take cells of L/4, and the walk steps of L/8 (L = 1e-9 froze it).
        # So a segment takes at most about 4 sqrt(3) MAX_CELLS_PER_AXIS steps, whatever L.
        fine = len(self.start) <= self.FINE_SEGMENTS
        width = np.full(3, max(influence / 4 if fine else influence, (high - low).max() / self.MAX_CELLS_PER_AXIS))
        self.dims = np.maximum(np.ceil((high - low) / width), 1).astype(np.int64)
        self.low, self.width = low, width
        # One walk into rows of (cell, segment), two rows a sample (the largest random curve takes 1.3), walked
        # again only where that was short (fine cells around short segments); then a counting sort by cell.
        pairs = np.empty((2 * len(self.start) + 2 * int(np.ceil(np.linalg.norm(self.direction, axis=1).sum()
                                                                 / (0.5 * width[0]))), 2), np.int32)
        count = segment_cells(self.start, self.direction, influence, low, width, self.dims, pairs)
        if count < 0:
            pairs = np.empty((-count, 2), np.int32)
            count = segment_cells(self.start, self.direction, influence, low, width, self.dims, pairs)
        offsets, items = cell_lists(pairs[:count], int(np.prod(self.dims)))
        if fine:
            slack = 1e-12 * float(np.abs(np.concatenate([low, high])).max())  # [m] the rounding of a position
            offsets, items = closest_candidates(offsets, items, self.start, self.direction, self.inv_len2, low, width,
                                                self.dims, influence, slack)
        self.offsets, self.items = offsets, items


@parallel_kernel
def field_kick(pos: np.ndarray, vel: np.ndarray, seg_start: np.ndarray, seg_dir: np.ndarray,
               seg_inv_len2: np.ndarray, grid_low: np.ndarray, cell_width: np.ndarray, grid_dims: np.ndarray,
               offsets: np.ndarray, items: np.ndarray, speed: float, influence: float, blend: float,
               exponent: float, speed_limit: float) -> int:
    """Blend each particle's velocity toward speed * tangent of its closest curve point, weighted by w(d); returns
    how many of the velocities it changed it left non-finite or faster than ``speed_limit``."""
    limit2 = speed_limit * speed_limit
    unfit = 0
    for i in prange(pos.shape[0]):
        c = 0
        outside = False
        for axis in range(3):
            k = int(math.floor((pos[i, axis] - grid_low[axis]) / cell_width[axis]))
            if k < 0 or k >= grid_dims[axis]:
                outside = True
                break
            c = c * grid_dims[axis] + k
        if outside:
            continue
        best_d2 = influence * influence
        best = -1
        for m in range(offsets[c], offsets[c + 1]):
            s = items[m]
            d2 = segment_distance2(pos[i, 0], pos[i, 1], pos[i, 2], seg_start, seg_dir, seg_inv_len2, s)
            if d2 < best_d2:  # items ascend, so ties keep the first segment
                best_d2 = d2
                best = s
        if best < 0:
            continue
        weight = math.cos(math.pi * math.sqrt(best_d2) / (2.0 * influence)) ** 2
        f = blend * weight
        # The strang kicks of two substeps take square roots, within an ulp of pow (a kick 0.85x the time).
        if exponent == 0.5:
            f = 1.0 - math.sqrt(1.0 - f)
        elif exponent == 0.25:
            f = 1.0 - math.sqrt(math.sqrt(1.0 - f))
        elif exponent != 1.0:
            f = 1.0 - (1.0 - f) ** exponent
        scale = speed * math.sqrt(seg_inv_len2[best])
        for axis in range(3):
            vel[i, axis] += f * (scale * seg_dir[best, axis] - vel[i, axis])
        unfit += 1 if too_fast(vel, i, limit2) else 0
    return unfit


class Field:
    """Pulls the velocity of particles within L of the curve toward ``speed`` times its tangent, by w(d) blend."""

    name = 'field'
    section = 'effects.field'
    kicks = True  # a velocity kick of duration h: the integrator may split it around the flight

    def __init__(self, scene: Scene) -> None:
        self.geometry: tuple | None = None  # (curve, closed, smooth, influence) the segment grid was built for
        self.configure(scene)

    def configure(self, scene: Scene) -> None:
        self.speed = scene.get('effects.field.speed')
        self.blend = scene.get('effects.field.blend')
        self.influence = scene.get('effects.field.influence')
        self.dt = scene.dt
        geometry = tuple(scene.get(f'effects.field.{key}') for key in ('curve', 'closed', 'smooth', 'influence'))
        if geometry != self.geometry:  # the segment grid is rebuilt only when the curve or L changed
            self.geometry = geometry
            self.vertices = curve_vertices(*geometry[:3])
            self.grid = SegmentGrid(self.vertices, self.influence)

    def apply(self, world: World, h: float) -> int | None:
        particles = world.particles
        if self.blend == 0.0 or particles.n == 0:
            return None
        g = self.grid
        return field_kick(particles.pos[:particles.n], particles.vel[:particles.n], g.start, g.direction,
                          g.inv_len2, g.low, g.width, g.dims, g.offsets, g.items, self.speed, self.influence,
                          self.blend, h / self.dt, world.speed_limit)
