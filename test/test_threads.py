"""Results do not depend on the thread count: the parallel kernels write one particle's row each."""
import os
import subprocess
import sys

import numpy as np
import pytest

SCRIPT = """
import sys
import numpy as np
from particle_sim import Scene, World
world = World(Scene.from_dict({'threads': int(sys.argv[1]), 'rate': 30.0, 'substeps': 2, 'seed': 0,
    'particles': {'radius': 0.05, 'max_count': 3000}, 'obstacle': {'center': [0, 0, 0], 'radius': 1.0},
    'effects': {'generator': {'center': [0.0, 1.35, 0.0], 'radius': 0.25, 'rate': 200.0, 'speed': 0.3},
                'gravity': {'k': 6.0}, 'field': {'curve': [[0, 1.3, 0], [0, 2.5, 0], [0.7, 3.1, 0], [1.5, 2.7, 0]],
                                                  'smooth': 8, 'speed': 1.0, 'blend': 0.7},
                'collisions': {'restitution': 0.8}, 'bounds': {'min': [-6] * 3, 'max': [6] * 3, 'mode': 'remove'}}}))
world.step(150)
np.save(sys.argv[2], np.column_stack([world.ids, world.positions, world.velocities]))
print(world.threads, world.stats['pp_collisions'], world.stats['po_collisions'])
"""


@pytest.mark.slow
def test_one_and_two_threads_give_the_same_fountain(tmp_path):
    runs = []
    for threads in (1, 2):
        out = tmp_path / f'{threads}.npy'
        result = subprocess.run([sys.executable, '-c', SCRIPT, str(threads), str(out)], capture_output=True,
                                text=True, timeout=300, check=True,
                                env=dict(os.environ, PARTICLE_SIM_PARALLEL_FROM='0'))  # the parallel kernels
        runs.append((result.stdout.split(), np.load(out)))
    (used1, *counts1), one = runs[0]
    (used2, *counts2), two = runs[1]
    assert used1 == '1' and int(used2) >= 1
    assert counts1 == counts2 and int(counts1[0]) > 100  # the same collisions, and there were many
    assert one.shape == two.shape
    np.testing.assert_allclose(one, two, rtol=0, atol=1e-12)
