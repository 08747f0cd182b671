"""The collision engines: physics checks, the four classic failures (simultaneous hits, chains, storms, contact),
and fast against the reference oracle."""
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import BOX, engine_keys, random_layout, world_of

from particle_sim import Scene, UnstableStep, World
from particle_sim.bench.common import gas_world, kinetic_energy
from particle_sim.core.collisions.buffers import Buffers
from particle_sim.core.collisions.cells import SAME_IMAGE, image_code, image_shifts
from particle_sim.core.collisions.fast_cells import CELL_ROW, plan_cells

# -- textbook collisions -----------------------------------------------------------------------------------

@pytest.mark.parametrize('engine', ['cells', 'lists', 'swept', 'reference', 'discrete'])
def test_head_on_equal_masses_exchange_velocities(engine):
    world = world_of(engine)
    world.add_particles([[0, 0, 0], [1, 0, 0]], [[1, 0, 0], [-0.5, 0, 0]])
    world.step(30)
    np.testing.assert_allclose(world.velocities, [[-0.5, 0, 0], [1, 0, 0]], atol=1e-12)
    assert world.stats['pp_collisions'] == 1


def test_oblique_hit_on_a_particle_at_rest_leaves_them_at_right_angles():
    world = world_of()
    world.add_particles([[0, 0.03, 0], [1, 0, 0]], [[1, 0, 0], [0, 0, 0]])
    world.step(30)
    v = world.velocities
    assert world.stats['pp_collisions'] == 1
    assert np.dot(v[0], v[1]) == pytest.approx(0.0, abs=1e-12)
    assert np.linalg.norm(v[0]) > 0.1 and np.linalg.norm(v[1]) > 0.1


def test_obstacle_bounce_angle_equals_incidence_angle():
    world = world_of(obstacle=0.5)
    c = BOX / 2
    world.add_particles([[c - 0.8, c + 0.3, c]], [[1.0, 0, 0]])
    world.step(30)
    assert world.stats['po_collisions'] == 1
    v = world.velocities[0]
    # Contact normal at the hit point: n = (p - c)/|p - c| with p.y - c.y = 0.3, |p - c| = 0.55.
    n = np.array([-np.sqrt(0.55 ** 2 - 0.3 ** 2), 0.3, 0.0]) / 0.55
    incoming = np.array([1.0, 0, 0])
    assert np.dot(v, n) == pytest.approx(-np.dot(incoming, n), abs=1e-12)
    np.testing.assert_allclose(v - np.dot(v, n) * n, incoming - np.dot(incoming, n) * n, atol=1e-12)


def test_restitution_scales_the_normal_speed():
    world = world_of(restitution=0.5)
    world.add_particles([[0, 0, 0], [1, 0, 0]], [[1, 0, 0], [-1, 0, 0]])
    world.step(30)
    np.testing.assert_allclose(world.velocities, [[-0.5, 0, 0], [0.5, 0, 0]], atol=1e-12)


def test_unequal_masses_conserve_momentum_and_energy():
    world = world_of()
    world.add_particles([[0, 0, 0], [1, 0.02, 0]], [[1, 0, 0], [-1, 0, 0]], masses=[1.0, 3.0])
    p0, e0 = (world.masses[:, None] * world.velocities).sum(0), kinetic_energy(world)
    world.step(30)
    np.testing.assert_allclose((world.masses[:, None] * world.velocities).sum(0), p0, atol=1e-12)
    assert kinetic_energy(world) == pytest.approx(e0, rel=1e-12)


# -- the four classic failures ------------------------------------------------------------------------------

