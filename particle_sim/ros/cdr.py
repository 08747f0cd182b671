"""Serialized ROS messages written and read directly (CDR, as rclpy's serialize_message writes them), for the
messages of every frame: building message objects point by point costs more than the physics at 10 000 particles
(and reading 100 000 points into rclpy objects, 70 ms for a cloud, 860 ms for markers)."""
from __future__ import annotations

import ctypes
import struct
from typing import Any

import numpy as np

# A bytes object filled in place: the C API allows writing the contents of an object just made by
# PyBytes_FromStringAndSize(NULL, size), and it saves copying megabytes of points twice per frame.
_new_bytes = ctypes.pythonapi.PyBytes_FromStringAndSize
_new_bytes.restype = ctypes.py_object
_new_bytes.argtypes = (ctypes.c_void_p, ctypes.c_ssize_t)
_bytes_contents = ctypes.pythonapi.PyBytes_AsString
_bytes_contents.restype = ctypes.c_void_p
_bytes_contents.argtypes = (ctypes.py_object,)


def new_bytes(size: int) -> tuple[bytes, np.ndarray]:
    """A new bytes object of ``size`` and a writable uint8 view of its contents, to fill in place."""
    out = _new_bytes(None, size)
    memory = (ctypes.c_char * size).from_address(_bytes_contents(out))
    return out, np.frombuffer(memory, np.uint8)  # type: ignore[call-overload]  # a ctypes array is a buffer


class CdrWriter:
    """Little-endian CDR (XCDR1) writer; alignment counts from after the 4-byte encapsulation header."""

    def __init__(self) -> None:
        self.parts = [bytearray(b'\x00\x01\x00\x00')]  # small fields gather in bytearrays between arrays
        self.offset = 0

    def _put(self, data):
        if isinstance(data, np.ndarray):
            self.parts += [data, bytearray()]
        else:
            self.parts[-1] += data
        self.offset += len(data)

    def align(self, size: int) -> None:
        pad = -self.offset % size
        if pad:
            self._put(b'\x00' * pad)

    def pack(self, fmt: str, *values: Any, alignment: int) -> None:
        self.align(alignment)
        self._put(struct.pack('<' + fmt, *values))

    def string(self, text: str) -> None:
        data = text.encode() + b'\x00'
        self.pack('I', len(data), alignment=4)
        self._put(data)

    def array(self, values: np.ndarray, alignment: int) -> None:
        """A sequence of fixed-size elements: count, then the packed rows (a view: copied once, in bytes())."""
        self.pack('I', len(values), alignment=4)
        if len(values):
            self.align(alignment)
            self._put(np.ascontiguousarray(values).reshape(-1).view(np.uint8))

    def header(self, sec: int, nanosec: int, frame_id: str) -> None:
        self.pack('iI', sec, nanosec, alignment=4)
        self.string(frame_id)

    def bytes(self) -> bytes:
        """Every part written once, straight into a new bytes object (no intermediate copies)."""
        out, target = new_bytes(sum(len(part) for part in self.parts))
        offset = 0
        for part in filter(len, self.parts):
            target[offset:offset + len(part)] = np.frombuffer(part, np.uint8) if isinstance(part, bytearray) else part
            offset += len(part)
        return out


class CdrReader:
    """Little-endian CDR (XCDR1) reader of a message's bytes; arrays come back as numpy views, not copied.

    Data too short for what is read raises ValueError.
    """

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[1] != 1:
            raise ValueError('not a little-endian CDR message')
        self.data = memoryview(data)
        self.offset = 4

    def align(self, size: int) -> None:
        self.offset += -(self.offset - 4) % size

    def unpack(self, fmt: str, *, alignment: int) -> tuple:
        self.align(alignment)
        try:
            values = struct.unpack_from('<' + fmt, self.data, self.offset)
        except struct.error:
            raise ValueError(f'the message ends at byte {len(self.data)}, inside a field at {self.offset}') from None
        self.offset += struct.calcsize('<' + fmt)
        return values

    def string(self) -> str:
        (size,) = self.unpack('I', alignment=4)
        if self.offset + size > len(self.data):
            raise ValueError(f'a string of {size} bytes at {self.offset} runs past the end ({len(self.data)})')
        text = bytes(self.data[self.offset:self.offset + max(size - 1, 0)]).decode()
        self.offset += size
        return text

    def array(self, dtype: str, alignment: int, width: int = 1) -> np.ndarray:
        """A sequence written by ``CdrWriter.array``: (count,) or (count, width) elements of ``dtype``."""
        (count,) = self.unpack('I', alignment=4)
        if count:
            self.align(alignment)
        item = np.dtype(dtype).itemsize * width
        if self.offset + count * item > len(self.data):
            raise ValueError(f'a sequence of {count} x {item} bytes at {self.offset} runs past the end '
                             f'({len(self.data)})')
        values = np.frombuffer(self.data, dtype, count * width, self.offset)
        self.offset += count * item
        return values.reshape(count, width) if width > 1 else values

    def header(self) -> tuple[int, int, str]:
        """std_msgs/Header: (sec, nanosec, frame_id)."""
        sec, nanosec = self.unpack('iI', alignment=4)
        return sec, nanosec, self.string()
