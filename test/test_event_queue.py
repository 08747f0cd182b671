"""The fast engine's parts on their own: the event queue (heapify, sift), the bucket order and shared buckets."""
import numpy as np
import pytest
from support import random_layout, world_of

from particle_sim.core.collisions.contact import BOUNDS_REMOVE, BOUNDS_WRAP, Box
from particle_sim.core.collisions.fast import bucket_order, heapify, plan_events, sift


def heap_holds(heap, slot, keys):
    """Every parent's key at most its children's, and ``slot`` the inverse of ``heap``."""
    n = len(heap)
    parents_ok = all(keys[heap[(k - 1) // 2]] <= keys[heap[k]] for k in range(1, n))
    return parents_ok and np.array_equal(slot[heap], np.arange(n))


def random_keys(rng, n):
    """Keys with ties, zeros and never (inf), as events have."""
    keys = rng.choice([0.0, 0.5, 1.0, np.inf], n) if n % 2 else rng.uniform(0, 1, n)
    keys[rng.integers(0, n, n // 4)] = np.inf
    return keys


@pytest.mark.parametrize('n', [1, 2, 3, 17, 256, 1001])
def test_heapify_makes_a_heap_of_any_keys(n):
    rng = np.random.default_rng(n)
    keys = random_keys(rng, n)
    heap, slot = np.zeros(n, np.int64), np.zeros(n, np.int64)
    heapify(heap, slot, keys)
    assert heap_holds(heap, slot, keys)
    assert keys[heap[0]] == keys.min()


@pytest.mark.parametrize('n', [2, 9, 500])
def test_sift_keeps_the_heap_through_changes_and_pops_in_time_order(n):
    rng = np.random.default_rng(100 + n)
    keys = random_keys(rng, n)
    heap, slot = np.zeros(n, np.int64), np.zeros(n, np.int64)
    heapify(heap, slot, keys)
    for _ in range(4 * n):  # re-predictions: later, earlier, never, the same
        i = int(rng.integers(n))
        keys[i] = rng.choice([keys[i], keys[i] + 0.3, keys[i] / 2, 0.0, np.inf])
        sift(heap, slot, keys, i)
        assert heap_holds(heap, slot, keys)
    expected = np.sort(keys)
    popped = []
    for _ in range(n):  # pop by pushing the earliest to never, as a processed event with nothing next
        i = heap[0]
        popped.append(keys[i])
        keys[i] = np.inf
        sift(heap, slot, keys, i)
    np.testing.assert_array_equal(popped, expected)


def test_bucket_order_is_a_permutation_sorted_by_bucket():
    positions, _ = random_layout(3, 300)
    box = Box(BOUNDS_REMOVE, np.zeros(3), np.full(3, 2.0))
    grid, state = plan_events(positions, np.ones(300, np.bool_), np.full(300, 0.05), box)
    order = bucket_order(positions, grid, state.bucket_mask, len(state.head))
    np.testing.assert_array_equal(np.sort(order), np.arange(300))
    cells = np.clip(np.floor((positions - grid.low) / grid.width).astype(np.int64), 0, grid.dims - 1)
    flat = (cells[:, 0] * grid.dims[1] + cells[:, 1]) * grid.dims[2] + cells[:, 2]
    assert np.all(np.diff(flat[order] & state.bucket_mask) >= 0)


@pytest.mark.parametrize('bounds', ['wrap', 'reflect'])
def test_buckets_shared_by_several_cells_change_nothing(bounds):
    """40 particles on a 19^3 grid share 128 buckets: a scan meets other cells' particles (in the periodic box,
    images one box length away), extra partners that cost work, not exactness."""
    positions, velocities = random_layout(7, 40)
    grid, state = plan_events(positions, np.ones(40, np.bool_), np.full(40, 0.05),
                              Box(BOUNDS_WRAP, np.zeros(3), np.full(3, 2.0)))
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
