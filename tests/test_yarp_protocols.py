"""The YARP releases' Sound layouts and control-board protocols, byte for byte.

Byte sequences are assembled by hand from robotology/yarp's sources (named per test):
``src/libYARP_sig/src/yarp/sig/Sound.cpp`` of 3.5.1 (PortablePair), 3.9.0 (4 fields),
3.10.0/3.12.3 (5 fields) and 4.0.0 (6 fields); ``RPCMessagesParser.cpp`` of 3.12.3 (vocab
RPC); ``ControlBoardMsgs.thrift``, ``idl/WireWriter.cpp`` (``writeTag``) and
``ReturnValue.cpp`` of 4.0.0 (thrift RPC). The fixtures captured from real peers are checked
in ``tests/test_yarp_captures.py``. Fault paths run against raw sockets on 127.0.0.1.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest
from yarp_bytes import accept_handshake, f64, i32, read_frame, s

from speakerloc.robot.yarp import carrier, messages
from speakerloc.robot.yarp.bottle import Vocab, decode, encode, vocab32
from speakerloc.robot.yarp.controlboard import ThriftBoard, VocabBoard, detect_board
from speakerloc.robot.yarp.errors import (
    ControlBoardProtocolError,
    PortNotFoundError,
    YarpCommandError,
    YarpNoReplyError,
    YarpProtocolError,
    YarpRateError,
)
from speakerloc.robot.yarp.transport import PureTransport, Transport, with_deadline

X = np.array([[1, -2, 3, 32767, 0], [-32768, 5, 6, 7, -1]], np.int16)   # 2 channels x 5


# ------------------------------------------------------------------------------- Sound layouts
def _flat(fields: int, *, samples_tag=1, sr=48000, bps=2) -> bytes:
    # SoundHeader: outerListTag LIST, outerListLen, then (tag, value) for samples, channels,
    # bytesPerSample, frequency -- in this order (Sound::write)
    return i32(256, fields, samples_tag, 5, 1, 2, 1, bps, 1, sr)


SOURCE_LAYOUTS = {
    # 3.9.0: 4 fields and raw int16, the samples' tag left 0 (samplesSize assigned twice)
    "flat4": _flat(4, samples_tag=0) + X.tobytes(),
    # 3.10.0..3.12.3: 5 fields, the 5th the samples as LIST+INT16 (320), channel-major
    "flat5": _flat(5) + i32(320, 10) + X.tobytes(),
    # 4.0.0: 6 fields, then an empty markers list (LIST, 0)
    "flat6": _flat(6) + i32(320, 10) + X.tobytes() + i32(256, 0),
}


@pytest.mark.parametrize("layout", sorted(SOURCE_LAYOUTS))
def test_sound_layouts_from_sound_cpp(layout):
    raw = SOURCE_LAYOUTS[layout]
    assert messages.sound_layout(raw) == layout
    x, sr = messages.decode_sound(raw)
    np.testing.assert_array_equal(x, X)
    assert sr == 48000 and x.dtype == np.int16
    assert messages.encode_sound(X, 48000, layout=layout) == raw


def test_sound_layout_is_read_from_the_header_not_the_version():
    pair = messages.encode_sound(X, 44100, layout="pair")
    assert messages.sound_layout(pair) == "pair"
    for version in (3, 4):                       # the version argument does not pick the layout
        x, sr = messages.decode_sound(SOURCE_LAYOUTS["flat6"], version=version)
        np.testing.assert_array_equal(x, X)


def test_sound_with_markers_is_read():
    # Sound::write (4.0.0) markers: LIST n, then per marker LIST 4, key, label, channel, int64
    marker = i32(256, 4) + i32(4) + s("m1") + i32(4) + s("beep") + i32(1, 0) + struct.pack("<iq", 17, 3)
    raw = _flat(6) + i32(320, 10) + X.tobytes() + i32(256, 1) + marker
    x, _ = messages.decode_sound(raw)
    np.testing.assert_array_equal(x, X)


@pytest.mark.parametrize("raw, err, why", [
    (i32(256, 3) + b"\0" * 40, YarpProtocolError, "2 \\(YARP <= 3.8"),
    (_flat(5, bps=1) + i32(320, 10) + X.tobytes(), YarpRateError, "byte"),
    (_flat(5) + i32(320, 9) + X.tobytes(), YarpProtocolError, "sample list"),
    (_flat(6) + i32(320, 10) + X.tobytes()[:-2], YarpProtocolError, "truncated"),
    (_flat(5, samples_tag=4) + i32(320, 10) + X.tobytes(), YarpProtocolError, "field tags"),
    (b"\0\1", YarpProtocolError, "shorter"),
])
def test_malformed_sounds_are_typed(raw, err, why):
    with pytest.raises(err, match=why):
        messages.decode_sound(raw)


# -------------------------------------------------------------------- control-board protocols
class ReplayTransport(Transport):
    """Answers RPC from a table of reply BYTES (as the board writes them), recording the
    request bytes: the boards' code is tested against the wire, not against Python values."""

    name = "replay"

    def __init__(self, replies: dict, *, version: int, ports=("/r/head/nws/rpc:i",)):
        self.replies, self.version, self.ports = replies, version, set(ports)
        self.requests: list[bytes] = []
        self.forgotten: list[str] = []

    def rpc(self, port, bottle, *, local, assume_version=None):
        req = encode(bottle, version=self.version)
        self.requests.append(req)
        key = (port, bottle[0] if isinstance(bottle[0], str) and not isinstance(bottle[0], Vocab)
               else str(bottle[1]))
        reply = self.replies.get(key)
        if reply is None:
            raise YarpNoReplyError(f"{port} acknowledged but sent no reply")
        return decode(reply, version=self.version)

    def forget(self, port):
        self.forgotten.append(port)

    def open_stream(self, port, kind, *, local):  # pragma: no cover - not used here
        raise AssertionError

    def exists(self, port):
        return port in self.ports

    def close(self):
        pass


