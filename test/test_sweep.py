"""The sweep: knob grids against a reference run, the same table serially and on a Dask LocalCluster."""
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from matplotlib.text import Text

import particle_sim.sweep as sweep
from particle_sim.sweep import cheapest, combinations, compare, execute, figure, noisy, parse_settings, run, verdict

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
    vary = parse_settings(['effects.collisions.engine=fast,discrete', 'effects.collisions.discrete_ticks=1,4'])
    engine, steps = 'effects.collisions.engine', 'effects.collisions.discrete_ticks'
    expected = [{engine: 'fast'}, {engine: 'discrete', steps: 1}, {engine: 'discrete', steps: 4}]
    assert combinations(data, vary) == expected
    with pytest.raises(ValueError, match='effects.collisions.engin: no such scene key or simulator parameter'):
        parse_settings(['effects.collisions.engin=fast'])


def test_vary_takes_the_simulators_parameter_names_as_well_as_scene_keys():
    assert parse_settings(['blend=0.2,0.8', 'k=1', 'effects.collisions.restitution=0.9']) == {
        'effects.field.blend': [0.2, 0.8], 'effects.gravity.k': [1], 'effects.collisions.restitution': [0.9]}
    with pytest.raises(ValueError, match='blnd: no such scene key or simulator parameter'):
        parse_settings(['blnd=0.5'])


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


def timed(ms_median, ms_spread, **settings):
    return dict(settings, error='', ms_median=ms_median, ms_spread=ms_spread, ms_low=ms_median - ms_spread / 2,
                ms_high=ms_median + ms_spread / 2, ms_p95=1.5 * ms_median, repeats=3, position_1s=0.01)


def test_a_setting_is_named_cheapest_only_when_its_lead_exceeds_the_spread():
    limits = {'position_1s': 0.02}
    clear = [timed(0.60, 0.02, substeps=2), timed(0.90, 0.08, substeps=4), timed(0.30, 0.01, substeps=1)]
    clear[2]['position_1s'] = 0.1  # cheaper still, but outside the limit
    assert [r['substeps'] for r in cheapest(clear, limits)] == [2]
    assert verdict(cheapest(clear, limits), ['substeps'], limits) == (
        'cheapest within position_1s <= 0.02: substeps=2 at 0.6 ms per frame (spread 0.02 ms)')
    # 2 substeps lead by 0.08 ms, but the runner-up's repeats spread over 0.1 ms: a tie
    close = [timed(0.65, 0.10, substeps=4), timed(0.57, 0.02, substeps=2), timed(1.0, 0.01, substeps=8)]
    assert [r['substeps'] for r in cheapest(close, limits)] == [2, 4]
    line = verdict(cheapest(close, limits), ['substeps'], limits)
    assert 'a tie within the timing spread: substeps=2 at 0.57' in line and 'substeps=4 at 0.65' in line
    assert verdict(cheapest(close, {'position_1s': 0.001}), ['substeps'], limits).endswith(': none')


def test_a_p95_beyond_three_medians_is_warned_of():
    steady, bursty = timed(1.0, 0.1, substeps=1), timed(1.0, 0.1, substeps=2)
    bursty['ms_p95'] = 3.5
    warnings = noisy([steady, bursty], ['substeps'])
    assert len(warnings) == 1 and warnings[0].startswith('warning: substeps=2: p95 3.5 ms is 3.5x the median 1 ms')


def test_repeats_run_interleaved_and_the_table_says_what_its_columns_mean(tmp_path, monkeypatch):
    user = tmp_path / 'mine.yaml'
    user.write_text(SCENE)
    real_run, order = sweep.run, []

    def recorded(task):
        order.append((task['settings'].get('substeps'), task['repeat']))
        return real_run(task)

    monkeypatch.setattr(sweep, 'run', recorded)
    assert sweep.main([str(user), '--vary', 'substeps=1,2', '--seconds', '0.2', '--scheduler', 'serial',
                       '--out', str(tmp_path / 'out')]) == 0
    assert order == [(64, 0), (1, 0), (2, 0), (1, 1), (2, 1), (1, 2), (2, 2)]
    table, legend = (tmp_path / 'out' / 'table.md').read_text().split('\nColumns:\n')
    header = [c.strip() for c in table.splitlines()[0].strip('|').split('|')]
    first = [c.strip() for c in table.splitlines()[2].strip('|').split('|')]
    assert 'ms_spread' in header and first[header.index('repeats')] == '3'
    for column in header:
        assert f'- `{column}`' in legend, column
    assert '`-`: not measured for this run' in legend
    assert sweep.main([str(user), '--vary', 'substeps=1,2', '--repeats', '2']) == 1


