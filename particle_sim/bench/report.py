"""What accuracy costs in time: every accuracy knob against an exact or analytic reference, with its price.

    python -m particle_sim.bench.report        (make report) -> docs/accuracy.md, docs/accuracy.png

Knobs: the collision engine (fast and reference are exact; discrete with 1-16 substeps), kick substeps
(1-64), and the event budget per frame. Every scene is fixed and seeded.
"""
from __future__ import annotations

import datetime
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..core import Scene, World
from ..sweep import measure
from .common import gas_world, versions

DOCS = Path(__file__).resolve().parents[2] / 'docs'
FRAMES = 15
PACKING = 0.2


def ms_per_frame(world: World, frames: int) -> float:
    started = time.perf_counter()
    world.step(frames)
    return 1e3 * (time.perf_counter() - started) / frames


def engine_rows() -> list[dict]:
    """Collision counts, overlap and energy of each engine on the same gas, and its time per frame."""
    rows = []
    settings = [('fast', 'fast', 1), ('reference', 'reference', 1)] + [
        (f'discrete x{s}', 'discrete', s) for s in (1, 2, 4, 8, 16)]
    exact_counts: dict[int, dict[str, float]] = {}
    for label, engine, substeps in settings:
        row: dict[str, Any] = {'setting': label}
        for n in (1000, 10000):
            if engine == 'reference':
                # O(N^2) per event: time a few budgeted frames and scale by the exact events per frame.
                world = gas_world(n, PACKING, engine='reference', mode='reflect', budget=20 if n > 1000 else 200)
                world.step(1)
                events_before = world.stats['events']
                started = time.perf_counter()
                world.step(2)
                per_event = (time.perf_counter() - started) / max(world.stats['events'] - events_before, 1)
                row[f'ms_{n}'] = 1e3 * per_event * exact_counts[n]['events_per_frame']
                row[f'estimated_{n}'] = True
                continue
            # Measured as the sweep measures a run: particle_sim.sweep.measure, against the exact engine.
            world = gas_world(n, PACKING, engine=engine, mode='reflect', discrete_ticks=substeps)
            exact = gas_world(n, PACKING, mode='reflect')
            exact.step(1)
            m = measure(world, FRAMES, exact)
            if engine == 'fast':
                exact_counts[n] = {'events_per_frame': world.stats['events'] / FRAMES}
            row.update({f'ms_{n}': m['ms_median'], f'missed_{n}': m['missed'], f'invented_{n}': m['invented'],
                        f'overlap_{n}': m['overlap'], f'energy_{n}': m['energy']})
        if engine == 'reference':
            row.update({f'{k}_{n}': np.nan for k in ('missed', 'invented', 'overlap', 'energy') for n in (1000, 10000)})
        row['tunnelled'] = tunnelled_fraction(engine, substeps)
        rows.append(row)
    return rows


def common_prefix(a: np.ndarray, b: np.ndarray) -> int:
    """How many leading rows two pair logs share."""
    length = min(len(a), len(b))
    differ = np.flatnonzero(np.any(a[:length] != b[:length], axis=1))
    return int(differ[0]) if len(differ) else length


def reference_agreement(n: int = 200) -> dict:
    """fast against reference on the same small gas: collision counts and the largest position difference."""
    worlds = {engine: gas_world(n, PACKING, engine=engine, mode='reflect') for engine in ('fast', 'reference')}
    for world in worlds.values():
        world.record_pairs(100 * n)
        world.step(FRAMES)
    fast, reference = worlds['fast'], worlds['reference']
    return {'n': n, 'fast': fast.stats['pp_collisions'], 'reference': reference.stats['pp_collisions'],
            'common_prefix': common_prefix(fast.recorded_pairs, reference.recorded_pairs),
            'position_diff': float(np.abs(fast.positions - reference.positions).max()),
            'overlap': World.deepest_overlap(reference)}


