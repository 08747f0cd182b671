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

    def apply(self, world: World, h: float) -> int | None:
        """Do its one job for a duration h [s]. None when it changed no velocity and no one's presence; else how
        many of the rows it changed it left non-finite or faster than ``world.speed_limit`` (the World then
        refuses the frame), counted in the kernel that changed them: a pass of its own over every row took
        0.2-0.3 ms at 96 000 particles, ten times a frame."""


# Order of application: emit, then kick.
REGISTRY: dict[str, type] = {'effects.generator': Generator, 'effects.field': Field, 'effects.gravity': Gravity}

__all__ = ['Effect', 'Field', 'Generator', 'Gravity', 'REGISTRY']
