"""Collision engine speed: hard-sphere gas in a wrap box, no kicks, one core; neighbour lists against cells.

    python -m particle_sim.bench.collisions [--quick] [--c-code EDMD/Single/mdSingle.c]

With ``--c-code`` the compiled C event-driven MD code (``bench.c_code``) runs each gas of the first table in
turn with ours, three times, and the ratio is of the medians of one run; without it the C column holds its
figures of an earlier day (2026-12-13, this machine), fixed, while ours move with the machine's day.
"""
import argparse
import statistics
import time
import tracemalloc
from pathlib import Path

from .c_code import c_code_rate
from .common import gas_world

EARLIER_C = {(0.10, 4000): 2.4e5, (0.25, 4000): 5.7e5, (0.25, 32000): 3.3e5, (0.45, 4000): 9.4e5,
             (0.45, 32000): 7.3e5}  # the C code's collisions/s on 2026-12-13, for runs without --c-code


def collisions_per_second(world, seconds: float) -> tuple[float, int]:
    world.step(1)  # compile / build the grid outside the timing
    before = world.stats['pp_collisions']
    started = time.perf_counter()
    frames = 0
    while time.perf_counter() - started < seconds:
        world.step(1)
        frames += 1
    elapsed = time.perf_counter() - started
    return (world.stats['pp_collisions'] - before) / elapsed, frames


def frame_by_frame(n: int, packing: float, rate: float, seconds: float = 1.0) -> dict:
    """A gas in a reflecting box, no kicks, stepped one frame at a time at ``rate`` as a user or the simulator
    steps it: wall seconds per simulated second, events and collisions per frame. The per-event cost comes from
    the same gas stepped at one frame a second (no frame overhead to speak of), so the rest is per frame."""
    costs = {}
    for frames_per_second in (1.0, rate):
        world = gas_world(n, packing, mode='reflect', rate=frames_per_second)
        world.step(1)  # plan and compile outside the timing
        frames = max(int(round(seconds * frames_per_second)), 1)
        events, collisions = world.stats['events'], world.stats['pp_collisions']
        started = time.perf_counter()
        for _ in range(frames):
            world.step(1)
        elapsed = time.perf_counter() - started
        costs[frames_per_second] = (elapsed / (frames / frames_per_second), (world.stats['events'] - events) / frames,
                                    (world.stats['pp_collisions'] - collisions) / frames)
    per_second, events, collisions = costs[rate]
    slow_seconds, slow_events, _ = costs[1.0]
    per_event = slow_seconds / slow_events
    return {'seconds': per_second, 'events': events, 'collisions': collisions, 'per_event_us': 1e6 * per_event,
            'overhead_ms': 1e3 * max(per_second - events * rate * per_event, 0.0) / rate}


