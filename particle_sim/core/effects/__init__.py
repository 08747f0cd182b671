"""The scene's effects, each built from its own section; a section absent from the scene builds nothing.

Collisions, walls and free flight are not effects: they are the flight between kicks (core/collisions/: Flight
and the engines), which every scene has.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from .field import Field
from .generator import Generator
from .gravity import Gravity

if TYPE_CHECKING:
    from ..scene import Scene
    from ..world import World


class Effect(Protocol):
    """What the World asks of an effect. Built as ``Effect(scene)`` from its section of the scene."""

    name: str  # 'field', 'gravity', 'generator': World.effect(name), the timings' time.<name>
    section: str  # the scene section it is built from, e.g. 'effects.field'
    kicks: bool  # a velocity kick of duration h (the integrator may split it); False: once per part

    def configure(self, scene: Scene) -> None:
        """Take new runtime values of its section (already validated by the scene)."""

    def apply(self, world: World, h: float) -> bool:
        """Do its one job for a duration h [s]; True when velocities or the population changed."""


# Order of application: emit, then kick.
REGISTRY: dict[str, type] = {'effects.generator': Generator, 'effects.field': Field, 'effects.gravity': Gravity}

__all__ = ['Effect', 'Field', 'Generator', 'Gravity', 'REGISTRY']
