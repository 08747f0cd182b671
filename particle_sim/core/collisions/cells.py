"""The cell grid: its plan, cell sorting and overlap search, shared by the engines, input checks and the tests."""
import math

import numpy as np

from ..jit import helper, kernel
from .contact import BOUNDS_WRAP

CELLS_PER_PARTICLE = 8.0


def plan_grid(pos, alive, radius, bounds_mode, low, high) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell grid (low corner, cell widths, cells per axis) with cells at least one contact distance wide.

    A periodic grid spans the box; any other spans the particles and its outer cells reach to infinity
    (indices are clamped), which stays exact: particles two cells apart are one cell width apart.
    """
    live = pos[alive]
    n = max(len(live), 1)
    sigma = 2.0 * float(radius[alive].max()) if len(live) else 1.0
    if bounds_mode != BOUNDS_WRAP:  # a periodic grid must span its box; any other spans the particles
        if len(live):
            low, high = live.min(axis=0) - sigma, live.max(axis=0) + sigma
        else:
            low, high = np.zeros(3), np.ones(3)
    extent = np.maximum(high - low, sigma)
    # Cells no narrower than sigma and at most CELLS_PER_PARTICLE per particle: a pile on the obstacle
    # then sits in cells of about its own spacing, not in a few crowded cells of a grid sized to the box.
    # The margin above sigma keeps a touching pair (exactly sigma apart) in neighbouring cells despite rounding.
    width = max(sigma * (1.0 + 1e-6), float(np.prod(extent) / (CELLS_PER_PARTICLE * n)) ** (1.0 / 3.0))
    dims = np.maximum(np.floor(extent / width), 1).astype(np.int64)
    return np.array(low, float), extent / dims, dims


@kernel
def sort_into_cells(pos, alive, glo, gw, gdim):
    """Counting sort of alive particles by cell: (cell of each particle or -1, start offsets, order)."""
    n = pos.shape[0]
    ncell = gdim[0] * gdim[1] * gdim[2]
    cell_of = np.empty(n, np.int64)
    start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        if not alive[i]:
            cell_of[i] = -1
            continue
        c = 0
        for axis in range(3):
            k = int(math.floor((pos[i, axis] - glo[axis]) / gw[axis]))
            c = c * gdim[axis] + min(max(k, 0), gdim[axis] - 1)
        cell_of[i] = c
        start[c + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:ncell].copy()
    order = np.empty(start[ncell], np.int64)
    for i in range(n):
        if cell_of[i] >= 0:
            order[fill[cell_of[i]]] = i
            fill[cell_of[i]] += 1
    return cell_of, start, order


@helper
def separation(pos, i, j, periodic, length, out):
    """Position of j relative to i into ``out`` (minimum image in a periodic box)."""
    for axis in range(3):
        d = pos[j, axis] - pos[i, axis]
        if periodic:
            d -= length[axis] * math.floor(d / length[axis] + 0.5)
        out[axis] = d


@helper
def neighbour_cells(c, gdim, periodic, out):
    """Flat indices of cell c and the cells around it (wrapped when periodic) into ``out``; returns how many."""
    cz = c % gdim[2]
    cy = (c // gdim[2]) % gdim[1]
    cx = c // (gdim[1] * gdim[2])
    count = 0
    for dx in range(-1, 2):
        for dy in range(-1, 2):
            for dz in range(-1, 2):
                ox, oy, oz = cx + dx, cy + dy, cz + dz
                if periodic:
                    ox, oy, oz = ox % gdim[0], oy % gdim[1], oz % gdim[2]
                elif ox < 0 or oy < 0 or oz < 0 or ox >= gdim[0] or oy >= gdim[1] or oz >= gdim[2]:
                    continue
                out[count] = (ox * gdim[1] + oy) * gdim[2] + oz
                count += 1
    return count


@kernel
def deepest_overlap(pos, radius, alive, first_new, glo, gw, gdim, periodic, length):
    """(depth / contact distance, i, j) of the deepest overlapping pair with j >= first_new; (0, -1, -1) if none.

    Cells must be at least one contact distance wide.
    """
    cell_of, start, order = sort_into_cells(pos, alive, glo, gw, gdim)
    worst, worst_i, worst_j = 0.0, -1, -1
    r = np.empty(3)
    cells = np.empty(27, np.int64)
    for j in range(first_new, pos.shape[0]):
        c = cell_of[j]
        if c < 0:
            continue
        for m in range(neighbour_cells(c, gdim, periodic, cells)):
            other = cells[m]
            for k in range(start[other], start[other + 1]):
                i = order[k]
                if i == j or (i >= first_new and i > j):
                    continue
                separation(pos, i, j, periodic, length, r)
                sigma = radius[i] + radius[j]
                depth = (sigma - math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])) / sigma
                if depth > worst:
                    worst, worst_i, worst_j = depth, i, j
    return worst, worst_i, worst_j
