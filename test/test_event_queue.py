"""The event queue on its own: the calendar pops events in time order through every kind of change."""
import numpy as np
import pytest

from particle_sim.core.collisions.calendar import (
    BIN,
    FAR_BIN,
    IN_HEAP,
    NEXT,
    NOWHERE,
    OVERFLOW,
    SLOT,
    earliest,
    fill_calendar,
    likely_next,
    move,
    new_calendar,
)


class Queue:
    """The calendar driven as an engine drives it: counters in locals, event times local to a call."""

    def __init__(self, keys):
        self.keys = keys
        self.calendar = new_calendar(len(keys))
        fill_calendar(self.calendar, keys)
        self.current, self.heap_size, self.in_bins = (int(c) for c in self.calendar.counts)
        self.offset, self.width = (float(c) for c in self.calendar.clock)

    def arrays(self):
        return self.calendar.heap, self.calendar.rows, self.calendar.first, self.keys

    def move(self, i):
        self.heap_size, self.in_bins = move(*self.arrays(), i, self.current, self.heap_size, self.in_bins,
                                            self.offset, self.width)

    def earliest(self):
        i, self.current, self.heap_size, self.in_bins, self.width = earliest(
            *self.arrays(), self.current, self.heap_size, self.in_bins, self.offset, self.width)
        return i

    def next_call(self, flown):
        """As at the end of an engine call: event times lowered by ``flown``, the clock's 0 moved by it."""
        self.keys -= flown
        self.offset += flown

    def holds(self):
        """Every row where its bin says, the heap a heap of the rows due by the current bin, the counts right."""
        heap, rows, first, keys = self.arrays()
        bins = len(first) - 1
        in_heap = set(heap[:self.heap_size].tolist())
        assert all(rows[i, BIN] == IN_HEAP and heap[rows[i, SLOT]] == i for i in in_heap)
        assert all(keys[heap[(k - 1) // 2]] <= keys[heap[k]] for k in range(1, self.heap_size))
        listed = {}
        for slot in range(bins + 1):
            i = first[slot]
            while i >= 0:
                listed[i] = slot
                i = rows[i, NEXT]
        assert self.in_bins == sum(1 for slot in listed.values() if slot < bins)
        for i in range(len(keys)):
            b = rows[i, BIN]
            if keys[i] == np.inf:
                assert b == NOWHERE and i not in listed and i not in in_heap
            elif b == IN_HEAP:
                assert i in in_heap and i not in listed
            elif b == OVERFLOW:
                assert listed.get(i) == bins
            else:
                assert b > self.current and listed.get(i) == b % bins
        due = [keys[i] for i in in_heap]
        waiting = [keys[i] for i in listed]
        assert not due or not waiting or max(due) <= min(waiting)
        return True


def random_keys(rng, n):
    """Event times with ties, zeros, never (inf) and times past every bin (1e300), as events have."""
    keys = rng.choice([0.0, 0.5, 1.0, np.inf], n) if n % 2 else rng.exponential(1.0, n)
    keys[rng.integers(0, n, n // 4)] = np.inf
    keys[rng.integers(0, n, max(n // 50, 1))] = 1e300
    return keys


@pytest.mark.parametrize('n', [1, 2, 3, 17, 256, 1001])
def test_a_filled_calendar_holds_every_row_in_its_place(n):
    queue = Queue(random_keys(np.random.default_rng(n), n))
    assert queue.holds()
    i = queue.earliest()
    assert (queue.keys[i] == queue.keys.min()) if np.isfinite(queue.keys.min()) else i == -1


@pytest.mark.parametrize('n', [2, 9, 500, 3000])
def test_events_come_out_in_time_order_through_changes_and_calls(n):
    """Re-predictions (later, earlier, never, now, far), processed events, and calls that end and shift the
    clock: each popped event is the earliest pending one, as a plain sort finds it."""
    rng = np.random.default_rng(100 + n)
    queue = Queue(random_keys(rng, n))
    now = 0.0
    for step in range(6 * n):
        i = queue.earliest()
        pending = queue.keys[np.isfinite(queue.keys)]
        if i < 0:
            assert len(pending) == 0
            break
        assert queue.keys[i] == pending.min() >= now
        now = queue.keys[i]
        queue.keys[i] = now + rng.choice([rng.exponential(1.0), 0.0, np.inf, 1e300 - now])
        queue.move(i)
        j = int(rng.integers(n))  # a partner's event changes too
        if j != i and np.isfinite(queue.keys[j]):
            queue.keys[j] = now + rng.choice([rng.exponential(0.1), rng.exponential(10.0), np.inf])
            queue.move(j)
        if step % 97 == 96:
            flown = now * rng.uniform(0.5, 1.0)
            queue.next_call(flown)
            now -= flown
        if step % 301 == 0:
            assert queue.holds()
    assert queue.holds()


def test_after_the_last_near_event_the_calendar_jumps_to_events_past_its_horizon():
    keys = np.array([1.0, 1e300, np.inf, 5e299, 1.0, 1.0])  # the near ones set bins about a second wide
    queue = Queue(keys)
    for _ in range(3):
        i = queue.earliest()
        assert keys[i] == 1.0
        keys[i] = np.inf
        queue.move(i)
    assert queue.earliest() == 3 and queue.current == FAR_BIN
    keys[3] = np.inf
    queue.move(3)
    assert queue.earliest() == 1
    keys[1] = np.inf
    queue.move(1)
    assert queue.earliest() == -1 and queue.holds()


def test_bins_sized_for_a_storm_of_tiny_times_widen_when_only_the_overflow_is_left():
    """Bins sized for events 1e-12 s apart would leave events a second away in the overflow, scanned at every
    pop; once the storm is over the calendar widens its bins until a quarter of a lap's events (here: all that
    are left) fit a lap."""
    rng = np.random.default_rng(7)
    n = 4096
    keys = np.concatenate([rng.uniform(0, 1e-9, 3 * n // 4), 1.0 + rng.uniform(0, 1.0, n // 4)])
    queue = Queue(keys)
    narrow = queue.width
    for _ in range(3 * n // 4):
        i = queue.earliest()
        assert keys[i] < 1e-9
        keys[i] = np.inf
        queue.move(i)
    i = queue.earliest()
    assert keys[i] == keys[np.isfinite(keys)].min()
    assert queue.width > 1e6 * narrow
    assert queue.in_bins + queue.heap_size == np.isfinite(keys).sum()  # no more than a quarter lap: all in bins
    assert queue.holds()


def test_the_likely_next_row_is_the_next_event_of_the_heap_or_a_row_of_the_next_bin():
    """``likely_next``, the row an engine asks memory for early, names at each pop the next pending event where
    the heap holds more than the earliest, else a row listed in the next bin (or -1 when that bin is empty)."""
    rng = np.random.default_rng(7)
    queue = Queue(rng.exponential(1.0, 400))
    bins = len(queue.calendar.first) - 1
    seen_heap = seen_bin = 0
    for _ in range(1200):
        i = queue.earliest()
        heap, rows, first, keys = queue.arrays()
        coming = likely_next(heap, first, keys, queue.current, queue.heap_size)
        if queue.heap_size > 1:
            assert keys[coming] == np.sort(keys[heap[:queue.heap_size]])[1]
            seen_heap += 1
        else:
            assert coming == first[(queue.current + 1) % bins]
            assert coming == -1 or rows[coming, BIN] == queue.current + 1
            seen_bin += coming >= 0
        keys[i] += rng.exponential(1.0)
        queue.move(i)
    assert seen_heap > 100 and seen_bin > 100  # both cases were met
