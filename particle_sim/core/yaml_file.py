"""YAML files read with bounds, so that no small file can take the process down.

A 470-byte alias tree (9 anchors, each naming the previous one 9 times) expands to 387 million values, and
10 000 nested brackets overflow the composer's recursion. The loader refuses both before anything is
built from them: files over MAX_BYTES, nesting deeper than MAX_DEPTH, and documents that would expand
through aliases to more than MAX_VALUES values. Each refusal is one line naming the file and the limit.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

MAX_BYTES = 16 << 20  # the largest curve (10 000 points) takes about 0.4 MB as text
MAX_DEPTH = 64
MAX_VALUES = 1_000_000  # values once aliases are expanded (the largest curve is 40 000)


class YamlLimitError(ValueError):
    """A file beyond one of the loader's bounds; the message names the file and the bound."""


class _BoundedLoader(yaml.SafeLoader):
    """A SafeLoader that counts nesting while it composes, and the expanded size of each document."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self._depth >= MAX_DEPTH:
            mark = self.peek_event().start_mark
            raise YamlLimitError(f'line {mark.line + 1}: nested deeper than {MAX_DEPTH} levels')
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_document(self, node: yaml.Node) -> Any:
        count = expanded_size(node, {})
        if count > MAX_VALUES:
            raise YamlLimitError(f'expands through aliases to more than {MAX_VALUES} values')
        return super().construct_document(node)


def expanded_size(node: yaml.Node, sizes: dict) -> int:
    """Values the node stands for with every alias expanded; ``sizes`` memoises shared nodes, so an alias
    tree costs its number of distinct nodes, not its expansion. Depth is bounded by the composer."""
    known = sizes.get(id(node))
    if known is not None:
        return known
    if isinstance(node, yaml.SequenceNode):
        total = 1 + sum(expanded_size(child, sizes) for child in node.value)
    elif isinstance(node, yaml.MappingNode):
        total = 1 + sum(expanded_size(key, sizes) + expanded_size(value, sizes) for key, value in node.value)
    else:
        total = 1
    sizes[id(node)] = min(total, MAX_VALUES + 1)  # saturate: a deep tree's count never grows without bound
    return sizes[id(node)]


def load_yaml(path: str | os.PathLike, what: str) -> Any:
    """The YAML document in ``path``; ValueError (one line: the file, then the reason) when it cannot be
    read, is not YAML, or passes a bound. ``what`` names the kind of file in the message ('scene')."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise YamlLimitError(f'{path}: {size} bytes; a {what} file may have at most {MAX_BYTES}')
        text = path.read_text()
    except OSError as error:
        raise ValueError(f'{path}: cannot read {what}: {error.strerror}') from None
    return parse_yaml(text, f'{path}', what)


def parse_yaml(text: str, source: str, what: str) -> Any:
    """The YAML document in ``text``, with the bounds of ``load_yaml``; errors start with ``source``."""
    if len(text) > MAX_BYTES:
        raise YamlLimitError(f'{source}: {len(text)} characters; a {what} may have at most {MAX_BYTES}')
    loader = _BoundedLoader(text)
    try:
        return loader.get_single_data()
    except YamlLimitError as error:
        raise YamlLimitError(f'{source}: {error} (a {what} file is refused beyond that)') from None
    except yaml.YAMLError as error:
        raise ValueError(f'{source}: not valid YAML: {" ".join(str(error).split())}') from None
    finally:
        loader.dispose()
