"""Little-endian byte builders for the YARP wire tests (``from yarp_bytes import i32, f64, s``),
and the server side of a tcp-carrier connection for the tests' raw-socket peers."""

from __future__ import annotations

import struct

from speakerloc.robot.yarp import carrier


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


def recv_exact(c, n: int) -> bytes:
    """Exactly ``n`` bytes from socket ``c`` (``OSError`` when the peer closes first)."""
    b = b""
    while len(b) < n:
        chunk = c.recv(n - len(b))
        if not chunk:
            raise OSError("closed")
        b += chunk
    return b


def accept_handshake(c, *, reply: int = 1) -> tuple[bytes, str]:
    """Server side of the tcp carrier handshake: answers ``reply``; returns the header and the sender's name."""
    header = recv_exact(c, 8)
    name = recv_exact(c, struct.unpack("<i", recv_exact(c, 4))[0])
    c.sendall(carrier.yarp_number(reply))
    return header, name.rstrip(b"\0").decode()


def read_frame(c) -> bytes:
    """The payload of one carrier message (its ``YA..RP`` header checked)."""
    assert recv_exact(c, 8) == b"YA\x0a\0\0\0RP"
    info = recv_exact(c, 10)
    lens = struct.unpack(f"<{info[0] + info[1]}i", recv_exact(c, 4 * (info[0] + info[1])))
    return recv_exact(c, sum(lens))
