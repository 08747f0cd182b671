"""The sweep: knob grids against a reference run, the same table serially and on a Dask LocalCluster."""
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from particle_sim.sweep import combinations, compare, execute, parse_settings, run

SCENE = """
rate: 30.0
particles: {radius: 0.05, max_count: 300, initial: 120, initial_speed: 1.0}
obstacle: {center: [0.0, 0.0, 0.0], radius: 0.3}
effects:
  collisions: {particles: true, obstacle: true, engine: fast}
  bounds: {min: [-1.0, -1.0, -1.0], max: [1.0, 1.0, 1.0], mode: reflect}
"""


def tasks(data, vary, seconds=1.5):
    reference = {'effects.collisions.engine': 'fast'}
    return [{'scene': data, 'source': '<test>', 'settings': s, 'seconds': seconds,
             'reference': None if s is reference else reference} for s in [reference] + combinations(data, vary)]


def without_timings(table):
    return [{k: v for k, v in row.items() if not k.startswith('ms_')} for row in table]


def test_combinations_leave_out_what_does_not_apply():
    data = yaml.safe_load(SCENE)
    vary = parse_settings(['effects.collisions.engine=fast,discrete', 'effects.collisions.discrete_steps=1,4'])
    engine, steps = 'effects.collisions.engine', 'effects.collisions.discrete_steps'
    expected = [{engine: 'fast'}, {engine: 'discrete', steps: 1}, {engine: 'discrete', steps: 4}]
    assert combinations(data, vary) == expected
    with pytest.raises(ValueError, match='effects.collisions.engin: no such scene key'):
        parse_settings(['effects.collisions.engin=fast'])


def test_the_exact_engine_matches_the_reference_and_discrete_does_not():
    data = yaml.safe_load(SCENE)
    rows = [run(t) for t in tasks(data, parse_settings(['effects.collisions.engine=fast,discrete']))]
    fast, discrete = compare(rows[1:], rows[0])
    assert fast['position_end'] < 1e-9 and fast['missed'] == 0 and fast['invented'] == 0 and fast['overlap'] < 1e-9
    assert fast['inside_obstacle'] == 0 and fast['energy'] < 1e-12
    assert discrete['missed'] > 0.05 and discrete['overlap'] > 0.01


def test_a_failed_run_is_a_row_with_its_error():
    data = yaml.safe_load(SCENE)
    rows = [run(t) for t in tasks(data, parse_settings(['particles.initial=10,100000']))]
    assert rows[1]['error'] == '' and 'particles.initial' in rows[2]['error']


@pytest.mark.slow
def test_serial_and_a_two_worker_cluster_give_the_same_table():
    data = yaml.safe_load(SCENE)
    work = tasks(data, parse_settings(['effects.collisions.engine=fast,discrete', 'substeps=1,2']))
    serial = execute(work, 'serial', 1)
    cluster = execute(work, 'local', 2)
    assert without_timings(compare(serial[1:], serial[0])) == without_timings(compare(cluster[1:], cluster[0]))
    assert len(serial) == len(work) == 5


@pytest.mark.slow
def test_the_command_on_a_shipped_scene_and_a_user_file(tmp_path):
    sweep = str(Path(sys.executable).with_name('sweep'))
    user = tmp_path / 'mine.yaml'
    user.write_text(SCENE)
    for scene, vary in (('orbit', ['substeps=2,8', 'integrator=first_order,strang']),
                        (str(user), ['effects.collisions.engine=fast,discrete'])):
        out = tmp_path / Path(scene).stem
        command = [sweep, scene, *[a for v in vary for a in ('--vary', v)], '--seconds', '1.5', '--out', str(out),
                   '--scheduler', 'serial', '--max-error', 'position_end=0.001']
        result = subprocess.run(command, capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
        assert 'cheapest within position_end <= 0.001:' in result.stdout
        assert (out / 'table.md').is_file() and (out / 'table.csv').is_file() and (out / 'pareto.png').is_file()
    assert 'integrator=strang' in result.stdout or 'engine=fast' in result.stdout


def test_ctrl_c_keeps_the_finished_runs(monkeypatch):
    import particle_sim.sweep as sweep

    data = yaml.safe_load(SCENE)
    work = tasks(data, parse_settings(['effects.collisions.engine=fast,discrete', 'substeps=1,2']), seconds=0.2)
    real_run, calls = sweep.run, []

    def interrupted_on_the_third(task):
        calls.append(task)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real_run(task)

    monkeypatch.setattr(sweep, 'run', interrupted_on_the_third)
    rows = execute(work, 'serial', 1)
    assert len(rows) == 2 and all(not r['error'] for r in rows)
