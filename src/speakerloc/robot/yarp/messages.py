"""Payloads of the iCub's streams: ``yarp::sig::Sound``, ``ImageOf<PixelRgb>``, ``Vector``, and
the envelope ``Stamp``.

What was taken from where (robotology/yarp, 3.5.0 unless said otherwise):

- ``src/libYARP_sig/src/yarp/sig/ImageNetworkHeader.h``: the image header, 16 packed little-endian
  fields: ``LIST(256) 4 VOCAB(9) [mat] VOCAB(9) <pixel code> LIST+INT32(257) 5 depth imgSize
  quantum(int16) topIsLow(int16) width height BLOB(12) blobLen``, then ``imgSize`` bytes of
  pixels; ``topIsLow`` is ``0`` for true (rows top to bottom) "for compatibility with YARP 3.4
  and older"; rows are padded to a multiple of ``quantum`` bytes (so a row is
  ``imgSize / height`` bytes long).
- ``src/libYARP_sig/src/yarp/sig/Image.cpp`` (``Image::read``): ``imgSize`` bytes follow the
  header; a zero width or height is an empty image.
- ``src/libYARP_sig/src/yarp/sig/Sound.cpp``: the Sound wire layout changed three times, and the
  reader picks it from the message's own header (:func:`sound_layout`), never from a version:

  * up to 3.8 (and ``libYARP_os/.../PortablePair.cpp``): a PortablePair ``LIST(256) 2,
    <FlexImage>, <Bottle>``; the FlexImage is ``MONO16`` with ``width = samples``,
    ``height = channels`` (one row per channel) and quantum 2; the Bottle holds the rate as
    its one int32;
  * 3.9: ``LIST 4`` then (tag, value) int32 pairs for samples, channels, bytes per sample and
    rate (the samples' tag is written as 0), then the int16 samples bare;
  * 3.10 to 3.12: ``LIST 5``, the same four pairs, then ``LIST+INT16 (320), channels*samples``
    and the samples;
  * 4.x: ``LIST 6``, the same, then a markers list ``LIST n`` of ``(key label channel
    sample_id)``.

  In the three newer layouts the samples are channel-major (sample ``t`` of channel ``c`` at
  ``t + c * samples``), so the block is ``(channels, samples)`` as well. The rate is read from
  every message, never assumed.
- ``src/libYARP_sig/src/yarp/sig/Vector.cpp`` (``VectorBase::write``): a Vector of doubles is
  ``LIST + FLOAT64, n, n doubles`` -- a specialised Bottle.
- ``src/libYARP_os/src/yarp/os/Stamp.cpp`` and ``impl/PortCore.cpp`` (``setEnvelope``): the
  envelope travels as the text form of the Stamp, ``"<seq> <time>"`` (``%d %.*g``).
- ``src/devices/audioRecorderWrapper/AudioRecorderWrapper.cpp``: the stamp is updated right
  after ``getSound()`` returns, i.e. it marks the END of the buffer; the chunk's first sample
  is at ``stamp - n / sr`` (:func:`sound_start_time`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from .bottle import ByteReader, TruncatedError, tag_table, vocab32, vocab_to_str
from .errors import YarpProtocolError, YarpRateError

#: Largest sound we accept (samples x channels): 10 minutes of stereo at 48 kHz.
MAX_SOUND_SAMPLES = 2 * 48000 * 600

VOCAB_MAT = vocab32("mat")
PIXEL_CODES = {
    "rgb": (vocab32("rgb"), 3),
    "bgr": (vocab32("bgr"), 3),
    "rgba": (vocab32("rgba"), 4),
    "mono": (vocab32("mono"), 1),
    "mo16": (vocab32("mo16"), 2),  # VOCAB_PIXEL_MONO16, used by Sound
}
_CODE_TO_NAME = {code: name for name, (code, _) in PIXEL_CODES.items()}

_IMAGE_HEADER = struct.Struct("<iiiiiiiiiihhiiii")  # 14 fields, two of them int16 (60 bytes, packed)


@dataclass(frozen=True)
class Stamp:
    """A YARP envelope: sequence number and time (s, the sender's clock)."""

    seq: int
    t: float


def parse_envelope(text: str) -> Stamp | None:
    """Parse the envelope text ``"<seq> <time>"``; ``None`` when there is no envelope."""
    text = (text or "").strip()
    if not text:
        return None
    parts = text.replace("(", " ").replace(")", " ").split()
    if len(parts) < 2:
        raise YarpProtocolError(f"malformed envelope {text!r}: expected '<seq> <time>'")
    try:
        return Stamp(seq=int(parts[0]), t=float(parts[1]))
    except ValueError as exc:
        raise YarpProtocolError(f"malformed envelope {text!r}: expected '<seq> <time>'") from exc


def format_envelope(stamp: Stamp) -> str:
    """The text form YARP writes for a Stamp envelope."""
    return f"{stamp.seq} {stamp.t:.15g}"


# -------------------------------------------------------------------------------------------
# images


@dataclass(frozen=True)
class RawImage:
    """A decoded image block: pixels ``(height, width, depth)`` and the pixel-code name."""

    pixels: np.ndarray
    pixel: str


def _read_image(r: ByteReader, *, what: str) -> RawImage:
    try:
        f = _IMAGE_HEADER.unpack(r.take(_IMAGE_HEADER.size))
    except TruncatedError as exc:
        raise TruncatedError(f"truncated {what}: shorter than the 60-byte image header") from exc
    (list_tag, list_len, name_tag, name, id_tag, code, plist_tag, plist_len,
     depth, img_size, quantum, top_is_low, width, height, blob_tag, blob_len) = f
    expected = (256, 4, 9, VOCAB_MAT, 9, 257, 5, 12)
    got = (list_tag, list_len, name_tag, name, id_tag, plist_tag, plist_len, blob_tag)
    if got != expected:
        raise YarpProtocolError(
            f"malformed {what}: not an ImageNetworkHeader (fields {got}, expected {expected})"
        )
    if width < 0 or height < 0 or depth <= 0 or img_size < 0 or blob_len != img_size:
        raise YarpProtocolError(
            f"malformed {what}: width {width}, height {height}, depth {depth}, "
            f"size {img_size}, blob {blob_len}"
        )
    data = r.take(img_size)
    if width == 0 or height == 0:
        return RawImage(np.zeros((0, 0, depth), np.uint8), _CODE_TO_NAME.get(code, "?"))
    row = img_size // height
    if row * height != img_size or row < width * depth:
        raise YarpProtocolError(
            f"malformed {what}: {img_size} bytes cannot hold {height} rows of {width}x{depth}"
        )
    px = np.frombuffer(data, np.uint8).reshape(height, row)[:, : width * depth]
    px = px.reshape(height, width, depth)
    if top_is_low != 0:  # 0 means "top is low index" (rows top to bottom)
        px = px[::-1]
    name = _CODE_TO_NAME.get(code) or vocab_to_str(code)
    return RawImage(np.ascontiguousarray(px), name)


def decode_image(payload: bytes) -> np.ndarray:
    """Decode an ``ImageOf<PixelRgb>`` (or BGR/RGBA/mono) message to ``(H, W, 3)`` uint8 RGB."""
    r = ByteReader(payload, what="image")
    img = _read_image(r, what="image")
    if r.remaining:
        raise YarpProtocolError(f"malformed image: {r.remaining} bytes after the pixels")
    px = img.pixels
    if img.pixel == "rgb":
        return px
    if img.pixel == "bgr":
        return np.ascontiguousarray(px[..., ::-1])
    if img.pixel == "rgba":
        return np.ascontiguousarray(px[..., :3])
    if img.pixel == "mono":
        return np.repeat(px, 3, axis=2)
    raise YarpProtocolError(
        f"image pixel code {img.pixel!r} is not supported: expected rgb, bgr, rgba or mono "
        "(the iCub cameras publish rgb)"
    )


def image_header(*, pixel: str, width: int, height: int, img_size: int, quantum: int,
                 top_is_low: bool = True) -> bytes:
    """The 60-byte ImageNetworkHeader for the given geometry."""
    code, depth = PIXEL_CODES[pixel]
    return _IMAGE_HEADER.pack(256, 4, 9, VOCAB_MAT, 9, code, 257, 5, depth, img_size, quantum,
                              0 if top_is_low else 1, width, height, 12, img_size)


def encode_image(rgb: np.ndarray, *, quantum: int = 8) -> bytes:
    """Encode ``(H, W, 3)`` uint8 RGB as YARP sends an ``ImageOf<PixelRgb>`` (rows padded)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise InputError(f"image must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    h, w, _ = rgb.shape
    row = -(-w * 3 // quantum) * quantum
    buf = np.zeros((h, row), np.uint8)
    buf[:, : w * 3] = rgb.reshape(h, w * 3)
    return image_header(pixel="rgb", width=w, height=h, img_size=h * row, quantum=quantum) + (
        buf.tobytes()
    )


# -------------------------------------------------------------------------------------------
# sound


#: The wire layouts of ``yarp::sig::Sound``, by the YARP releases that write them.
SOUND_LAYOUTS = {
    "pair": "YARP <= 3.8: PortablePair (FlexImage mono16, Bottle with the rate)",
    "flat4": "YARP 3.9: list of 4 (samples, channels, bytes/sample, rate), raw int16",
    "flat5": "YARP 3.10-3.12: list of 5 (samples, channels, bytes/sample, rate, int16 list)",
    "flat6": "YARP 4.x: list of 6 (samples, channels, bytes/sample, rate, int16 list, markers)",
}
_LAYOUT_BY_LEN = {2: "pair", 4: "flat4", 5: "flat5", 6: "flat6"}
#: ``SoundHeader`` of ``Sound.cpp`` (3.9 and later): outer list, then four tagged int32s.
_SOUND_HEADER = struct.Struct("<10i")
_TAG_INT32, _TAG_LIST, _TAG_INT16 = 1, 256, 64  # the same in 3.x and 4.x (Bottle.h)


def sound_layout(payload: bytes) -> str:
    """Which Sound wire layout a message uses, from its header shape (never a version guess).

    Returns one of :data:`SOUND_LAYOUTS`: ``"pair"`` (``LIST 2``: YARP up to 3.8),
    ``"flat4"`` (3.9), ``"flat5"`` (3.10-3.12), ``"flat6"`` (4.x).
    """
    if len(payload) < 8:
        raise YarpProtocolError(f"malformed sound: {len(payload)} bytes, shorter than a header")
    tag, n = struct.unpack_from("<ii", payload)
    layout = _LAYOUT_BY_LEN.get(n) if tag == _TAG_LIST else None
    if layout is None:
        raise YarpProtocolError(
            f"malformed sound: header (tag {tag}, length {n}); expected tag 256 with 2 (YARP "
            "<= 3.8 PortablePair), 4 (3.9), 5 (3.10-3.12) or 6 (4.x) fields")
    return layout


def _decode_sound_pair(r: ByteReader, version: int) -> tuple[np.ndarray, int]:
    img = _read_image(r, what="sound")
    if img.pixel != "mo16" or img.pixels.shape[2] != 2:
        raise YarpProtocolError(f"malformed sound: sample block has pixel code {img.pixel!r}, "
                                "expected mono16")
    samples = img.pixels.reshape(img.pixels.shape[0], -1).view("<i2")
    tags = tag_table(version)
    tag, count = r.int32(), r.int32()
    if count < 1:
        raise YarpProtocolError("malformed sound: the rate bottle is empty")
    if tag == tags.list + tags.int32:
        sr = r.int32()
        r.take(4 * (count - 1))
    elif tag == tags.list:
        t = r.int32()
        if t != tags.int32:
            raise YarpProtocolError(f"malformed sound: rate has tag {t}, expected int32")
        sr = r.int32()
    else:
        raise YarpProtocolError(f"malformed sound: rate bottle has tag {tag}")
    return np.ascontiguousarray(samples), int(sr)


def _decode_sound_flat(r: ByteReader, layout: str) -> tuple[np.ndarray, int]:
    try:
        h = _SOUND_HEADER.unpack(r.take(_SOUND_HEADER.size))
    except TruncatedError as exc:
        raise TruncatedError("truncated sound: shorter than its 40-byte header") from exc
    _, _, t_n, n, t_ch, ch, t_b, bps, t_sr, sr = h
    # YARP 3.9 writes the samples' tag as 0 (Sound.cpp sets samplesSize twice): not checked
    tags_ok = (t_ch, t_b, t_sr) == (_TAG_INT32,) * 3 and (layout == "flat4" or t_n == _TAG_INT32)
    if not tags_ok:
        raise YarpProtocolError(
            f"malformed sound ({SOUND_LAYOUTS[layout]}): field tags {(t_n, t_ch, t_b, t_sr)}, "
            "expected int32 (1)")
    if bps != 2:
        raise YarpRateError(f"sound has {bps} byte(s) per sample: 16-bit samples expected")
    if n < 0 or ch < 0 or n * ch > MAX_SOUND_SAMPLES:
        raise YarpProtocolError(f"malformed sound: {ch} channels x {n} samples")
    if layout != "flat4":
        tag, size = r.int32(), r.int32()
        if tag != _TAG_LIST + _TAG_INT16 or size != n * ch:
            raise YarpProtocolError(
                f"malformed sound: sample list (tag {tag}, {size} values), expected tag 320 "
                f"with channels x samples = {n * ch} values")
    try:
        data = r.take(2 * n * ch)
    except TruncatedError as exc:
        raise TruncatedError(f"truncated sound: {ch} x {n} samples announced, "
                             f"{r.remaining} bytes left") from exc
    # channel-major (Sound.cpp: sample t of channel c at t + c * samples)
    x = np.frombuffer(data, "<i2").reshape(ch, n)
    if layout == "flat6":
        tag, n_markers = r.int32(), r.int32()
        if tag != _TAG_LIST or n_markers < 0:
            raise YarpProtocolError(f"malformed sound: markers list (tag {tag}, {n_markers})")
        r.take(r.remaining)  # markers (key, label, channel, sample) are not used here
    return np.ascontiguousarray(x.astype(np.int16)), int(sr)


def decode_sound(payload: bytes, *, version: int = 3) -> tuple[np.ndarray, int]:
    """Decode a ``yarp::sig::Sound`` message in any of its wire layouts (:func:`sound_layout`).

    The layout is read from the message's own header, so one reader takes every YARP
    release; ``version`` only matters for the rate Bottle of the oldest layout.

    Returns
    -------
    samples : ndarray, shape (channels, n), int16
        One row per channel, as YARP stores it.
    sr : int
        The sample rate (Hz) carried by the message.
    """
    layout = sound_layout(payload)
    r = ByteReader(payload, what="sound")
    if layout == "pair":
        r.take(8)
        return _decode_sound_pair(r, version)
    return _decode_sound_flat(r, layout)


def encode_sound(samples: np.ndarray, sr: int, *, version: int = 3,
                 layout: str = "pair") -> bytes:
    """Encode ``(channels, n)`` int16 samples as YARP sends a ``yarp::sig::Sound``.

    ``layout`` is one of :data:`SOUND_LAYOUTS` (``"pair"`` for YARP <= 3.8, ``"flat4"`` 3.9,
    ``"flat5"`` 3.10-3.12, ``"flat6"`` 4.x, with an empty markers list).
    """
    x = np.asarray(samples)
    if x.ndim != 2 or x.dtype != np.int16:
        raise InputError(f"samples must be (channels, n) int16, got {x.shape} {x.dtype}")
    if layout not in SOUND_LAYOUTS:
        raise InputError(f"layout must be one of {sorted(SOUND_LAYOUTS)}, got {layout!r}")
    ch, n = x.shape
    body = x.astype("<i2").tobytes()
    if layout == "pair":
        tags = tag_table(version)
        head = image_header(pixel="mo16", width=n, height=ch, img_size=len(body), quantum=2)
        rate = struct.pack("<iii", tags.list + tags.int32, 1, int(sr))
        return struct.pack("<ii", 256, 2) + head + body + rate
    fields = {"flat4": 4, "flat5": 5, "flat6": 6}[layout]
    t_n = 0 if layout == "flat4" else _TAG_INT32  # what YARP 3.9 really writes
    out = _SOUND_HEADER.pack(_TAG_LIST, fields, t_n, n, _TAG_INT32, ch, _TAG_INT32, 2,
                             _TAG_INT32, int(sr))
    if layout != "flat4":
        out += struct.pack("<ii", _TAG_LIST + _TAG_INT16, n * ch)
    out += body
    if layout == "flat6":
        out += struct.pack("<ii", _TAG_LIST, 0)
    return out


def sound_start_time(stamp_t: float, n: int, sr: int) -> float:
    """Time (s) of the first sample of a chunk whose stamp marks the END of the buffer."""
    return stamp_t - n / sr


# -------------------------------------------------------------------------------------------
# vectors


def decode_vector(payload: bytes, *, version: int = 3) -> np.ndarray:
    """Decode a ``yarp::sig::Vector`` (doubles) or any all-number Bottle to float64 ``(n,)``."""
    tags = tag_table(version)
    r = ByteReader(payload, what="vector")
    tag, n = r.int32(), r.length()
    if tags.version >= 4 and tag == tags.list + tags.float32 and r.remaining == 8 * n != 4 * n:
        raise YarpProtocolError(
            f"malformed vector: tag {tag} with {r.remaining} bytes for {n} values: that is a "
            "YARP 3.x float64 vector read with the 4.x tag table (is the wire version right?)")
    if tag == tags.list + tags.float64:
        out = np.frombuffer(r.take(8 * n), "<f8").astype(np.float64)
    elif tag == tags.list + tags.float32:
        out = np.frombuffer(r.take(4 * n), "<f4").astype(np.float64)
    elif tag == tags.list + tags.int32:
        out = np.frombuffer(r.take(4 * n), "<i4").astype(np.float64)
    else:
        other = 4 if version < 4 else 3
        hint = ""
        if tag in (tag_table(other).list + tag_table(other).float64,):
            hint = f" (that is a YARP {other}.x float64 vector: is the wire version right?)"
        raise YarpProtocolError(
            f"malformed vector: list tag {tag}, expected {tags.list + tags.float64} "
            f"(YARP {tags.version}.x Vector of doubles){hint}"
        )
    if r.remaining:
        raise YarpProtocolError(f"malformed vector: {r.remaining} trailing bytes")
    return out


def encode_vector(values, *, version: int = 3) -> bytes:
    """Encode a float64 Vector as ``VectorBase::write`` does."""
    tags = tag_table(version)
    v = np.asarray(values, dtype="<f8").ravel()
    return struct.pack("<ii", tags.list + tags.float64, v.size) + v.tobytes()


def guess_version_from_vector(payload: bytes) -> int | None:
    """3 or 4 from the list tag of a float64 Vector (266 in 3.x, 276 in 4.x), else ``None``."""
    if len(payload) < 4:
        return None
    tag = struct.unpack("<i", payload[:4])[0]
    for v in (3, 4):
        t = tag_table(v)
        if tag == t.list + t.float64:
            return v
    return None
