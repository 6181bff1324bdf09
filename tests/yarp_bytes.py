"""Little-endian byte builders for the YARP wire tests (``from yarp_bytes import i32, f64, s``)."""

from __future__ import annotations

import struct


def i32(*xs: int) -> bytes:
    """int32 values, little-endian, as YARP writes them."""
    return b"".join(struct.pack("<i", x) for x in xs)


def f64(*xs: float) -> bytes:
    """float64 values, little-endian."""
    return b"".join(struct.pack("<d", x) for x in xs)


def s(text: str) -> bytes:
    """A YARP string: its byte length as int32, then its UTF-8 bytes."""
    raw = text.encode()
    return i32(len(raw)) + raw
