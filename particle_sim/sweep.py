"""`sweep`: what accuracy costs for your own scene. Every combination of the knobs you vary runs the scene
from the same seed and initial state and is compared with a reference run (fast engine, many kick
substeps, no event budget), on Dask: an in-process LocalCluster by default, or an existing cluster
(--scheduler tcp://HOST:8786). A knob is a scene key (docs/parameters.md) or the simulator's ROS
parameter that carries it (blend, k, restitution, ...). Each setting is timed in --repeats interleaved
runs; one is named cheapest only when its lead over the next exceeds their timing spread.

examples:
  sweep fountain --vary substeps=1,2,4 --vary integrator=first_order,strang --seconds 1 \\
        --max-error position_1s=0.02
  sweep gas --vary effects.collisions.engine=fast,discrete --vary discrete_ticks=1,8 --seconds 0.5 \\
        --max-error missed=0.01
  sweep fountain --vary blend=0.2,0.8 --vary k=0.5,2 --seconds 0.5 --repeats 5 --scheduler serial

Workers need only the core (numpy + numba), never ROS. Each run is deterministic, so the table does not
depend on where it ran (timings aside).
"""
from __future__ import annotations

import argparse
import csv
import itertools
import math
import os
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .core import Scene, SceneError, World
from .core.collisions.contact import PP
from .core.params import BY_PATH, BY_ROS_NAME, OLD_ROS_NAMES
from .core.yaml_file import load_yaml

REFERENCE = {'substeps': 64, 'integrator': 'strang', 'effects.collisions.engine': 'fast',
             'effects.collisions.max_events_per_frame': 10**12}
MEASURES = ('position_1s', 'position_end', 'missed', 'invented', 'overlap', 'energy', 'inside_obstacle')
REPEATS = 3  # timing repeats of each setting, interleaved: the least that gives a spread
NOISY_P95 = 3.0  # a setting whose p95 frame exceeds this many medians gets a warning


def scene_key(name: str) -> str:
    """The scene key of ``name``: a scene key itself, or the ROS parameter that carries one (blend ->
    effects.field.blend); ValueError names it otherwise."""
    if name in BY_PATH:
        return name
    if name in BY_ROS_NAME:
        return BY_ROS_NAME[name].path
    if name in OLD_ROS_NAMES:
        print(f'note: {name} is now called {OLD_ROS_NAMES[name]}', file=sys.stderr)
        return BY_ROS_NAME[OLD_ROS_NAMES[name]].path
    raise ValueError(f'{name}: no such scene key or simulator parameter (see docs/parameters.md)')


def parse_settings(texts: list[str]) -> dict:
    """'key=v1,v2' (values typed by YAML, as in a scene file; key a scene key or a ROS parameter name) ->
    {scene key: [v1, v2]}; ValueError names the key."""
    settings = {}
    for text in texts:
        key, sep, values = text.partition('=')
        if not sep or not values:
            raise ValueError(f'{text!r}: expected KEY=VALUE[,VALUE...]')
        settings[scene_key(key)] = [yaml.safe_load(v) for v in values.split(',')]
    return settings


def nested(data: dict, settings: dict) -> dict:
    """A copy of the scene mapping with dotted ``settings`` put in (sections created as needed)."""
    out = yaml.safe_load(yaml.safe_dump(data))
    for path, value in settings.items():
        section = out
        *parents, key = path.split('.')
        for parent in parents:
            if not isinstance(section.get(parent), dict):
                section[parent] = {}
            section = section[parent]
        section[key] = value
    return out


def effective(data: dict, settings: dict) -> dict:
    """The settings that change something in this scene: their section exists, and engine-specific keys go
    with their engine (discrete_ticks only with the discrete engine)."""
    scene = Scene.from_dict(data)
    kept = {path: value for path, value in settings.items() if scene.has(BY_PATH[path].section)}
    engine = kept.get('effects.collisions.engine', scene.get('effects.collisions.engine')
                      if scene.has('effects.collisions') else 'fast')
    if engine != 'discrete':
        kept.pop('effects.collisions.discrete_ticks', None)
    return kept


