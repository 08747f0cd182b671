"""The cell grid: its plan, cell sorting and overlap search, shared by the engines, input checks and the tests."""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..jit import helper, kernel
from .buffers import FRESH, Buffers
from .contact import BOUNDS_WRAP, Box

CELLS_PER_PARTICLE = 8.0
MAX_CELLS_PER_AXIS = 1 << 20
NON_NEGATIVE = (1 << 63) - 1  # every bit of an int64 but its sign


class Grid(NamedTuple):
    """A cell grid, one value every cell user takes; cell (x, y, z) has the flat index (x dims[1] + y) dims[2] + z."""

    low: np.ndarray  # (3,) low corner [m]
    width: np.ndarray  # (3,) cell widths [m]
    dims: np.ndarray  # (3,) int64 cells per axis


def plan_grid(pos: np.ndarray, alive: np.ndarray, radius: np.ndarray, box: Box,
              cell_width: float | None = None,
              alive_span: tuple[int, np.ndarray, np.ndarray, float] | None = None) -> Grid:
    """A grid with cells at least one contact distance wide, for particles ``pos`` (n, 3) [m] in ``box``.

    A periodic grid spans the box; any other spans the particles and its outer cells reach to infinity
    (indices are clamped), which stays exact: particles two cells apart are one cell width apart.
    ``cell_width`` (in contact distances): cells that wide however many there are, for cell lists in shared
    buckets; None: also at most CELLS_PER_PARTICLE cells per particle, for arrays of every cell.
    ``alive_span``: ``alive_extent``'s result where the caller has it (a pass over every row: 0.6 ms at 96 000).
    """
    count, live_low, live_high, largest = alive_span or alive_extent(pos, alive, radius)
    n = max(count, 1)
    sigma = 2.0 * largest if count else 1.0
    low, high = box.low, box.high
    if box.mode != BOUNDS_WRAP:  # a periodic grid must span its box; any other spans the particles
        if count:
            low, high = live_low - sigma, live_high + sigma
        else:
            low, high = np.zeros(3), np.ones(3)
    extent = np.maximum(high - low, sigma)
    # The margin above sigma keeps a touching pair (exactly sigma apart) in neighbouring cells despite rounding.
    width = sigma * max(1.0 + 1e-6, cell_width or 0.0)
    if cell_width is None:
        # At most CELLS_PER_PARTICLE per particle: a pile on the obstacle then sits in cells of about its own
        # spacing, not in a few crowded cells of a grid sized to the box.
        width = max(width, float(np.prod(extent) / (CELLS_PER_PARTICLE * n)) ** (1.0 / 3.0))
    width = max(width, float(extent.max()) / MAX_CELLS_PER_AXIS)  # flat indices stay in int64
    dims = np.maximum(np.floor(extent / width), 1).astype(np.int64)
    return Grid(low=np.array(low, float), width=extent / dims, dims=dims)


@kernel
def alive_extent(pos: np.ndarray, alive: np.ndarray, radius: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, float]:
    """(how many are alive, their lowest and highest coordinates (3,) [m], their largest radius [m])."""
    low = np.full(3, np.inf)
    high = np.full(3, -np.inf)
    count = 0
    largest = 0.0
    for i in range(pos.shape[0]):
        if alive[i]:
            count += 1
            largest = max(largest, radius[i])
            for axis in range(3):
                low[axis] = min(low[axis], pos[i, axis])
                high[axis] = max(high[axis], pos[i, axis])
    return count, low, high, largest


@kernel
def alive_volume(radius: np.ndarray, alive: np.ndarray) -> float:
    """[m^3] the volume of the alive spheres, in one pass without copies."""
    cubes = 0.0
    for i in range(radius.shape[0]):
        if alive[i]:
            cubes += radius[i] ** 3
    return 4.0 / 3.0 * math.pi * cubes


@helper
def cell_along_axis(x: float, low: float, width: float, cells: int) -> int:
    """The cell holding coordinate x on an axis of ``cells`` cells of ``width`` from ``low``, clamped to the grid
    (the outer cells reach to infinity)."""
    return min(max(int(math.floor((x - low) / width)), 0), cells - 1)


@helper
def flat_cell(pos: np.ndarray, i: int, grid: Grid) -> int:
    """Flat index of the cell holding particle i (outer cells reach to infinity)."""
    c = 0
    for axis in range(3):
        c = c * grid.dims[axis] + cell_along_axis(pos[i, axis], grid.low[axis], grid.width[axis], grid.dims[axis])
    return c


