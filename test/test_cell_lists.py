"""The cell engine's cell lists: rows in bucket order, buckets shared by several cells, crossings that scan only
the cells they bring in; each against the reference engine."""
import itertools

import numpy as np
import pytest
from support import random_layout, world_of

from particle_sim.core.collisions.cells import alive_extent, bucket_order, plan_grid
from particle_sim.core.collisions.contact import BOUNDS_REMOVE, BOUNDS_WRAP, Box
from particle_sim.core.collisions.fast_cells import plan_cells, scan_offsets


def test_bucket_order_is_a_permutation_sorted_by_bucket():
    positions, _ = random_layout(3, 300)
    box = Box(mode=BOUNDS_REMOVE, low=np.zeros(3), high=np.full(3, 2.0))
    grid, state = plan_cells(positions, np.ones(300, np.bool_), np.full(300, 0.05), box)
    order = bucket_order(positions, grid, state.bucket_mask, len(state.head))
    np.testing.assert_array_equal(np.sort(order), np.arange(300))
    cells = np.clip(np.floor((positions - grid.low) / grid.width).astype(np.int64), 0, grid.dims - 1)
    flat = (cells[:, 0] * grid.dims[1] + cells[:, 1]) * grid.dims[2] + cells[:, 2]
    assert np.all(np.diff(flat[order] & state.bucket_mask) >= 0)


@pytest.mark.parametrize('mode', [BOUNDS_REMOVE, BOUNDS_WRAP])
def test_a_grid_planned_from_the_callers_extent_is_the_grid_planned_without_it(mode):
    """The list engine hands plan_grid the alive rows' span it already has: the same grid as plan_grid's own pass (a
    dead particle far out, and radii of two sizes, would show a wrong extent)."""
    positions, _ = random_layout(5, 200)
    positions[7] = (50.0, -40.0, 9.0)
    alive = np.ones(200, np.bool_)
    alive[7] = False
    radius = np.where(np.arange(200) % 3 == 0, 0.08, 0.05)
    box = Box(mode=mode, low=np.zeros(3), high=np.full(3, 2.0))
    for width in (None, 1.5):
        own = plan_grid(positions, alive, radius, box, cell_width=width)
        span = alive_extent(positions, alive, radius)
        given = plan_grid(positions, alive, radius, box, cell_width=width, alive_span=span)
        for field in own._fields:
            np.testing.assert_array_equal(getattr(given, field), getattr(own, field))


@pytest.mark.parametrize('bounds', ['wrap', 'reflect'])
def test_buckets_shared_by_several_cells_change_nothing(bounds):
    """40 particles on a 19^3 grid share 128 buckets: a scan meets other cells' particles (in the periodic box,
    images one box length away), extra partners that cost work, not exactness."""
    positions, velocities = random_layout(7, 40)
    grid, state = plan_cells(positions, np.ones(40, np.bool_), np.full(40, 0.05),
                              Box(mode=BOUNDS_WRAP, low=np.zeros(3), high=np.full(3, 2.0)))
    assert len(state.head) == 128 < np.prod(grid.dims)
    worlds = []
    for engine in ('reference', 'fast'):
        world = world_of(engine, bounds=bounds)
        world.add_particles(positions, velocities)
        world.step(30)
        worlds.append(world)
    reference, fast = worlds
    assert fast.stats['pp_collisions'] == reference.stats['pp_collisions'] > 5
    np.testing.assert_allclose(fast.positions, reference.positions, atol=1e-9)


@pytest.mark.parametrize('bounds', ['reflect', 'remove'])
def test_crossings_that_scan_only_the_new_cells_find_the_same_collisions_in_the_same_order(bounds):
    """A crossing re-predicts from the cells it brings in and the earliest pair of the last scan: 250 particles
    in a box of cells one contact distance wide cross cells thousands of times between their collisions."""
    positions, velocities = random_layout(21, 250, 0.3)
    logs = []
    for engine in ('reference', 'fast'):
        world = world_of(engine, bounds=bounds, obstacle=0.3)
        world.add_particles(positions, 3.0 * velocities)
        world.record_pairs(100_000)
        world.step(20)
        logs.append((world.recorded_pairs, world.stats, world.positions))
    (reference, stats, positions_reference), (fast, fast_stats, positions_fast) = logs
    assert len(reference) == stats['pp_collisions'] > 80
    np.testing.assert_array_equal(reference, fast)
    assert fast_stats['events'] > 5 * stats['pp_collisions'] + stats['po_collisions']  # crossings, mostly
    # Rounding differences (the reference advances everyone at every event) grow through ~1000 collisions of a
    # chaotic gas to about 1e-6 m here, with or without the partial scans.
    np.testing.assert_allclose(positions_fast, positions_reference, atol=1e-4)


@pytest.mark.parametrize('dims_y, dims_z', [(3, 3), (5, 7), (29, 29)])
def test_an_inner_cell_scans_the_cells_of_the_loops_over_offsets_in_their_order(dims_y, dims_z):
    """An inner cell's scan reads flat offsets from a table instead of looping over offsets per axis: the same
    cells in the same order (x, then y, then z), so that ties go to the same pair; a crossing's 9 are the layer
    on its face's side."""
    offsets = scan_offsets(dims_y, dims_z)
    steps = list(itertools.product((-1, 0, 1), repeat=3))
    flat = [(dx * dims_y + dy) * dims_z + dz for dx, dy, dz in steps]
    assert offsets[:27].tolist() == flat
    for face in range(6):
        side = 1 if face & 1 else -1
        layer = [f for f, step in zip(flat, steps) if step[face >> 1] == side]
        assert offsets[27 + 9 * face:36 + 9 * face].tolist() == layer
