"""The scene's effects, each built from its own section; a section absent from the scene builds nothing.

Contract of a part: ``Part(scene, particles)`` reads its section; ``configure(scene)`` takes new runtime
values (validated by the scene); ``apply(world, h)`` does its one job for a part of a frame of length h
and returns True when it changed velocities or the population.
"""
from .field import Field
from .generator import Generator
from .gravity import Gravity

# Order of application within a part: emit, then kick.
REGISTRY = {'effects.generator': Generator, 'effects.field': Field, 'effects.gravity': Gravity}

__all__ = ['Field', 'Generator', 'Gravity', 'REGISTRY']
