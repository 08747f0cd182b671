"""Speed colours, one definition for markers, clouds, pictures and videos: viridis (colour-blind safe, and
lightness grows with speed), dark purple at rest through teal to yellow at the full scale and above."""
from __future__ import annotations

import math

import numpy as np

from .core.jit import helper, kernel

# Viridis at 9 even stops of [0, 1] of the full scale (matplotlib's values); linear in between.
SPEED_COLOR_STOPS = np.array([
    (0.267004, 0.004874, 0.329415), (0.278826, 0.17549, 0.483397), (0.229739, 0.322361, 0.545706),
    (0.172719, 0.448791, 0.557885), (0.127568, 0.566949, 0.550556), (0.157851, 0.683765, 0.501686),
    (0.369214, 0.788888, 0.382914), (0.678489, 0.863742, 0.189503), (0.993248, 0.906157, 0.143936)])


@helper
def speed_color(speed: float, full_scale: float) -> tuple[float, float, float]:
    """(r, g, b) in [0, 1] of a speed: the stops interpolated at min(speed / full_scale, 1)."""
    stops = SPEED_COLOR_STOPS  # a constant of the compiled code (the cache follows this file: jit.SOURCE_DIGEST)
    s = min(speed / full_scale, 1.0) * (stops.shape[0] - 1)
    k = min(int(math.floor(s)), stops.shape[0] - 2)
    f = s - k
    return (stops[k, 0] + f * (stops[k + 1, 0] - stops[k, 0]), stops[k, 1] + f * (stops[k + 1, 1] - stops[k, 1]),
            stops[k, 2] + f * (stops[k + 1, 2] - stops[k, 2]))


@kernel
def speed_colors(velocities, full_scale):
    """RGBA float32 per particle from its speed (``speed_color``)."""
    n = velocities.shape[0]
    colors = np.empty((n, 4), np.float32)
    for i in range(n):
        v = velocities[i]
        red, green, blue = speed_color(math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]), full_scale)
        colors[i, 0] = red
        colors[i, 1] = green
        colors[i, 2] = blue
        colors[i, 3] = 1.0
    return colors


def speed_colormap():
    """The same mapping as a matplotlib colormap over [0, 1] of the full scale (for colour bars)."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list('particle_sim_speed', [tuple(stop) for stop in SPEED_COLOR_STOPS])
