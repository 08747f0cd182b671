"""The event queue on its own: heapify and sift keep an indexed min-heap through every change."""
import numpy as np
import pytest

from particle_sim.core.collisions.queue import heapify, sift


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
