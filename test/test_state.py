"""The particle arrays: compaction keeps the chosen rows, in order, in every array."""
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
