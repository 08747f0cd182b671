"""Field curve, generator and gravity against their formulas; substep behaviour; gating of absent effects."""
from pathlib import Path

import numpy as np
import pytest

from particle_sim import Scene, World
from particle_sim.core.effects import field as field_module
from particle_sim.core.effects import generator as generator_module
from particle_sim.core.effects import gravity as gravity_module
from particle_sim.core.effects.field import cell_lists, curve_vertices, field_kick, influence_weight, segment_cells
from particle_sim.core.effects.generator import near_surface, place_on_sphere, sample_directions
from particle_sim.core.effects.gravity import acceleration

SCENES = Path(__file__).resolve().parents[1] / 'config' / 'scenes'


def field_world(blend=1.0, substeps=1, curve=((-10, 0, 0), (10, 0, 0)), closed=False, influence=1.0, speed=2.0,
                integrator='first_order'):
    """One kick a frame by default (first_order), so the closed form of one kick applies."""
    return World(Scene.from_dict({'rate': 10.0, 'substeps': substeps, 'integrator': integrator, 'effects': {'field': {
        'curve': [list(p) for p in curve], 'closed': closed, 'influence': influence, 'speed': speed,
        'blend': blend}}}))


# -- field ---------------------------------------------------------------------------------------------------

def test_influence_weight_is_one_at_the_curve_monotone_and_zero_from_L():
    d = np.linspace(0.0, 2.0, 2001)
    w = influence_weight(d, 1.0)
    assert w[0] == 1.0
    assert np.all(np.diff(w[d < 1.0]) < 0)
    assert np.all(w[d >= 1.0] == 0.0)
    assert influence_weight(1.0 - 1e-9, 1.0) < 1e-15  # continuous at L


@pytest.mark.parametrize('distance', [0.0, 0.25, 0.5, 0.9, 1.5])
def test_kick_on_a_straight_curve_follows_the_formula(distance):
    world = field_world(blend=0.3)
    v0 = np.array([0.0, 0.5, -0.2])
    world.add_particles([[0.0, distance, 0.0]], [v0])
    world.step(1)
    f = 0.3 * influence_weight(distance, 1.0)
    expected_velocity = v0 + f * (np.array([2.0, 0, 0]) - v0)
    np.testing.assert_allclose(world.velocities[0], expected_velocity, atol=1e-14)


def test_on_the_curve_with_blend_one_a_particle_takes_the_field_velocity():
    world = field_world(blend=1.0)
    world.add_particles([[0.0, 0.0, 0.0]], [[0.0, 0.0, 3.0]])
    world.step(1)
    np.testing.assert_allclose(world.velocities[0], [2.0, 0.0, 0.0], atol=1e-14)


def test_tangent_on_a_closed_square_turns_around_it():
    square = ((1, -1, 0), (1, 1, 0), (-1, 1, 0), (-1, -1, 0))
    world = field_world(curve=square, closed=True, influence=0.5, speed=1.0)
    world.add_particles([[1.1, 0, 0], [0, 1.1, 0], [-1.1, 0, 0], [0, -1.1, 0]], np.zeros((4, 3)))
    world.step(1)
    v = world.velocities
    directions = v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(directions, [[0, 1, 0], [-1, 0, 0], [0, -1, 0], [1, 0, 0]], atol=1e-14)


@pytest.mark.parametrize('integrator', ['first_order', 'strang'])
def test_field_kick_does_not_depend_on_substeps_for_a_particle_held_on_the_curve(integrator):
    results = []
    for substeps in (1, 4, 16):
        world = field_world(blend=0.4, substeps=substeps, speed=2.0, integrator=integrator)
        world.add_particles([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]])  # moves along the curve: d stays 0
        world.step(1)
        results.append(world.velocities[0, 0])
    np.testing.assert_allclose(results, 1.0 + 0.4 * (2.0 - 1.0), rtol=1e-12)


def test_smoothed_curve_passes_through_its_control_points():
    points = np.array([[0, 0, 0], [1, 1, 0], [2, 0, 0], [3, 1, 1]], float)
    vertices = curve_vertices(points, closed=False, smooth=8)
    for p in points:
        assert np.min(np.linalg.norm(vertices - p, axis=1)) < 1e-12


def test_a_long_curve_prunes_segments_by_the_grid():
    t = np.linspace(0, 4 * np.pi, 200)
    curve = np.stack([np.cos(t) * 5, np.sin(t) * 5, t], axis=1)
    world = field_world(curve=curve, influence=0.3)
    grid = world.effects[0].grid
    per_cell = np.diff(grid.offsets)
    assert per_cell.max() < 20  # a particle checks a handful of the 199 segments


