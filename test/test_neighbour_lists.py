"""The neighbour-list engine's own invariants: symmetric, complete lists, spheres that hold their particles,
capacity that grows without changing the physics, and the boxes too small for a shell."""
from pathlib import Path

import numpy as np
import pytest
from support import world_of

from particle_sim.bench.common import gas_box_side, gas_world
from particle_sim.core import Scene, World
from particle_sim.core.collisions.buffers import FRESH
from particle_sim.core.collisions.fast_lists import (
    IMAGE_BITS,
    IMAGE_MASK,
    gather_lists,
    interleaved_row,
    list_events,
    register_all,
)
from particle_sim.core.collisions.flight import BY_NAME

SCENES = Path(__file__).resolve().parents[1] / 'config' / 'scenes'


def images(d, length):
    """Minimum images of separations d (..., 3) in a periodic box of sides ``length`` (None: not periodic)."""
    return d if length is None else d - length * np.round(d / length)


@pytest.mark.parametrize('mode, neighbours, rate', [('wrap', 'lists', 30.0), ('reflect', 'lists', 30.0),
                                                   ('reflect', 'swept', 60.0)])
def test_lists_are_symmetric_complete_and_hold_their_particles(mode, neighbours, rate):
    """After frames of a dense gas, j is listed by i exactly when their bounding spheres overlap, both ways,
    once; and every particle is inside its sphere (swept spheres, sized by a frame's flight, at 60 frames/s, where
    they fill two levels of the grid)."""
    world = gas_world(400, 0.4, mode=mode, neighbours=neighbours, rate=rate)
    world.step(3)
    assert world.flight.neighbours_in_use == neighbours
    state = world.flight.planned.state
    length = world.flight.high - world.flight.low if mode == 'wrap' else None
    n = len(state.motion)
    listed = np.zeros((n, n), bool)
    for i in range(n):
        partners = state.neighbours[i, :state.neighbour_count[i]] >> IMAGE_BITS
        assert len(set(partners)) == len(partners), f'{i} lists a partner twice'
        listed[i, partners] = True
    np.testing.assert_array_equal(listed, listed.T)
    centers = state.sphere[:, :3]
    apart = np.linalg.norm(images(centers[None, :, :] - centers[:, None, :], length), axis=-1)
    reach = state.sphere[:, 3][:, None] + state.sphere[None, :, 3]  # radius + shell, each
    overlapping = (apart < reach) & ~np.eye(n, dtype=bool)
    assert overlapping.sum(axis=1).mean() > 4
    np.testing.assert_array_equal(listed, overlapping)
    if mode == 'wrap':  # each entry's image code names the partner's nearest image
        rows = np.repeat(np.arange(n), state.neighbour_count)
        entries = np.concatenate([state.neighbours[i, :state.neighbour_count[i]] for i in range(n)])
        codes = entries & IMAGE_MASK
        shift = np.stack([codes // 9 - 1, codes // 3 % 3 - 1, codes % 3 - 1], axis=1) * length
        seen = centers[entries >> IMAGE_BITS] + shift - centers[rows]
        assert np.any(codes != 13), 'no pair across a face: the test would not see a wrong image'
        np.testing.assert_allclose(seen, images(seen, length), atol=1e-12)
    if neighbours == 'swept':  # sized by speed: spheres on more than one level
        levels = np.searchsorted(state.level_offset, state.cell_key, side='right') - 1
        assert len(set(levels[state.alive])) >= 2
    strayed = np.linalg.norm(images(state.motion[:, :3] - centers, length), axis=1)
    assert np.all(strayed <= (state.sphere[:, 3] - state.radius) * (1 + 1e-9))  # within its shell
    if mode == 'wrap':
        assert np.all((world.positions >= world.flight.low) & (world.positions < world.flight.high))


def test_lists_that_outgrow_their_capacity_grow_and_change_nothing():
    """Lists of 8 hold the lattice start (6 partners each) but not the gas it melts into: calls stop mid-flight,
    plan again with more room and fly on, colliding as the reference does."""
    reference = gas_world(125, 0.45, rate=120.0, engine='reference')
    listed = gas_world(125, 0.45, rate=120.0, neighbours='lists')
    listed.flight.list_capacity = 8
    for world in (reference, listed):
        world.step(3)
    assert listed.flight.list_capacity > 8
    assert listed.stats['pp_collisions'] == reference.stats['pp_collisions'] > 500
    np.testing.assert_allclose(listed.positions, reference.positions, atol=1e-6)


def test_the_smallest_periodic_box_lists_each_partner_once_by_its_nearest_image():
    """The smallest wrap box the world takes (3 diameters) has 2 cells per axis and a thinner shell: every
    neighbouring cell is scanned once, and the lists collide as the reference does."""
    velocities = np.random.default_rng(4).normal(0, 1, (3, 3))
    results = []
    for engine in ('reference', 'lists'):
        world = World(Scene.from_dict({
            'particles': {'radius': 0.05},
            'effects': {'collisions': {'engine': 'reference' if engine == 'reference' else 'fast',
                                       'neighbours': 'lists'},
                        'bounds': {'min': [0.0] * 3, 'max': [0.31] * 3, 'mode': 'wrap'}}}))
        world.add_particles([[0.05, 0.05, 0.05], [0.2, 0.2, 0.2], [0.05, 0.2, 0.12]], velocities)
        world.step(20)  # three particles this close are chaotic: rounding grows ~10x a collision after that
        results.append(world)
    reference, listed = results
    assert listed.flight.neighbours_in_use == 'lists' and list(listed.flight.planned.grid.dims) == [2, 2, 2]
    assert listed.stats['pp_collisions'] == reference.stats['pp_collisions'] > 5
    np.testing.assert_allclose(listed.positions, reference.positions, atol=1e-9)


def test_auto_lists_dense_gases_kicked_or_not_sweeps_kicked_sprays_and_leaves_dilute_gases_to_cells():
    chosen = {}
    for packing in (0.1, 0.45):
        world = gas_world(300, packing)
        world.step(1)
        chosen[packing] = world.flight.neighbours_in_use
    side = gas_box_side(300, 0.45, 0.05)
    kicked = World(Scene.from_dict({
        'particles': {'radius': 0.05}, 'obstacle': {'center': [side / 2] * 3, 'radius': 0.05},
        'effects': {'gravity': {'k': 1.0}, 'bounds': {'min': [0.0] * 3, 'max': [side] * 3}, 'collisions': {}}}))
    lattice = gas_world(300, 0.45, mode='reflect').positions
    lattice = lattice[np.linalg.norm(lattice - side / 2, axis=1) > 0.11]
    kicked.add_particles(lattice, np.random.default_rng(2).normal(0, 1, lattice.shape))
    kicked.step(2)
    everyone = np.ones(kicked.count_alive, bool)
    assert kicked.flight.neighbours_for(kicked.radii, everyone) == 'lists' and kicked.stats['pp_collisions'] > 100
    fountain = World(Scene.from_yaml(SCENES / 'fountain.yaml'))
    fountain.step(3)
    assert chosen == {0.1: 'cells', 0.45: 'lists'}
    assert fountain.flight.neighbours_for(fountain.radii, np.ones(fountain.count_alive, bool)) == 'swept'


def test_lists_too_long_for_their_limit_hand_the_flight_to_cells_and_stay_exact():
    """One sphere ten times larger than the 90 small ones around it would list them all, more than
    LONGEST_LISTS allows: the flight goes on with cells, colliding as the reference does."""
    rng = np.random.default_rng(8)
    radii = np.full(91, 0.02)
    radii[0] = 0.2
    positions = [np.full(3, 1.0)]
    while len(positions) < len(radii):
        p = 1.0 + rng.uniform(-0.38, 0.38, 3)
        if 0.23 < np.linalg.norm(p - 1.0) < 0.38 and all(np.linalg.norm(p - q) > 0.045 for q in positions[1:]):
            positions.append(p)
    velocities = rng.normal(0, 1, (len(radii), 3))
    worlds = []
    for engine in ('reference', 'lists'):
        world = world_of(engine, bounds='reflect')
        world.add_particles(np.array(positions), velocities, radii=radii)
        world.flight.list_capacity = 8
        world.step(10)
        worlds.append(world)
    reference, listed = worlds
    assert listed.flight.lists_outgrown and listed.flight.neighbours_in_use == 'cells'
    assert listed.stats['pp_collisions'] == reference.stats['pp_collisions'] > 20
    np.testing.assert_allclose(listed.positions, reference.positions, atol=1e-9)


def planned_rebuild(world, neighbours: str, capacity: int = 64):
    """A fresh plan of ``world``'s particles with ``neighbours``, gathered for a rebuild: (grid, state)."""
    flight, particles, n = world.flight, world.particles, world.particles.n
    pos, vel = particles.pos[:n].copy(), particles.vel[:n].copy()
    radius, mass, last_hit = particles.radius[:n], particles.mass[:n], particles.last_hit[:n].copy()
    alive = np.ones(n, np.bool_)
    grid, state = BY_NAME[neighbours].plan(pos, vel, alive, radius, flight.box, capacity, world.scene.dt,
                                           buffers=FRESH)
    gather_lists(pos, vel, radius, mass, alive, last_hit, state)
    return grid, state


@pytest.mark.parametrize('mode, neighbours, rate', [('wrap', 'lists', 30.0), ('reflect', 'lists', 30.0),
                                                   ('reflect', 'swept', 60.0)])
def test_a_rebuild_reading_runs_of_rows_lists_what_one_reading_cell_lists_does(mode, neighbours, rate):
    """A rebuild reads the registered rows of cells as runs of the sorted rows (``key_end``), outside periodic
    boxes a row of cells at once; a row found out of its run sends it back to the cell lists from there on. Both
    list the same partners and predict the same events: here once as planned and once with the runs' ends
    cleared, which sends row 0 back."""
    world = gas_world(400, 0.4, mode=mode, neighbours=neighbours, rate=rate)
    world.step(2)
    flight, n = world.flight, world.particles.n
    results = []
    for clear_runs in (False, True):
        grid, state = planned_rebuild(world, neighbours)
        if clear_runs:
            state.key_end[:] = 0
        counters = np.zeros_like(flight.counters)
        list_events(world.scene.dt, True, False, flight.contacts, flight.box, grid, state, 0, counters, flight.pair_log)
        assert not state.overflowed[0]
        results.append(state)
    runs, lists = results
    assert runs.level_dims.shape[0] == (2 if neighbours == 'swept' else 1)
    np.testing.assert_array_equal(runs.neighbour_count, lists.neighbour_count)
    assert runs.neighbour_count.sum() > 2 * n
    for i in range(n):
        np.testing.assert_array_equal(np.sort(runs.neighbours[i, :runs.neighbour_count[i]]),
                                      np.sort(lists.neighbours[i, :lists.neighbour_count[i]]))
    for name in ('event_time', 'event_kind', 'event_partner'):
        np.testing.assert_array_equal(getattr(runs, name), getattr(lists, name), err_msg=name)


@pytest.mark.parametrize('mode, neighbours, rate', [('wrap', 'lists', 30.0), ('reflect', 'lists', 30.0),
                                                   ('reflect', 'swept', 60.0)])
def test_a_rebuild_registered_on_all_cores_leaves_what_the_sequential_one_leaves(mode, neighbours, rate):
    """``register_all`` (its parallel build, whatever the row count) registers a rebuild's rows as the
    sequential registration does: the same spheres, cell lists and neighbour lists entry for entry, so the same
    events; where a row is out of its run, or a list would outgrow its capacity, it declines and keeps nothing."""
    world = gas_world(400, 0.4, mode=mode, neighbours=neighbours, rate=rate)
    world.step(2)
    flight, dt = world.flight, world.scene.dt
    results = []
    for registered in (False, True):
        grid, state = planned_rebuild(world, neighbours)
        if registered:
            assert register_all.parallel(state.motion, state, grid.low, flight.box, flight.contacts, dt, 2)
        counters = np.zeros_like(flight.counters)
        list_events(dt, True, registered, flight.contacts, flight.box, grid, state, 0, counters, flight.pair_log)
        assert not state.overflowed[0]
        results.append(state)
    sequential, parallel = results
    assert parallel.level_dims.shape[0] == (2 if neighbours == 'swept' else 1)
    assert sequential.neighbour_count.sum() > 2 * len(sequential.order)
    for name in ('sphere', 'cell_key', 'level_reach', 'head', 'next_in_cell', 'prev_in_cell',
                 'neighbour_count', 'neighbours', 'event_time', 'event_kind', 'event_partner', 'motion'):
        if name == 'neighbours':
            for i in range(len(sequential.order)):
                np.testing.assert_array_equal(sequential.neighbours[i, :sequential.neighbour_count[i]],
                                              parallel.neighbours[i, :parallel.neighbour_count[i]])
        else:
            np.testing.assert_array_equal(getattr(sequential, name), getattr(parallel, name), err_msg=name)
    grid, state = planned_rebuild(world, neighbours)
    state.key_end[:] = 0  # no row in its run
    assert not register_all.parallel(state.motion, state, grid.low, flight.box, flight.contacts, dt, 2)
    grid, state = planned_rebuild(world, neighbours, capacity=2)  # lists of 10 and more partners
    assert not register_all.parallel(state.motion, state, grid.low, flight.box, flight.contacts, dt, 2)


@pytest.mark.parametrize('n', [1, 2, 7, 96, 97])
@pytest.mark.parametrize('threads', [1, 2, 3, 4])
def test_interleaved_rows_give_each_thread_every_threads_th_row_and_every_row_once(n, threads):
    """The registration's scan on all cores: the iterations of thread t (its block of ``share``) take the rows
    t, t + threads, t + 2 threads, ..., and together every row once (past the last row: none)."""
    share = -(-n // threads)
    taken = np.array([interleaved_row(r, share, threads) for r in range(share * threads)])
    np.testing.assert_array_equal(np.sort(taken[taken < n]), np.arange(n))
    for thread in range(threads):
        block = taken[thread * share:(thread + 1) * share]
        np.testing.assert_array_equal(block, np.arange(thread, thread + threads * share, threads))


def test_the_gather_on_all_cores_fills_every_engine_row_the_serial_one_fills():
    """``gather_lists`` built parallel (whatever the row count) copies the caller's rows into every engine array
    (motion, radius, mass, alive) as its serial build does: none is left as it was."""
    world = gas_world(400, 0.4, mode='reflect', neighbours='lists')
    world.step(1)
    flight, particles, n = world.flight, world.particles, world.particles.n
    columns = (particles.pos[:n], particles.vel[:n], particles.radius[:n], particles.mass[:n], np.ones(n, np.bool_),
               particles.last_hit[:n])
    gathered = []
    for build in (gather_lists.serial, gather_lists.parallel):
        _, state = BY_NAME['lists'].plan(columns[0], columns[1], columns[4], columns[2], flight.box, 64,
                                         world.scene.dt, buffers=FRESH)
        state.motion[:], state.radius[:], state.mass[:], state.alive[:] = -1.0, -1.0, -1.0, False
        build(*columns, state)
        gathered.append(state)
    serial, parallel = gathered
    assert serial.alive.all() and (serial.radius > 0).all()
    for name in ('motion', 'radius', 'mass', 'alive'):
        np.testing.assert_array_equal(getattr(serial, name), getattr(parallel, name), err_msg=name)
