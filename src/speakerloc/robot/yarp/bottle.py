"""The YARP Bottle binary encoding, with both float-tag tables (YARP 3.x and 4.x).

A Bottle is YARP's self-describing list: every value carries a 32-bit little-endian type tag,
lists carry a count, and a list whose elements all share one scalar type is "specialised"
(the tag becomes ``LIST + T`` and the elements are written without their own tags).

What was taken from where (robotology/yarp):

- ``doc/data_rep.dox`` ("Standard data representation format"): NetInt, NetFloat, NetString
  (there: a 4-byte length that counts a terminating NUL, then the bytes and the NUL; YARP 3.5's
  ``impl/Storable.cpp`` ``StoreString::writeRaw`` sends the length and bytes WITHOUT the NUL,
  and the real 3.5 peer keeps a received NUL inside the string, so we send none and strip one
  when present), NetBlob,
  NetVocab (lowest byte is the first character), the NetList layout and the two worked
  examples ``2 3 5 7 11 13 17 19`` and ``(91 92 93) (this is a "good list")`` that
  ``tests/test_yarp_wire.py`` checks byte for byte.
- ``src/libYARP_os/src/yarp/os/Bottle.h`` (3.5.0): the tag values ``INT8 = 32``,
  ``INT16 = 64``, ``INT32 = 1``, ``INT64 = 1 + 16``, ``VOCAB32 = 1 + 8``, ``FLOAT32 = 128``,
  ``FLOAT64 = 2 + 8``, ``STRING = 4``, ``BLOB = 4 + 8``, ``LIST = 256``, ``DICT = 512``.
- ``src/libYARP_os/src/yarp/os/impl/BottleImpl.cpp`` and ``impl/Storable.cpp`` (3.5.0): a
  top-level Bottle is ``tag, count, items``; nested lists are ``count, items`` after their
  tag; ``(tag & GROUP_MASK)`` marks a (typed) list or a dict; a dict's body is a whole
  Property bottle of ``(key value)`` lists.
- YARP 4.x float tags (``FLOAT32 = 2 + 8 = 10``, ``FLOAT64 = 4 + 16 = 20``,
  ``VOCAB64 = 2 + 16 = 18``): ``src/libYARP_os/src/yarp/os/Bottle.h`` of 4.0.0 (3.12.3 still
  has the 3.x table). A 3.x float64 (tag 10) and a 4.x float32 (tag 10) share a tag: the wire
  version must be known before a float can be read, which is why the transports detect the
  peer's version (the name server, the first Vector's tag, or the control board's protocol)
  and never send a float before they know it.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

from ...errors import InputError
from .errors import YarpProtocolError


@dataclass(frozen=True)
class TagTable:
    """Bottle type tags of one YARP major version."""

    version: int
    float32: int
    float64: int
    vocab64: int | None
    int8: int = 32
    int16: int = 64
    int32: int = 1
    int64: int = 1 + 16
    vocab32: int = 1 + 8
    string: int = 4
    blob: int = 4 + 8
    list: int = 256
    dict: int = 512


#: YARP 2.x/3.x tags (``Bottle.h``): float64 = 10, float32 = 128.
TAGS_YARP3 = TagTable(version=3, float32=128, float64=10, vocab64=None)
#: YARP 4.x tags: float32 = 10, float64 = 20, vocab64 = 18.
TAGS_YARP4 = TagTable(version=4, float32=10, float64=20, vocab64=18)

#: Bits that mark a list or a dict (``GROUP_MASK`` in ``impl/Storable.h``).
GROUP_MASK = 256 | 512
#: Bits of the element type in a specialised list (``UNIT_MASK``).
UNIT_MASK = 255

#: Upper bound on any single length field; protects against garbage lengths (1 GiB).
MAX_LENGTH = 1 << 30


def tag_table(version: int) -> TagTable:
    """The tag table of YARP major ``version`` (2 and 3 share one; 4 and later the other)."""
    if isinstance(version, bool) or not isinstance(version, int):
        raise InputError(f"YARP version must be an int major version (3 or 4), got {version!r}")
    if version in (2, 3):
        return TAGS_YARP3
    if version >= 4:
        return TAGS_YARP4
    raise InputError(f"unsupported YARP major version {version}: expected 3 or 4")


class Vocab(str):
    """A YARP vocab: a short identifier sent as an integer (``[set]``, ``[poss]``)."""

    __slots__ = ()

    def __repr__(self) -> str:
        return f"Vocab({str(self)!r})"


class Float32(float):
    """A float to be sent with the float32 tag (plain ``float`` goes as float64)."""

    __slots__ = ()


class Int64(int):
    """An int to be sent with the int64 tag (plain ``int`` goes as int32 when it fits)."""

    __slots__ = ()


def vocab32(text: str) -> int:
    """Encode up to 4 characters as a vocab32 integer (first character in the lowest byte)."""
    raw = text.encode("ascii")
    if len(raw) > 4:
        raise InputError(f"a vocab32 holds at most 4 characters, got {text!r}")
    return sum(b << (8 * i) for i, b in enumerate(raw))


def vocab64(text: str) -> int:
    """Encode up to 8 characters as a vocab64 integer (YARP 4.x)."""
    raw = text.encode("ascii")
    if len(raw) > 8:
        raise InputError(f"a vocab64 holds at most 8 characters, got {text!r}")
    return sum(b << (8 * i) for i, b in enumerate(raw))


def vocab_to_str(code: int) -> str:
    """Decode a vocab integer (32 or 64 bit) back to its characters."""
    out = []
    code &= (1 << 64) - 1
    while code:
        out.append(chr(code & 0xFF))
        code >>= 8
    return "".join(out)


# --------------------------------------------------------------------------------------------
# encoding


def _kind(value) -> str:
    """The wire kind of a Python value (the key for list specialisation)."""
    if isinstance(value, Vocab):
        return "vocab32"
    if isinstance(value, str):
        return "string"
    if isinstance(value, bool):
        return "int32"
    if isinstance(value, Int64):
        return "int64"
    if isinstance(value, int):
        return "int32" if -(2**31) <= value < 2**31 else "int64"
    if isinstance(value, Float32):
        return "float32"
    if isinstance(value, float):
        return "float64"
    if isinstance(value, (bytes, bytearray, memoryview)):
        return "blob"
    if isinstance(value, (list, tuple)):
        return "list"
    try:  # numpy scalars, without importing numpy here
        import numpy as np

        if isinstance(value, np.integer):
            return _kind(int(value))
        if isinstance(value, np.floating):
            return "float32" if value.dtype == np.float32 else "float64"
    except ImportError:  # pragma: no cover
        pass
    raise InputError(
        f"cannot put a {type(value).__name__} in a Bottle: expected int, float, str, Vocab, "
        "bytes or a list of those"
    )


def _raw(value, kind: str, tags: TagTable, nul: bool = False) -> bytes:
    """The value's body, without its tag."""
    if kind == "int32":
        return struct.pack("<i", int(value))
    if kind == "int64":
        return struct.pack("<q", int(value))
    if kind == "float64":
        return struct.pack("<d", float(value))
    if kind == "float32":
        return struct.pack("<f", float(value))
    if kind == "vocab32":
        return struct.pack("<i", _signed32(vocab32(str(value))))
    if kind == "string":
        data = str(value).encode("utf-8") + (b"\0" if nul else b"")
        return struct.pack("<i", len(data)) + data
    if kind == "blob":
        data = bytes(value)
        return struct.pack("<i", len(data)) + data
    if kind == "list":
        return _list_tag_and_body(list(value), tags, nul)[1]
    raise InputError(f"unknown Bottle kind {kind!r}")  # pragma: no cover