def test_the_segment_walk_asks_for_the_rows_it_needs_when_given_too_few():
    """The grid walks its curve once into rows of (cell, segment); rows too few give minus the count needed."""
    rng = np.random.default_rng(4)
    world = field_world(curve=np.cumsum(rng.normal(0, 1.0, (30, 3)), axis=0), influence=0.7)
    grid = world.effect('field').grid
    walk = (grid.start, grid.direction, 0.7, grid.low, grid.width, grid.dims)
    needed = -segment_cells(*walk, np.empty((1, 2), np.int32))
    pairs = np.empty((needed, 2), np.int32)
    assert segment_cells(*walk, pairs) == needed
    offsets, items = cell_lists(pairs, int(np.prod(grid.dims)))
    for c in rng.integers(len(offsets) - 1, size=50):  # each cell's segments ascend
        assert np.all(np.diff(items[offsets[c]:offsets[c + 1]]) > 0)
    # The grid keeps of each cell's segments those that can be its closest (ascending still), far fewer.
    for c in range(len(offsets) - 1):
        kept = grid.items[grid.offsets[c]:grid.offsets[c + 1]]
        assert np.all(np.isin(kept, items[offsets[c]:offsets[c + 1]])) and np.all(np.diff(kept) > 0)
    assert len(grid.items) < 0.7 * needed


@pytest.mark.parametrize('seed', [0, 1])
def test_pruned_cells_give_each_particle_the_kick_of_all_the_segments_its_cell_is_within_reach_of(seed):
    """Bit for bit, on random points, the curve's vertices (ties between two segments) and the cells' corners."""
    rng = np.random.default_rng(seed)
    world = field_world(curve=np.cumsum(rng.normal(0, 1.0, (12, 3)), axis=0), influence=0.7)
    field = world.effect('field')
    grid = field.grid
    walk = (grid.start, grid.direction, 0.7, grid.low, grid.width, grid.dims)
    pairs = np.empty((-segment_cells(*walk, np.empty((1, 2), np.int32)), 2), np.int32)
    segment_cells(*walk, pairs)
    every = cell_lists(pairs, int(np.prod(grid.dims)))
    corners = grid.low + grid.width * rng.integers(0, grid.dims + 1, (2000, 3))
    pos = np.vstack([field.vertices[rng.integers(len(field.vertices), size=3000)] + rng.normal(0, 0.4, (3000, 3)),
                     field.vertices, corners])
    vel = rng.normal(0, 1, pos.shape)
    kicked = []
    for offsets, items in ((grid.offsets, grid.items), every):
        v = vel.copy()
        field_kick(pos, v, grid.start, grid.direction, grid.inv_len2, grid.low, grid.width, grid.dims, offsets, items,
                   1.5, 0.7, 0.6, 0.25, 1e6)
        kicked.append(v)
    assert np.count_nonzero(np.any(kicked[1] != vel, axis=1)) > len(pos) // 3
    assert np.array_equal(kicked[0], kicked[1])


def naive_field_kick(pos, vel, vertices, speed, influence, blend):
    """The kick of one frame in numpy: the closest point over every segment. At a vertex two segments are
    equally close up to rounding; the squared distances are computed in the kernel's order of operations, so
    that the same one (the first of exact ties) wins."""
    start, direction = vertices[:-1], vertices[1:] - vertices[:-1]
    inv_len2 = 1.0 / (direction ** 2).sum(axis=1)
    p = [pos[:, axis, None] - start[None, :, axis] for axis in range(3)]
    u = np.clip((p[0] * direction[:, 0] + p[1] * direction[:, 1] + p[2] * direction[:, 2]) * inv_len2, 0.0, 1.0)
    q = [p[axis] - u * direction[:, axis] for axis in range(3)]
    d2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2]
    best = d2.argmin(axis=1)
    d = np.sqrt(d2[np.arange(len(pos)), best])
    tangent = direction[best] * np.sqrt(inv_len2[best])[:, None]
    f = (blend * influence_weight(d, influence))[:, None]
    return vel + f * (speed * tangent - vel)


