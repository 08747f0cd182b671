"""The stress suite: hard cases that must finish with finite values, no overlap, bounded work, and the
quantities that should be conserved, conserved."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import random_layout, world_of

from particle_sim import Scene, UnstableStep, World
from particle_sim.bench.common import gas_world, kinetic_energy


def assert_sound(world, tolerance=1e-9):
    assert np.isfinite(world.positions).all() and np.isfinite(world.velocities).all()
    assert world.deepest_overlap() < tolerance


def test_storm_from_the_field_pushing_particles_together_stays_bounded():
    """A field curve into a wall drives a dense crowd: the budget bounds each frame, overlap stays zero."""
    scene = Scene.from_dict({'rate': 30.0, 'substeps': 4, 'particles': {'radius': 0.05, 'max_count': 400},
                             'effects': {'field': {'curve': [[-1, 0, 0], [1, 0, 0]], 'speed': 5.0, 'influence': 2.0,
                                                   'blend': 1.0},
                                         'collisions': {'max_events_per_frame': 5000, 'restitution': 0.5},
                                         'bounds': {'min': [-1, -1, -1], 'max': [1, 1, 1], 'mode': 'reflect'}}})
    world = World(scene)
    positions, velocities = random_layout(3, 200, None)
    world.add_particles(positions - 1.0, velocities)
    for _ in range(20):
        world.step(1)
        assert_sound(world)
    assert world.stats['events'] <= 20 * 5000


def test_many_simultaneous_pairs_in_a_row():
    world = world_of()
    n = 20
    left = [[0.0, 0.2 * k, 0.0] for k in range(n)]
    right = [[1.0, 0.2 * k, 0.0] for k in range(n)]
    world.add_particles(left + right, [[1, 0, 0]] * n + [[-1, 0, 0]] * n)
    world.step(30)
    assert world.stats['pp_collisions'] == n
    np.testing.assert_allclose(world.velocities[:n, 0], -1.0, atol=1e-12)
    assert_sound(world)


def test_many_bodies_at_once_a_cluster_hit_from_two_sides():
    world = world_of()
    row = [[0.1 * k, 0, 0] for k in range(6)]
    world.add_particles([[-0.5, 0, 0]] + row + [[1.0, 0, 0]], [[1, 0, 0]] + [[0, 0, 0]] * 6 + [[-1, 0, 0]])
    energy = kinetic_energy(world)
    momentum = world.velocities.sum(axis=0)
    world.step(30)
    assert kinetic_energy(world) == pytest.approx(energy, rel=1e-12)
    np.testing.assert_allclose(world.velocities.sum(axis=0), momentum, atol=1e-12)
    assert_sound(world)


@pytest.mark.parametrize('offset', [0.0, 1e3, 1e4 - 0.2])  # 1e4 m: the limit of every coordinate
def test_floating_point_near_contact_far_from_the_origin(offset):
    world = world_of()
    base = np.array([offset, offset, offset])
    world.add_particles([base, base + [0.1 + 1e-13, 0, 0], base + [0.0, 0.1, 0.0]],
                        [[1e-9, 0, 0], [-1e-9, 0, 0], [0, -1e-6, 0]])
    world.step(30)
    assert_sound(world, tolerance=1e-9)


def test_particles_beyond_the_coordinate_and_speed_limits_are_refused():
    world = world_of()
    with pytest.raises(ValueError, match=r'positions\[0\]: a coordinate beyond \+-10000 m'):
        world.add_particles([[1e39, 0, 0]], [[0, 0, 0]])
    with pytest.raises(ValueError, match=r'velocities\[0\]: faster than 10000 m/s'):
        world.add_particles([[0, 0, 0]], [[2e6, 0, 0]])
    assert world.count_alive == 0


KICKS = {'effects.gravity': {'gravity': {'k': 10.0, 'center': [0.0, 0.0, 0.0]}},
         'effects.field': {'field': {'curve': [[-2, 0, 0], [2, 0, 0]], 'speed': 20.0, 'influence': 1.0,
                                     'blend': 1.0}}}


@pytest.mark.parametrize('section', sorted(KICKS))
def test_a_kick_that_makes_a_speed_unfit_refuses_its_frame_and_names_itself(section):
    """Each kick checks the velocities it changes in its own kernel: one pushed past the speed limit refuses the
    frame, naming the kick and the particle, and the world is back where the frame began."""
    world = World(Scene.from_dict({'effects': KICKS[section]}))
    ids = world.add_particles([[0.0, 0.3, 0.0], [5.0, 5.0, 5.0], [0.0, -0.2, 0.0]],
                              [[0.1, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.1]])
    world.step(2)
    before = world.positions, world.velocities, world.frame
    world.speed_limit = 1.0  # the kicks reach 2-20 m/s near the centre or the curve
    with pytest.raises(UnstableStep, match=f'^{section} made a velocity non-finite or faster than 1 m/s') as refused:
        world.step(1)
    assert refused.value.section == section and refused.value.particle_id in (ids[0], ids[2])
    np.testing.assert_array_equal(world.positions, before[0])
    np.testing.assert_array_equal(world.velocities, before[1])
    assert world.frame == before[2]


def test_a_speed_no_kick_changed_is_refused_after_the_flight():
    """The field's kick counts only the rows it changes; a particle out of its reach that is too fast (as a long
    run of kicks could leave it) is found by the check after the flight."""
    world = World(Scene.from_dict({'effects': {'field': dict(KICKS['effects.field']['field'], speed=1.0)}}))
    far = world.add_particles([[0.0, 0.5, 0.0], [0.0, 5.0, 0.0]], [[0.1, 0.0, 0.0], [0.0, 0.0, 0.0]])[1]
    world.speed_limit = 1.5
    world.particles.vel[1] = [0.0, 0.0, 2.0]
    with pytest.raises(UnstableStep, match='^flight made a state') as refused:
        world.step(1)
    assert refused.value.particle_id == far


@pytest.mark.parametrize('engine, neighbours', [('fast', 'cells'), ('fast', 'lists'), ('fast', 'swept'),
                                               ('reference', 'auto'), ('discrete', 'auto')])
def test_a_flight_with_collisions_refuses_a_state_it_leaves_unfit(engine, neighbours):
    """Each engine checks the rows it leaves (the fast ones in the pass that copies their rows back, in the
    order they sorted them to): a particle faster than the limit is named, and the world is back at the frame's
    start; the same world flies on once the limit allows it."""
    world = World(Scene.from_dict({
        'effects': {'collisions': {'engine': engine, 'neighbours': neighbours},
                    'bounds': {'min': [-2.0] * 3, 'max': [2.0] * 3, 'mode': 'reflect'}}}))
    world.flight.sort_from = 0
    g = np.linspace(-1.5, 1.5, 4)
    lattice = np.stack(np.meshgrid(g, g, g, indexing='ij'), axis=-1).reshape(-1, 3)
    velocities = np.random.default_rng(2).normal(0.0, 0.3, lattice.shape)
    ids = world.add_particles(lattice, velocities)
    world.step(3)
    fast = int(np.flatnonzero(world.ids == ids[37])[0])
    world.particles.vel[fast] = [0.0, 0.0, 1.2]
    world.flight.invalidate()
    world.speed_limit = 1.0
    before = world.positions, world.velocities, world.frame
    with pytest.raises(UnstableStep, match='^effects.collisions made a state non-finite or faster') as refused:
        world.step(1)
    assert refused.value.particle_id == ids[37]
    np.testing.assert_array_equal(world.positions, before[0])
    np.testing.assert_array_equal(world.velocities, before[1])
    assert world.frame == before[2]
    world.speed_limit = 2.0
    world.step(1)
    assert world.frame == before[2] + 1


def test_grazing_contacts_change_nothing():
    world = world_of()
    world.add_particles([[0, 0, 0], [1, 0.1, 0]], [[1, 0, 0], [-1, 0, 0]])
    world.step(30)
    np.testing.assert_allclose(world.velocities, [[1, 0, 0], [-1, 0, 0]], atol=1e-12)
    assert_sound(world)


def test_a_particle_at_the_gravity_centre():
    world = World(Scene.from_dict({'effects': {'gravity': {'k': 10.0, 'softening': 1e-3}}}))
    world.add_particles([[0, 0, 0], [0.5, 0, 0]], [[0, 0, 0], [0, 0, 0]])
    world.step(30)
    assert np.isfinite(world.positions).all() and np.isfinite(world.velocities).all()


def test_huge_k_with_an_obstacle_never_tunnels():
    scene = Scene.from_dict({'rate': 30.0, 'obstacle': {'center': [0, 0, 0], 'radius': 0.5},
                             'effects': {'gravity': {'k': 1e6}, 'collisions': {}}})
    world = World(scene)
    world.add_particles([[2, 0, 0], [0, 2, 0], [0, 0, -2]], np.zeros((3, 3)))
    for _ in range(30):
        world.step(1)
        assert np.all(np.linalg.norm(world.positions, axis=1) >= 0.55 * (1 - 1e-9))
    assert np.isfinite(world.velocities).all()


@pytest.mark.parametrize('engine', ['cells', 'lists', 'swept', 'reference'])
def test_a_particle_many_diameters_per_frame_bounces_off_the_obstacle(engine):
    world = world_of(engine, obstacle=0.3, rate=1.0)
    world.add_particles([[-50.0, 1.0, 1.0]], [[100.0, 0.0, 0.0]])
    world.step(1)
    assert world.stats['po_collisions'] == 1
    assert world.velocities[0, 0] == pytest.approx(-100.0)


def test_discrete_tunnels_through_the_obstacle_at_that_speed():
    world = world_of('discrete', obstacle=0.3, rate=1.0)
    world.add_particles([[-50.0, 1.0, 1.0]], [[100.0, 0.0, 0.0]])
    world.step(1)
    assert world.stats['po_collisions'] == 0  # the known fault the exact engines fix


@pytest.mark.parametrize('neighbours', ['cells', 'lists', 'swept'])
def test_jammed_packing_pressed_onto_the_obstacle_hits_the_budget_without_overlap(neighbours):
    scene = Scene.from_dict({'rate': 30.0, 'substeps': 2, 'particles': {'radius': 0.05, 'max_count': 500},
                             'obstacle': {'center': [0, 0, 0], 'radius': 0.5},
                             'effects': {'gravity': {'k': 1000.0},
                                         'collisions': {'max_events_per_frame': 300, 'restitution': 0.5,
                                                        'neighbours': neighbours}}})
    world = World(scene)
    directions = np.random.default_rng(0).standard_normal((3000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    candidates = directions * 0.62
    chosen = []
    for p in candidates:
        if all(np.linalg.norm(p - q) >= 0.1 for q in chosen):
            chosen.append(p)
    world.add_particles(np.array(chosen), np.zeros((len(chosen), 3)))
    for _ in range(15):
        world.step(1)
        assert_sound(world)
    assert world.stats['budget_hits'] > 0


@pytest.mark.slow
@pytest.mark.parametrize('neighbours', ['cells', 'lists', 'swept'])
def test_a_million_collisions_of_an_elastic_gas_keep_energy(neighbours):
    world = gas_world(2000, 0.3, mode='wrap', neighbours=neighbours)
    energy = kinetic_energy(world)
    while world.stats['pp_collisions'] < 1_000_000:
        world.step(5)
    drift = abs(kinetic_energy(world) - energy) / energy
    print(f'energy drift after {world.stats["pp_collisions"]} collisions: {drift:.2e}')
    assert drift < 1e-9
    assert_sound(world)


def test_a_generator_flooding_the_scene_stops_at_max_count():
    scene = Scene.from_dict({'rate': 30.0, 'particles': {'radius': 0.05, 'max_count': 300},
                             'effects': {'generator': {'center': [0, 0, 0], 'radius': 1.0, 'rate': 1e5, 'speed': 0.1},
                                         'collisions': {}}})
    world = World(scene)
    world.step(10)
    assert world.count_alive == 300
    assert world.stats['spawn_capped'] > 0
    assert_sound(world)


@pytest.mark.parametrize('curve, closed', [
    ([[0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 1, 0]], False),  # repeated points
    ([[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]], False),  # zero-length segments at the end
    ([[0, 0, 0], [1, 0, 0]], True),  # a closed curve of two points
])
def test_awkward_curves_give_finite_kicks(curve, closed):
    scene = Scene.from_dict({'effects': {'field': {'curve': curve, 'closed': closed, 'influence': 0.5, 'blend': 0.5,
                                                   'smooth': 4}}})
    world = World(scene)
    grid = np.stack(np.meshgrid(*[np.linspace(-0.5, 1.5, 9)] * 3, indexing='ij'), -1).reshape(-1, 3)
    world.add_particles(grid, np.zeros_like(grid), radii=0.01)
    world.step(5)
    assert np.isfinite(world.velocities).all()
    assert np.abs(world.velocities).max() <= 1.0 + 1e-12


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**6), n=st.integers(1, 30), k=st.sampled_from([0.0, 1.0, 50.0]),
       blend=st.sampled_from([0.0, 0.3, 1.0]), restitution=st.sampled_from([0.5, 1.0]),
       substeps=st.sampled_from([1, 3]), neighbours=st.sampled_from(['cells', 'lists', 'swept']))
def test_random_scenes_stay_sound_every_frame(seed, n, k, blend, restitution, substeps, neighbours):
    scene = Scene.from_dict({
        'rate': 30.0, 'substeps': substeps, 'obstacle': {'center': [1, 1, 1], 'radius': 0.3},
        'effects': {'gravity': {'k': k}, 'collisions': {'restitution': restitution, 'max_events_per_frame': 20000,
                                                        'neighbours': neighbours},
                    'field': {'curve': [[0, 0, 0], [2, 2, 2]], 'blend': blend, 'influence': 0.5, 'speed': 2.0},
                    'bounds': {'min': [0, 0, 0], 'max': [2, 2, 2], 'mode': 'reflect'}}})
    world = World(scene)
    positions, velocities = random_layout(seed, n, 0.3)
    world.add_particles(positions, velocities)
    for _ in range(6):
        world.step(1)
        assert_sound(world)
        assert np.all(np.linalg.norm(world.positions - 1.0, axis=1) >= 0.35 * (1 - 1e-9))