def _signed32(x: int) -> int:
    return x - (1 << 32) if x >= 1 << 31 else x


def _tag(kind: str, tags: TagTable) -> int:
    return getattr(tags, kind)


def _list_tag_and_body(items: list, tags: TagTable, nul: bool = False) -> tuple[int, bytes]:
    kinds = [_kind(v) for v in items]
    count = struct.pack("<i", len(items))
    if items and len(set(kinds)) == 1 and kinds[0] != "list":
        # Specialised list: LIST + T, then bare elements (what BottleImpl writes too).
        k = kinds[0]
        return tags.list + _tag(k, tags), count + b"".join(_raw(v, k, tags, nul) for v in items)
    parts = [count]
    for v, k in zip(items, kinds, strict=True):
        if k == "list":
            sub_tag, sub_body = _list_tag_and_body(list(v), tags, nul)
            parts.append(struct.pack("<i", sub_tag) + sub_body)
        else:
            parts.append(struct.pack("<i", _tag(k, tags)) + _raw(v, k, tags, nul))
    return tags.list, b"".join(parts)


def encode(values: Sequence, *, version: int = 3, nul_strings: bool = False) -> bytes:
    """Serialise a top-level Bottle.

    Parameters
    ----------
    values : sequence
        The Bottle's elements: ``int`` (int32, or int64 when it does not fit), :class:`Int64`,
        ``float`` (float64), :class:`Float32`, ``str`` (string), :class:`Vocab`, ``bytes``
        (blob) and nested lists or tuples of those.
    version : int
        YARP major version of the peer (3 or 4): picks the float tags.
    nul_strings : bool
        Count and send a terminating NUL with each string, as ``doc/data_rep.dox`` shows.
        YARP 3.5 (``StoreString::writeRaw``) sends strings WITHOUT it and keeps a received NUL
        as part of the string (checked against the real 3.5 peer), so the default is off.

    Returns
    -------
    bytes
        ``tag, count, items`` exactly as ``yarp::os::Bottle::write`` produces them.
    """
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise InputError(f"a Bottle is a sequence of values, got {type(values).__name__}")
    tags = tag_table(version)
    tag, body = _list_tag_and_body(list(values), tags, nul_strings)
    return struct.pack("<i", tag) + body


