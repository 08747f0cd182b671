"""The particle arrays: compaction keeps the chosen rows, in order, in every array; snapshots put them back."""
import numpy as np
import pytest

from particle_sim.core.state import Particles


@pytest.mark.parametrize('share', [0.0, 0.3, 1.0])
def test_keep_moves_the_kept_rows_to_the_front_in_order_in_every_array(share):
    rng = np.random.default_rng(4)
    particles = Particles(50)
    particles.append(rng.normal(size=(40, 3)), rng.normal(size=(40, 3)), rng.uniform(0.1, 1, 40),
                     rng.uniform(1, 2, 40), 0.0)
    particles.birth[:40] = rng.uniform(0, 5, 40)
    before = [array[:40].copy() for array in particles._arrays()]
    mask = rng.random(40) < share
    removed = particles.keep(mask)
    assert removed == 40 - mask.sum() and particles.n == mask.sum()
    for array, old in zip(particles._arrays(), before):
        np.testing.assert_array_equal(array[:particles.n], old[mask])


def filled(rng, capacity=50, count=40):
    particles = Particles(capacity)
    particles.append(rng.normal(size=(count, 3)), rng.normal(size=(count, 3)), rng.uniform(0.1, 1, count),
                     rng.uniform(1, 2, count), 0.0)
    particles.birth[:count] = rng.uniform(0, 5, count)
    particles.last_hit[:count] = rng.uniform(-1, 0, count)
    return particles


def test_a_snapshot_restores_every_column_after_moves_removals_and_appends():
    rng = np.random.default_rng(5)
    particles = filled(rng)
    before = [array[:40].copy() for array in particles._arrays()]
    outer = particles.snapshot()  # two alive at once, as the simulator's and the frame's
    inner = particles.snapshot()
    assert inner.fixed is None  # nothing reordered yet: only the moving columns were copied
    particles.pos[:40] += 1.0
    particles.append(rng.normal(size=(5, 3)), rng.normal(size=(5, 3)), np.full(5, 0.3), np.ones(5), 1.0)
    particles.keep(rng.random(45) < 0.5)
    particles.keep(rng.random(particles.n) < 0.5)
    for snapshot in (inner, outer):
        particles.restore(snapshot)
        assert particles.n == 40 and particles.next_id == 40
        for array, old in zip(particles._arrays(), before):
            np.testing.assert_array_equal(array[:40], old)


def test_a_snapshot_for_other_particles_must_be_complete():
    rng = np.random.default_rng(6)
    source, target = filled(rng), filled(rng, count=10)
    with pytest.raises(ValueError, match='complete'):
        target.restore(source.snapshot())
    target.restore(source.snapshot(complete=True))
    for mine, theirs in zip(target._arrays(), source._arrays()):
        np.testing.assert_array_equal(mine[:40], theirs[:40])