@pytest.mark.parametrize('engine', ['cells', 'lists', 'swept', 'reference'])
def test_newtons_cradle_passes_velocity_to_last_ball(engine):
    world = world_of(engine)
    row = [[0.1 * k, 0, 0] for k in range(5)]
    world.add_particles([[-0.5, 0, 0]] + row, [[1, 0, 0]] + [[0, 0, 0]] * 5)
    world.step(30)
    v = world.velocities
    np.testing.assert_allclose(v[:-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(v[-1], [1, 0, 0], atol=1e-12)
    assert world.stats['pp_collisions'] == 5


@pytest.mark.parametrize('engine', ['cells', 'lists', 'swept', 'reference'])
def test_simultaneous_pairs_are_all_processed(engine):
    world = world_of(engine)
    world.add_particles([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],
                        [[1, 0, 0], [-1, 0, 0], [1, 0, 0], [-1, 0, 0]])
    world.step(30)
    np.testing.assert_allclose(world.velocities[:, 0], [-1, 1, -1, 1], atol=1e-12)
    assert world.stats['pp_collisions'] == 2


@pytest.mark.parametrize('engine', ['cells', 'lists', 'swept', 'reference'])
def test_touching_approaching_pair_collides_at_time_zero(engine):
    world = world_of(engine, rate=1e3)
    world.add_particles([[0, 0, 0], [0.1, 0, 0]], [[1, 0, 0], [0, 0, 0]])
    world.step(1)
    np.testing.assert_allclose(world.velocities, [[0, 0, 0], [1, 0, 0]], atol=1e-12)


@pytest.mark.parametrize('engine', ['cells', 'lists', 'swept', 'reference'])
def test_storm_hits_the_budget_and_ends_with_no_overlap(engine):
    world = gas_world(300, 0.4, **engine_keys(engine), mode='reflect', budget=200)
    world.step(3)
    stats = world.stats
    assert stats['budget_hits'] == 3
    assert stats['events'] <= 3 * 200
    assert world.deepest_overlap() < 1e-9


def test_inelastic_collapse_is_prevented_by_the_elastic_threshold():
    """Three balls between two walls with e = 0.1 would collide infinitely often in finite time."""
    world = world_of(bounds='reflect', restitution=0.1, elastic_below=1e-3, budget=100000)
    world.add_particles([[0.5, 1, 1], [0.62, 1, 1], [0.74, 1, 1]], [[1, 0, 0], [0, 0, 0], [-1, 0, 0]])
    world.step(30)
    assert world.stats['budget_hits'] == 0
    assert world.deepest_overlap() < 1e-9


@pytest.mark.parametrize('engine', ['cells', 'lists', 'swept', 'reference'])
@pytest.mark.parametrize('contact_time', [0.0, 0.5])
def test_a_collision_within_the_contact_time_of_another_is_elastic(engine, contact_time):
    """The TC model: A hits B at t = 0.01 s (e = 0.5: B leaves at 0.75 m/s, A keeps 0.25), B hits C 0.0133 s
    later, in the next frame (60 Hz): elastic within t_c (B stops, C takes 0.75), else e = 0.5 again."""
    world = world_of(engine, restitution=0.5, rate=60.0, contact_time=contact_time)
    world.add_particles([[0, 0, 0], [0.11, 0, 0], [0.22, 0, 0]], [[1, 0, 0], [0, 0, 0], [0, 0, 0]])
    world.step(2)
    assert world.stats['pp_collisions'] == 2
    expected = [0.25, 0.0, 0.75] if contact_time else [0.25, 0.75 * 0.25, 0.75 * 0.75]
    np.testing.assert_allclose(world.velocities[:, 0], expected, atol=1e-12)


@pytest.mark.parametrize('restitution', [0.0, 5e-324])
@pytest.mark.parametrize('neighbours', ['cells', 'lists', 'swept'])
def test_perfectly_inelastic_piles_under_strong_gravity_run_at_bounded_event_rates(restitution, neighbours):
    """The fountain's obstacle coated by a pile pulled at a = 1e6 / r^2, with e = 0 and no event budget to
    speak of: the TC model and the separation floor keep every frame to a bounded number of events."""
    scene = Scene.from_yaml(Path(__file__).parents[1] / 'config' / 'scenes' / 'fountain.yaml')
    world = World(scene.with_values({'effects.collisions.neighbours': neighbours, 'particles.max_count': 600}))
    world.step(240)
    world.set_many({'effects.collisions.restitution': restitution, 'effects.gravity.k': 1e6,
                    'effects.collisions.max_events_per_frame': 10**12})
    for _ in range(20):
        before = world.stats['events']
        world.step(1)
        assert world.stats['events'] - before < 200_000
        assert np.isfinite(world.positions).all() and world.deepest_overlap() < 1e-9
    assert world.stats['budget_hits'] == 0


def test_a_flight_time_limit_ends_a_frame_as_the_budget_does():
    world = world_of(bounds='reflect', budget=10**12)
    positions, velocities = random_layout(3, 300)
    world.add_particles(positions, velocities * 1000.0)  # about 250 000 events a frame, 0.035 s or more here
    world.flight_time_limit = 0.005
    started = time.perf_counter()
    world.step(1)
    assert time.perf_counter() - started < 1.0
    assert world.stats['budget_hits'] == 1 and world.stats['flight_cut'] > 0
    assert world.deepest_overlap() < 1e-9


# -- exactness against the discrete engine ----------------------------------------------------------------

def test_discrete_tunnels_where_fast_does_not():
    """A particle 20 diameters per frame crosses a thin pair; only the event engine sees the hit."""
    results = {}
    for engine in ('fast', 'discrete'):
        world = world_of(engine, rate=10.0)
        world.add_particles([[-1.0, 0, 0], [0.0, 0, 0]], [[20.0, 0, 0], [0, 0, 0]])
        world.step(1)
        results[engine] = world.stats['pp_collisions']
    assert results == {'fast': 1, 'discrete': 0}


# -- fast against reference --------------------------------------------------------------------------------

@pytest.mark.parametrize('bounds', ['reflect', 'wrap', 'remove', None])
@pytest.mark.parametrize('obstacle', [None, 0.4])
@pytest.mark.parametrize('seed', [0, 1])
@pytest.mark.parametrize('neighbours', ['cells', 'lists', 'swept'])
def test_fast_matches_reference(bounds, obstacle, seed, neighbours):
    if bounds == 'wrap' and obstacle:
        obstacle = None  # a periodic box has no single obstacle image
    positions, velocities = random_layout(seed, 40, obstacle)
    results = []
    for engine in ('reference', neighbours):
        world = world_of(engine, bounds=bounds, obstacle=obstacle)
        world.add_particles(positions, velocities)
        world.step(15)
        results.append(world)
    reference, fast = results
    for key in ('pp_collisions', 'po_collisions', 'wall_collisions', 'removed'):
        assert fast.stats[key] == reference.stats[key], key
    assert reference.stats['pp_collisions'] + reference.stats['po_collisions'] > 0
    np.testing.assert_array_equal(fast.ids, reference.ids)
    np.testing.assert_allclose(fast.positions, reference.positions, atol=1e-9)
    np.testing.assert_allclose(fast.velocities, reference.velocities, atol=1e-9)


@pytest.mark.parametrize('bounds', ['reflect', 'wrap'])
@pytest.mark.parametrize('neighbours', ['cells', 'lists', 'swept'])
def test_fast_matches_reference_with_mixed_radii_and_masses(bounds, neighbours):
    rng = np.random.default_rng(11)
    radii = rng.uniform(0.02, 0.12, 80)
    positions = []
    while len(positions) < len(radii):
        r = radii[len(positions)]
        p = rng.uniform(r, BOX - r, 3)
        if all(np.linalg.norm(p - q) >= r + radii[k] for k, q in enumerate(positions)):
            positions.append(p)
    velocities, masses = rng.normal(0, 1, (80, 3)), rng.uniform(0.5, 4.0, 80)
    results = []
    for engine in ('reference', neighbours):
        world = world_of(engine, bounds=bounds)
        world.add_particles(np.array(positions), velocities, radii=radii, masses=masses)
        world.step(30)
        results.append(world)
    reference, fast = results
    assert reference.stats['pp_collisions'] == fast.stats['pp_collisions'] > 10
    np.testing.assert_allclose(fast.positions, reference.positions, atol=1e-9)
    np.testing.assert_allclose(fast.velocities, reference.velocities, atol=1e-9)
    momentum = (masses[:, None] * velocities).sum(axis=0)
    if bounds == 'wrap':
        np.testing.assert_allclose((fast.masses[:, None] * fast.velocities).sum(axis=0), momentum, atol=1e-9)


@pytest.mark.parametrize('bounds', ['reflect', 'wrap'])
@pytest.mark.parametrize('neighbours', ['cells', 'lists', 'swept'])
def test_fast_and_reference_collide_the_same_pairs_in_the_same_order(neighbours, bounds):
    """In a periodic box too: there a cell crossing re-predicts from the layer it brings in and its partner's
    image, a crossing through the box's face from all 27 cells."""
    positions, velocities = random_layout(5, 80, None)
    logs = []
    for engine in ('reference', neighbours):
        world = world_of(engine, bounds=bounds)
        world.add_particles(positions, velocities)
        world.record_pairs(10_000)
        world.step(30)
        logs.append(world.recorded_pairs)
    assert len(logs[0]) == world.stats['pp_collisions'] > 20
    np.testing.assert_array_equal(logs[0], logs[1])


def test_a_periodic_gas_collides_the_same_pairs_as_the_reference_across_its_faces():
    """A gas in a periodic box 6 cells wide, where many pairs meet through the box's faces: the cell engine (its
    crossings re-predict from the layer they bring in and the partner's image) logs the reference's pairs."""
    logs = []
    for engine in ('reference', 'fast'):
        world = gas_world(150, 0.25, engine=engine, mode='wrap', neighbours='cells', rate=60.0)
        world.record_pairs(100_000)
        world.step(20)
        logs.append(world.recorded_pairs)
    assert world.flight.neighbours_in_use == 'cells' and len(logs[0]) > 300
    np.testing.assert_array_equal(logs[0], logs[1])


# -- properties on random states ---------------------------------------------------------------------------

@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**6), n=st.integers(2, 40), mode=st.sampled_from(['reflect', 'wrap']),
       obstacle=st.sampled_from([None, 0.3]), rate=st.sampled_from([5.0, 30.0]),
       neighbours=st.sampled_from(['cells', 'lists', 'swept']))
