"""Speed colours, one definition for markers, clouds and pictures: blue (at rest) through green to red."""
from __future__ import annotations

import math

import numpy as np

from .core.jit import kernel

# The colour at speed 0, at half the full scale and at the full scale and above; linear in between.
SPEED_COLOR_STOPS = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0))


@kernel
def speed_colors(velocities, full_scale):
    """RGBA float32 per particle from its speed: blue (slow) through green to red at ``full_scale`` and above."""
    n = velocities.shape[0]
    colors = np.empty((n, 4), np.float32)
    for i in range(n):
        v = velocities[i]
        s = min(math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) / full_scale, 1.0)
        colors[i, 0] = min(max(2.0 * s - 1.0, 0.0), 1.0)
        colors[i, 1] = 1.0 - abs(2.0 * s - 1.0)
        colors[i, 2] = min(max(1.0 - 2.0 * s, 0.0), 1.0)
        colors[i, 3] = 1.0
    return colors


def speed_colormap():
    """The same mapping as a matplotlib colormap over [0, 1] of the full scale (for colour bars)."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list('particle_sim_speed', SPEED_COLOR_STOPS)