@pytest.mark.parametrize('seed, points, n', [(0, 8, 3000), (1, 8, 3000), (2, 8, 3000), (3, 2500, 800)])
def test_field_kick_matches_a_search_over_every_segment(seed, points, n):
    """8 control points: cells of L/2; 2 500 (more segments than FINE_SEGMENTS): cells of L."""
    rng = np.random.default_rng(seed)
    control = np.cumsum(rng.normal(0, 1.0, (points, 3)), axis=0)
    world = field_world(blend=0.6, curve=control, influence=0.7, speed=1.5)
    field = world.effect('field')
    assert (len(field.grid.start) > field.grid.FINE_SEGMENTS) == (points == 2500)
    positions = field.vertices[rng.integers(len(field.vertices), size=n)] + rng.normal(0, 0.5, (n, 3))
    velocities = rng.normal(0, 1, (n, 3))
    world.add_particles(positions, velocities, radii=np.full(n, 1e-4))  # points: no overlaps
    expected = naive_field_kick(world.positions, world.velocities, field.vertices, 1.5, 0.7, 0.6)
    assert np.count_nonzero(np.any(expected != world.velocities, axis=1)) > n // 3  # most are within reach, some not
    field.apply(world, world.scene.dt)
    np.testing.assert_allclose(world.velocities, expected, rtol=0, atol=1e-12)

# -- generator -------------------------------------------------------------------------------------------

def test_uniform_sampling_puts_ten_percent_near_the_poles():
    directions = sample_directions(np.random.default_rng(1), 100_000, 'uniform')
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    assert abs(np.mean(np.abs(directions[:, 2]) > 0.9) - 0.10) < 0.01


def test_polar_angles_bunch_at_the_poles():
    directions = sample_directions(np.random.default_rng(1), 100_000, 'polar_angles')
    assert np.mean(np.abs(directions[:, 1]) > 0.9) > 0.25


def test_the_old_name_of_polar_angles_is_taken_with_a_note():
    data = {'particles': {'radius': 0.05}, 'effects': {'generator': {'sampling': 'seed_angles'}}}
    with pytest.warns(FutureWarning, match="'seed_angles' is now called 'polar_angles'"):
        scene = Scene.from_dict(data)
    assert scene.get('effects.generator.sampling') == 'polar_angles'


def generator_world(rate, max_count=100000, lifetime=0.0, obstacle=False):
    data = {'rate': 10.0, 'particles': {'radius': 0.05, 'max_count': max_count},
            'effects': {'generator': {'center': [0, 0, 0], 'radius': 0.5, 'rate': rate, 'speed': 0.2,
                                      'lifetime': lifetime}}}
    if obstacle:
        data['obstacle'] = {'center': [0.5, 0, 0], 'radius': 0.3}
    return World(Scene.from_dict(data))


def test_generator_emits_fractional_rates_across_frames():
    world = generator_world(rate=2.5)  # 0.25 per frame
    world.step(8)
    assert world.count_alive == 2  # emitted at the start of frames 4 and 8, then flown 5 and 1 frames
    np.testing.assert_allclose(np.linalg.norm(world.positions, axis=1), 0.5 + 0.2 * np.array([0.5, 0.1]),
                               atol=1e-9)


def test_generator_never_spawns_overlapping_and_counts_what_it_skips():
    world = generator_world(rate=2000.0, obstacle=True)
    world.step(3)
    pos = world.positions
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(len(pos)) * 10
    assert d.min() >= 0.1 - 1e-9
    assert np.all(np.linalg.norm(pos - [0.5, 0, 0], axis=1) >= 0.35 - 1e-9)
    assert world.stats['spawn_skipped'] > 0


@pytest.mark.parametrize('radius, reach', [(1.0, 0.1), (0.05, 0.1)])
def test_near_surface_finds_every_particle_within_reach_of_the_sphere_and_few_beyond(radius, reach):
    """Compared in squares, with a relative margin of 1e-9: every particle whose distance to the surface is under
    ``reach`` is a candidate (inside a sphere smaller than the reach, the centre too), and none beyond the margin."""
    rng = np.random.default_rng(4)
    center = np.array([0.3, -0.2, 0.1])
    distances = np.concatenate([rng.uniform(0.0, radius + 2 * reach, 4000), [0.0, radius + reach, radius - reach]])
    pos = center + sample_directions(rng, len(distances), 'uniform') * distances[:, None]
    found = set(near_surface(pos, center, radius, reach).tolist())
    gap = np.abs(np.linalg.norm(pos - center, axis=1) - radius)
    assert set(np.flatnonzero(gap < reach).tolist()) <= found
    assert all(gap[i] < reach * (1 + 1e-6) for i in found)
    assert (4000 in found) == (radius < reach)  # the particle at the centre


