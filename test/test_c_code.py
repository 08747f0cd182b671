"""The C code's timing for bench.collisions: its source set to the benchmark's gas, its reports read."""
import pytest

from particle_sim.bench.c_code import REPORT, REPORT_INTERVAL, configured_source, steady_rate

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