def test_an_unknown_measure_or_a_bad_limit_is_named(capsys):
    assert sweep.main(['gas', '--max-error', 'position=0.01']) == 1
    assert "--max-error position=0.01: unknown measure 'position'" in capsys.readouterr().err
    assert sweep.main(['gas', '--max-error', 'missed=lots']) == 1
    assert 'the limit a number' in capsys.readouterr().err


def help_examples() -> list[list[str]]:
    """The example commands of `sweep --help`, continuation lines joined."""
    text = subprocess.run([str(Path(sys.executable).with_name('sweep')), '--help'], capture_output=True,
                          text=True, check=True).stdout
    block = text.split('examples:\n', 1)[1].split('\n\n', 1)[0].replace('\\\n', ' ')
    return [line.split() for line in block.splitlines()]


@pytest.mark.slow
def test_every_example_in_the_help_runs(tmp_path):
    examples = help_examples()
    assert len(examples) == 3 and all(words[0] == 'sweep' for words in examples)
    for index, words in enumerate(examples):
        out = tmp_path / str(index)
        command = [str(Path(sys.executable).with_name('sweep')), *words[1:], '--scheduler', 'serial', '--out', str(out)]
        result = subprocess.run(command, capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, (words, result.stderr)
        assert (out / 'pareto.png').is_file()
        if '--max-error' in words:
            assert 'cheapest within' in result.stdout and ': none' not in result.stdout


def overlapping(boxes) -> list:
    return [(a, b) for i, a in enumerate(boxes) for b in boxes[i + 1:] if a.overlaps(b)]


def test_the_pareto_plot_is_legible():
    # close points, a zero, values over many decades and within one: the cases that overlapped before
    rows = [timed(0.38, 0.03, substeps=1, integrator='first_order'), timed(0.39, 0.05, substeps=1, integrator='strang'),
            timed(0.61, 0.02, substeps=2, integrator='first_order'), timed(0.60, 0.11, substeps=2, integrator='strang'),
            timed(0.91, 0.08, substeps=4, integrator='first_order'), timed(0.97, 0.12, substeps=4, integrator='strang')]
    for row, error, missed in zip(rows, (0.12, 0.149, 0.0122, 0.0905, 0.00621, 0.00671),
                                  (0.07, 0.0, 0.0, 0.05, 1e-9, 0.0)):
        row.update(position_1s=error, missed=missed)
    fig = figure(rows, ['substeps', 'integrator'])
    renderer = fig.canvas.get_renderer()
    fig.draw(renderer)
    assert len(fig.axes) == 2
    for ax in fig.axes:
        assert '[ms]' in ax.get_xlabel() and '[' in ax.get_ylabel() and ']' in ax.get_ylabel()
        for axis in (ax.xaxis, ax.yaxis):
            ticks = [t for t in axis.get_ticklabels() if t.get_visible() and t.get_text()]
            assert len(ticks) >= 2, ax.get_ylabel()
            assert not overlapping([t.get_window_extent(renderer) for t in ticks])
        inside = ax.get_window_extent(renderer)
        labels = [Text.get_window_extent(t, renderer) for t in ax.texts]  # the text, not its leader line
        assert len(labels) == len(rows)
        assert all(inside.x0 <= b.x0 and b.x1 <= inside.x1 and inside.y0 <= b.y0 and b.y1 <= inside.y1 for b in labels)
        assert not overlapping(labels)
