"""The C code's timing for bench.collisions (its source set to the benchmark's gas, its reports read) and the
counts of bench.counts (cachegrind's summary read, runs subtracted)."""
import math
import subprocess

import pytest

from particle_sim.bench.c_code import REPORT, REPORT_INTERVAL, configured_source, steady_rate
from particle_sim.bench.counts import Counts, cachegrind, host_cpu_env, host_has_avx512, per_collision

SOURCE = """double maxtime = 100;           //Simulation stops at this time
int makesnapshots = 1;          //Whether to make snapshots during the run
double writeinterval = 1;     //Time between output to screen / data file
double snapshotinterval = 1;  //Time between snapshots
int initialconfig = 0;    //= 0 load from file, 1 = FCC crystal
double packfrac = 0.25;                     //Packing fraction (for initialconfig = 1)
int N = 4000;             //Number of particles (for FCC)
"""


def test_the_source_is_set_to_the_gas_and_runs_until_stopped():
    text = configured_source(SOURCE, 0.45, 32000)
    assert 'int N = 32000;' in text and 'double packfrac = 0.45;' in text
    assert 'int initialconfig = 1;' in text and 'int makesnapshots = 0;' in text
    assert f'double writeinterval = {REPORT_INTERVAL};' in text and 'double maxtime = 1e9;' in text
    assert text.count('//') == SOURCE.count('//')  # the comments stay
    assert 'double maxtime = 0.75;' in configured_source(SOURCE, 0.45, 4000, maxtime=0.75)


def test_a_source_without_a_setting_or_a_gas_it_cannot_start_is_refused_by_name():
    with pytest.raises(ValueError, match='packfrac'):
        configured_source(SOURCE.replace('double packfrac = 0.25;', ''), 0.45, 4000)
    with pytest.raises(ValueError, match='4 k\\^3'):
        configured_source(SOURCE, 0.45, 5000)


def test_the_rate_leaves_out_the_start_up():
    lines = ['Simtime: 0.100000, Collisions: 1000, Press: 1.0, T: 1.0, Listsizes: (1.0, 0), Neigh: 4 - 9',
             'Simtime: 0.200000, Collisions: 5000, Press: 1.0']
    assert [int(REPORT.match(line).group(2)) for line in lines] == [1000, 5000]
    assert steady_rate([(0.0, 1000), (10.0, 5000), (12.0, 9000), (14.0, 13000)]) == 2000.0
    with pytest.raises(ValueError, match='too few'):
        steady_rate([(0.0, 1000), (1.0, 2000)])


CACHEGRIND_STDERR = """==7690== Cachegrind, a cache and branch-prediction profiler
==7690== I   refs:      120,000
==7690== D1  misses:        1,000  (      900 rd   +     100 wr)
==7690== LLd misses:           10  (        5 rd   +       5 wr)
==7716== I   refs:      4,210,802,560
==7716== D   refs:      1,761,844,486  (1,261,772,836 rd   + 500,071,650 wr)
==7716== D1  misses:       58,416,947  (   52,322,081 rd   +   6,094,866 wr)
==7716== LLd misses:        1,487,299  (      293,689 rd   +   1,193,610 wr)
"""


def test_cachegrind_counts_come_from_the_process_that_ran_longest(monkeypatch, tmp_path):
    def fake_run(command, **kwargs):
        assert command[:2] == ['valgrind', '--tool=cachegrind'] and '--trace-children=yes' in command
        return subprocess.CompletedProcess(command, 0, stdout='counted 5 8\n', stderr=CACHEGRIND_STDERR)

    monkeypatch.setattr(subprocess, 'run', fake_run)
    counts, out = cachegrind(['./md'], tmp_path, {})
    assert counts == {'I': 4210802560, 'D1': 58416947, 'LLd': 1487299} and out == 'counted 5 8\n'
    monkeypatch.setattr(subprocess, 'run', lambda command, **kwargs: subprocess.CompletedProcess(
        command, 0, stdout='', stderr='==1== Cachegrind, a cache and branch-prediction profiler\n'))
    with pytest.raises(RuntimeError, match='no cachegrind summary'):
        cachegrind(['./md'], tmp_path, {})


def test_counts_per_collision_are_the_longer_run_less_the_shorter():
    short, long = Counts(1000, 100, 10, 50, 80), Counts(7000, 400, 30, 150, 240)
    assert per_collision(short, long) == {'collisions': 100, 'instructions': 60.0, 'd1': 3.0, 'll': 0.2,
                                          'events': 1.6}
    assert math.isnan(per_collision(short._replace(events=-1), long._replace(events=-1))['events'])
    with pytest.raises(RuntimeError, match='no more collisions'):
        per_collision(long, long)


def test_counted_kernels_leave_out_avx512_which_valgrind_cannot_run(monkeypatch):
    import llvmlite.binding
    import numba.core.codegen

    monkeypatch.setattr(llvmlite.binding, 'get_host_cpu_name', lambda: 'znver5')
    monkeypatch.setattr(numba.core.codegen, 'get_host_cpu_features', lambda: '+avx2,+avx512f,+fma')
    env = host_cpu_env()
    assert env['NUMBA_CPU_NAME'] == 'x86-64-v3' and 'avx512' not in env['NUMBA_CPU_FEATURES']
    assert host_has_avx512()
    monkeypatch.setattr(numba.core.codegen, 'get_host_cpu_features', lambda: '+avx2,-avx512f,+fma')
    env = host_cpu_env()
    assert env['NUMBA_CPU_NAME'] == 'znver5' and env['NUMBA_CPU_FEATURES'] == '+avx2,-avx512f,+fma'
    assert not host_has_avx512()
    assert env['NUMBA_NUM_THREADS'] == '1' and env['PYTHONHASHSEED'] == '0'