@kernel
def sort_into_cells(pos: np.ndarray, alive: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Counting sort of alive particles by cell: (cell of each particle or -1, start offsets, order)."""
    n = pos.shape[0]
    dims = grid.dims
    ncell = dims[0] * dims[1] * dims[2]
    cell_of = np.empty(n, np.int64)
    start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        if not alive[i]:
            cell_of[i] = -1
            continue
        c = flat_cell(pos, i, grid)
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
def separation(pos: np.ndarray, i: int, j: int, periodic: bool, length: np.ndarray, out: np.ndarray) -> None:
    """Position of j relative to i into ``out`` (minimum image in a periodic box)."""
    for axis in range(3):
        d = pos[j, axis] - pos[i, axis]
        if periodic:
            d -= length[axis] * math.floor(d / length[axis] + 0.5)
        out[axis] = d


@helper
def neighbour_cells(c: int, dims: np.ndarray, periodic: bool, out: np.ndarray) -> int:
    """Flat indices of cell c and the cells around it (wrapped when periodic) into ``out``; returns how many."""
    cz = c % dims[2]
    cy = (c // dims[2]) % dims[1]
    cx = c // (dims[1] * dims[2])
    count = 0
    for dx in range(-1, 2):
        for dy in range(-1, 2):
            for dz in range(-1, 2):
                ox, oy, oz = cx + dx, cy + dy, cz + dz
                if periodic:
                    ox, oy, oz = ox % dims[0], oy % dims[1], oz % dims[2]
                elif ox < 0 or oy < 0 or oz < 0 or ox >= dims[0] or oy >= dims[1] or oz >= dims[2]:
                    continue
                out[count] = (ox * dims[1] + oy) * dims[2] + oz
                count += 1
    return count


@kernel
def deepest_overlap(pos: np.ndarray, radius: np.ndarray, alive: np.ndarray, first_new: int, box: Box,
                    grid: Grid) -> tuple[float, int, int]:
    """(depth / contact distance, i, j) of the deepest overlapping pair with j >= first_new; (0, -1, -1) if none.

    Cells must be at least one contact distance wide.
    """
    periodic = box.mode == BOUNDS_WRAP
    length = box.high - box.low
    cell_of, start, order = sort_into_cells(pos, alive, grid)
    worst, worst_i, worst_j = 0.0, -1, -1
    r = np.empty(3)
    cells = np.empty(27, np.int64)
    for j in range(first_new, pos.shape[0]):
        c = cell_of[j]
        if c < 0:
            continue
        for m in range(neighbour_cells(c, grid.dims, periodic, cells)):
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


# -- cell lists in shared buckets (the exact engines) ---------------------------------------------------

def plan_buckets(grid: Grid, n: int) -> tuple[Grid, int, int]:
    """(grid, buckets, bucket mask) for cell lists of n particles: a bucket per cell where there are at most
    CELLS_PER_PARTICLE cells per particle (mask -1), else a power of two, two to four per particle, on a grid
    with odd cells per row and per plane, so that the flat indices of nearby cells differ in their low bits."""
    cells = int(np.prod(grid.dims))
    if cells <= CELLS_PER_PARTICLE * n:
        return grid, cells, -1
    buckets = 1 << max(int(2 * n - 1).bit_length(), 1)
    dims = grid.dims - np.array([0, 1, 1]) * ((grid.dims > 1) & (grid.dims % 2 == 0))
    return Grid(low=grid.low, width=grid.width * grid.dims / dims, dims=dims), buckets, buckets - 1


def bucket_order(pos: np.ndarray, grid: Grid, mask: int, buckets: int, buffers: Buffers = FRESH) -> np.ndarray:
    """Rows sorted by the bucket of their cell: neighbours then sit close in memory, so a scan of a cell's
    neighbourhood reads a few cache lines instead of one per partner."""
    key = buffers.empty('sort key', pos.shape[0], np.int64)
    bucket_keys(key, pos, grid, mask)
    return order_by_key(key, buffers.empty('sort start', buckets + 1, np.int32),
                        buffers.empty('order', pos.shape[0], np.int64))


@kernel
def bucket_keys(key: np.ndarray, pos: np.ndarray, grid: Grid, mask: int) -> None:
    """Each row's key for ``bucket_order``: the bucket of its cell."""
    for i in range(pos.shape[0]):
        key[i] = flat_cell(pos, i, grid) & mask


@kernel
def order_by_key(key: np.ndarray, start: np.ndarray, order: np.ndarray) -> np.ndarray:
    """``order``: the rows sorted by ``key`` (values 0..len(start) - 2), in their order within a key, by a counting
    sort that counts in ``start``."""
    n = key.shape[0]
    start[:] = 0
    for i in range(n):
        start[key[i] + 1] += 1
    for k in range(start.shape[0] - 1):
        start[k + 1] += start[k]
    for i in range(n):
        order[start[key[i]]] = i
        start[key[i]] += 1
    return order


@helper
def bucket_of(flat: int, mask: int) -> int:
    """The bucket of a flat cell index: its low bits (odd cells per row and plane spread neighbours apart). Masked
    to the bits of a non-negative int64 too, so that the compiler knows it and leaves out numba's wrap-around of
    a negative index where it reads the bucket's head."""
    return flat & mask & NON_NEGATIVE


# A shift of (sx, sy, sz) box lengths, each -1, 0 or 1, has the image code 9 (sx + 1) + 3 (sy + 1) + sz + 1:
SAME_IMAGE = 13  # the code of no shift


@kernel
def image_shifts(length: np.ndarray, periodic: bool) -> np.ndarray:
    """(27, 3) [m] the shift of each image code in a periodic box of sides ``length``; all 0 in any other box
    (whose sides may be infinite)."""
    shift = np.zeros((27, 3))
    for code in range(27 if periodic else 0):
        shift[code, 0] = (code // 9 - 1) * length[0]
        shift[code, 1] = (code // 3 % 3 - 1) * length[1]
        shift[code, 2] = (code % 3 - 1) * length[2]
    return shift


@helper
def image_code(sx: float, sy: float, sz: float) -> int:
    """The image code of a shift [m] of 0 or one box length per axis, either way."""
    return 9 * ((sx > 0.0) - (sx < 0.0) + 1) + 3 * ((sy > 0.0) - (sy < 0.0) + 1) + (sz > 0.0) - (sz < 0.0) + 1


@helper
def neighbour_along(c: int, step: int, cells: int, length: float, periodic: bool) -> tuple[int, float, bool]:
    """Cell c + step on one axis: (index, image shift of what it holds, whether it exists)."""
    o = c + step
    if 0 <= o < cells:
        return o, 0.0, True
    if not periodic:
        return o, 0.0, False
    return o % cells, (-length if o < 0 else length), True
