"""`sweep`: what accuracy costs for your own scene. Every combination of the knobs you vary runs the scene
from the same seed and initial state and is compared with a reference run (fast engine, many kick
substeps, no event budget), on Dask: an in-process LocalCluster by default, or an existing cluster.

    sweep SCENE.yaml --vary substeps=1,2,4,8 --vary effects.collisions.engine=fast,discrete \\
          --seconds 5 --out sweeps/NAME [--max-error position=0.01] [--scheduler tcp://HOST:8786]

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

import numpy as np
import yaml

from .core import Scene, SceneError, World
from .core.collisions.contact import PP
from .core.params import BY_PATH
from .core.yaml_file import load_yaml

REFERENCE = {'substeps': 64, 'integrator': 'strang', 'effects.collisions.engine': 'fast',
             'effects.collisions.max_events_per_frame': 10**12}
MEASURES = ('position_1s', 'position_end', 'missed', 'invented', 'overlap', 'energy', 'inside_obstacle')


def parse_settings(texts: list[str]) -> dict:
    """'key=v1,v2' (values typed by YAML, as in a scene file) -> {key: [v1, v2]}; ValueError names the key."""
    settings = {}
    for text in texts:
        key, sep, values = text.partition('=')
        if not sep or not values:
            raise ValueError(f'{text!r}: expected KEY=VALUE[,VALUE...]')
        if key not in BY_PATH:
            raise ValueError(f'{key}: no such scene key (see docs/parameters.md)')
        settings[key] = [yaml.safe_load(v) for v in values.split(',')]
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
    with their engine (discrete_steps only with the discrete engine)."""
    scene = Scene.from_dict(data)
    kept = {path: value for path, value in settings.items() if scene.has(BY_PATH[path].section)}
    engine = kept.get('effects.collisions.engine', scene.get('effects.collisions.engine')
                      if scene.has('effects.collisions') else 'fast')
    if engine != 'discrete':
        kept.pop('effects.collisions.discrete_steps', None)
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
    gravity = world.effect('gravity')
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
        trial.particles.restore(reference.particles.snapshot())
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
               overlap=overlap, inside_obstacle=len(inside), alive=world.count_alive,
               collisions=int(world.flight.counters[PP]),
               energy=abs(energy(world) / e0 - 1.0) if e0 else None)
    return row


def run(task: dict) -> dict:
    """One run (on a worker): the scene with the task's settings, measured by ``measure``. Errors come back
    as a row, not an exception."""
    row = {'settings': task['settings'], 'error': ''}
    try:
        scene = Scene.from_dict(nested(task['scene'], task['settings']), source=task['source'])
        world = World(scene)
        steady = not scene.has('effects.generator') and not (
            scene.has('effects.bounds') and scene.get('effects.bounds.mode') == 'remove')
        reference = None
        if steady and task.get('reference') is not None:  # pairs can be compared frame by frame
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
    """Rows of plain values: settings, costs and the error measures against the reference."""
    table = []
    for row in rows:
        out = {key: row['settings'].get(key) for key in row['settings']}
        out['error'] = row['error']
        if not row['error']:
            out.update(ms_median=row['ms_median'], ms_p95=row['ms_p95'], alive=row['alive'],
                       position_1s=position_error(row, reference, 'at_1s'),
                       position_end=position_error(row, reference, 'at_end'), overlap=row['overlap'],
                       energy=row['energy'], inside_obstacle=row['inside_obstacle'])
            out['missed'], out['invented'] = row.get('missed'), row.get('invented')
        table.append(out)
    return table


def execute(tasks: list[dict], scheduler: str, workers: int) -> list[dict]:
    """Run the tasks: 'serial' in this process, 'local' on a LocalCluster, else the Dask scheduler at that
    address. A progress bar counts runs done; Ctrl-C stops and keeps the finished rows."""
    from tqdm import tqdm

    done = [None] * len(tasks)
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


def write_table(table: list[dict], keys: list[str], out: Path) -> str:
    columns = keys + ['ms_median', 'ms_p95'] + list(MEASURES) + ['alive', 'error']
    with (out / 'table.csv').open('w', newline='') as handle:
        writer = csv.DictWriter(handle, columns, extrasaction='ignore')
        writer.writeheader()
        writer.writerows(table)
    lines = ['| ' + ' | '.join(columns) + ' |', '|' + '---|' * len(columns)]
    lines += ['| ' + ' | '.join(fmt(row.get(c)) for c in columns) + ' |' for row in table]
    markdown = '\n'.join(lines) + '\n'
    (out / 'table.md').write_text(markdown)
    return markdown


