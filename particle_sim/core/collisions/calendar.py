"""The event queue of the exact engines: a calendar of time bins with a small heap for the current bin.

Each particle holds one predicted event (the engine's ``event_time``). Events are bucketed by time into bins
about as wide as two events take to fall due; only the events of the current bin (and any earlier) sit in an
indexed binary heap, the others in unsorted doubly linked lists, one per bin, and events past a lap of the bins
in an overflow list. Moving an event is then a few links in the common case, where a heap of all particles
costs O(log n) dependent, mispredicted steps (measured alone: 180 ns per replace-top at 5 000 particles,
530 ns at 256 000). This is the queue of Paul (J. Comput. Phys. 221, 2007), as in the C EDMD code.

Bins are counted on an absolute clock: event times are local to one engine call, and at the end of a call
the time flown goes into the calendar's offset instead of into every bin. A particle's bin is stored when it
is placed, so taking it out never recomputes it; between bins events go in the order of their absolute times,
which can differ from the local times' order by rounding only (1e-16 of the offset), where events are
simultaneous anyway.

The queue's operations are helpers that the engines inline into their event loops. They take the arrays one
by one and the calendar's counters as scalars, which an engine keeps in locals for the whole call, and each ends
with ``hold`` of its arrays (see there): without it the queue cost more than the heap it replaces.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..jit import helper, hold, kernel
from .buffers import FRESH, Buffers
from .cells import NON_NEGATIVE

EVENTS_PER_BIN = 2.0  # bins are as wide as this many events take to fall due, near the present
SAMPLE = 1024  # rows sampled for the typical time to an event
FAR_BIN = 1 << 62  # the bin of every later time (a lap of bins past it still fits in int64)
WIDEN = 16.0  # how much wider the bins get at each step when only the overflow holds events
MOST_WIDENINGS = 8  # steps at one jump (a factor of 4e9): the next jump goes on, each costs a pass over the overflow
# Columns of ``Calendar.rows``, and the values of its BIN column that are not a bin:
BIN, SLOT, NEXT, PREV = 0, 1, 2, 3
IN_HEAP, NOWHERE, OVERFLOW = -1, -2, -3
# Entries of ``Calendar.counts`` and ``Calendar.clock``:
CURRENT, HEAP_SIZE, IN_BINS = 0, 1, 2
OFFSET, WIDTH = 0, 1


class Calendar(NamedTuple):
    """The queue, for rows 0..n-1 of an engine."""

    heap: np.ndarray  # (n,) int64 rows of the current bin and earlier, in heap order (the first counts[HEAP_SIZE])
    rows: np.ndarray  # (n, 4) int64 per row: its absolute bin (or IN_HEAP, NOWHERE, OVERFLOW), heap slot,
    #                   next and previous row in its bin's list (-1: none)
    first: np.ndarray  # (bins + 1,) int64 first row of each bin's list; the last entry: of the overflow
    counts: np.ndarray  # (3,) int64 between calls: the current absolute bin, the heap's size, rows in bin lists
    clock: np.ndarray  # (2,) float64: the absolute time of local time 0 and the bin width [s]


def new_calendar(n: int, buffers: Buffers = FRESH) -> Calendar:
    """An empty calendar for n rows, with a power of two bins, at least n."""
    bins = 1 << max(int(n - 1).bit_length(), 1)
    rows = buffers.full('calendar rows', (n, 4), -1, np.int64)
    rows[:, BIN] = NOWHERE
    return Calendar(heap=buffers.zeros('calendar heap', n, np.int64), rows=rows,
                    first=buffers.full('calendar bins', bins + 1, -1, np.int64), counts=np.zeros(3, np.int64),
                    clock=np.array([0.0, 1.0]))


@kernel
def fill_calendar(calendar: Calendar, event_time: np.ndarray) -> tuple[int, int, int, float, float]:
    """Empty the calendar and place every row, with local time 0 as its clock's 0 and bins as wide as
    ``bin_width`` says; returns its counters (``calendar_counters``)."""
    heap, rows, first = calendar.heap, calendar.rows, calendar.first
    first[:] = -1
    width = bin_width(event_time)
    heap_size, in_bins = 0, 0
    for i in range(event_time.shape[0]):
        heap_size, in_bins = place(heap, rows, first, event_time, i, 0, heap_size, in_bins, 0.0, width)
    store_counters(calendar, 0, heap_size, in_bins, 0.0, width)
    return 0, heap_size, in_bins, 0.0, width


@kernel
def calendar_counters(calendar: Calendar) -> tuple[int, int, int, float, float]:
    """(current bin, heap size, rows in bin lists, absolute time of local time 0, bin width), for an engine's
    locals during a call."""
    counts, clock = calendar.counts, calendar.clock
    return counts[CURRENT], counts[HEAP_SIZE], counts[IN_BINS], clock[OFFSET], clock[WIDTH]


@kernel
def store_counters(calendar: Calendar, current: int, heap_size: int, in_bins: int, offset: float,
                   width: float) -> None:
    """Keep an engine's counters for its next call (``offset``: the absolute time of the next call's 0)."""
    calendar.counts[CURRENT], calendar.counts[HEAP_SIZE], calendar.counts[IN_BINS] = current, heap_size, in_bins
    calendar.clock[OFFSET], calendar.clock[WIDTH] = offset, width


@kernel
def bin_width(event_time: np.ndarray) -> float:
    """Bin width [s] for EVENTS_PER_BIN events a bin: where events come at random, the median time to an
    event (of up to SAMPLE rows, spread evenly) is ln 2 of the mean, and n / mean of them fall due a second."""
    n = event_time.shape[0]
    count = min(n, SAMPLE)
    sample = np.empty(count)
    finite = 0
    for k in range(count):
        t = event_time[(k * n) // count]
        if t < math.inf:
            sample[finite] = t
            finite += 1
    median = np.median(sample[:finite]) if finite else 0.0
    return EVENTS_PER_BIN * median / math.log(2.0) / n if median > 0.0 else 1.0


@helper
def absolute_bin(t: float, offset: float, width: float) -> int:
    """The absolute bin of local time t: 0 at the earliest, FAR_BIN at the latest (as for t = inf)."""
    b = (t + offset) / width
    return max(int(math.floor(b)), 0) if b < FAR_BIN else FAR_BIN


@helper
def place(heap: np.ndarray, rows: np.ndarray, first: np.ndarray, event_time: np.ndarray, i: int, current: int,
          heap_size: int, in_bins: int, offset: float, width: float) -> tuple[int, int]:
    """Put row i, which is in no list and not in the heap, where its event time says; returns the heap's
    size and the count of rows in bin lists."""
    bins = first.shape[0] - 1
    t = event_time[i]
    b = absolute_bin(t, offset, width)
    if t == math.inf:
        rows[i, BIN] = NOWHERE
    elif b <= current:
        heap_size = push(heap, rows, event_time, i, heap_size)
    else:
        slot = bins
        if b < current + bins:
            slot = b & (bins - 1) & NON_NEGATIVE
            in_bins += 1
            rows[i, BIN] = b
        else:
            rows[i, BIN] = OVERFLOW
        head = first[slot]
        rows[i, NEXT] = head
        rows[i, PREV] = -1
        if head >= 0:
            rows[head, PREV] = i
        first[slot] = i
    hold(heap, rows, first, event_time)
    return heap_size, in_bins


@helper
def take_out(heap: np.ndarray, rows: np.ndarray, first: np.ndarray, event_time: np.ndarray, i: int,
             heap_size: int, in_bins: int) -> tuple[int, int]:
    """Take row i out of the heap or its list (a row whose event is never is in neither); returns the heap's
    size and the count of rows in bin lists."""
    bins = first.shape[0] - 1
    b = rows[i, BIN]
    if b == IN_HEAP:
        k = rows[i, SLOT] & NON_NEGATIVE  # masked: no wrap-around of a negative index at each use
        heap_size -= 1
        if k != heap_size:
            heap[k] = heap[heap_size]
            rows[heap[k], SLOT] = k
            heap_down(heap, rows, event_time, heap_up(heap, rows, event_time, k), heap_size)
    elif b != NOWHERE:
        slot = bins
        if b != OVERFLOW:
            slot = b & (bins - 1) & NON_NEGATIVE
            in_bins -= 1
        before = rows[i, PREV]
        after = rows[i, NEXT]
        if before >= 0:
            rows[before, NEXT] = after
        else:
            first[slot] = after
        if after >= 0:
            rows[after, PREV] = before
    rows[i, BIN] = NOWHERE
    hold(heap, rows, first, event_time)
    return heap_size, in_bins


@helper
def move(heap: np.ndarray, rows: np.ndarray, first: np.ndarray, event_time: np.ndarray, i: int, current: int,
         heap_size: int, in_bins: int, offset: float, width: float) -> tuple[int, int]:
    """Row i's event time changed: put it in its new place; returns the heap's size and the count of rows in
    bin lists."""
    heap_size, in_bins = take_out(heap, rows, first, event_time, i, heap_size, in_bins)
    return place(heap, rows, first, event_time, i, current, heap_size, in_bins, offset, width)


@helper
def earliest(heap: np.ndarray, rows: np.ndarray, first: np.ndarray, event_time: np.ndarray, current: int,
             heap_size: int, in_bins: int, offset: float, width: float) -> tuple[int, int, int, int, float]:
    """(the row with the earliest event or -1 when none is pending, current bin, heap size, rows in bin lists,
    bin width). While the heap is empty the calendar moves to the next bin and heaps its list; at each lap of
    the bins it places the overflow again. When the bins are all empty it jumps to the overflow's earliest
    bin, first widening the bins (by WIDEN, at most MOST_WIDENINGS times, while only the overflow holds events)
    until a quarter of a lap's events, or all the overflow, fall within a lap: bins sized at a rebuild for a
    storm of tiny collisions would otherwise leave the rest in the overflow, scanned again at every event."""
    bins = first.shape[0] - 1
    while heap_size == 0 and (in_bins > 0 or first[bins] >= 0):
        if in_bins == 0:
            soonest = math.inf
            waiting = 0
            i = first[bins]
            while i >= 0:
                soonest = min(soonest, event_time[i])
                waiting += 1
                i = rows[i, NEXT]
            within = -1
            widenings = 0
            while within < min(waiting, bins // 4 + 1) and widenings <= MOST_WIDENINGS:
                if within >= 0:
                    width *= WIDEN
                    widenings += 1
                current = absolute_bin(soonest, offset, width)
                within = 0
                i = first[bins]
                while i >= 0:
                    if absolute_bin(event_time[i], offset, width) < current + bins:
                        within += 1
                    i = rows[i, NEXT]
        else:
            current += 1
        if in_bins == 0 or current & (bins - 1) == 0:
            i = first[bins]
            first[bins] = -1
            while i >= 0:
                after = rows[i, NEXT]
                heap_size, in_bins = place(heap, rows, first, event_time, i, current, heap_size, in_bins, offset,
                                           width)
                i = after
        slot = current & (bins - 1)
        i = first[slot]
        first[slot] = -1
        while i >= 0:
            after = rows[i, NEXT]
            in_bins -= 1
            heap_size = push(heap, rows, event_time, i, heap_size)
            i = after
    row = heap[0] if heap_size > 0 else -1
    hold(heap, rows, first, event_time)
    return row, current, heap_size, in_bins, width


@helper
def likely_next(heap: np.ndarray, first: np.ndarray, event_time: np.ndarray, current: int, heap_size: int) -> int:
    """The row whose event most likely follows the earliest one (heap[0]) once it is done: the sooner of the
    heap's next two, else the first of the next bin's list (-1: none), for an engine to ask for its rows early."""
    bins = first.shape[0] - 1
    row = first[(current + 1) & (bins - 1)]
    if heap_size > 1:
        row = heap[2] if heap_size > 2 and event_time[heap[2]] < event_time[heap[1]] else heap[1]
    hold(heap, first, event_time, event_time)
    return row


@helper
def push(heap: np.ndarray, rows: np.ndarray, event_time: np.ndarray, i: int, heap_size: int) -> int:
    """Put row i, in no list, into the heap of ``heap_size`` rows; returns the heap's new size."""
    rows[i, BIN] = IN_HEAP
    heap[heap_size] = i
    heap_up(heap, rows, event_time, heap_size)
    return heap_size + 1


@helper
def heap_up(heap: np.ndarray, rows: np.ndarray, event_time: np.ndarray, k: int) -> int:
    """Move the heap entry at k up to its place; returns where it ended."""
    i = heap[k]
    key = event_time[i]
    while k > 0 and event_time[heap[(k - 1) >> 1]] > key:
        heap[k] = heap[(k - 1) >> 1]
        rows[heap[k], SLOT] = k
        k = (k - 1) >> 1
    heap[k] = i
    rows[i, SLOT] = k
    return k


@helper
def heap_down(heap: np.ndarray, rows: np.ndarray, event_time: np.ndarray, k: int, size: int) -> None:
    """Move the heap entry at k down to its place in the heap's first ``size`` entries."""
    i = heap[k]
    key = event_time[i]
    child = 2 * k + 1
    while child < size:
        if child + 1 < size and event_time[heap[child + 1]] < event_time[heap[child]]:
            child += 1
        if event_time[heap[child]] >= key:
            child = size
        else:
            heap[k] = heap[child]
            rows[heap[k], SLOT] = k
            k = child
            child = 2 * k + 1
    heap[k] = i
    rows[i, SLOT] = k