def test_placement_tests_each_candidate_against_the_particles_of_its_x_slab_as_against_all():
    """``place_on_sphere`` reads the particles near the surface by x (sorted), within the widest contact distance
    of a candidate: it chooses the candidates a test against every particle chooses, with contact distances of
    several sizes and particles packed at the surface."""
    rng = np.random.default_rng(3)
    center, radius, r = np.array([0.2, -0.1, 0.3]), 1.0, 0.02
    others = center + radius * sample_directions(rng, 3000, 'uniform') * rng.uniform(0.98, 1.02, (3000, 1))
    sigma = r + rng.choice([0.005, 0.02, 0.04], 3000)
    others = others[np.argsort(others[:, 0], kind='stable')]
    candidates = sample_directions(rng, 400 * 8, 'uniform')
    chosen = place_on_sphere(candidates, 8, 400, center, radius, r, others, sigma, np.zeros(3), 0.0)
    placed = []  # the candidates a test against every particle and every earlier spawn takes
    for w in range(400):
        for t in range(8):
            p = center + radius * candidates[w * 8 + t]
            free = np.all(((others - p) ** 2).sum(axis=1) >= sigma ** 2)
            if free and all(((radius * (candidates[q] - candidates[w * 8 + t])) ** 2).sum() >= 4 * r * r
                            for q in placed):
                placed.append(w * 8 + t)
                break
    assert 50 < len(placed) < 400  # some were refused, some taken
    np.testing.assert_array_equal(chosen, placed)


def test_max_count_caps_and_lifetime_retires():
    world = generator_world(rate=100.0, max_count=15, lifetime=0.25)
    world.step(2)
    assert world.count_alive == 15 and world.stats['spawn_capped'] == 5
    world.step(3)
    assert world.stats['expired'] > 0
    assert world.count_alive <= 15


# -- gravity ----------------------------------------------------------------------------------------------

def test_gravity_points_to_the_centre_with_k_over_r_squared():
    a = acceleration([[2.0, 0, 0], [0, -3.0, 0]], [0, 0, 0], 4.0, 0.0)
    np.testing.assert_allclose(a, [[-1.0, 0, 0], [0, 4.0 / 9.0, 0]])


def test_gravity_at_the_centre_is_finite():
    world = World(Scene.from_dict({'effects': {'gravity': {'k': 1e6, 'softening': 1e-3}}}))
    world.add_particles([[0, 0, 0]], [[0, 0, 0]])
    world.step(10)
    assert np.isfinite(world.positions).all() and np.isfinite(world.velocities).all()


def orbit_radius_error(substeps, integrator='strang'):
    world = World(Scene.from_dict({'rate': 10.0, 'substeps': substeps, 'integrator': integrator,
                                   'effects': {'gravity': {'k': 1.0, 'softening': 0.0}}}))
    world.add_particles([[1.0, 0, 0]], [[0, 1.0, 0]])
    world.step(int(round(2 * np.pi * 10)))
    return abs(np.linalg.norm(world.positions[0]) - 1.0)


@pytest.mark.parametrize('integrator', ['first_order', 'strang'])
def test_circular_orbit_keeps_its_radius_better_as_substeps_grow(integrator):
    errors = [orbit_radius_error(s, integrator) for s in (1, 4, 16, 64)]
    assert all(later < earlier for earlier, later in zip(errors, errors[1:]))
    assert errors[-1] < 1e-3


def fitted_order(errors, factor=4.0):
    """The convergence order from errors at substeps growing by ``factor``: the slope of log error."""
    return -np.polyfit(np.log(factor) * np.arange(len(errors)), np.log(errors), 1)[0]


def test_strang_is_second_order_and_first_order_is_first():
    strang = [orbit_radius_error(s, 'strang') for s in (4, 16, 64)]
    first = [orbit_radius_error(s, 'first_order') for s in (4, 16, 64)]
    assert 1.8 < fitted_order(strang) < 2.2, strang
    assert 0.8 < fitted_order(first) < 1.2, first


def kepler_world(substeps, integrator, eccentricity, k=1.0, a=1.0):
    """A particle at pericentre of an orbit of semi-major axis a: r = a (1 - e), v = sqrt(k (1 + e) / r)."""
    world = World(Scene.from_dict({'rate': 20.0, 'substeps': substeps, 'integrator': integrator,
                                   'effects': {'gravity': {'k': k, 'softening': 0.0}}}))
    r = a * (1 - eccentricity)
    world.add_particles([[r, 0, 0]], [[0, np.sqrt(k * (1 + eccentricity) / r), 0]])
    return world


def orbit_energy(world, k=1.0):
    return 0.5 * (world.velocities[0] ** 2).sum() - k / np.linalg.norm(world.positions[0])


