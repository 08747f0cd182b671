"""The simulation core: numpy + numba only, never ROS."""
from .scene import Scene, SceneError
from .world import UnstableStep, World

__all__ = ['Scene', 'SceneError', 'UnstableStep', 'World']
