"""A validated scene: the parameter values of the sections it names, with defaults filled in.

Errors name the source (file or '<dict>'), the key path and the reason, and are raised before any
kernel sees the values.
"""
from __future__ import annotations

import os
import warnings
from collections.abc import ItemsView
from pathlib import Path
from typing import Any

import numpy as np

from .params import (
    BY_PATH,
    MAX_CURVE_VERTICES,
    OLD_KEYS,
    OPTIONAL_SECTIONS,
    RENAMED,
    SECTION_KEYS,
    TABLE,
    coerce,
    short,
)
from .yaml_file import load_yaml

ALWAYS_SECTIONS = ('', 'particles')


class SceneError(ValueError):
    """A scene that cannot be simulated; the message names where and why."""


class Scene:
    """Parameter values by key path, for the top level, ``particles`` and the sections present.

    Top-level keys: rate, substeps, integrator, seed, particles, obstacle, effects (collisions, bounds,
    field, generator, gravity); docs/parameters.md lists every key with its type, range, default and unit.
    Make one with ``Scene.from_yaml(path)`` or ``Scene.from_dict({...})``.
    """

    def __init__(self, values: dict, sections: frozenset, source: str = '<dict>') -> None:
        self._values = dict(values)
        self.sections = sections
        self.source = source

    @property
    def name(self) -> str:
        """What titles say: the file's name without .yaml, or 'scene' for one built from a mapping."""
        return 'scene' if self.source == '<dict>' else Path(self.source).stem

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> Scene:
        """A scene from a YAML file (the layout of ``from_dict``); errors name the file."""
        try:
            data = load_yaml(path, 'scene')
        except ValueError as error:
            raise SceneError(str(error)) from None
        return cls.from_dict(data if data is not None else {}, source=str(path))

    @classmethod
    def from_dict(cls, data: dict, source: str = '<dict>') -> Scene:
        """A scene from nested mappings, e.g. ``{'rate': 30, 'effects': {'gravity': {'k': 2.0}}}``; missing keys
        take their defaults; SceneError names the key and the reason. Keys: see ``help(Scene)``."""
        if not isinstance(data, dict):
            raise SceneError(f'{source}: a scene is a mapping of keys, got {type(data).__name__}')
        flat: dict[str, object] = {}
        present = set(ALWAYS_SECTIONS)
        _flatten(data, '', flat, present, source)
        values = {}
        for param in TABLE:
            if param.section not in present:
                continue
            if param.meaningless_with in present and param.path in flat:
                raise SceneError(f'{source}: {param.path}: refused in a scene with {param.meaningless_with} '
                                 f'({param.description})')
            raw = flat.get(param.path, param.default)
            try:
                values[param.path] = coerce(param, raw)
            except ValueError as error:
                raise SceneError(f'{source}: {error}') from None
        scene = cls(values, frozenset(present), source)
        scene._check_consistency()
        return scene

    def has(self, section: str) -> bool:
        """Whether the scene names this section (e.g. ``effects.field``, ``obstacle``)."""
        return section in self.sections

    def get(self, path: str) -> Any:
        return self._values[path]

    def items(self) -> ItemsView[str, Any]:
        return self._values.items()

    def with_value(self, path: str, value: Any) -> Scene:
        """A copy with one value changed, validated like a loaded scene; ValueError if it is not allowed."""
        return self.with_values({path: value})

    def with_values(self, changes: dict) -> Scene:
        """A copy with several values changed, checked together (as one file would be)."""
        values = dict(self._values)
        for path, value in changes.items():
            param = BY_PATH.get(path)
            if param is None:
                raise SceneError(f'{path}: no such parameter')
            if param.section not in self.sections:
                raise SceneError(f'{path}: the scene has no {param.section} section')
            if param.meaningless_with in self.sections:
                raise SceneError(f'{path}: refused in a scene with {param.meaningless_with} ({param.description})')
            values[path] = coerce(param, value)
        scene = Scene(values, self.sections, self.source)
        scene._check_consistency()
        return scene

    @property
    def dt(self) -> float:
        return 1.0 / self._values['rate']

    def obstacle(self) -> tuple[np.ndarray, float] | None:
        """(centre (3,), radius) of the obstacle, or None."""
        if not self.has('obstacle'):
            return None
        return np.array(self.get('obstacle.center')), self.get('obstacle.radius')

    def _fail(self, path: str, reason: str):
        raise SceneError(f'{self.source}: {path}: {reason}')

    def _check_consistency(self):
        """Checks that involve more than one value."""
        radius = self.get('particles.radius')
        if self.get('particles.initial') > self.get('particles.max_count'):
            self._fail('particles.initial', f'{self.get("particles.initial")} is more than particles.max_count = '
                       f'{self.get("particles.max_count")}')
        if self.has('effects.bounds'):
            low, high = np.array(self.get('effects.bounds.min')), np.array(self.get('effects.bounds.max'))
            if np.any(low >= high):
                self._fail('effects.bounds', f'min {low.tolist()} must be below max {high.tolist()} on every axis')
            if self.get('effects.bounds.mode') == 'wrap' and np.any(high - low < 4 * radius):
                self._fail('effects.bounds', 'a wrap box needs every side at least 2 particle diameters')
        if self.has('effects.field'):
            curve = np.array(self.get('effects.field.curve'))
            if not np.any(np.linalg.norm(np.diff(curve, axis=0), axis=1) > 0):
                self._fail('effects.field.curve', 'all points coincide: the curve has no tangent')
            spans = len(curve) - (0 if self.get('effects.field.closed') else 1)
            vertices = spans * max(self.get('effects.field.smooth'), 1) + 1
            if vertices > MAX_CURVE_VERTICES:
                self._fail('effects.field.smooth', f'{len(curve)} points sampled {self.get("effects.field.smooth")} '
                           f'times per span make {vertices} vertices; at most {MAX_CURVE_VERTICES}')
        if self.has('effects.generator'):
            center = np.array(self.get('effects.generator.center'))
            gen_radius = self.get('effects.generator.radius')
            obstacle = self.obstacle()
            if obstacle is not None:
                gap = np.linalg.norm(center - obstacle[0])
                if gap + gen_radius <= obstacle[1] + radius:
                    self._fail('effects.generator', 'the generator sphere lies inside the obstacle: '
                               'no particle could ever be emitted')
            if self.has('effects.bounds'):
                low, high = np.array(self.get('effects.bounds.min')), np.array(self.get('effects.bounds.max'))
                if np.any(center - gen_radius - radius < low) or np.any(center + gen_radius + radius > high):
                    self._fail('effects.generator', 'the generator sphere must lie inside the bounds')