def pareto(points: list[tuple[float, float]]) -> list[bool]:
    """Which (cost, error) points no other point beats on both (ties allowed)."""
    return [not any(c2 <= c and e2 <= e and (c2, e2) != (c, e) for c2, e2 in points) for c, e in points]


def plot(table: list[dict], keys: list[str], out: Path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    # A measure that is 0 for every run (no overlap anywhere, say) says so in the table; no panel for it.
    measures = [m for m in MEASURES if any((row.get(m) or 0) > 0 for row in table if not row['error'])]
    fig, axes = plt.subplots(1, max(len(measures), 1), figsize=(4.2 * max(len(measures), 1), 4), squeeze=False)
    for ax, measure in zip(axes[0], measures):
        rows = [r for r in table if r.get(measure) is not None and not r['error']]
        points = [(r['ms_median'], r[measure]) for r in rows]
        front = pareto(points)
        for (cost, error), best, row in zip(points, front, rows):
            ax.plot(cost, max(error, 1e-16), 'o', color='tab:red' if best else 'tab:gray', ms=7 if best else 5)
            ax.annotate(', '.join(f'{k.split(".")[-1]}={row.get(k)}' for k in keys), (cost, max(error, 1e-16)),
                        fontsize=6, xytext=(3, 3), textcoords='offset points')
        ax.set_xscale('log')
        ax.set_yscale('log')
        ax.set_xlabel('ms per frame (median)')
        ax.set_title(measure + ' (red: not beaten on both)', fontsize=9)
        ax.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'pareto.png', dpi=100)
    plt.close(fig)


def cheapest(table: list[dict], limits: dict) -> dict | None:
    """The run with the lowest median ms per frame whose measures are all within ``limits``."""
    ok = [r for r in table if not r['error'] and all(r.get(m) is not None and r[m] <= limit
                                                      for m, limit in limits.items())]
    return min(ok, key=lambda r: r['ms_median']) if ok else None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='sweep', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('scene', help='scene file, or the name of a shipped scene (fountain, gas, ...)')
    parser.add_argument('--vary', action='append', default=[], metavar='KEY=V1,V2',
                        help='a scene key and its values; repeat for more keys (every combination runs)')
    parser.add_argument('--seconds', type=float, default=5.0, help='simulated seconds per run (default 5)')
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
        data = load_yaml(path, 'scene') or {}
        Scene.from_dict(data, source=str(path))
        vary = parse_settings(args.vary)
        reference_settings = dict(REFERENCE, **{k: v[0] for k, v in parse_settings(args.reference).items()})
        limits = {m: float(v) for m, _, v in (t.partition('=') for t in args.max_error)}
        unknown = set(limits) - set(MEASURES)
        if unknown:
            raise ValueError(f'--max-error: unknown measures {sorted(unknown)} (known: {", ".join(MEASURES)})')
    except (OSError, ValueError, yaml.YAMLError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 1
    scene_has = Scene.from_dict(data)
    reference_settings = {k: v for k, v in reference_settings.items() if scene_has.has(BY_PATH[k].section)}
    settings = combinations(data, vary)
    out = args.out or Path('sweeps') / path.stem
    out.mkdir(parents=True, exist_ok=True)
    print(f'sweep: {path} for {args.seconds:g} s, {len(settings)} runs (+1 reference: {reference_settings}) '
          f'on {args.scheduler}')
    tasks = [{'scene': data, 'source': str(path), 'settings': s, 'seconds': args.seconds,
              'reference': None if s is reference_settings else reference_settings}
             for s in [reference_settings] + settings]
    rows = execute(tasks, args.scheduler, args.workers)
    if not rows or rows[0]['settings'] != reference_settings or rows[0]['error']:
        print(f'error: the reference run failed: {rows[0]["error"] if rows else "not run"}', file=sys.stderr)
        return 1
    table = compare(rows[1:], rows[0])
    print(write_table(table, list(vary), out), end='')
    plot(table, list(vary), out)
    print(f'wrote {out / "table.md"}, {out / "table.csv"}, {out / "pareto.png"}')
    if limits:
        best = cheapest(table, limits)
        within = ', '.join(f'{m} <= {v:g}' for m, v in limits.items())
        print(f'cheapest within {within}: ' + (', '.join(f'{k}={best[k]}' for k in vary if best.get(k) is not None) +
                                                f' at {best["ms_median"]:.2f} ms per frame' if best else 'none'))
    return 0


if __name__ == '__main__':
    sys.exit(main())