def test_frames_keep_no_overlap_finite_values_and_energy(seed, n, mode, obstacle, rate, neighbours):
    if mode == 'wrap':
        obstacle = None
    positions, velocities = random_layout(seed, n, obstacle)
    world = world_of(neighbours, bounds=mode, obstacle=obstacle, rate=rate)
    world.add_particles(positions, velocities)
    energy = kinetic_energy(world)
    momentum = velocities.sum(axis=0)
    for _ in range(5):
        world.step(1)
        assert np.isfinite(world.positions).all() and np.isfinite(world.velocities).all()
        assert world.deepest_overlap() < 1e-9
        assert kinetic_energy(world) == pytest.approx(energy, rel=1e-10)
    if mode == 'wrap':
        np.testing.assert_allclose(world.velocities.sum(axis=0), momentum, atol=1e-9)


@pytest.mark.parametrize('neighbours', ['cells', 'lists', 'swept'])
def test_predictions_carry_over_between_frames_without_kicks(neighbours):
    carried, rebuilt = gas_world(200, 0.2, neighbours=neighbours), gas_world(200, 0.2, neighbours=neighbours)
    carried.step(1)
    rebuilt.step(1)
    kept = carried.flight.planned
    carried.step(2)
    assert carried.flight.planned is kept
    for _ in range(2):
        rebuilt.flight.invalidate()
        rebuilt.step(1)
    assert carried.stats['pp_collisions'] == rebuilt.stats['pp_collisions']
    np.testing.assert_allclose(carried.positions, rebuilt.positions, atol=1e-9)