def combinations(data: dict, vary: dict) -> list[dict]:
    """Every combination of the values, with what does not apply left out and repeats run once."""
    keys = list(vary)
    unique = []
    for values in itertools.product(*(vary[k] for k in keys)):
        settings = effective(data, dict(zip(keys, values)))
        if settings not in unique:
            unique.append(settings)
    return unique


def conserves_energy(scene: Scene) -> bool:
    """Kinetic + gravity energy is conserved: no field, no generator, elastic collisions, no removal."""
    return not (scene.has('effects.field') or scene.has('effects.generator')
                or (scene.has('effects.collisions') and scene.get('effects.collisions.restitution') < 1.0)
                or (scene.has('effects.bounds') and scene.get('effects.bounds.mode') == 'remove'))


def energy(world: World) -> float:
    kinetic = 0.5 * float((world.masses * (world.velocities ** 2).sum(axis=1)).sum())
    gravity: Any = world.effect('gravity')  # the gravity effect: center, softening, k
    if gravity is None:
        return kinetic
    distance = np.sqrt(((world.positions - gravity.center) ** 2).sum(axis=1) + gravity.softening ** 2)
    return kinetic - float((gravity.k * world.masses / distance).sum())


def same_state_pairs(reference: World, trial: World, frames: int = 4) -> tuple[float, float]:
    """Fractions of the reference's colliding pairs that the trial misses and that it invents, frame by
    frame from the reference's state (each frame the trial starts where the reference is, so the comparison
    does not drift with the chaos of a gas). For worlds whose population does not change within a frame."""
    missed = invented = total = 0
    for _ in range(frames):
        trial.particles.restore(reference.particles.snapshot(complete=True))
        trial.flight.invalidate()
        counts = []
        for world in (reference, trial):
            world.record_pairs(max(10 * world.count_alive, 1000))
            world.step(1)
            counts.append(Counter(map(tuple, world.recorded_pairs.tolist())))
        wanted, got = counts
        missed += sum((wanted - got).values())
        invented += sum((got - wanted).values())
        total += sum(wanted.values())
    return (missed / total, invented / total) if total else (0.0, 0.0)


def measure(world: World, frames: int, reference: World | None = None) -> dict:
    """Step ``world`` ``frames`` frames and measure it: ms per frame (median, p95), positions by id at 1 s
    and at the end, deepest overlap over the frames, energy drift where the scene conserves it, particles
    found inside the obstacle; with a ``reference`` (one frame ahead of the world's start, same scene
    otherwise), the colliding pairs missed and invented frame by frame from its state. The sweep's runs
    and `make report` both measure through here."""
    scene = world.scene
    row: dict = {}
    if reference is not None and world.count_alive:
        row['missed'], row['invented'] = same_state_pairs(reference, World(scene))
    one_second = max(int(round(1.0 / scene.dt)), 1)
    e0 = energy(world) if conserves_energy(scene) else None
    obstacle = scene.obstacle()
    inside, overlap, times = set(), 0.0, []
    for frame in range(1, frames + 1):
        started = time.perf_counter()
        world.step(1)
        times.append(time.perf_counter() - started)
        n = world.count_alive
        overlap = max(overlap, world.deepest_overlap())
        if n and obstacle is not None:
            pos, radius = world.particles.pos[:n], world.particles.radius[:n]
            depth = obstacle[1] + radius - np.linalg.norm(pos - obstacle[0], axis=1)
            inside.update(world.particles.ids[:n][depth > 1e-6 * (obstacle[1] + radius)].tolist())
        if frame == one_second:
            row['at_1s'] = (world.ids, world.positions)
    row['at_end'] = (world.ids, world.positions)
    row.update(ms_median=1e3 * float(np.median(times)), ms_p95=1e3 * float(np.percentile(times, 95)),
               frame_ms=1e3 * np.array(times), overlap=overlap, inside_obstacle=len(inside), alive=world.count_alive,
               collisions=int(world.flight.counters[PP]),
               energy=abs(energy(world) / e0 - 1.0) if e0 else None)
    return row