OK4 = i32(256, 1, 9, vocab32("ok"))                      # ReturnValue::write: LIST 1 VOCAB32 ok
THRIFT = {
    ("/r/head/nws/rpc:i", "getAxesRPC"): i32(256, 2) + OK4 + i32(1, 6),       # (([ok]) 6)
    ("/r/head/nws/rpc:i", "getEncoderAllRPC"): i32(256, 2) + OK4 + i32(256 + 20, 3) + f64(1.5, 0, -20),
    ("/r/head/nws/rpc:i", "setTrajSpeedGroupRPC"): OK4,
    ("/r/head/nws/rpc:i", "positionMoveGroupRPC"): OK4,
    ("/r/head/nws/rpc:i", "stopGroupRPC"): OK4,
    ("/r/head/nws/rpc:i", "setControlModeGroupRPC"): OK4,
}


def test_thrift_board_requests_and_replies_follow_controlboardmsgs():
    t = ReplayTransport(THRIFT, version=4)
    b = ThriftBoard(t, "/r/head/nws/rpc:i", local="/me")
    assert b.axes() == 6
    # WireWriter::writeTag: a name longer than 4 characters and without '_' is one string
    assert t.requests[-1] == i32(256 + 4, 1) + s("getAxesRPC")
    np.testing.assert_array_equal(b.encoders(), [1.5, 0.0, -20.0])
    b.position_move([0, 2], [10.0, 20.0])
    assert t.requests[-1] == (i32(256, 3) + i32(4) + s("positionMoveGroupRPC") + i32(257, 2, 0, 2)
                              + i32(256 + 20, 2) + f64(10.0, 20.0))
    b.set_position_mode([0, 2])
    # SelectableControlModeEnum is int32-based: VOCAB_CM_POSITION = createVocab32('p','o','s')
    assert t.requests[-1].endswith(i32(257, 2, vocab32("pos"), vocab32("pos")))
    b.stop([0, 1, 2])
    assert t.requests[-1] == i32(256, 2) + i32(4) + s("stopGroupRPC") + i32(257, 3, 0, 1, 2)


def test_thrift_failure_codes_are_command_errors():
    bad = dict(THRIFT)
    bad[("/r/head/nws/rpc:i", "positionMoveGroupRPC")] = i32(256, 1, 9, vocab32("err7"))
    b = ThriftBoard(ReplayTransport(bad, version=4), "/r/head/nws/rpc:i", local="/me")
    with pytest.raises(YarpCommandError, match="err7.*out of bounds"):
        b.position_move([0], [200.0])


