"""The event queue of the exact engines: an indexed binary min-heap of particles by the time of their next
event. ``heap`` holds rows in heap order and ``heap_slot`` where each row sits, so a row whose event changed
moves to its place in O(log n) (``sift``), and a rebuild makes the heap in O(n) (``heapify``).
"""
from __future__ import annotations

import numpy as np

from ..jit import helper, kernel


@helper
def sift_down(heap: np.ndarray, heap_slot: np.ndarray, keys: np.ndarray, k: int) -> None:
    """Move the row at heap position k down to its place (the subtrees below k are heaps)."""
    n = heap.shape[0]
    item = heap[k]
    key = keys[item]
    while True:
        child = 2 * k + 1
        if child >= n:
            break
        if child + 1 < n and keys[heap[child + 1]] < keys[heap[child]]:
            child += 1
        if keys[heap[child]] >= key:
            break
        heap[k] = heap[child]
        heap_slot[heap[k]] = k
        k = child
    heap[k] = item
    heap_slot[item] = k


@kernel
def heapify(heap: np.ndarray, heap_slot: np.ndarray, keys: np.ndarray) -> None:
    """Make ``heap`` a min-heap of all rows by ``keys`` (Floyd's bottom-up build, O(n))."""
    for i in range(heap.shape[0]):
        heap[i] = i
        heap_slot[i] = i
    for k in range(heap.shape[0] // 2 - 1, -1, -1):
        sift_down(heap, heap_slot, keys, k)


@helper
def sift(heap: np.ndarray, heap_slot: np.ndarray, keys: np.ndarray, i: int) -> None:
    """Move row i to its place in the min-heap after its key changed (up, then down)."""
    key = keys[i]
    k = heap_slot[i]
    while k > 0:
        parent = (k - 1) >> 1
        if keys[heap[parent]] <= key:
            break
        heap[k] = heap[parent]
        heap_slot[heap[k]] = k
        k = parent
    heap[k] = i
    heap_slot[i] = k
    sift_down(heap, heap_slot, keys, k)