# -- input checks -----------------------------------------------------------------------------------------

@pytest.mark.parametrize('positions, velocities, radii, message', [
    ([[0, 0, 0], [0.05, 0, 0]], [[0, 0, 0]] * 2, None, r'positions\[1\]: overlaps positions\[0\]'),
    ([[0, 0, 0]], [[np.nan, 0, 0]], None, r'velocities\[0\]: non-finite'),
    ([[0, 0]], [[0, 0]], None, r'positions: expected shape \(n, 3\)'),
    ([[0, 0, 0]], [[0, 0, 0]], [-1.0], r'radii\[0\]: -1 is outside \(0, 100\]'),
])
def test_add_particles_refuses_bad_input(positions, velocities, radii, message):
    world = world_of()
    with pytest.raises(ValueError, match=message):
        world.add_particles(positions, velocities, radii=radii)
    assert world.count_alive == 0


def test_add_particles_refuses_the_obstacle_and_outside_the_bounds():
    world = world_of(bounds='reflect', obstacle=0.5)
    with pytest.raises(ValueError, match=r'positions\[0\]: overlaps the obstacle'):
        world.add_particles([[BOX / 2, BOX / 2, BOX / 2]], [[0, 0, 0]])
    with pytest.raises(ValueError, match=r'positions\[1\]: lies outside the bounds'):
        world.add_particles([[0.1, 0.1, 0.1], [BOX + 1, 0.1, 0.1]], [[0, 0, 0]] * 2)