# --------------------------------------------------------------------------------------------
# decoding


class TruncatedError(YarpProtocolError):
    """The bytes end before the structure does (more may still arrive on a stream)."""


class ByteReader:
    """Reads little-endian fields from a bytes buffer, raising :class:`YarpProtocolError` on
    truncation (never an IndexError or a silent short read)."""

    def __init__(self, data: bytes, *, what: str = "message"):
        self.data = memoryview(bytes(data))
        self.pos = 0
        self.what = what

    @property
    def remaining(self) -> int:
        return len(self.data) - self.pos

    def take(self, n: int) -> bytes:
        if n < 0:
            raise YarpProtocolError(f"malformed {self.what}: negative length {n} at {self.pos}")
        if n > self.remaining:
            raise TruncatedError(
                f"truncated {self.what}: needed {n} bytes at offset {self.pos}, "
                f"only {self.remaining} left"
            )
        out = bytes(self.data[self.pos : self.pos + n])
        self.pos += n
        return out

    def int32(self) -> int:
        return struct.unpack("<i", self.take(4))[0]

    def int16(self) -> int:
        return struct.unpack("<h", self.take(2))[0]

    def length(self, *, unit: int = 1) -> int:
        """A non-negative int32 length that fits in what is left (``unit`` bytes per item)."""
        at = self.pos
        n = self.int32()
        if n < 0 or n > MAX_LENGTH:
            raise YarpProtocolError(f"malformed {self.what}: length {n} at offset {at}")
        if n * unit > self.remaining:
            raise TruncatedError(
                f"truncated {self.what}: length {n} at offset {at} but only "
                f"{self.remaining} bytes follow"
            )
        return n

    def rest(self) -> bytes:
        return self.take(self.remaining)


