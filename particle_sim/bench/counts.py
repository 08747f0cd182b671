"""Instructions and cache misses per collision, this engine against the compiled C code, counted by valgrind's
cachegrind on the gas of ``bench.collisions``: counts that this machine's noise (a rate moves 25 % from run to run)
does not move, and that say whether an engine waits for memory or executes too much.

    python -m particle_sim.bench.counts [--c-code EDMD/Single/mdSingle.c] [--n 32000] [--packing 0.45]

Each code runs twice under cachegrind, once longer; the differences (instructions, misses, collisions) leave out
start-up, compiling and the plan. Ours runs the kernels the cache already holds, compiled for this CPU (cachegrind
reports a CPU of its own, for which numba would compile again: half an hour), so they are loaded once natively
first (on a CPU with AVX-512, which valgrind 3.19 cannot run, they are compiled for x86-64-v3 instead, and the C
code with -mno-avx512f: counts from such a machine compare with each other, not with an AVX2 machine's); the C
code is built with its Makefile's flags. Takes some minutes (cachegrind runs code about 50x slower).
Needs valgrind (Debian: apt install valgrind) and, for the C code, gcc.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import NamedTuple

from .c_code import REPORT, REPORT_INTERVAL, build_c_code

SUMMARY = re.compile(r'==\d+== (I|D1|LLd) +(refs|misses): +([\d,]+)')
OUR_GAS = '''import sys
from particle_sim.bench.common import gas_world
n, packing, frames = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
world = gas_world(n, packing)
world.step(1 + frames)
print('counted', world.stats['pp_collisions'], world.stats['events'])
'''
COUNTED = re.compile(r'counted (\d+) (\d+)')
# What counted code is built for on a CPU with AVX-512, which valgrind 3.19 cannot run: AVX2, no AVX-512.
VALGRIND_CPU, VALGRIND_CPU_FEATURES = 'x86-64-v3', '+avx2,+fma,+bmi,+bmi2,+lzcnt,+popcnt,+movbe'
VALGRIND_C_FLAGS = ('-mno-avx512f',)


class Counts(NamedTuple):
    """What one run under cachegrind counted."""

    instructions: int
    d1_misses: int  # first-level data cache
    ll_misses: int  # last-level data cache
    collisions: int
    events: int  # -1 where the code does not say


def cachegrind(command: list[str], cwd: Path, env: dict[str, str]) -> tuple[dict[str, int], str]:
    """Run ``command`` under cachegrind; (its data counts of the process that ran longest, its stdout)."""
    ran = subprocess.run(['valgrind', '--tool=cachegrind', '--cache-sim=yes', '--trace-children=yes',
                          f'--cachegrind-out-file={cwd}/cachegrind.%p', *command], cwd=cwd, env=env,
                         capture_output=True, text=True)
    if ran.returncode != 0:
        raise RuntimeError(f'{" ".join(command)} under cachegrind: exit {ran.returncode}\n{ran.stderr[-2000:]}')
    processes: dict[str, dict[str, int]] = {}
    for line in ran.stderr.splitlines():
        found = SUMMARY.match(line)
        if found:
            pid = line.split('==')[1]
            processes.setdefault(pid, {})[found.group(1)] = int(found.group(3).replace(',', ''))
    if not processes:
        raise RuntimeError(f'{" ".join(command)}: no cachegrind summary in its output\n{ran.stderr[-2000:]}')
    longest = max(processes.values(), key=lambda counts: counts.get('I', 0))
    return longest, ran.stdout


def host_has_avx512() -> bool:
    """Whether this CPU has AVX-512, which valgrind 3.19 cannot run: counted code is then built without it."""
    from numba.core.codegen import get_host_cpu_features

    return '+avx512f' in get_host_cpu_features().split(',')


def host_cpu_env() -> dict[str, str]:
    """The environment of a counted run of ours: numba's CPU name and features fixed to this machine's (the
    cache's keys), and the run made repeatable: one thread for BLAS, OpenMP and numba (idle BLAS threads spin
    into the counts) and a fixed hash seed."""
    import llvmlite.binding as llvm
    from numba.core.codegen import get_host_cpu_features

    if host_has_avx512():
        name, features = VALGRIND_CPU, VALGRIND_CPU_FEATURES
    else:
        name, features = llvm.get_host_cpu_name(), get_host_cpu_features()
    return {**os.environ, 'NUMBA_CPU_NAME': name, 'NUMBA_CPU_FEATURES': features,
            'PYTHONHASHSEED': '0', 'OPENBLAS_NUM_THREADS': '1', 'OMP_NUM_THREADS': '1',
            'NUMBA_NUM_THREADS': '1'}


def our_counts(n: int, packing: float, frames: int, folder: Path) -> Counts:
    """Our gas stepped 1 + ``frames`` frames under cachegrind."""
    env = host_cpu_env()
    command = [sys.executable, '-c', OUR_GAS, str(n), str(packing), str(frames)]
    counts, out = cachegrind(command, folder, env)
    found = COUNTED.search(out)
    if found is None:
        raise RuntimeError(f'our gas under cachegrind printed no counts: {out[-500:]}')
    return Counts(counts['I'], counts['D1'], counts['LLd'], int(found.group(1)), int(found.group(2)))


def c_counts(program: Path) -> Counts:
    """The built C code run to its maxtime under cachegrind; collisions as its last report says."""
    counts, out = cachegrind([str(program)], program.parent, dict(os.environ))
    reports = [int(found.group(2)) for found in map(REPORT.match, out.splitlines()) if found]
    if not reports:
        raise RuntimeError(f'{program} under cachegrind printed no reports: {out[-500:]}')
    return Counts(counts['I'], counts['D1'], counts['LLd'], reports[-1], -1)


def per_collision(short: Counts, long: Counts) -> dict[str, float]:
    """The longer run less the shorter, per collision."""
    collisions = long.collisions - short.collisions
    if collisions <= 0:
        raise RuntimeError(f'the longer run counted no more collisions ({long.collisions} against {short.collisions})')
    events = (long.events - short.events) / collisions if long.events >= 0 else float('nan')
    return {'collisions': collisions, 'instructions': (long.instructions - short.instructions) / collisions,
            'd1': (long.d1_misses - short.d1_misses) / collisions,
            'll': (long.ll_misses - short.ll_misses) / collisions, 'events': events}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='bench.counts', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--c-code', type=Path, metavar='MDSINGLE_C', help="the C EDMD code's Single/mdSingle.c")
    parser.add_argument('--n', type=int, default=32000, help='particles (the C code: 4 k^3; default 32000)')
    parser.add_argument('--packing', type=float, default=0.45, help='packing fraction (default 0.45)')
    parser.add_argument('--frames', type=int, default=2, help='our frames (1/30 s) counted (default 2)')
    parser.add_argument('--c-time', type=float, default=0.5,
                        help="the C code's simulated time counted, in its units (default 0.5)")
    args = parser.parse_args(argv)
    if shutil.which('valgrind') is None:
        parser.error('valgrind is not installed (Debian: apt install valgrind)')
    if args.c_code is not None and not args.c_code.is_file():
        parser.error(f'--c-code {args.c_code}: no such file')
    rows = {}
    with tempfile.TemporaryDirectory(prefix='counts_') as folder:
        work = Path(folder)
        # The kernels compiled (or loaded) natively for this CPU first, on the counted gas itself: from
        # PARALLEL_FROM rows its rebuild runs kernels that a smaller gas would leave for cachegrind to compile.
        subprocess.run([sys.executable, '-c', OUR_GAS, str(args.n), str(args.packing), '0'], env=host_cpu_env(),
                       check=True, capture_output=True)
        rows['ours'] = per_collision(our_counts(args.n, args.packing, 0, work),
                                     our_counts(args.n, args.packing, args.frames, work))
        if args.c_code is not None:
            runs: list[Counts] = []
            for maxtime in (2 * REPORT_INTERVAL, 2 * REPORT_INTERVAL + args.c_time):
                built = work / f'edmd_{len(runs)}'
                built.mkdir()
                runs.append(c_counts(build_c_code(args.c_code, args.packing, args.n, built,
                                                  maxtime + REPORT_INTERVAL / 2,
                                                  VALGRIND_C_FLAGS if host_has_avx512() else ())))
            rows['C EDMD code'] = per_collision(*runs)
    print(f'## instructions and cache misses per collision: hard-sphere gas, N = {args.n}, packing {args.packing}, '
          'wrap box')
    print("(valgrind's cachegrind, its simulated caches: first-level data (D1) and last level (LL); a longer run less "
          'a shorter one)')
    print('| code | collisions counted | instructions/collision | D1 misses/collision | LL misses/collision | '
          'events/collision |')
    print('|---|---|---|---|---|---|')
    for name, row in rows.items():
        events = '-' if math.isnan(row['events']) else f'{row["events"]:.2f}'
        print(f'| {name} | {row["collisions"]:.0f} | {row["instructions"]:.0f} | {row["d1"]:.0f} | {row["ll"]:.1f} | '
              f'{events} |')
    if len(rows) == 2:
        ours, theirs = rows['ours'], rows['C EDMD code']
        print(f'\nours / the C code: instructions {ours["instructions"] / theirs["instructions"]:.2f}x, '
              f'D1 misses {ours["d1"] / theirs["d1"]:.2f}x')
    return 0


if __name__ == '__main__':
    sys.exit(main())