@pytest.mark.parametrize('neighbours', ['cells', 'lists', 'swept'])
def test_fast_matches_reference_in_a_kicked_dense_pile(neighbours):
    """Gravity kicks every part (each flight starts from a rebuild) and the pile stays dense: the engine's rows are
    gathered again after every kick, and its pairs, counts and states match the reference's."""
    positions, velocities = random_layout(7, 70, 0.3)
    results = []
    for engine in ('reference', neighbours):
        scene = Scene.from_dict({
            'rate': 30.0, 'substeps': 2, 'particles': {'radius': 0.05, 'max_count': 70},
            'obstacle': {'center': [BOX / 2] * 3, 'radius': 0.3},
            'effects': {'gravity': {'k': 3.0}, 'bounds': {'min': [0.0] * 3, 'max': [BOX] * 3, 'mode': 'reflect'},
                        'collisions': {**engine_keys(engine), 'restitution': 0.9}}})
        world = World(scene)
        world.add_particles(positions, 0.3 * velocities)
        world.record_pairs(100_000)
        world.step(20)
        results.append(world)
    reference, fast = results
    for key in ('pp_collisions', 'po_collisions', 'wall_collisions'):
        assert fast.stats[key] == reference.stats[key], key
    assert reference.stats['pp_collisions'] > 50 and reference.stats['po_collisions'] > 20
    np.testing.assert_array_equal(fast.recorded_pairs, reference.recorded_pairs)
    np.testing.assert_allclose(fast.positions, reference.positions, atol=1e-9)
    np.testing.assert_allclose(fast.velocities, reference.velocities, atol=1e-9)


def kicked_pile(neighbours: str, generator: bool = True) -> World:
    """A pile kicked by gravity every part onto the obstacle, fed by a generator whose particles retire after
    0.45 s (the first 70 with them): rows come, go and change order."""
    positions, velocities = random_layout(7, 70, 0.3)
    effects = {'gravity': {'k': 3.0}, 'bounds': {'min': [0.0] * 3, 'max': [BOX] * 3, 'mode': 'reflect'},
               'collisions': {**engine_keys(neighbours), 'restitution': 0.9}}
    if generator:
        effects['generator'] = {'center': [BOX / 2, BOX / 2, BOX - 0.3], 'radius': 0.15, 'rate': 150.0,
                                'speed': 0.5, 'lifetime': 0.45}
    world = World(Scene.from_dict({'rate': 30.0, 'substeps': 2, 'particles': {'radius': 0.05, 'max_count': 200},
                                   'obstacle': {'center': [BOX / 2] * 3, 'radius': 0.3}, 'effects': effects}))
    world.add_particles(positions, 0.3 * velocities)
    return world


@pytest.mark.parametrize('neighbours', ['cells', 'lists', 'swept'])
def test_rows_sorted_into_the_engines_order_fly_as_rows_left_alone(neighbours):
    """From SORT_FROM particles a plan leaves the rows in the engine's order: every particle, found by its id,
    ends bit for bit where it does with the rows left in their order, through kicks, spawns and retirements."""
    worlds = []
    for sort_from in (0, 10**9):
        world = kicked_pile(neighbours)
        world.flight.sort_from = sort_from
        world.step(20)
        worlds.append(world)
    moved, kept = worlds
    assert kept.stats['pp_collisions'] > 50 and kept.stats['spawned'] > 10 and kept.stats['expired'] > 10
    for key in ('pp_collisions', 'po_collisions', 'wall_collisions', 'spawned', 'expired'):
        assert moved.stats[key] == kept.stats[key], key
    np.testing.assert_array_equal(kept.ids, np.sort(kept.ids))
    assert not np.array_equal(moved.ids, np.sort(moved.ids))  # the rows did move
    by_id = np.argsort(moved.ids)
    np.testing.assert_array_equal(moved.ids[by_id], kept.ids)
    for name in ('positions', 'velocities', 'radii', 'masses'):
        np.testing.assert_array_equal(getattr(moved, name)[by_id], getattr(kept, name), err_msg=name)