def test_eccentric_orbit_energy_stays_bounded_and_the_period_is_keplers():
    k = (2 * np.pi / 5.0) ** 2  # Kepler: period 2 pi sqrt(a^3 / k) = 5 s = 100 frames at 20 Hz
    world = kepler_world(8, 'strang', 0.5, k=k)
    e0 = orbit_energy(world, k)
    assert e0 == pytest.approx(-k / 2)
    errors = []
    for frame in range(50 * 100):  # 50 periods, every frame
        world.step(1)
        errors.append(abs(orbit_energy(world, k) - e0) / abs(e0))
        if frame == 99:
            assert np.linalg.norm(world.positions[0] - [0.5, 0, 0]) < 0.005  # one period: back at pericentre
    first, last = max(errors[:1000]), max(errors[-1000:])  # the band over the first and the last 10 periods
    assert last < 1e-3 and last < 1.5 * first, (first, last)  # bounded: no secular drift
    # After 50 periods the phase lags by a few hundredths of a second: within 0.05 % of Kepler's period.
    assert np.linalg.norm(world.positions[0] - [0.5, 0, 0]) < 0.25


def test_strang_energy_band_shrinks_16x_for_4x_the_substeps():
    def band(substeps, integrator):
        world = kepler_world(substeps, integrator, 0.5)
        e0, worst = orbit_energy(world), 0.0
        for _ in range(3 * 126):  # 3 periods of 2 pi s, sampled every 1/20 s
            world.step(1)
            worst = max(worst, abs(orbit_energy(world) - e0))
        return worst

    strang = band(4, 'strang') / band(16, 'strang')
    first = band(4, 'first_order') / band(16, 'first_order')
    assert strang > 10 and 2.5 < first < 6, (strang, first)


# -- gating: an absent effect's code is never entered -------------------------------------------------------

KERNELS = {'field': (field_module, 'field_kick'), 'gravity': (gravity_module, 'gravity_kick'),
           'generator': (generator_module, 'sample_directions')}
SCENE_EFFECTS = {'fountain': {'field', 'gravity', 'generator'}, 'curve_flow': {'field', 'generator'},
                 'gas': set(), 'orbit': {'gravity'}}


@pytest.mark.parametrize('scene_name', sorted(SCENE_EFFECTS))
def test_each_scene_runs_only_the_effects_it_names(scene_name, monkeypatch):
    present = SCENE_EFFECTS[scene_name]
    entered = set()
    for name, (module, attribute) in KERNELS.items():
        original = getattr(module, attribute)

        def spy(*args, _name=name, _original=original, **kwargs):
            entered.add(_name)
            return _original(*args, **kwargs)
        monkeypatch.setattr(module, attribute, spy)
    world = World(Scene.from_yaml(SCENES / f'{scene_name}.yaml'))
    world.step(20)
    assert entered == present
    assert {k[5:] for k in world.stats if k.startswith('time.') and k[5:] in KERNELS} == present
    assert np.isfinite(world.positions).all()


def test_zero_k_and_zero_blend_skip_their_kicks(monkeypatch):
    world = World(Scene.from_yaml(SCENES / 'fountain.yaml'))
    world.set('effects.gravity.k', 0.0)
    world.set('effects.field.blend', 0.0)
    for module, attribute in (KERNELS['field'], KERNELS['gravity']):
        monkeypatch.setattr(module, attribute, lambda *a, **k: pytest.fail('kick entered'))
    world.step(5)
    assert world.count_alive > 0


def test_runtime_set_validates_and_keeps_the_old_value():
    world = World(Scene.from_yaml(SCENES / 'fountain.yaml'))
    with pytest.raises(ValueError, match='effects.field.blend: 2 is outside'):
        world.set('effects.field.blend', 2.0)
    with pytest.raises(ValueError, match=r'effects.field.curve: expected 2 to 10000 points'):
        world.set('effects.field.curve', [[0, 0, 0]])
    with pytest.raises(ValueError, match='fixed when the scene is loaded'):
        world.set('obstacle.radius', 2.0)
    assert world.scene.get('effects.field.blend') == 0.7  # the scene file's value
    world.set('effects.field.curve', [[0, 0, 0], [1, 0, 0]])
    assert len(world.effect('field').vertices) == 2


def test_changes_checked_together_apply_together():
    world = World(Scene.from_yaml(SCENES / 'fountain.yaml'))
    # Each alone would put the generator inside the obstacle; the pair moves it to a valid place.
    world.set_many({'effects.generator.center': [0.0, 0.2, 0.0], 'effects.generator.radius': 1.5})
    assert world.effects[0].radius == 1.5
    with pytest.raises(ValueError, match='inside the obstacle'):
        world.set_many({'effects.generator.center': [0.0, 0.0, 0.0], 'effects.generator.radius': 0.5})
    assert world.effects[0].radius == 1.5 and world.scene.get('effects.generator.radius') == 1.5
