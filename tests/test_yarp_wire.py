"""Wire-level tests of the pure-Python YARP client.

Byte sequences come from YARP's own documentation and headers (robotology/yarp 3.5.0):
``doc/data_rep.dox`` (Bottle examples), ``doc/yarp_protocol.dox`` (tcp carrier and port
commands), ``Bottle.h`` (tags, both float tables), ``ImageNetworkHeader.h`` and ``Sound.cpp``.
Fault handling runs against raw sockets on 127.0.0.1 only.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest
from yarp_bytes import accept_handshake, i32, read_frame, s

from speakerloc.errors import AudioInputError, InputError, RobotError
from speakerloc.robot.yarp import bottle, carrier, messages
from speakerloc.robot.yarp.bottle import Float32, Int64, Vocab, decode, encode
from speakerloc.robot.yarp.errors import (
    PeerGoneError,
    PortNotFoundError,
    YarpConnectionError,
    YarpProtocolError,
    YarpRateError,
)
from speakerloc.robot.yarp.nameserver import NameServer


# ------------------------------------------------------------------------------ data_rep.dox
def test_primes_example_from_data_rep_doc():
    # "binary: [4:257] [4:8] [4:2] [4:3] [4:5] [4:7] [4:11] [4:13] [4:17] [4:19]"
    doc = i32(257, 8, 2, 3, 5, 7, 11, 13, 17, 19)
    assert encode([2, 3, 5, 7, 11, 13, 17, 19]) == doc
    assert decode(doc) == [2, 3, 5, 7, 11, 13, 17, 19]


def test_mixed_list_example_from_data_rep_doc():
    # text: (91 92 93) (this is a "good list")
    doc = (i32(256, 2, 257, 3, 91, 92, 93, 260, 4) + i32(5) + b"this\0" + i32(3) + b"is\0"
           + i32(2) + b"a\0" + i32(10) + b"good list\0")
    value = [[91, 92, 93], ["this", "is", "a", "good list"]]
    assert encode(value, nul_strings=True) == doc
    assert decode(doc) == value
    # YARP 3.5 itself sends strings without the NUL (StoreString::writeRaw); both decode
    yarp35 = (i32(256, 2, 257, 3, 91, 92, 93, 260, 4) + i32(4) + b"this" + i32(2) + b"is"
              + i32(1) + b"a" + i32(9) + b"good list")
    assert encode(value) == yarp35
    assert decode(yarp35) == value
    assert bottle.to_text(value) == '(91 92 93) (this is a "good list")'


def test_vocab_lowest_byte_is_first_character():
    assert bottle.vocab32("set") == ord("s") | ord("e") << 8 | ord("t") << 16
    assert encode([Vocab("set")]) == i32(256 + 9, 1) + b"set\0"
    assert decode(i32(256 + 9, 2) + b"set\0" + b"poss") == [Vocab("set"), Vocab("poss")]


# ------------------------------------------------------------------ Bottle.h, both tag tables
@pytest.mark.parametrize("version, f64, f32", [(3, 10, 128), (4, 20, 10)])
def test_float_tags_per_version(version, f64, f32):
    got = encode([1.5, Float32(0.25), "x"], version=version)
    want = (i32(256, 3, f64) + struct.pack("<d", 1.5) + i32(f32) + struct.pack("<f", 0.25)
            + i32(4) + s("x"))
    assert got == want
    back = decode(got, version=version)
    assert back == [1.5, 0.25, "x"] and isinstance(back[1], Float32)
    # homogeneous doubles become a specialised list, like yarp::sig::Vector
    assert encode([1.0, 2.0], version=version)[:4] == i32(256 + f64)


def test_version_split_matters():
    """A 3.x float64 read with the 4.x table is a float32: wrong, so the version must be known."""
    v3 = encode([0.5, 1], version=3)
    with pytest.raises(YarpProtocolError):
        decode(v3, version=4)  # 8-byte double read as a 4-byte float leaves garbage tags
    assert decode(encode([0.5, 1], version=4), version=4) == [0.5, 1]


def test_vocab64_and_int_widths():
    v4 = i32(256, 3, 18) + struct.pack("<Q", bottle.vocab64("position")) + i32(17) + \
        struct.pack("<q", 2**40) + i32(32) + struct.pack("<b", -3)
    assert decode(v4, version=4) == [Vocab("position"), 2**40, -3]
    with pytest.raises(YarpProtocolError, match="unknown Bottle tag 18"):
        decode(v4, version=3)  # no vocab64 in YARP 3
    assert decode(encode([Int64(5), 2**40]))[0] == 5
    assert encode([2**40])[:4] == i32(256 + 17)


def test_control_board_command_bytes():
    # [set] [posg] 2 (0 2) (10.0 -20.0): what RemoteControlBoard::set1V1I1IA1DA sends
    got = encode([Vocab("set"), Vocab("posg"), 2, [0, 2], [10.0, -20.0]], version=3)
    want = (i32(256, 5, 9) + b"set\0" + i32(9) + b"posg" + i32(1, 2) + i32(257, 2, 0, 2)
            + i32(256 + 10, 2) + struct.pack("<dd", 10.0, -20.0))
    assert got == want


def test_bottle_round_trip_random_nested():
    rng = np.random.default_rng(0)
    for version in (3, 4):
        for _ in range(50):
            value = [int(rng.integers(-1000, 1000)), float(rng.normal()), "w" * int(rng.integers(0, 9)),
                     [float(x) for x in rng.normal(size=int(rng.integers(0, 5)))],
                     [Vocab("ok"), [1, "a", []]], bytes(rng.integers(0, 256, 7, dtype=np.uint8))]
            assert decode(encode(value, version=version), version=version) == value


@pytest.mark.parametrize("data, why", [
    (i32(257, 3, 1, 2), "truncated"),                    # count says 3, only 2 ints
    (i32(256, 1, 99, 0), "unknown Bottle tag 99"),       # tag that does not exist
    (i32(256, 1, 4, -5), "negative|length"),             # negative string length
    (i32(256, 2**30 + 5), "length"),                     # absurd element count
    (i32(4, 1), "list tag"),                             # not a list at top level
    (i32(257, 1, 7, 8), "trailing"),                     # bytes after the bottle
    (b"\x01\x01", "truncated"),                          # shorter than a tag
])
def test_malformed_bottles_raise_protocol_error(data, why):
    with pytest.raises(YarpProtocolError, match=why):
        decode(data)


def test_bad_values_and_versions_raise_input_errors():
    with pytest.raises(InputError, match="cannot put a set"):
        encode([{1, 2}])
    with pytest.raises(InputError, match="sequence"):
        encode("abc")
    with pytest.raises(InputError, match="unsupported YARP major version 1"):
        encode([1], version=1)
    with pytest.raises(InputError, match="at most 4"):
        bottle.vocab32("toolong")


# ------------------------------------------------------------------ yarp_protocol.dox: carrier
def test_tcp_carrier_header_bytes_from_protocol_doc():
    assert carrier.tcp_header(ack=True) == bytes([ord("Y"), ord("A"), 0xE4, 0x1E, 0, 0, ord("R"), ord("P")])
    assert carrier.tcp_header(ack=False) == bytes([ord("Y"), ord("A"), 0x64, 0x1E, 0, 0, ord("R"), ord("P")])
    assert carrier.sender_name("/foo") == i32(5) + b"/foo\0"


def test_index_and_port_command_bytes_from_protocol_doc():
    assert carrier.port_command("d") == b"\0\0\0\0~d\0\x01"
    msg = carrier.frame([b"abc", b"de"])
    assert msg[:8] == b"YA\x0a\0\0\0RP"
    assert msg[8:18] == bytes([2, 1]) + b"\xff" * 8
    assert msg[18:] == i32(3, 2, 0) + b"abcde"
    assert carrier.ack() == b"YA\0\0\0\0RP"
    m = carrier.split_message(carrier.port_command_text("D 12 1700000000.25") + b"payload")
    assert (m.command, m.envelope, m.payload) == ("D", "12 1700000000.25", b"payload")
    assert messages.parse_envelope(m.envelope) == messages.Stamp(12, 1700000000.25)


def test_malformed_carrier_bytes():
    with pytest.raises(YarpProtocolError, match="YA....RP"):
        carrier.parse_yarp_number(b"GET / HT")
    with pytest.raises(YarpProtocolError, match="port command"):
        carrier.split_message(b"\0\0\0\0?d\0\x01xx")
    with pytest.raises(YarpProtocolError, match="envelope"):
        messages.parse_envelope("twelve o'clock")


# ------------------------------------------------------- ImageNetworkHeader.h and Sound.cpp
def _hand_image_header(code, depth, img_size, quantum, top_is_low_field, w, h):
    # field by field, in the order of yarp::sig::ImageNetworkHeader
    return (i32(256, 4, 9, bottle.vocab32("mat"), 9, code, 257, 5, depth, img_size)
            + struct.pack("<hh", quantum, top_is_low_field) + i32(w, h, 12, img_size))


def test_image_decoding_follows_image_network_header():
    w, h, q = 5, 2, 8                       # 15 bytes per row, padded to 16
    rgb = np.arange(w * h * 3, dtype=np.uint8).reshape(h, w, 3)
    rows = b"".join(rgb[r].tobytes() + b"\xee" for r in range(h))
    payload = _hand_image_header(bottle.vocab32("rgb"), 3, 16 * h, q, 0, w, h) + rows
    assert len(_hand_image_header(0, 0, 0, 0, 0, 0, 0)) == 60   # 14 int32 + 2 int16, packed
    np.testing.assert_array_equal(messages.decode_image(payload), rgb)
    assert messages.encode_image(rgb, quantum=q)[:60] == payload[:60]
    np.testing.assert_array_equal(messages.decode_image(messages.encode_image(rgb)), rgb)
    # topIsLow field 1 means bottom row first: decoded image is flipped back
    flipped = _hand_image_header(bottle.vocab32("rgb"), 3, 16 * h, q, 1, w, h) + rows
    np.testing.assert_array_equal(messages.decode_image(flipped), rgb[::-1])
    # BGR is converted to RGB
    bgr = _hand_image_header(bottle.vocab32("bgr"), 3, 16 * h, q, 0, w, h) + rows
    np.testing.assert_array_equal(messages.decode_image(bgr), rgb[..., ::-1])


@pytest.mark.parametrize("mutate, why", [
    (lambda p: p[:40], "truncated"),
    (lambda p: i32(256, 4, 9, bottle.vocab32("mat"), 9) + p[20:40] + p[40:], "not an ImageNetworkHeader"),
    (lambda p: p[:-3], "truncated"),
    (lambda p: p + b"xx", "after the pixels"),
])
def test_malformed_images(mutate, why):
    payload = messages.encode_image(np.zeros((4, 6, 3), np.uint8))
    bad = mutate(payload)
    if why == "not an ImageNetworkHeader":
        bad = payload[:24] + i32(258) + payload[28:]   # parameter list tag corrupted
    with pytest.raises(YarpProtocolError, match=why):
        messages.decode_image(bad)


@pytest.mark.parametrize("sr", [44100, 48000])
def test_sound_follows_sound_cpp(sr):
    x = np.array([[1, -2, 3, 32767], [-32768, 5, 6, 7]], np.int16)       # 2 channels, 4 samples
    # PortablePair(FlexImage MONO16 width=samples height=channels quantum 2, Bottle(rate))
    hand = (i32(256, 2) + _hand_image_header(bottle.vocab32("mo16"), 2, 16, 2, 0, 4, 2)
            + x.tobytes() + i32(257, 1, sr))
    got, rate = messages.decode_sound(hand)
    np.testing.assert_array_equal(got, x)
    assert rate == sr
    assert messages.encode_sound(x, sr) == hand


def test_malformed_sound():
    x = np.zeros((2, 8), np.int16)
    good = messages.encode_sound(x, 48000)
    with pytest.raises(YarpProtocolError, match="PortablePair"):
        messages.decode_sound(i32(256, 3) + good[8:])
    with pytest.raises(YarpProtocolError, match="mono16"):
        messages.decode_sound(i32(256, 2) + messages.encode_image(np.zeros((2, 8, 3), np.uint8)) + i32(257, 1, 48000))
    with pytest.raises(YarpProtocolError, match="truncated"):
        messages.decode_sound(good[:-4])


def test_vector_and_version_hint():
    v = np.array([1.0, -2.5, 30.0, 0.0, 0.0, 0.0])
    for version in (3, 4):
        np.testing.assert_array_equal(messages.decode_vector(messages.encode_vector(v, version=version), version=version), v)
    assert messages.guess_version_from_vector(messages.encode_vector(v, version=4)) == 4
    with pytest.raises(YarpProtocolError, match="YARP 3.x float64 vector"):
        messages.decode_vector(messages.encode_vector(v, version=3), version=4)


# --------------------------------------------------------------- faults, raw sockets on loopback
class RawServer:
    """A listening socket on 127.0.0.1 whose ``handler(conn)`` runs per connection."""

    def __init__(self, handler):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self.handler = handler
        self.conns = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            threading.Thread(target=self._safe, args=(c,), daemon=True).start()

    def _safe(self, c):
        try:
            self.handler(c)
        except OSError:
            pass

    def close(self):
        self.sock.close()
        for c in self.conns:
            c.close()


def yarp_handshake(c):
    """Server side of the tcp carrier handshake; returns the announced sender name."""
    header, name = accept_handshake(c, reply=10002)
    assert header == carrier.tcp_header(ack=True)
    return name


def free_port():
    s_ = socket.socket()
    s_.bind(("127.0.0.1", 0))
    p = s_.getsockname()[1]
    s_.close()
    return p


def test_name_server_unreachable_is_typed_and_bounded():
    ns = NameServer("127.0.0.1", free_port(), timeout=0.5)
    t = time.monotonic()
    with pytest.raises(YarpConnectionError, match="yarpserver") as info:
        ns.query("/icub/head/state:o")
    assert isinstance(info.value, RobotError)
    assert time.monotonic() - t < 5.0   # a hang guard, not a speed test


def test_silent_name_server_times_out():
    srv = RawServer(lambda c: time.sleep(3))
    try:
        with pytest.raises(YarpConnectionError, match="stopped answering"):
            NameServer("127.0.0.1", srv.port, timeout=0.3).query("/x")
    finally:
        srv.close()


def test_non_yarp_server_is_a_protocol_error():
    srv = RawServer(lambda c: (c.recv(100), c.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")))
    try:
        with pytest.raises(YarpProtocolError, match="not a YARP port"):
            NameServer("127.0.0.1", srv.port, timeout=0.5).query("/x")
    finally:
        srv.close()


def _text_name_server(registry):
    def handle(c):
        f = c.makefile("rb")
        line = f.readline()
        c.sendall(b"Welcome " + line.split()[1] + b"\n")
        assert f.readline().strip() == b"d"
        cmd = f.readline().decode().split()
        if cmd[0] == "query" and cmd[1] in registry:
            c.sendall(f"registration name {cmd[1]} ip 127.0.0.1 port {registry[cmd[1]]} type tcp\n".encode())
        elif cmd[0] == "query":
            c.sendall(f"registration name {cmd[1]} ip none port none type none\n".encode())
        else:
            c.sendall(b"version 3.5.0\n")
        c.sendall(b"*** end of message\n")
    return RawServer(handle)


def test_port_missing_is_port_not_found():
    ns_srv = _text_name_server({})
    try:
        ns = NameServer("127.0.0.1", ns_srv.port, timeout=0.5)
        with pytest.raises(PortNotFoundError, match="/icubSim/cam/left is not registered"):
            ns.query("/icubSim/cam/left")
        assert ns.version() == "3.5.0"
    finally:
        ns_srv.close()


def test_peer_closing_mid_message_is_peer_gone():
    def handle(c):
        yarp_handshake(c)
        assert carrier.split_message(read_frame(c)).command == "r"
        c.sendall(carrier.ack())
        whole = carrier.frame([carrier.port_command("D"), messages.encode_vector([1.0, 2.0, 3.0])])
        c.sendall(whole)                     # one good message ...
        c.sendall(whole[: len(whole) // 2])  # ... then half of one, and hang up
        time.sleep(0.1)
        c.close()

    srv = RawServer(handle)
    try:
        conn = carrier.Connection("127.0.0.1", srv.port, name="/speakerloc/test:i", timeout=1.0)
        conn.reverse()
        m = conn.read_message()
        np.testing.assert_array_equal(messages.decode_vector(m.payload), [1.0, 2.0, 3.0])
        with pytest.raises(PeerGoneError, match="closed|dropped"):
            conn.read_message()
        conn.close()
    finally:
        srv.close()


def test_port_that_accepts_but_never_replies_times_out():
    srv = RawServer(lambda c: time.sleep(3))
    try:
        with pytest.raises(YarpConnectionError, match="no data"):
            carrier.Connection("127.0.0.1", srv.port, name="/x", timeout=0.3)
    finally:
        srv.close()


def test_rpc_round_trip_over_raw_socket():
    """The client's RPC framing against a hand-written responder (bare reply + ack)."""
    seen = []

    def handle(c):
        yarp_handshake(c)
        m = carrier.split_message(read_frame(c))
        seen.append((m.command, decode(m.payload)))
        c.sendall(encode([Vocab("ok")]) + carrier.ack())

    srv = RawServer(handle)
    try:
        conn = carrier.Connection("127.0.0.1", srv.port, name="/speakerloc/rpc", timeout=1.0)
        assert conn.rpc([Vocab("set"), Vocab("stog"), 3, [0, 1, 2]]) == [Vocab("ok")]
        assert seen == [("d", [Vocab("set"), Vocab("stog"), 3, [0, 1, 2]])]
        conn.close()
    finally:
        srv.close()


def test_rate_error_is_an_audio_input_error():
    assert issubclass(YarpRateError, AudioInputError) and issubclass(YarpRateError, RobotError)