def neighbours_of(world) -> str:
    """'cells', 'lists' or 'swept': what the fast engine of ``world`` flies with now."""
    return world.flight.neighbours_in_use


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--quick', action='store_true', help='shorter runs')
    parser.add_argument('--c-code', type=Path, metavar='MDSINGLE_C',
                        help="the C EDMD code's Single/mdSingle.c, to time it in this run (needs gcc)")
    args = parser.parse_args(argv)
    if args.c_code is not None and not args.c_code.is_file():
        parser.error(f'--c-code {args.c_code}: no such file')
    seconds = 1.0 if args.quick else 4.0
    collisions_per_second(gas_world(500, 0.10), 0.1)  # compile (or load) first: the rows measure the engine
    print('## fast engine: hard-sphere gas, wrap box, r = 0.05, 30 Hz frames')
    if args.c_code is not None:
        print('(C EDMD code: a compiled C event-driven MD code with neighbour lists and an event calendar, timed in')
        print('this run on the same gases, each row alternating with ours 3 times: medians; ratio = ours / theirs;')
    else:
        print('(C EDMD code: a compiled C event-driven MD code with neighbour lists and an event calendar, as it ran')
        print('on this machine on 2026-12-13 (`--c-code` times it in the run); ratio = ours / that, which moves')
        print('with the day: time both in one run to compare;')
    print('neighbours: what `auto` chose; bytes/particle: peak traced memory / N)')
    print('| packing | N | neighbours | collisions/s | C EDMD code | ratio | bytes/particle |')
    print('|---|---|---|---|---|---|---|')
    rates, c_rates = {}, {}
    for packing in (0.10, 0.25, 0.45):
        for n in (4000, 32000) if packing < 0.2 else (4000, 32000, 256000):
            ours, theirs = [], []
            for _ in range(3 if args.c_code is not None else 1):
                tracemalloc.start()
                world = gas_world(n, packing)
                ours.append(collisions_per_second(world, seconds)[0])
                _, peak = tracemalloc.get_traced_memory()
                tracemalloc.stop()
                if args.c_code is not None:
                    theirs.append(c_code_rate(args.c_code, packing, n, seconds))
            rate = statistics.median(ours)
            reference = statistics.median(theirs) if theirs else EARLIER_C.get((packing, n))
            ratio = f'{rate / reference:.2f}' if reference else '-'
            shown = f'{reference:.3g}' if reference else '-'
            print(f'| {packing:.2f} | {n} | {neighbours_of(world)} | {rate:.3g} | {shown} | {ratio} | '
                  f'{peak / n:.0f} |', flush=True)
            rates[packing, n] = rate
            if theirs:
                c_rates[packing, n] = reference
    print()
    for name, measured in (('ours', rates), ('the C code', c_rates)):
        if measured:
            print(f'growing N, {name}: the rate at 256 000 as a fraction of the rate at 4 000: ' + ', '.join(
                f'packing {packing:.2f}: {measured[packing, 256000] / measured[packing, 4000]:.2f}'
                for packing in (0.25, 0.45)))
    print()
    print('## frame by frame: a dilute gas as the simulator steps it (5 000 spheres, packing 0.10, reflecting box,')
    print('no kicks); wall s per simulated s (target 0.05 at 240 frames/s), events and collisions per frame, the')
    print('cost of an event (measured at 1 frame/s) and what is left per frame; 3 runs, alternating')
    print('| frames/s | s per simulated s | events/frame | collisions/frame | events/collision | us/event | '
          'ms/frame overhead |')
    print('|---|---|---|---|---|---|---|')
    for rate in (30.0, 240.0):
        runs = sorted((frame_by_frame(5000, 0.10, rate, seconds / 4) for _ in range(3)), key=lambda r: r['seconds'])
        best, worst = runs[0], runs[-1]
        print(f'| {rate:.0f} | {best["seconds"]:.3f}-{worst["seconds"]:.3f} | {best["events"]:.0f} | '
              f'{best["collisions"]:.0f} | {best["events"] / max(best["collisions"], 1e-9):.2f} | '
              f'{best["per_event_us"]:.2f} | {best["overhead_ms"]:.3f} |', flush=True)
    print()
    print('## neighbour lists against cells (same run, alternating), wrap box, N = 4 000')
    print('(`auto` takes lists from packing 0.3 on; events/collision: collisions, stale predictions, and cell')
    print('crossings or sphere exits)')
    print('| packing | cells collisions/s | lists collisions/s | lists / cells | cells events/collision | '
          'lists events/collision |')
    print('|---|---|---|---|---|---|')
    for packing in (0.10, 0.25, 0.30, 0.35, 0.45):
        rates = {'cells': [], 'lists': []}
        ratios = {}
        for _ in range(2):
            for neighbours in rates:
                world = gas_world(4000, packing, neighbours=neighbours)
                rates[neighbours].append(collisions_per_second(world, seconds / 4)[0])
                ratios[neighbours] = world.stats['events'] / max(world.stats['pp_collisions'], 1)
        cells, lists = max(rates['cells']), max(rates['lists'])
        print(f'| {packing:.2f} | {cells:.3g} | {lists:.3g} | {lists / cells:.2f} | {ratios["cells"]:.2f} | '
              f'{ratios["lists"]:.2f} |')
    print()
    print('## fast against reference (same run), packing 0.10, reflecting box')
    print('(the reference runs with a budget of 50 events per frame: its rate is per wall second all the same)')
    print('| N | fast collisions/s | reference collisions/s | speed-up |')
    print('|---|---|---|---|')
    for n in (200, 1000, 2000):
        fast, _ = collisions_per_second(gas_world(n, 0.10, mode='reflect'), seconds)
        ref, _ = collisions_per_second(gas_world(n, 0.10, engine='reference', mode='reflect', budget=50), seconds)
        print(f'| {n} | {fast:.3g} | {ref:.3g} | {fast / ref:.0f}x |')


if __name__ == '__main__':
    main()