def run(task: dict) -> dict:
    """One run (on a worker): the scene with the task's settings, measured by ``measure``. Errors come back
    as a row, not an exception."""
    row = {'settings': task['settings'], 'repeat': task.get('repeat', 0), 'error': ''}
    try:
        scene = Scene.from_dict(nested(task['scene'], task['settings']), source=task['source'])
        World(scene).step(2)  # loads the kernels in this process: the timed frames do not pay for it
        world = World(scene)
        steady = not scene.has('effects.generator') and not (
            scene.has('effects.bounds') and scene.get('effects.bounds.mode') == 'remove')
        reference = None
        if steady and task.get('reference') is not None and row['repeat'] == 0:  # pairs, frame by frame
            reference = World(Scene.from_dict(nested(task['scene'], task['reference']), source=task['source']))
            reference.step(1)
        row.update(measure(world, max(int(round(task['seconds'] / scene.dt)), 1), reference))
    except (SceneError, ValueError) as error:
        row['error'] = str(error)
    return row


def position_error(row: dict, reference: dict, key: str):
    """RMS distance [m] between the run and the reference, over the particles alive in both."""
    if key not in row or key not in reference:
        return None
    ids, positions = row[key]
    ref_ids, ref_positions = reference[key]
    common, mine, theirs = np.intersect1d(ids, ref_ids, return_indices=True)
    if not len(common):
        return None
    return float(np.sqrt(((positions[mine] - ref_positions[theirs]) ** 2).sum(axis=1).mean()))


def compare(rows: list[dict], reference: dict) -> list[dict]:
    """Rows of plain values, one per setting: settings, costs over its repeats (the median of the repeats'
    medians, their spread max - min, the p95 of all their frames) and the error measures of its first run
    against the reference. Runs are deterministic: a repeat that ends elsewhere is an error of the row."""
    table = []
    for runs in grouped(rows):
        row = runs[0]
        out = {key: row['settings'].get(key) for key in row['settings']}
        out['error'] = next((r['error'] for r in runs if r['error']), '')
        if not out['error'] and any(r['collisions'] != row['collisions'] or r['alive'] != row['alive']
                                    for r in runs):
            out['error'] = 'repeats differ (collisions ' + ', '.join(str(r['collisions']) for r in runs) + ')'
        if not out['error']:
            medians = [r['ms_median'] for r in runs]
            out.update(ms_median=float(np.median(medians)), ms_spread=max(medians) - min(medians),
                       ms_low=min(medians), ms_high=max(medians),
                       ms_p95=float(np.percentile(np.concatenate([r['frame_ms'] for r in runs]), 95)),
                       repeats=len(runs), alive=row['alive'],
                       position_1s=position_error(row, reference, 'at_1s'),
                       position_end=position_error(row, reference, 'at_end'), overlap=row['overlap'],
                       energy=row['energy'], inside_obstacle=row['inside_obstacle'])
            out['missed'], out['invented'] = row.get('missed'), row.get('invented')
        table.append(out)
    return table


def grouped(rows: list[dict]) -> list[list[dict]]:
    """Runs of the same settings together, in order of first appearance, first repeat first."""
    groups: dict = {}
    for row in rows:
        groups.setdefault(repr(sorted(row['settings'].items())), []).append(row)
    return [sorted(runs, key=lambda r: r.get('repeat', 0)) for runs in groups.values()]


def execute(tasks: list[dict], scheduler: str, workers: int) -> list[dict]:
    """Run the tasks: 'serial' in this process, 'local' on a LocalCluster, else the Dask scheduler at that
    address. A progress bar counts runs done; Ctrl-C stops and keeps the finished rows."""
    from tqdm import tqdm

    done: list[dict | None] = [None] * len(tasks)
    if scheduler == 'serial':
        try:
            for index, task in enumerate(tqdm(tasks, desc='runs', unit='run')):
                done[index] = run(task)
        except KeyboardInterrupt:
            print('sweep: stopped; keeping the finished runs', file=sys.stderr)
        return [row for row in done if row is not None]
    from distributed import Client, LocalCluster, as_completed

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) \
        if scheduler == 'local' else None
    client = Client(cluster if cluster is not None else scheduler)
    try:
        futures = {client.submit(run, task, pure=False): index for index, task in enumerate(tasks)}
        try:
            with tqdm(total=len(tasks), desc='runs', unit='run') as bar:
                for future in as_completed(futures):
                    try:
                        done[futures[future]] = future.result()
                    except Exception as error:  # a worker died or raised: a row with the error
                        done[futures[future]] = {'settings': tasks[futures[future]]['settings'],
                                                 'error': f'{type(error).__name__}: {error}'}
                    bar.update()
        except KeyboardInterrupt:
            print('sweep: stopped; keeping the finished runs', file=sys.stderr)
            client.cancel(list(futures))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return [row for row in done if row is not None]