def test_vocab_board_follows_rpcmessagesparser():
    # [get] [axes] -> [is] [axes] 6 [tsta] count time [ok] (appendTimeStamp adds the stamp
    # flat); a set answers [ok], a refusal [fail]
    port = "/r/head/rpc:i"
    stamp = [Vocab("tsta"), 3, 12.5]
    replies = {
        (port, "axes"): encode([Vocab("is"), Vocab("axes"), 6, *stamp, Vocab("ok")]),
        (port, "encs"): encode([Vocab("is"), Vocab("encs"), [1.0, 2.0, 3.0], *stamp, Vocab("ok")]),
        (port, "posg"): encode([Vocab("ok")]),
        (port, "velg"): encode([Vocab("fail")]),
    }
    t = ReplayTransport(replies, version=3, ports=(port,))
    b = VocabBoard(t, port, local="/me")
    assert b.axes() == 6
    np.testing.assert_array_equal(b.encoders(), [1.0, 2.0, 3.0])
    b.position_move([0, 2], [5.0, -10.0])
    assert t.requests[-1] == (i32(256, 5, 9, vocab32("set"), 9, vocab32("posg"), 1, 2)
                              + i32(257, 2, 0, 2) + i32(256 + 10, 2) + f64(5.0, -10.0))
    with pytest.raises(YarpCommandError, match="refused"):
        b.set_ref_speeds([0, 2], [10.0, 10.0])


def test_a_board_that_refuses_the_stop_is_told_to_hold_the_measured_pose():
    # YARP 3.5.1's fakeMotionControl answers [set] [stog] with [fail] (its stopRaw(j) returns
    # false) and takes position moves: halt() holds the joints at their encoder angles
    port = "/r/head/rpc:i"
    stamp = [Vocab("tsta"), 1, 2.5]
    replies = {
        (port, "stog"): encode([Vocab("fail")]),
        (port, "encs"): encode([Vocab("is"), Vocab("encs"), [-4.0, 0.5, 12.0, 0, 0, 0], *stamp,
                                Vocab("ok")]),
        (port, "posg"): encode([Vocab("ok")]),
    }
    t = ReplayTransport(replies, version=3, ports=(port,))
    b = VocabBoard(t, port, local="/me")
    assert b.halt([0, 1, 2]) == "hold"
    assert [str(c[1]) for c in b.sent] == ["stog", "encs", "posg"]
    assert b.sent[-1] == [Vocab("set"), Vocab("posg"), 3, [0, 1, 2], [-4.0, 0.5, 12.0]]
    # a board that takes the stop is only stopped
    replies[(port, "stog")] = encode([Vocab("ok")])
    b2 = VocabBoard(t, port, local="/me")
    assert b2.halt([0, 1, 2]) == "stop" and [str(c[1]) for c in b2.sent] == ["stog"]
    # refusing both: the stop's refusal is the error
    replies[(port, "stog")] = encode([Vocab("fail")])
    replies[(port, "posg")] = encode([Vocab("fail")])
    with pytest.raises(YarpCommandError, match="stog"):
        VocabBoard(t, port, local="/me").halt([0, 1, 2])


def test_detection_uses_the_boards_answer():
    # a 4.x board: the thrift port answers getAxesRPC; vocab would only be acknowledged
    t = ReplayTransport(THRIFT, version=4, ports=("/r/head/nws/rpc:i",))
    b = detect_board(t, ["/r/head/nws/rpc:i", "/r/head/rpc:i"], local="/me")
    assert b.protocol == "thrift" and b.n_axes == 6
    # a 3.x board on rpc:i: thrift is not answered, vocab is
    port = "/r/head/rpc:i"
    t3 = ReplayTransport({(port, "axes"): encode([Vocab("is"), Vocab("axes"), 6, Vocab("ok")])},
                         version=3, ports=(port,))
    b3 = detect_board(t3, ["/r/head/nws/rpc:i", port], local="/me")
    assert b3.protocol == "vocab" and b3.port == port
    # the protocol the name suggests is wrong: the answer still decides (and the failed
    # attempt's connection is dropped)
    t_odd = ReplayTransport({("/r/head/nws/rpc:i", "axes"): encode([Vocab("is"), Vocab("axes"), 4,
                                                                    Vocab("ok")])}, version=3)
    assert detect_board(t_odd, ["/r/head/nws/rpc:i"], local="/me").protocol == "vocab"
    assert t_odd.forgotten == ["/r/head/nws/rpc:i"]