@pytest.mark.parametrize('neighbours', ['cells', 'lists', 'swept'])
def test_plans_on_kept_buffers_fly_as_plans_on_fresh_memory(neighbours):
    """A plan takes its arrays from the last plan's memory (``Buffers``): whatever that memory holds, flights are bit
    for bit those of plans on fresh memory, through kicks, spawns and retirements. Between frames the kept arrays
    of a dropped plan are filled with garbage (bytes of 0x7F: large numbers, true), and the next plan reuses them."""
    kept, fresh = kicked_pile(neighbours), kicked_pile(neighbours)
    fresh.flight.buffers = Buffers(keep=False)
    for world in (kept, fresh):
        world.flight.sort_from = 0
    reused = 0
    for _ in range(20):
        assert kept.flight.planned is None  # the frame's last kick dropped the plan: its memory is the next plan's
        held = dict(kept.flight.buffers._held)
        for array in held.values():
            array.view(np.uint8).fill(0x7F)
        kept.step(1)
        fresh.step(1)
        reused += held.get('calendar rows') is kept.flight.buffers._held['calendar rows']
    assert reused >= 15 and fresh.flight.buffers._held == {}  # new arrays only where the rows outgrew the kept ones
    assert kept.stats['pp_collisions'] > 50 and kept.stats['spawned'] > 10 and kept.stats['expired'] > 10
    for key in ('pp_collisions', 'po_collisions', 'wall_collisions', 'spawned', 'expired'):
        assert kept.stats[key] == fresh.stats[key], key
    np.testing.assert_array_equal(kept.ids, fresh.ids)
    for name in ('positions', 'velocities', 'radii', 'masses'):
        np.testing.assert_array_equal(getattr(kept, name), getattr(fresh, name), err_msg=name)


@pytest.mark.parametrize('keep', [True, False])
def test_plan_arrays_start_on_a_cache_line(keep):
    """Every array a plan gets starts on a 64-byte line, so that a motion row of 8 float64 is one line (numpy alone
    aligns to 16): at packing 0.45 lines misaligned by 16 bytes cost 25 % more first-level cache misses."""
    buffers = Buffers(keep=keep)
    for k, (shape, dtype) in enumerate([((1000, 8), np.float64), (999, np.int32), ((7, 3), np.int8), (1, np.bool_)]):
        for _ in range(3):  # fresh memory, kept memory, and again
            array = buffers.empty(f'array {k}', shape, dtype)
            assert array.ctypes.data % 64 == 0 and array.dtype == dtype and array.flags.c_contiguous
            assert array.shape == (shape if isinstance(shape, tuple) else (shape,))
            array[...] = 1
            assert np.all(buffers.zeros(f'array {k}', shape, dtype) == 0)
    world = gas_world(500, 0.45)  # neighbour lists
    world.step(1)
    state = world.flight.planned.state
    assert state.motion.ctypes.data % 64 == 0 and state.neighbours.ctypes.data % 64 == 0


def test_cell_rows_hold_their_columns_apart_in_one_line_each():
    """The cell engine's columns of one row (``CELL_ROW``) share no byte and fit one line; each row starts on a line
    and a plan on garbage memory starts every column at its value of no event."""
    fields = sorted((offset, offset + kind.itemsize) for kind, offset in CELL_ROW.fields.values())
    assert all(end <= start for (_, end), (start, _) in zip(fields, fields[1:])) and fields[-1][1] <= 64
    assert CELL_ROW.itemsize == 64
    buffers = Buffers()
    buffers.empty('cell row', 300, CELL_ROW).view(np.uint8).fill(0x7F)
    world = gas_world(200, 0.10, neighbours='cells')
    pos, alive = world.positions, np.ones(200, bool)
    _, state = plan_cells(pos, alive, world.radii, world.flight.box, buffers)
    assert state.event_time.base is not None and state.event_time.ctypes.data % 64 == 0
    assert np.all(state.event_time == np.inf) and np.all(state.collisions == 0) and np.all(state.event_kind == 0)
    for column in (state.event_partner, state.pair_partner, state.prev_in_cell):
        assert np.all(column == -1)
    for column in (state.event_partner_collisions, state.pair_collisions, state.cell):
        assert np.all(column == 0)
    assert np.all(state.event_image == SAME_IMAGE) and np.all(state.pair_image == SAME_IMAGE)


def test_image_codes_name_their_shifts():
    """Each of the 27 image codes names the shift it stands for, exactly (the cell engine keeps its partners'
    images as codes); outside periodic boxes, whose sides may be infinite, every code shifts by 0."""
    length = np.array([1.5, 2.0, 0.7])
    shifts = image_shifts(length, True)
    for code in range(27):
        assert image_code(*shifts[code]) == code
        assert set(np.abs(shifts[code]) / length) <= {0.0, 1.0}
    assert image_code(0.0, 0.0, 0.0) == SAME_IMAGE and not np.any(shifts[SAME_IMAGE])
    assert not np.any(image_shifts(np.full(3, np.inf), False))


