"""The arrays of the fast engine's plans, kept from one plan to the next.

A kicked scene plans afresh at every part: the settled fountain twice a frame, about 30 MB of state each time.
Pages the process touched before cost a fraction of fresh ones to fill (6 MB here: 0.4 ms against 2.5, the rest
is the kernel zeroing new pages and the unmapping of the old plan's), so ``Flight`` hands its plans a ``Buffers``
that gives out the same memory again, by name, once the plan that held it is dropped.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import DTypeLike

GROWTH = 1.1  # rows given to an array that must grow: room for the spawns of the next parts, 10 % more memory
LINE = 64  # [bytes] every array starts on a cache line, so that a row of 64 bytes (a motion row) is one line


def line_aligned(shape: tuple[int, ...], dtype: DTypeLike) -> np.ndarray:
    """An empty array of ``shape`` whose first byte starts a cache line (numpy aligns to 16 bytes only, so a
    64-byte row would straddle two lines in three allocations of four)."""
    item = np.dtype(dtype)
    size = int(np.prod(shape)) * item.itemsize
    raw = np.empty(size + LINE, np.uint8)
    start = -raw.ctypes.data % LINE
    return raw[start:start + size].view(item).reshape(shape)


class Buffers:
    """Named arrays by shape: the first rows of the array kept under that name where it is large enough and of the
    same row shape and type, else a new one, GROWTH times the rows asked for, kept from then on. With ``keep``
    False every call gets fresh memory (what a one-off plan needs)."""

    def __init__(self, keep: bool = True) -> None:
        self.keep = keep
        self._held: dict[str, np.ndarray] = {}

    def empty(self, name: str, shape: int | tuple[int, ...], dtype: DTypeLike = np.float64) -> np.ndarray:
        """Rows of ``shape`` under ``name``, their values left as they were."""
        rows, *row_shape = (shape,) if isinstance(shape, int) else shape
        held = self._held.get(name)
        if held is None or held.shape[0] < rows or held.shape[1:] != tuple(row_shape) or held.dtype != dtype:
            held = line_aligned((int(rows * GROWTH) + 1 if self.keep else rows, *row_shape), dtype)
            if self.keep:
                self._held[name] = held
        return held[:rows]

    def full(self, name: str, shape: int | tuple[int, ...], value: float, dtype: DTypeLike = np.float64) -> np.ndarray:
        """Rows of ``shape`` under ``name``, every value set to ``value``."""
        array = self.empty(name, shape, dtype)
        array.fill(value)
        return array

    def zeros(self, name: str, shape: int | tuple[int, ...], dtype: DTypeLike = np.float64) -> np.ndarray:
        return self.full(name, shape, 0, dtype)


FRESH = Buffers(keep=False)