def _decode_scalar(tag: int, r: ByteReader, tags: TagTable):
    if tag == tags.int32:
        return r.int32()
    if tag == tags.float64:
        return struct.unpack("<d", r.take(8))[0]
    if tag == tags.float32:
        return Float32(struct.unpack("<f", r.take(4))[0])
    if tag == tags.vocab32:
        return Vocab(vocab_to_str(struct.unpack("<I", r.take(4))[0]))
    if tags.vocab64 is not None and tag == tags.vocab64:
        return Vocab(vocab_to_str(struct.unpack("<Q", r.take(8))[0]))
    if tag == tags.string:
        raw = r.take(r.length())
        if raw.endswith(b"\0"):
            raw = raw[:-1]
        return raw.decode("utf-8", errors="surrogateescape")
    if tag == tags.blob:
        return r.take(r.length())
    if tag == tags.int64:
        return struct.unpack("<q", r.take(8))[0]
    if tag == tags.int8:
        return struct.unpack("<b", r.take(1))[0]
    if tag == tags.int16:
        return r.int16()
    raise YarpProtocolError(
        f"malformed {r.what}: unknown Bottle tag {tag} at offset {r.pos - 4} "
        f"(YARP {tags.version}.x tag table)"
    )


def _decode_tagged(tag: int, r: ByteReader, tags: TagTable, depth: int):
    if tag & GROUP_MASK:
        if depth > 64:
            raise YarpProtocolError(f"malformed {r.what}: lists nested deeper than 64")
        if tag & tags.dict:
            return _decode_dict(r, tags, depth + 1)
        return _decode_list_body(tag & UNIT_MASK, r, tags, depth + 1)
    return _decode_scalar(tag, r, tags)


def _decode_list_body(sub: int, r: ByteReader, tags: TagTable, depth: int) -> list:
    n = r.length()
    if sub:
        return [_decode_scalar(sub, r, tags) for _ in range(n)]
    out = []
    for _ in range(n):
        tag = r.int32()
        out.append(_decode_tagged(tag, r, tags, depth))
    return out


def _decode_dict(r: ByteReader, tags: TagTable, depth: int) -> dict:
    # A dict's body is a Property, itself written as a whole bottle of (key value...) lists.
    inner = read_bottle(r, tags=tags, depth=depth)
    out = {}
    for entry in inner:
        if not isinstance(entry, list) or not entry:
            raise YarpProtocolError(f"malformed {r.what}: dict entry {entry!r} is not (key value)")
        out[str(entry[0])] = entry[1] if len(entry) == 2 else entry[1:]
    return out


def read_bottle(r: ByteReader, *, tags: TagTable, depth: int = 0) -> list:
    """Read one top-level Bottle (``tag, count, items``) from ``r``."""
    at = r.pos
    tag = r.int32()
    if not tag & tags.list or tag & tags.dict:
        raise YarpProtocolError(
            f"malformed {r.what}: expected a Bottle list tag (256 + T) at offset {at}, got {tag}"
        )
    return _decode_list_body(tag & UNIT_MASK, r, tags, depth)


def decode(data: bytes, *, version: int = 3, exact: bool = True) -> list:
    """Parse a top-level Bottle.

    Parameters
    ----------
    data : bytes
        The serialised Bottle.
    version : int
        YARP major version of the peer (3 or 4).
    exact : bool
        Require that the Bottle uses every byte (trailing bytes are a protocol error).

    Returns
    -------
    list
        The elements: ``int``, ``float``, :class:`Float32`, ``str``, :class:`Vocab`, ``bytes``,
        nested ``list`` and ``dict``.
    """
    r = ByteReader(data, what="Bottle")
    out = read_bottle(r, tags=tag_table(version))
    if exact and r.remaining:
        raise YarpProtocolError(f"malformed Bottle: {r.remaining} trailing bytes after the list")
    return out


def to_text(values) -> str:
    """The Bottle text form (as ``Bottle::toString``): for logs and error messages."""
    parts = []
    for v in values:
        if isinstance(v, list):
            parts.append("(" + to_text(v) + ")")
        elif isinstance(v, dict):
            parts.append("{" + " ".join(f"({k} {v2})" for k, v2 in v.items()) + "}")
        elif isinstance(v, Vocab):
            parts.append(f"[{v}]")
        elif isinstance(v, str):
            parts.append(v if v.isidentifier() else '"' + v.replace('"', '\\"') + '"')
        elif isinstance(v, bytes):
            parts.append("{" + " ".join(str(b) for b in v[:16]) + (" ..." if len(v) > 16 else "") + "}")
        else:
            parts.append(repr(float(v)) if isinstance(v, float) else str(v))
    return " ".join(parts)