def fmt(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return '-'
    if isinstance(value, float):
        return f'{value:.3g}'
    return str(value)


UNITS = {'position_1s': 'm', 'position_end': 'm', 'missed': 'fraction of pairs', 'invented': 'fraction of pairs',
         'overlap': 'fraction of contact distance', 'energy': 'relative drift', 'inside_obstacle': 'particles'}
COLUMNS = {
    'ms_median': 'wall time per frame [ms]: the median over the repeats of each run\'s median frame',
    'ms_spread': 'the largest minus the smallest of the repeats\' medians [ms]; a lead smaller than this is a tie',
    'ms_p95': '95th percentile of every frame of every repeat [ms]',
    'repeats': 'interleaved timing runs of the setting',
    'position_1s': 'RMS distance to the reference run at 1 s simulated, over particles alive in both [m]',
    'position_end': 'the same at the end of the run [m]',
    'missed': 'fraction of the reference\'s colliding pairs this run does not see, frame by frame from the '
              'reference\'s state over 4 frames',
    'invented': 'fraction (of the same count) of colliding pairs this run sees that the reference does not',
    'overlap': 'deepest overlap of two particles over the run, as a fraction of their contact distance',
    'energy': 'relative drift of the energy (kinetic + gravity) from start to end, |E/E0 - 1|',
    'inside_obstacle': 'particles found inside the obstacle at any frame',
    'alive': 'particles alive at the end',
    'error': 'why the run failed (empty: it ran)',
}
NOT_MEASURED = ('`-`: not measured for this run. energy only where the scene conserves it (no field, no generator, '
                'restitution 1, no removal at the bounds); missed and invented only where the population does not '
                'change within a frame (no generator, no removal); position_1s only in runs of 1 s or more; '
                'every measure of a failed run.')


def legend(keys: list[str]) -> str:
    """What each column of the table means, and what `-` means."""
    lines = ['', 'Columns:', '']
    for key in keys:
        param = BY_PATH[key]
        ros = f' (ROS parameter `{param.ros_name}`)' if param.ros_name else ''
        unit = f' [{param.unit}]' if param.unit else ''
        lines.append(f'- `{key}`{ros}: the setting varied: {param.description}{unit}')
    lines += [f'- `{column}`: {text}' for column, text in COLUMNS.items()]
    return '\n'.join(lines + ['', NOT_MEASURED, ''])


def write_table(table: list[dict], keys: list[str], out: Path) -> str:
    columns = keys + ['ms_median', 'ms_spread', 'ms_p95', 'repeats'] + list(MEASURES) + ['alive', 'error']
    with (out / 'table.csv').open('w', newline='') as handle:
        writer = csv.DictWriter(handle, columns, extrasaction='ignore')
        writer.writeheader()
        writer.writerows(table)
    lines = ['| ' + ' | '.join(columns) + ' |', '|' + '---|' * len(columns)]
    lines += ['| ' + ' | '.join(fmt(row.get(c)) for c in columns) + ' |' for row in table]
    markdown = '\n'.join(lines) + '\n'
    (out / 'table.md').write_text(markdown + legend(keys))
    return markdown


def pareto(points: list[tuple[float, float]]) -> list[bool]:
    """Which (cost, error) points no other point beats on both (ties allowed)."""
    return [not any(c2 <= c and e2 <= e and (c2, e2) != (c, e) for c2, e2 in points) for c, e in points]


def log_limits(values: list[float], pad: float = 0.25) -> tuple[float, float]:
    """Limits of a log axis holding ``values`` with ``pad`` of the span (at least a decade) on each side."""
    low, high = math.log10(min(values)), math.log10(max(values))
    span = max(high - low, 1.0)
    return 10 ** (low - pad * span), 10 ** (high + pad * span)


def figure(table: list[dict], keys: list[str]):
    """Cost against each error measure that is not 0 everywhere, one panel each: a point per setting, red where
    no other setting beats it on both, its timing spread as a bar, its label inside the panel. Zeros sit on
    the panel's floor as downward triangles."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    measures = [m for m in MEASURES if any((row.get(m) or 0) > 0 for row in table if not row['error'])]
    panels = max(len(measures), 1)
    fig, axes = plt.subplots(1, panels, figsize=(4.6 * panels, 4.2), squeeze=False)
    repeats = max((row.get('repeats', 1) for row in table if not row['error']), default=1)
    axes_labels = []
    for ax, measure in zip(axes[0], measures):
        rows = [r for r in table if r.get(measure) is not None and not r['error']]
        nonzero = [r[measure] for r in rows if r[measure] > 0]
        y_low, y_high = log_limits(nonzero)
        x_low, x_high = log_limits([r['ms_low'] for r in rows] + [r['ms_high'] for r in rows], pad=0.15)
        ax.set_xlim(x_low, x_high)
        ax.set_ylim(y_low, y_high)
        floor = y_low * (y_high / y_low) ** 0.04
        front = pareto([(r['ms_median'], r[measure]) for r in rows])
        labels = []
        for row, best in zip(rows, front):
            cost, error = row['ms_median'], row[measure] if row[measure] > 0 else floor
            color = 'tab:red' if best else 'tab:gray'
            ax.errorbar(cost, error, xerr=[[cost - row['ms_low']], [row['ms_high'] - cost]], color=color,
                        marker='o' if row[measure] > 0 else 'v', ms=7 if best else 5, capsize=2, lw=1)
            right = math.log(cost / x_low) > 0.5 * math.log(x_high / x_low)
            high = math.log(error / y_low) > 0.5 * math.log(y_high / y_low)
            labels.append(ax.annotate(described(row, keys), (cost, error),
                                      fontsize=6, xytext=(-4 if right else 4, -4 if high else 4),
                                      textcoords='offset points', ha='right' if right else 'left',
                                      va='top' if high else 'bottom',
                                      arrowprops={'arrowstyle': '-', 'color': color, 'lw': 0.5, 'shrinkB': 3}))
        ax.set_xscale('log')
        ax.set_yscale('log')
        for axis, (lowest, highest) in ((ax.xaxis, (x_low, x_high)), (ax.yaxis, (y_low, y_high))):
            # Within two decades ticks at 1, 2 and 5 of each (one decade alone would show one tick), else decades.
            narrow = math.log10(highest / lowest) < 2
            axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0) if narrow else (1.0,), numticks=7))
            axis.set_major_formatter(FuncFormatter(lambda value, _: f'{value:g}'))
            axis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(f'wall time per frame [ms], median of {repeats} repeats (bar: their range)', fontsize=8)
        ax.set_ylabel(f'{measure} [{UNITS[measure]}]', fontsize=8)
        ax.set_title(f'{measure}: red is beaten by no other setting on both axes', fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which='both', alpha=0.3)
        axes_labels.append((ax, labels))
    if not measures:
        axes[0][0].set_axis_off()
        axes[0][0].text(0.5, 0.5, 'every error measure is 0 (or not measured): see table.md', ha='center')
    fig.tight_layout()
    renderer = FigureCanvasAgg(fig).get_renderer()
    for ax, labels in axes_labels:
        untangle(ax, labels, renderer)
    return fig


MARKER_PX = 4  # half the width of a point's marker, in pixels at the saved resolution


def untangle(ax, labels: list, renderer):
    """Move each point label to the first place where it stays inside the axes and clear of the points and
    of the labels placed before it: its own side of its point, the other three, then each of them further
    from the point (a stack beside points that sit close together); nowhere: its own side."""
    from matplotlib.text import Text
    from matplotlib.transforms import Bbox

    inside = ax.get_window_extent(renderer)
    points = [ax.transData.transform(label.xy) for label in labels]
    placed = [Bbox.from_extents(x - MARKER_PX, y - MARKER_PX, x + MARKER_PX, y + MARKER_PX) for x, y in points]
    for label in labels:
        own = tuple(1 if offset > 0 else -1 for offset in label.xyann)
        sides = [own] + [side for side in ((1, 1), (1, -1), (-1, 1), (-1, -1)) if side != own]
        for dx, dy, away in [(dx, dy, away) for away in (1, 3, 5, 7, 9) for dx, dy in sides] + [(*own, 1)]:
            label.xyann = (4 * dx, 4 * away * dy)
            label.set_ha('left' if dx > 0 else 'right')
            label.set_va('bottom' if dy > 0 else 'top')
            label.update_positions(renderer)
            box = Text.get_window_extent(label, renderer)  # the text alone, not its leader line
            fits = inside.x0 <= box.x0 and box.x1 <= inside.x1 and inside.y0 <= box.y0 and box.y1 <= inside.y1
            if fits and not any(box.overlaps(other) for other in placed):
                break
        placed.append(Text.get_window_extent(label, renderer))


def plot(table: list[dict], keys: list[str], out: Path):
    import matplotlib.pyplot as plt

    fig = figure(table, keys)
    fig.savefig(out / 'pareto.png', dpi=100)
    plt.close(fig)


def cheapest(table: list[dict], limits: dict) -> list[dict]:
    """The runs within ``limits`` that could be the cheapest: the lowest median ms per frame first, then every
    run whose median is within the timing spread of it (the larger of the two spreads). One run: a clear
    lead; several: a tie; none: nothing within the limits."""
    ok = sorted((r for r in table if not r['error'] and all(r.get(m) is not None and r[m] <= limit
                                                             for m, limit in limits.items())),
                key=lambda r: r['ms_median'])
    if not ok:
        return []
    best = ok[0]
    return [best] + [r for r in ok[1:] if r['ms_median'] - best['ms_median'] <= max(best['ms_spread'],
                                                                                      r['ms_spread'])]


def described(row: dict, keys: list[str]) -> str:
    """A setting in a few words: 'substeps=2, integrator=strang' (the last part of each key)."""
    return ', '.join(f'{k.split(".")[-1]}={row[k]}' for k in keys if row.get(k) is not None) or 'the scene as it is'


def verdict(candidates: list[dict], keys: list[str], limits: dict) -> str:
    """One line: the cheapest setting within the limits, a tie, or none."""
    within = ', '.join(f'{m} <= {v:g}' for m, v in limits.items())
    if not candidates:
        return f'cheapest within {within}: none'
    best = candidates[0]
    timing = f'{best["ms_median"]:.3g} ms per frame (spread {best["ms_spread"]:.2g} ms)'
    if len(candidates) == 1:
        return f'cheapest within {within}: {described(best, keys)} at {timing}'
    others = '; '.join(f'{described(r, keys)} at {r["ms_median"]:.3g} (spread {r["ms_spread"]:.2g})'
                       for r in candidates[1:])
    return (f'cheapest within {within}: a tie within the timing spread: {described(best, keys)} at {timing}; '
            f'{others}. Run with more --repeats or --seconds to separate them')


def noisy(table: list[dict], keys: list[str]) -> list[str]:
    """A warning for each setting whose p95 frame exceeds NOISY_P95 times its median."""
    return [f'warning: {described(r, keys)}: p95 {r["ms_p95"]:.3g} ms is {r["ms_p95"] / r["ms_median"]:.1f}x the '
            f'median {r["ms_median"]:.3g} ms: frames vary (bursts of events, or other load on this machine)'
            for r in table if not r['error'] and r['ms_p95'] > NOISY_P95 * r['ms_median']]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='sweep', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('scene', help='scene file, or the name of a shipped scene (fountain, gas, ...)')
    parser.add_argument('--vary', action='append', default=[], metavar='KEY=V1,V2',
                        help='a scene key or simulator parameter and its values; repeat for more keys (every '
                             'combination runs)')
    parser.add_argument('--seconds', type=float, default=5.0, help='simulated seconds per run (default 5)')
    parser.add_argument('--repeats', type=int, default=REPEATS,
                        help=f'interleaved timing runs of each setting, at least 3 (default {REPEATS})')
    parser.add_argument('--out', type=Path, help='folder for table.md, table.csv, pareto.png (default sweeps/SCENE)')
    parser.add_argument('--reference', action='append', default=[], metavar='KEY=VALUE',
                        help=f'reference settings beyond the default {REFERENCE}')
    parser.add_argument('--max-error', action='append', default=[], metavar='MEASURE=LIMIT',
                        help=f'name the cheapest run within these limits; measures: {", ".join(MEASURES)}')
    parser.add_argument('--scheduler', default='local',
                        help="'local' (a LocalCluster, one worker per core: default), 'serial', or tcp://HOST:8786")
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1, help='LocalCluster workers')
    args = parser.parse_args(argv)
    path = Path(args.scene)
    if not path.is_file():
        path = Path(__file__).resolve().parents[1] / 'config' / 'scenes' / f'{args.scene.removesuffix(".yaml")}.yaml'
    try:
        if args.repeats < REPEATS:
            raise ValueError(f'--repeats {args.repeats}: at least {REPEATS} (a timing spread needs them)')
        data = load_yaml(path, 'scene') or {}
        Scene.from_dict(data, source=str(path))
        vary = parse_settings(args.vary)
        reference_settings = dict(REFERENCE, **{k: v[0] for k, v in parse_settings(args.reference).items()})
        limits = {}
        for text in args.max_error:
            measure_name, _, limit = text.partition('=')
            if measure_name not in MEASURES:
                raise ValueError(f'--max-error {text}: unknown measure {measure_name!r} (known: {", ".join(MEASURES)})')
            try:
                limits[measure_name] = float(limit)
            except ValueError:
                raise ValueError(f'--max-error {text}: expected MEASURE=LIMIT, the limit a number') from None
            if not limits[measure_name] >= 0:
                raise ValueError(f'--max-error {text}: the limit must be a number >= 0')
    except (OSError, ValueError, yaml.YAMLError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 1
    scene_has = Scene.from_dict(data)
    reference_settings = {k: v for k, v in reference_settings.items() if scene_has.has(BY_PATH[k].section)}
    settings = combinations(data, vary)
    for key in vary:
        if not any(key in s for s in settings):
            print(f'note: {key} does not apply to {path.name} (it has no {BY_PATH[key].section}); left out',
                  file=sys.stderr)
    keys = [k for k in vary if any(k in s for s in settings)]
    out = args.out or Path('sweeps') / path.stem
    out.mkdir(parents=True, exist_ok=True)
    print(f'sweep: {path} for {args.seconds:g} s, {len(settings)} settings x {args.repeats} interleaved repeats '
          f'(+1 reference: {reference_settings}) on {args.scheduler}')
    reference_task = {'scene': data, 'source': str(path), 'settings': reference_settings, 'seconds': args.seconds,
                      'reference': None, 'repeat': 0}
    tasks = [reference_task] + [dict(reference_task, settings=s, reference=reference_settings, repeat=repeat)
                                for repeat in range(args.repeats) for s in settings]
    rows = execute(tasks, args.scheduler, args.workers)
    if not rows or rows[0]['settings'] != reference_settings or rows[0]['error']:
        print(f'error: the reference run failed: {rows[0]["error"] if rows else "not run"}', file=sys.stderr)
        return 1
    table = compare(rows[1:], rows[0])
    print(write_table(table, keys, out), end='')
    plot(table, keys, out)
    print(f'wrote {out / "table.md"} (with what each column means), {out / "table.csv"}, {out / "pareto.png"}')
    for line in noisy(table, keys):
        print(line, file=sys.stderr)
    if limits:
        print(verdict(cheapest(table, limits), keys, limits))
    return 0


if __name__ == '__main__':
    sys.exit(main())