def _flatten(data: dict, prefix: str, flat: dict, present: set, source: str):
    """Flatten nested mappings into key paths, rejecting keys the table does not know."""
    for key, value in data.items():
        name = key if isinstance(key, str) else short(key)  # YAML keys may be lists, even alias trees
        path = f'{prefix}.{name}' if prefix else name
        if path in OLD_KEYS:
            warnings.warn(f'{source}: {path} is now called {OLD_KEYS[path]}', FutureWarning, stacklevel=2)
            path = OLD_KEYS[path]
        if path in BY_PATH:
            flat[path] = value
            continue
        if path in RENAMED:
            raise SceneError(f'{source}: {path}: renamed to {RENAMED[path]} (the kick substeps are the top-level '
                             'substeps)')
        is_section = path in OPTIONAL_SECTIONS or path in ('particles', 'effects')
        if not is_section:
            known = sorted(SECTION_KEYS.get(prefix, set()) | {
                s.rpartition('.')[2] for s in OPTIONAL_SECTIONS if s.rpartition('.')[0] == prefix}
                | ({'effects', 'particles'} if prefix == '' else set()))
            raise SceneError(f'{source}: {path}: unknown key (known here: {", ".join(known)})')
        if value is None:
            value = {}
        if not isinstance(value, dict):
            raise SceneError(f'{source}: {path}: expected a mapping, got {short(value)}')
        if path != 'effects':
            present.add(path)
        _flatten(value, path, flat, present, source)

