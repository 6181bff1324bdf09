"""Wire bytes captured from REAL YARP peers, checked against the layouts read from that
version's sources (tests/test_yarp_protocols.py builds the same bytes by hand).

Each ``tests/yarp_captures/yarp-<version>.json`` was recorded by
``tools/yarp/capture_fixtures.py`` from that version's ``yarpserver`` and ``yarpdev`` fake
devices (``controlBoard_nws_yarp`` + ``fakeMotionControl``, ``audioRecorder_nws_yarp`` +
``fakeMicrophone`` with 16-sample packets; on 3.5.1 ``controlboardwrapper2`` and
``AudioRecorderWrapper`` with those subdevices), built from robotology/yarp under /tmp.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from yarp_bytes import i32

from speakerloc.robot.yarp import messages
from speakerloc.robot.yarp.bottle import Vocab, decode, vocab32
from speakerloc.robot.yarp.controlboard import ThriftBoard, VocabBoard
from speakerloc.robot.yarp.errors import YarpCommandError

CAPTURES = sorted((Path(__file__).parent / "yarp_captures").glob("yarp-*.json"))
IDS = [p.stem for p in CAPTURES]


def load(path: Path) -> dict:
    return json.loads(path.read_text())


def major(cap: dict) -> int:
    return int(cap["yarp_version"].split(".")[0])


def minor(cap: dict) -> tuple[int, int]:
    a, b = cap["yarp_version"].split(".")[:2]
    return int(a), int(b)


def expected_layout(cap: dict) -> str:
    v = minor(cap)
    return "flat6" if v >= (4, 0) else "flat5" if v >= (3, 10) else "flat4" if v >= (3, 9) else "pair"


def test_captures_cover_the_versions_labs_run():
    versions = {load(p)["yarp_version"] for p in CAPTURES}
    assert any(v.startswith("4.") for v in versions), versions
    assert any(v.startswith(("3.10.", "3.11.", "3.12.")) for v in versions), versions
    assert any(v.startswith(("3.5.", "3.6.", "3.7.", "3.8.")) for v in versions), versions


@pytest.mark.parametrize("path", CAPTURES, ids=IDS)
def test_captured_sound_follows_that_versions_sound_cpp(path):
    cap = load(path)
    raw = bytes.fromhex(cap["sound"])
    layout = messages.sound_layout(raw)
    assert layout == expected_layout(cap)
    x, sr = messages.decode_sound(raw)
    assert x.shape[0] == 2 and x.shape[1] > 0 and sr == 48000
    assert np.any(x != 0)                           # the fake microphone's tone, not silence
    # byte for byte what Sound::write of that version produces for these samples
    assert messages.encode_sound(x, sr, layout=layout) == raw
    n, ch = x.shape[1], x.shape[0]
    if layout == "pair":
        # PortablePair: a MONO16 FlexImage (width = samples, height = channels, quantum 2,
        # topIsLow written as 0), the samples channel by channel, then the rate bottle
        size = 2 * n * ch
        head = (i32(256, 2, 256, 4, 9, vocab32("mat"), 9, vocab32("mo16"), 257, 5, 2, size)
                + struct.pack("<hh", 2, 0) + i32(n, ch, 12, size))
        assert raw[:len(head)] == head
        assert raw[len(head) + size:] == i32(257, 1, 48000)
        return
    # the header fields as SoundHeader orders them: samples, channels, bytes, rate
    head = i32(256, {"flat6": 6, "flat5": 5, "flat4": 4}[layout], 1, n, 1, ch, 1, 2, 1, 48000)
    assert raw[:40] == head


@pytest.mark.parametrize("path", CAPTURES, ids=IDS)
def test_captured_head_state_float_tags(path):
    cap = load(path)
    raw = bytes.fromhex(cap["state"])
    assert messages.guess_version_from_vector(raw) == major(cap)
    v = messages.decode_vector(raw, version=major(cap))
    assert v.shape == (6,) and np.all(np.isfinite(v))
    # Vector of doubles: LIST + FLOAT64 (266 in 3.x, 276 in 4.x), 6, then 48 bytes
    assert raw[:8] == i32(266 if major(cap) < 4 else 276, 6) and len(raw) == 8 + 48


class _Replay:
    """Replays the captured reply bytes to the board classes, checking the request bytes."""

    def __init__(self, calls, version):
        self.calls = {c["request"]: c for c in calls}
        self.version = version
        self.seen = []

    def rpc(self, port, bottle, *, local, assume_version=None):
        from speakerloc.robot.yarp.bottle import encode

        req = encode(bottle, version=self.version).hex()
        call = self.calls[req]                        # our request is the one captured
        self.seen.append(call["text"])
        if call["reply"] is None:
            from speakerloc.robot.yarp.errors import YarpNoReplyError

            raise YarpNoReplyError("acknowledged only")
        return decode(bytes.fromhex(call["reply"]), version=self.version)


@pytest.mark.parametrize("path", CAPTURES, ids=IDS)
def test_captured_control_board_replies(path):
    cap = load(path)
    v = major(cap)
    boards = {k: b for k, b in cap["rpc"].items() if b is not None}
    assert len(boards) == 1                          # one board port per version
    (port, board), = boards.items()
    if v >= 4:
        assert port.endswith("/head/nws/rpc:i") and board["protocol_sent"] == "thrift"
        ok = i32(256, 1, 9, vocab32("ok"))            # ReturnValue::write
        replies = {c["text"]: bytes.fromhex(c["reply"]) for c in board["calls"]}
        assert replies["getAxesRPC"] == i32(256, 2) + ok + i32(1, 6)
        for name in ("positionMoveGroupRPC", "stopGroupRPC", "setTrajSpeedGroupRPC",
                     "setControlModeGroupRPC"):
            (text,) = [t for t in replies if t.startswith(name)]
            assert replies[text] == ok, text
        enc = replies["getEncoderAllRPC"]
        assert enc[:24] == i32(256, 2) + ok and enc[24:32] == i32(276, 6)
        b = ThriftBoard(_Replay(board["calls"], 4), port, local="/t")
    else:
        assert port.endswith("/head/rpc:i") and board["protocol_sent"] == "vocab"
        replies = {c["text"]: bytes.fromhex(c["reply"]) for c in board["calls"]}
        axes = decode(replies["[get] [axes]"], version=3)
        # RPCMessagesParser: [is] [axes] 6, then appendTimeStamp's flat [tsta] count time, [ok]
        assert len(axes) == 7 and axes[:4] == [Vocab("is"), Vocab("axes"), 6, Vocab("tsta")]
        assert isinstance(axes[4], int) and isinstance(axes[5], float) and axes[6] == Vocab("ok")
        enc = replies["[get] [encs]"]
        # the angles: a list of float64 with the 3.x tag (LIST + FLOAT64 = 266), 6 of them
        assert enc[:32] == i32(256, 7, 9, vocab32("is"), 9, vocab32("encs"), 266, 6)
        ok = i32(256 + 9, 1, vocab32("ok"))           # a set is answered [ok] alone
        fail = i32(256 + 9, 1, vocab32("fail"))
        # ... except that 3.5's fakeMotionControl refuses every stop (stopRaw(j) is false)
        refused = {"[set] [stog] 3 (0 1 2)"} if minor(cap) < (3, 10) else set()
        for text, raw in replies.items():
            if text.startswith("[set]"):
                assert raw == (fail if text in refused else ok), text
        b = VocabBoard(_Replay(board["calls"], 3), port, local="/t")
    assert b.axes() == 6
    assert b.encoders().shape == (6,)
    b.set_ref_speeds([0, 2], [10.0, 10.0])
    b.position_move([0, 2], [0.0, 0.0])
    if v < 4 and minor(cap) < (3, 10):
        with pytest.raises(YarpCommandError, match="refused"):
            b.stop([0, 1, 2])
    else:
        b.stop([0, 1, 2])


@pytest.mark.parametrize("path", CAPTURES, ids=IDS)
def test_captured_protocol_mismatch(path):
    """The other protocol on the real board: a 4.x board only acknowledges a vocab Bottle
    (no reply bytes at all), which the transports report as YarpNoReplyError; a 3.x board
    answers a thrift call with ``[nak]``."""
    cap = load(path)
    mm = cap["rpc_mismatch"]
    (call,) = mm["calls"]
    if major(cap) >= 4:
        assert call["text"] == "[get] [axes]" and call["reply"] is None
    else:
        # a 3.x board answers a method name it does not know with [nak] (a vocab list of one)
        assert call["text"] == "getAxesRPC"
        assert bytes.fromhex(call["reply"]) == i32(256 + 9, 1, vocab32("nak"))