def test_detection_failures_are_typed():
    t = ReplayTransport({}, version=4, ports=("/r/head/nws/rpc:i",))
    with pytest.raises(ControlBoardProtocolError, match="as thrift.*as vocab"):
        detect_board(t, ["/r/head/nws/rpc:i"], local="/me")
    with pytest.raises(PortNotFoundError, match="--rpc-port"):
        detect_board(t, ["/nobody/rpc:i"], local="/me")


# --------------------------------------------------------- the pure client on raw sockets
class AckOnlyBoard:
    """A port that acknowledges every message and never replies (what a 4.0 thrift board
    does with a 3.x vocab Bottle), or replies ``reply`` bytes when given."""

    def __init__(self, reply: bytes | None = None):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.port = self.sock.getsockname()[1]
        self.reply = reply
        self.seen: list[bytes] = []
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self):
        try:
            c, _ = self.sock.accept()
            accept_handshake(c)
            while True:
                self.seen.append(read_frame(c))
                c.sendall((self.reply or b"") + carrier.ack())
        except OSError:
            pass

    def close(self):
        self.sock.close()


def _pure_with(ports: dict, version=None, timeout=0.5):
    t = PureTransport.__new__(PureTransport)   # no name server: contacts are given directly
    from speakerloc.robot.yarp.nameserver import Contact

    class NS:
        host, port = "127.0.0.1", 0

        def query(self, name):
            if name not in ports:
                raise PortNotFoundError(name)
            return Contact(name, "127.0.0.1", ports[name], "tcp")

    t.timeout, t.ns, t.peer_version = timeout, NS(), None
    t.wire_version, t.version_source, t.reconnects = version, None, 0
    t._streams, t._rpc, t._lock = [], {}, threading.Lock()
    return t


def test_ack_without_reply_is_a_typed_protocol_mismatch_not_a_misread():
    srv = AckOnlyBoard()
    t = _pure_with({"/b/rpc:i": srv.port}, version=4)
    try:
        t0 = time.monotonic()
        with pytest.raises(YarpNoReplyError, match="acknowledged the command but sent no reply"):
            t.rpc("/b/rpc:i", [Vocab("get"), Vocab("axes")], local="/me")
        assert time.monotonic() - t0 < 0.5          # recognised at once, not by the timeout
    finally:
        t.close()
        srv.close()


def test_pure_client_never_guesses_float_tags():
    srv = AckOnlyBoard(reply=encode([Vocab("ok")]))
    t = _pure_with({"/b/rpc:i": srv.port}, version=None)
    try:
        with pytest.raises(YarpProtocolError, match="float tags"):
            t.rpc("/b/rpc:i", ["positionMoveGroupRPC", [0], [1.5]], local="/me")
        assert srv.seen == []                          # nothing was sent
        # without floats the bytes are the same in 3.x and 4.x: sent, version still unknown
        assert t.rpc("/b/rpc:i", ["getAxesRPC"], local="/me") == [Vocab("ok")]
        assert t.wire_version is None
        # a thrift command implies a 4.x library: its floats go with the 4.x tags
        t.rpc("/b/rpc:i", ["positionMoveGroupRPC", [0], [1.5]], local="/me", assume_version=4)
        assert srv.seen[-1].endswith(i32(256 + 20, 1) + f64(1.5))
        assert t.wire_version == 4 and t.version_source == "control-board protocol"
    finally:
        t.close()
        srv.close()


def test_with_deadline_bounds_a_blocking_call():
    t0 = time.monotonic()
    with pytest.raises(YarpNoReplyError, match="no answer within 0.2 s"):
        with_deadline(lambda: time.sleep(5), 0.2, "a stuck write")
    assert time.monotonic() - t0 < 1.0
    assert with_deadline(lambda: 7, 1.0, "quick") == 7
    with pytest.raises(KeyError):
        with_deadline(lambda: {}["x"], 1.0, "raises")
