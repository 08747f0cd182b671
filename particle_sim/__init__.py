"""particle_sim: an exact event-driven 3D particle simulator with ROS 2 nodes."""
from .core import Scene, SceneError, UnstableStep, World


def plot(world, path, color_scale=None):
    """Draw a live World to a PNG (two views, true sizes, speed colour bar); see ``particle_sim.render.plot``."""
    from .render import plot as draw

    return draw(world, path, color_scale)


__all__ = ['Scene', 'SceneError', 'UnstableStep', 'World', 'plot']
