"""particle_sim: an exact event-driven 3D particle simulator with ROS 2 nodes."""
from .core import Scene, SceneError, UnstableStep, World

__all__ = ['Scene', 'SceneError', 'UnstableStep', 'World']