@pytest.mark.parametrize('neighbours', ['cells', 'swept'])
def test_pairs_recorded_across_sorts_name_the_same_particles(neighbours):
    """Pairs are noted by row: a sort of the rows renames the ones noted before it."""
    logs = []
    for sort_from in (0, 10**9):
        world = kicked_pile(neighbours, generator=False)
        world.flight.sort_from = sort_from
        world.record_pairs(100_000)
        world.step(20)
        logs.append(world.recorded_pairs)
    assert len(logs[1]) > 50
    np.testing.assert_array_equal(logs[0], logs[1])


def test_a_refused_frame_puts_rows_sorted_during_it_back(monkeypatch):
    """A frame refused after its flight sorted the rows leaves every row as it was at the frame's start (no
    generator: nothing but the sort moves the rows in the frame)."""
    world = kicked_pile('swept', generator=False)
    world.flight.sort_from = 0
    world.step(5)
    before = {name: getattr(world, name).copy() for name in ('ids', 'positions', 'velocities', 'radii', 'masses')}
    fly = world.flight.fly

    def flight_left_row_0_unfit(*args):
        return fly(*args)._replace(unfit=0)
    monkeypatch.setattr(world.flight, 'fly', flight_left_row_0_unfit)
    with pytest.raises(UnstableStep, match='effects.collisions'):
        world.step(1)
    for name, value in before.items():
        np.testing.assert_array_equal(getattr(world, name), value, err_msg=name)


def test_swept_spheres_let_kicked_particles_fly_freely_without_events():
    """A sparse spray kicked by gravity every part, at speeds from 0 to 2.7 diameters a frame (spheres on all
    three levels of the grid): in spheres sized by each part's flight nothing happens, where cells cross cells."""
    rng = np.random.default_rng(3)
    g = np.arange(-12.0, 12.1, 6.0)  # 6 m apart: no two come within 0.6 m over the 2.7 m they fly
    lattice = np.stack(np.meshgrid(g, g, g, indexing='ij'), axis=-1).reshape(-1, 3) + 40.0
    directions = rng.normal(0.0, 1.0, lattice.shape)
    velocities = directions / np.linalg.norm(directions, axis=1, keepdims=True) * rng.uniform(0, 8, (len(lattice), 1))
    worlds = {}
    for neighbours in ('cells', 'swept'):
        world = World(Scene.from_dict({
            'rate': 30.0, 'substeps': 2, 'particles': {'radius': 0.05, 'max_count': len(lattice)},
            'obstacle': {'center': [0.0] * 3, 'radius': 0.5},
            'effects': {'gravity': {'k': 50.0}, 'collisions': {'neighbours': neighbours}}}))
        world.add_particles(lattice, velocities)
        world.step(10)
        worlds[neighbours] = world
    assert worlds['cells'].stats['events'] > 1000
    assert worlds['swept'].stats['events'] == 0
    np.testing.assert_allclose(worlds['swept'].positions, worlds['cells'].positions, atol=1e-9)


def test_swept_spheres_too_fast_for_the_top_level_register_again_on_the_way_and_stay_exact():
    """Three particles at 60 m/s (a box length a frame) among slow ones: their shells are held to what the top
    level's cells allow, so they leave their spheres and register again many times a frame; the collisions, the
    pair order and the end state are the reference's."""
    positions, velocities = random_layout(5, 80)
    velocities[:3] *= 60.0 / np.linalg.norm(velocities[:3], axis=1, keepdims=True)
    worlds = []
    for engine in ('reference', 'swept'):
        world = world_of(engine, bounds='reflect')
        world.add_particles(positions, velocities)
        world.record_pairs(10_000)
        world.step(3)  # rounding grows about 10x a frame here, with cells as with swept spheres: 1e-10 after 3
        worlds.append(world)
    reference, swept = worlds
    state = swept.flight.planned.state
    assert swept.flight.neighbours_in_use == 'swept' and len(state.level_offset) == 3
    assert 60.0 * swept.scene.dt / 2 > 3 * state.shell_cap  # half a frame's flight: thrice the thickest shell
    assert reference.stats['pp_collisions'] > 10
    for key in ('pp_collisions', 'wall_collisions'):
        assert swept.stats[key] == reference.stats[key], key
    np.testing.assert_array_equal(swept.recorded_pairs, reference.recorded_pairs)
    np.testing.assert_allclose(swept.positions, reference.positions, atol=1e-9)