def tunnelled_fraction(engine: str, substeps: int) -> float:
    """Particles at 30 m/s (one metre per frame) aimed at the obstacle that pass through it untouched."""
    scene = Scene.from_dict({'rate': 30.0, 'obstacle': {'center': [0, 0, 0], 'radius': 0.3},
                             'particles': {'radius': 0.05, 'max_count': 200},
                             'effects': {'collisions': {'engine': engine, 'discrete_ticks': substeps,
                                                        'particles': False}}})
    world = World(scene)
    rng = np.random.default_rng(7)
    offsets = rng.uniform(-0.2, 0.2, (200, 2))
    positions = np.column_stack([-2.0 - 0.11 * np.arange(200), offsets])  # a file of particles, 0.11 m apart
    world.add_particles(positions, np.tile([30.0, 0.0, 0.0], (200, 1)))
    world.step(45)
    return float(np.mean(np.all(world.velocities == [30.0, 0.0, 0.0], axis=1)))


INTEGRATORS = ('first_order', 'strang')


def orbit_rows() -> list[dict]:
    """Radius error of a circular orbit after one period, and kick cost per frame at 10 000 particles, for
    each integrator."""
    rows = []
    for integrator in INTEGRATORS:
        for substeps in (1, 2, 4, 16, 64):
            world = World(Scene.from_dict({'rate': 30.0, 'substeps': substeps, 'integrator': integrator,
                                           'effects': {'gravity': {'k': 1.0, 'softening': 0.0}}}))
            world.add_particles([[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
            world.step(int(round(2 * np.pi * 30)))
            error = abs(np.linalg.norm(world.positions[0]) - 1.0)
            big = World(Scene.from_dict({'rate': 30.0, 'substeps': substeps, 'integrator': integrator,
                                         'particles': {'max_count': 10000}, 'effects': {'gravity': {'k': 1.0}}}))
            g = np.linspace(1.0, 4.0, 22)  # 0.14 m apart: no overlaps
            big.add_particles(np.stack(np.meshgrid(g, g, g, indexing='ij'), -1).reshape(-1, 3)[:10000],
                              np.zeros((10000, 3)))
            big.step(1)
            rows.append({'integrator': integrator, 'substeps': substeps, 'orbit_error': error,
                         'ms_10000': ms_per_frame(big, 10), 'field_error': field_error(substeps, integrator)})
    return rows


def fitted_order(rows: list[dict], integrator: str) -> float:
    """Slope of log(orbit error) against log(substeps), from 4 substeps on (below that the error saturates)."""
    chosen = [r for r in rows if r['integrator'] == integrator and r['substeps'] >= 4]
    return float(-np.polyfit(np.log([r['substeps'] for r in chosen]), np.log([r['orbit_error'] for r in chosen]),
                             1)[0])


ENERGY_PERIODS = 1000
ENERGY_SUBSTEPS = (2, 8, 32)


def energy_runs() -> dict:
    """|dE/E| of an eccentric orbit (e = 0.5, period 1 s, 30 Hz frames) over 1 000 periods: the largest
    error in each period, for each integrator and number of substeps."""
    k, a, e = (2 * np.pi) ** 2, 1.0, 0.5  # period 2 pi sqrt(a^3 / k) = 1 s
    runs = {}
    for integrator in INTEGRATORS:
        for substeps in ENERGY_SUBSTEPS:
            world = World(Scene.from_dict({'rate': 30.0, 'substeps': substeps, 'integrator': integrator,
                                           'effects': {'gravity': {'k': k, 'softening': 0.0}}}))
            r = a * (1 - e)
            world.add_particles([[r, 0, 0]], [[0, np.sqrt(k * (1 + e) / r), 0]])
            e0, band = -k / (2 * a), np.zeros(ENERGY_PERIODS)
            particles = world.particles
            for period in range(ENERGY_PERIODS):
                worst = 0.0
                for _ in range(30):
                    world.step(1)
                    energy = 0.5 * float(particles.vel[0] @ particles.vel[0]) - k / float(
                        np.linalg.norm(particles.pos[0]))
                    worst = max(worst, abs(energy / e0 - 1.0))
                band[period] = worst
            runs[(integrator, substeps)] = band
    return runs


def field_error(substeps: int, integrator: str) -> float:
    """Velocity of a particle moving along a straight curve against v_n = U + (v0 - U)(1 - f)^n."""
    world = World(Scene.from_dict({'rate': 30.0, 'substeps': substeps, 'integrator': integrator, 'effects': {'field': {
        'curve': [[-100, 0, 0], [100, 0, 0]], 'speed': 2.0, 'influence': 1.0, 'blend': 0.3}}}))
    world.add_particles([[0.0, 0.0, 0.0]], [[0.5, 0.0, 0.0]])
    world.step(30)
    exact = 2.0 + (0.5 - 2.0) * 0.7 ** 30
    return abs(world.velocities[0, 0] - exact) / 2.0


def budget_rows() -> list[dict]:
    """Flight time lost to the event budget in a dense gas, against the cost per frame."""
    rows = []
    for budget in (1000, 3000, 10000, 30000, 10**9):
        world = gas_world(10000, 0.4, mode='reflect', budget=budget)
        world.step(1)
        cut_before = world.stats['flight_cut']
        ms = ms_per_frame(world, 10)
        rows.append({'setting': 'unlimited' if budget == 10**9 else f'{budget}',
                     'cut': (world.stats['flight_cut'] - cut_before) / (10 / 30.0), 'ms_10000': ms})
    return rows


def fmt(value, digits=3):
    if isinstance(value, float) and np.isnan(value):
        return '-'
    return f'{value:.{digits}g}'


def ms_at(orbits, integrator: str, substeps: int) -> float:
    return next(r['ms_10000'] for r in orbits if r['integrator'] == integrator and r['substeps'] == substeps)


def band_ratio(energy: dict, integrator: str, fewer: int, more: int) -> float:
    return float(energy[(integrator, fewer)].max() / energy[(integrator, more)].max())


def markdown_table(header: list[str], rows: list[list]) -> str:
    return '\n'.join(['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)] +
                     ['| ' + ' | '.join(str(cell) for cell in row) + ' |' for row in rows])


# The page: prose with named fields; ``page_fields`` fills them from the measured rows.
PAGE = """# What accuracy costs

Made by `make report` (`python -m particle_sim.bench.report`) on {date} in {seconds:.0f} s; machine: {machine}, \
{system}, {versions}, one core.

## In short

- Exact events cost {fast_ms:.1f} ms per frame for a gas of 10 000 particles at packing {packing} (30 Hz frames) \
and miss nothing, overlap nothing, conserve energy to {fast_energy}.
- `discrete` with 8 steps costs {d8_ms:.1f} ms per frame there and still misses {d8_missed:.1f}% of the colliding \
pairs (and invents {d8_invented:.1f}%), leaves overlaps of {d8_overlap:.0f}% of a diameter and lets \
{d8_tunnelled:.0f}% of particles at 30 m/s pass through the obstacle.
- Kick substeps buy accuracy at second order with the default `strang` integrator (half kick, exact flight, half \
kick): fitted order {order_strang:.2f} for the orbit radius error, against {order_first:.2f} for `first_order`, for \
one extra kick a frame ({strang_ms_4:.2f} against {first_ms_4:.2f} ms per frame for 10 000 particles at 4 \
substeps). The energy error of an eccentric orbit stays bounded over {energy_periods} periods with both; 4 times \
the substeps shrink its band {strang_2_8:.0f}x and {strang_8_32:.0f}x with strang, {first_2_8:.1f}x and \
{first_8_32:.1f}x with first_order. The field kick matches its closed form at any substeps.
- The event budget bounds the work of a frame; when it is hit, flight stops for the rest of that frame (no overlap \
is ever created), and the table shows how much simulated time that loses.

## Collision engines (hard-sphere gas in a reflecting box, r = 0.05, 15 frames at 30 Hz)

Measured by `particle_sim.sweep.measure`, as `sweep` measures your scenes: ms/frame the median; "missed" / \
"invented": colliding pairs of the exact engine an engine does not see, and pairs it sees that the exact engine does \
not, as fractions of the exact count, compared frame by frame from the same exact state over 4 frames; "overlap" \
the deepest overlap over the frames, as a fraction of the contact distance; "energy" the relative drift of the \
kinetic energy; "tunnelled" the fraction of 200 particles at 30 m/s that pass through the obstacle. The reference \
engine is timed on a budgeted frame and scaled to the exact number of events (marked ~). On a gas of {agree_n} it \
counts {agree_reference} collisions where fast counts {agree_fast}; the first {agree_prefix} colliding pairs are the \
same, in the same order; final positions agree to {agree_position:.1e} m (differences of rounding grow through the \
chaos of a gas until trajectories part), deepest overlap {agree_overlap:.1e}.

{engine_table}

## Kick substeps and the integrator

Orbit: one particle on a circular orbit (k = 1, r = 1) for one period; error = |r - 1|. Field: a particle moving \
along a straight curve for 30 frames against the closed form; relative error. Cost: gravity kick + flight for \
10 000 particles per frame. Fitted order (4 to 64 substeps): strang {order_strang:.2f}, first_order \
{order_first:.2f}.

{orbit_table}

Energy of an eccentric orbit (e = 0.5, period 1 s, 30 Hz frames) over {energy_periods} periods: the largest |dE/E| \
in the first and in the last 100 periods (bounded: no drift).

{energy_table}

![energy error over 1000 periods](energy.png)

## Event budget (gas of 10 000 at packing 0.4, 30 Hz)

{budget_table}

![error against time per frame](accuracy.png)
"""


def page_fields(engines, orbits, energy, budgets, agreement, seconds) -> dict:
    """Every value the page names, from the measured rows."""
    fast = next(r for r in engines if r['setting'] == 'fast')
    d8 = next(r for r in engines if r['setting'] == 'discrete x8')

    def estimated(r, n):  # the reference's times are scaled from budgeted frames
        return ('~' if r.get(f'estimated_{n}') else '') + fmt(r[f'ms_{n}'])

    engine_table = markdown_table(
        ['engine', 'ms/frame N=1000', 'ms/frame N=10000', 'missed N=1000', 'invented N=1000', 'missed N=10000',
         'invented N=10000', 'overlap N=10000', 'energy N=10000', 'tunnelled'],
        [[r['setting'], estimated(r, 1000), estimated(r, 10000)] +
         [fmt(r[key]) for key in ('missed_1000', 'invented_1000', 'missed_10000', 'invented_10000', 'overlap_10000',
                                  'energy_10000', 'tunnelled')] for r in engines])
    orbit_table = markdown_table(
        ['integrator', 'substeps', 'orbit radius error', 'field velocity error', 'ms/frame N=10000'],
        [[r['integrator'], r['substeps'], fmt(r['orbit_error']), fmt(r['field_error']), fmt(r['ms_10000'])]
         for r in orbits])
    energy_table = markdown_table(
        ['integrator', 'substeps', 'first 100 periods', 'last 100 periods'],
        [[integrator, substeps, fmt(band[:100].max()), fmt(band[-100:].max())]
         for (integrator, substeps), band in energy.items()])
    budget_table = markdown_table(['max_events_per_frame', 'flight time lost', 'ms/frame'],
                                  [[r['setting'], f'{100 * r["cut"]:.1f}%', fmt(r['ms_10000'])] for r in budgets])
    return dict(
        date=datetime.date.today(), seconds=seconds, machine=platform.processor() or platform.machine(),
        system=platform.system(), versions=versions(), packing=PACKING,
        fast_ms=fast['ms_10000'], fast_energy=fmt(fast['energy_10000'], 2), d8_ms=d8['ms_10000'],
        d8_missed=100 * d8['missed_10000'], d8_invented=100 * d8['invented_10000'],
        d8_overlap=100 * d8['overlap_10000'], d8_tunnelled=100 * d8['tunnelled'],
        order_strang=fitted_order(orbits, 'strang'), order_first=fitted_order(orbits, 'first_order'),
        strang_ms_4=ms_at(orbits, 'strang', 4), first_ms_4=ms_at(orbits, 'first_order', 4),
        energy_periods=ENERGY_PERIODS, strang_2_8=band_ratio(energy, 'strang', 2, 8),
        strang_8_32=band_ratio(energy, 'strang', 8, 32), first_2_8=band_ratio(energy, 'first_order', 2, 8),
        first_8_32=band_ratio(energy, 'first_order', 8, 32), agree_n=agreement['n'],
        agree_reference=agreement['reference'], agree_fast=agreement['fast'], agree_prefix=agreement['common_prefix'],
        agree_position=agreement['position_diff'], agree_overlap=agreement['overlap'], engine_table=engine_table,
        orbit_table=orbit_table, energy_table=energy_table, budget_table=budget_table)


def write_markdown(engines, orbits, energy, budgets, agreement, seconds) -> str:
    return PAGE.format(**page_fields(engines, orbits, energy, budgets, agreement, seconds))


def plot(engines, orbits, budgets, path: Path):
    """One measure per panel, cost on the x axis of each; exact zeros are said in words, not drawn."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    discrete = [r for r in engines if r['setting'].startswith('discrete')]
    fast = next(r for r in engines if r['setting'] == 'fast')
    for ax, key, label in ((axes[0, 0], 'missed_10000', 'colliding pairs missed (fraction)'),
                           (axes[0, 1], 'overlap_10000', 'deepest overlap (fraction of a diameter)')):
        ax.plot([r['ms_10000'] for r in discrete], [r[key] for r in discrete], 'o-', label='discrete, 1..16 steps')
        for r in discrete:
            ax.annotate(r['setting'].split()[-1], (r['ms_10000'], r[key]), fontsize=7, xytext=(3, 3),
                        textcoords='offset points')
        ax.axvline(fast['ms_10000'], color='tab:green', ls='--', label=f'fast (exact): {fast[key]:g}')
        ax.set_title(f'collision engines, gas of 10 000: {label}', fontsize=9)
        ax.set_yscale('log')
    ax = axes[1, 0]
    for integrator, marker in zip(INTEGRATORS, ('^-', 's-')):
        chosen = [r for r in orbits if r['integrator'] == integrator]
        ax.plot([r['ms_10000'] for r in chosen], [r['orbit_error'] for r in chosen], marker,
                label=f'{integrator}, 1..64 substeps (order {fitted_order(orbits, integrator):.2f})')
    ax.set_title('kick substeps: orbit radius error after one period [m]', fontsize=9)
    ax.set_yscale('log')
    ax = axes[1, 1]
    ax.plot([r['ms_10000'] for r in budgets], [100 * r['cut'] for r in budgets], 'd-')
    for r in budgets:
        ax.annotate(str(r['setting']), (r['ms_10000'], 100 * r['cut']), fontsize=7, xytext=(3, 3),
                    textcoords='offset points')
    ax.set_title('event budget, gas of 10 000 at packing 0.4: flight lost [%]', fontsize=9)
    from matplotlib.ticker import NullFormatter

    for ax in axes.ravel():
        ax.set_xscale('log')
        ax.xaxis.set_minor_formatter(NullFormatter())  # log minor labels crowd each other
        ax.set_xlabel('wall time per frame, N = 10 000 [ms]')
        ax.grid(True, which='both', alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle('particle_sim: what accuracy costs (one measure per panel)')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_energy(energy: dict, path: Path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for (integrator, substeps), band in energy.items():
        ax.plot(np.arange(1, len(band) + 1), band, '-' if integrator == 'strang' else '--', lw=1,
                label=f'{integrator}, {substeps} substeps')
    ax.set_yscale('log')
    ax.set_xlabel('period')
    ax.set_ylabel('largest |dE / E| in the period')
    ax.set_title('eccentric orbit (e = 0.5): energy error stays bounded; strang shrinks it 16x per 4x substeps')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    started = time.perf_counter()
    engines = engine_rows()
    orbits = orbit_rows()
    energy = energy_runs()
    budgets = budget_rows()
    agreement = reference_agreement()
    seconds = time.perf_counter() - started
    DOCS.mkdir(exist_ok=True)
    (DOCS / 'accuracy.md').write_text(write_markdown(engines, orbits, energy, budgets, agreement, seconds))
    plot(engines, orbits, budgets, DOCS / 'accuracy.png')
    plot_energy(energy, DOCS / 'energy.png')
    print((DOCS / 'accuracy.md').read_text())
    print(f'wrote {DOCS / "accuracy.md"} and {DOCS / "accuracy.png"} in {seconds:.0f} s')


if __name__ == '__main__':
    main()
