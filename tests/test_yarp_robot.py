"""YarpRobot: the Robot protocol, command clamping, watchdog, time alignment and faults.

Most tests drive YarpRobot through a scripted :class:`Transport` (the interface the real
transports implement), fed with real speech and a real video frame encoded exactly as YARP
sends them. The last tests run the pure-Python client end to end against raw sockets on
127.0.0.1 (a hand-written name server and ports) for the fault paths only; the real-peer
tests are in tests/yarp/ (``make test-yarp``).
"""

from __future__ import annotations

import socket
import struct
import threading
import time
import warnings

import av
import numpy as np
import pytest
from yarp_bytes import accept_handshake, read_frame, recv_exact

from speakerloc.audio.io import load_audio
from speakerloc.config import HeadConfig
from speakerloc.data import av_clips, speech_files
from speakerloc.errors import HeadLimitWarning, InputError, SpeakerlocWarning
from speakerloc.robot import Face, Observation, Robot
from speakerloc.robot.yarp import PureTransport, YarpRobot, carrier, messages
from speakerloc.robot.yarp.bottle import Vocab, decode, encode
from speakerloc.robot.yarp.errors import (
    PortNotFoundError,
    YarpCommandError,
    YarpConnectionError,
    YarpProtocolError,
    YarpRateError,
)
from speakerloc.robot.yarp.messages import Stamp
from speakerloc.robot.yarp.transport import StreamItem, StreamReader, Transport

PREFIX = "/icubSim"
PORTS = [f"{PREFIX}/head/state:o", f"{PREFIX}/head/rpc:i", f"{PREFIX}/cam/left",
         f"{PREFIX}/microphone/audio:o"]


@pytest.fixture(scope="module")
def speech():
    y, sr = load_audio(speech_files()[0], sr=48000)
    return np.vstack([y[0], np.roll(y[0], 7)]), sr        # right ear 7 samples late


@pytest.fixture(scope="module")
def frame():
    with av.open(str(av_clips()[0])) as c:
        img = next(c.decode(video=0)).to_ndarray(format="rgb24")
    return img


class ScriptedStream(StreamReader):
    def feed(self, value, t):
        self._push(StreamItem(value, Stamp(self.received, t) if t is not None else None,
                              time.time()))


class ScriptedTransport(Transport):
    """Records RPC commands, answers [ok] (or what ``replies`` says), streams what tests feed."""

    name = "scripted"

    def __init__(self, ports=PORTS, replies=None):
        self.ports = set(ports)
        self.streams: dict[str, ScriptedStream] = {}
        self.commands: list[list] = []
        self.replies = replies or {}
        self.closed = False

    def open_stream(self, port, kind, *, local):
        s = ScriptedStream(port, kind)
        if kind == "vector":
            s.feed(np.array([5.0, 0.0, -10.0, 1.0, 2.0, 3.0]), 100.0)
        self.streams[port] = s
        return s

    def rpc(self, port, bottle, *, local, assume_version=None):
        self.commands.append(bottle)
        if bottle[:2] == [Vocab("get"), Vocab("axes")]:      # the protocol probe (3.x vocab)
            return [Vocab("is"), Vocab("axes"), 6, Vocab("tsta"), 1, 100.0, Vocab("ok")]
        return self.replies.get(str(bottle[1]), [Vocab("ok")])

    def exists(self, port):
        return port in self.ports

    def close(self):
        self.closed = True


def make_robot(**kw):
    t = ScriptedTransport(replies=kw.pop("replies", None))
    r = YarpRobot(PREFIX, transport=t, timeout=0.5, **kw)
    return r, t


def moves(t):
    return [c for c in t.commands if str(c[1]) in ("posg", "velg")]


def test_yarp_robot_satisfies_the_robot_protocol():
    r, _ = make_robot()
    try:
        assert isinstance(r, Robot)
    finally:
        r.close()


def test_commands_are_clamped_before_sending():
    limits = HeadConfig(yaw_min_deg=-40, yaw_max_deg=40, pitch_min_deg=-25, pitch_max_deg=20,
                        speed_dps=25)
    r, t = make_robot(limits=limits, speed_dps=300.0)
    try:
        with pytest.warns(HeadLimitWarning, match="clamped"):
            r.move(80.0, -50.0)
        vel, pos = moves(t)
        assert vel == [Vocab("set"), Vocab("velg"), 2, [0, 2], [25.0, 25.0]]   # speed clamped
        assert pos == [Vocab("set"), Vocab("posg"), 2, [0, 2], [-25.0, 40.0]]  # (tilt, pan)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            r.move(10.0, 5.0)                                      # inside: no warning
        assert moves(t)[-1][4] == [5.0, 10.0]
        # every position ever sent is inside the limits
        for c in moves(t):
            if str(c[1]) == "posg":
                tilt, pan = c[4]
                assert -40 <= pan <= 40 and -25 <= tilt <= 20
    finally:
        r.close()


def test_step_head_is_relative_to_the_encoders_and_clamped():
    r, t = make_robot()
    try:
        assert (r.head().pan_deg, r.head().tilt_deg) == (-10.0, 5.0)   # joint 2 yaw, joint 0 pitch
        r.step_head(5.0, 2.0)
        assert moves(t)[-1][4] == [7.0, -5.0]
        with pytest.warns(HeadLimitWarning):
            r.step_head(-100.0, 0.0)
        assert moves(t)[-1][4] == [5.0, -45.0]
    finally:
        r.close()


def test_eyes_are_stopped_and_never_commanded():
    r, t = make_robot()
    try:
        r.move(20.0, 10.0)
        r.step_head(-3.0, 1.0)
        assert [Vocab("set"), Vocab("stog"), 3, [3, 4, 5]] in t.commands
        for c in moves(t):
            assert set(c[3]) <= {0, 2}, c
    finally:
        r.close()


def test_bad_commands_are_refused_before_sending():
    r, t = make_robot()
    try:
        n = len(t.commands)
        with pytest.raises(InputError, match="pan_deg must be finite"):
            r.move(float("nan"), 0.0)
        with pytest.raises(InputError, match="tilt_deg must be a number"):
            r.move(0.0, "up")
        assert len(t.commands) == n
        with pytest.raises(InputError, match="seconds must be a positive"):
            r.read(0)
    finally:
        r.close()


def test_watchdog_stops_the_head_when_commands_stop():
    r, t = make_robot(watchdog_s=0.15)
    try:
        r.move(30.0, 0.0)
        n = len(t.commands)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not any(
                str(c[1]) == "stog" and c[3] == [0, 1, 2] for c in t.commands[n:]):
            time.sleep(0.02)
        assert [Vocab("set"), Vocab("stog"), 3, [0, 1, 2]] in t.commands[n:]
        stops = len(t.commands)
        time.sleep(0.4)
        assert len(t.commands) == stops    # one stop, not a stream of them
    finally:
        r.close()


def test_close_stops_the_head_and_is_final():
    r, t = make_robot()
    r.move(10.0, 0.0)
    r.close()
    assert t.commands[-1] == [Vocab("set"), Vocab("stog"), 3, [0, 1, 2]]
    assert all(s._closed.is_set() for s in t.streams.values())   # streams released
    assert not t.closed                         # a transport passed in stays the caller's
    r.close()                                   # idempotent
    with pytest.raises(YarpConnectionError, match="closed"):
        r.move(0.0, 0.0)


def test_refused_command_is_typed_and_stops_the_head():
    r, t = make_robot(replies={"posg": [Vocab("fail")]})
    try:
        with pytest.raises(YarpCommandError, match="refused"):
            r.move(10.0, 0.0)
        assert t.commands[-1] == [Vocab("set"), Vocab("stog"), 3, [0, 1, 2]]
    finally:
        r.close()


def test_missing_ports_are_named():
    t = ScriptedTransport(ports=PORTS[:2])
    with pytest.raises(PortNotFoundError, match="cam/left.*microphone/audio:o|microphone.*cam"):
        YarpRobot(PREFIX, transport=t, timeout=0.3)


def _to_int16(x):
    return np.round(np.clip(x, -1, 1 - 1 / 32768) * 32768).astype(np.int16)


def _feed_audio(t, speech, *, sr, t_start, block=4800, n_blocks=None):
    y, _ = speech
    s = t.streams[f"{PREFIX}/microphone/audio:o"]
    n_blocks = n_blocks or y.shape[1] // block
    for k in range(n_blocks):
        x = _to_int16(y[:, k * block:(k + 1) * block])
        # round trip through the wire format, as the pure client would receive it
        got, rate = messages.decode_sound(messages.encode_sound(x, sr))
        s.feed((got, rate), t_start + (k + 1) * block / sr)   # stamp = END of the buffer


def test_head_states_stamped_at_time_zero_are_aligned_by_arrival():
    # YARP 3.5.1 controlboardwrapper2 + fakeMotionControl: envelopes (count, 0.0) on state:o
    r, t = make_robot()
    try:
        st = t.streams[f"{PREFIX}/head/state:o"]
        before = time.time()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            # (n, 0.0) once, or (0, 0.0) again and again: a clock starting at 0 (a simulator's)
            for _ in range(3):
                st._push(StreamItem(np.array([1.0, 0.0, 6.0, 0, 0, 0]), Stamp(0, 0.0), time.time()))
                assert r.head().t == 0.0
        with pytest.warns(SpeakerlocWarning, match="envelope times of 0"):
            # the count advances, the time stays 0: a stream without times
            st._push(StreamItem(np.array([1.0, 0.0, 7.0, 0, 0, 0]), Stamp(1, 0.0), time.time()))
            pose = r.head()
        assert pose.pan_deg == 7.0 and before <= pose.t <= time.time()
    finally:
        r.close()


def test_read_aligns_audio_video_and_head_by_timestamp(speech, frame):
    calls = []

    def detector(img):
        calls.append(img.shape)
        return (Face(track_id=1, box=(10.0, 20.0, 30.0, 40.0), mouth_area=0.1),)

    r, t = make_robot(face_detector=detector)
    try:
        _feed_audio(t, speech, sr=48000, t_start=1000.0, n_blocks=12)   # 1.2 s of real speech
        cam = t.streams[f"{PREFIX}/cam/left"]
        img = messages.decode_image(messages.encode_image(frame))
        for k in range(40):                                             # 25 fps from t=999.5
            cam.feed(img, 999.5 + k * 0.04)
        st = t.streams[f"{PREFIX}/head/state:o"]
        for k in range(20):
            st.feed(np.array([1.0, 0.0, 2.0 * k, 0, 0, 0]), 999.9 + k * 0.05)
        obs = r.read(1.0)
        assert isinstance(obs, Observation)
        a = obs.audio
        assert a.sr == 48000 and a.samples.shape == (2, 48000)
        assert a.t0 == pytest.approx(1000.0)                 # first sample, not arrival time
        # the samples are the speech we sent (int16 quantisation only)
        err = np.max(np.abs(a.samples - speech[0][:, :48000]))
        assert err < 2 / 32768
        # left/right kept apart: right is the left delayed by 7 samples
        xc = np.correlate(a.samples[1, 1000:20000], a.samples[0, 1000:20000], "full")
        assert int(np.argmax(xc)) - (19000 - 1) == 7
        ts = [f.t for f in obs.frames]
        assert ts == sorted(ts) and min(ts) >= 1000.0 and max(ts) <= 1001.0
        assert len(ts) == 25                                  # 25 fps for one second
        assert all(f.faces[0].track_id == 1 for f in obs.frames)
        assert len(calls) == 25 and calls[0] == frame.shape
        np.testing.assert_array_equal(obs.frames[0].image, frame)
        assert obs.camera.width == frame.shape[1] and obs.camera.height == frame.shape[0]
        assert obs.head_track[0].t <= 1000.0 and obs.head_track[-1].t <= 1001.0
        assert obs.head.pan_deg == obs.head_track[-1].pan_deg
        # the next read continues exactly where this one stopped
        obs2 = r.read(0.1)
        assert obs2.audio.t0 == pytest.approx(1001.0)
        np.testing.assert_allclose(obs2.audio.samples, speech[0][:, 48000:52800], atol=2 / 32768)
    finally:
        r.close()


def test_rate_is_read_from_the_stream(speech):
    r, t = make_robot()
    try:
        _feed_audio(t, speech, sr=44100, t_start=5.0, n_blocks=3)
        obs = r.read(0.2)
        assert obs.audio.sr == 44100 and obs.audio.samples.shape == (2, 8820)
    finally:
        r.close()


@pytest.mark.parametrize("rate, channels, match", [
    (8000, 2, "8000 Hz: the pipeline needs 16000"),
    (48000, 1, "1 channel"),
])
def test_unusable_sound_is_a_rate_error_and_stops_the_head(speech, rate, channels, match):
    r, t = make_robot()
    try:
        r.move(10.0, 0.0)
        x = _to_int16(speech[0][:channels, :800])
        t.streams[f"{PREFIX}/microphone/audio:o"].feed((x, rate), 1.0)
        with pytest.raises(YarpRateError, match=match):
            r.read(0.05)
        assert t.commands[-1] == [Vocab("set"), Vocab("stog"), 3, [0, 1, 2]]
    finally:
        r.close()


def test_rate_change_mid_read_is_an_error(speech):
    r, t = make_robot()
    try:
        s = t.streams[f"{PREFIX}/microphone/audio:o"]
        s.feed((_to_int16(speech[0][:, :480]), 48000), 1.01)
        s.feed((_to_int16(speech[0][:, :441]), 44100), 1.02)
        with pytest.raises(YarpRateError, match="changed rate"):
            r.read(0.5)
    finally:
        r.close()


def test_no_audio_is_a_timeout_not_a_hang():
    r, t = make_robot()
    try:
        with pytest.raises(YarpConnectionError, match="no audio"):
            r.read(0.1)
    finally:
        r.close()


# ------------------------------------------------ pure client end to end, raw sockets (faults)
class RawICub:
    """Hand-written name server + ports on 127.0.0.1, for the pure client's fault paths."""

    def __init__(self, sound_payloads, *, drop_audio_after=None):
        self.sound_payloads = sound_payloads
        self.drop_audio_after = drop_audio_after
        self.audio_connections = 0
        self.rpc_seen = []
        self.socks = []
        self.ports = {}
        for name, fn in [(f"{PREFIX}/head/state:o", self._state),
                         (f"{PREFIX}/head/rpc:i", self._rpc),
                         (f"{PREFIX}/cam/left", self._cam),
                         (f"{PREFIX}/microphone/audio:o", self._audio)]:
            self.ports[name] = self._listen(fn)
        self.ns_port = self._listen(self._ns)

    def _listen(self, fn):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        s.listen(8)
        self.socks.append(s)

        def loop():
            while True:
                try:
                    c, _ = s.accept()
                except OSError:
                    return
                self.socks.append(c)
                threading.Thread(target=self._guard, args=(fn, c), daemon=True).start()

        threading.Thread(target=loop, daemon=True).start()
        return s.getsockname()[1]

    @staticmethod
    def _guard(fn, c):
        try:
            fn(c)
        except OSError:
            pass

    def _ns(self, c):
        f = c.makefile("rb")
        c.sendall(b"Welcome " + f.readline().split()[1] + b"\n")
        f.readline()
        cmd = f.readline().decode().split()
        if cmd[0] == "query" and cmd[1] in self.ports:
            c.sendall(f"registration name {cmd[1]} ip 127.0.0.1 port {self.ports[cmd[1]]} "
                      "type tcp\n".encode())
        elif cmd[0] == "version":
            c.sendall(b"version 3.5.0\n")
        c.sendall(b"*** end of message\n")

    @staticmethod
    def _accept_reader(c):
        accept_handshake(c)
        return read_frame(c)

    def _send(self, c, payload, t):
        env = carrier.port_command_text(f"D {messages.format_envelope(Stamp(0, t))}")
        c.sendall(carrier.frame([env, payload]))
        recv_exact(c, 8)                                          # the client's acknowledgement

    def _state(self, c):
        self._accept_reader(c)
        c.sendall(carrier.ack())
        k = 0
        while True:
            self._send(c, messages.encode_vector([0.0, 0, 0, 0, 0, 0]), 100.0 + 0.01 * k)
            k += 1
            time.sleep(0.01)

    def _cam(self, c):
        self._accept_reader(c)
        c.sendall(carrier.ack())
        time.sleep(30)

    def _audio(self, c):
        self._accept_reader(c)
        c.sendall(carrier.ack())
        self.audio_connections += 1
        for k, p in enumerate(self.sound_payloads):
            if self.drop_audio_after is not None and k == self.drop_audio_after \
                    and self.audio_connections == 1:
                c.close()                                     # peer gone mid-stream
                return
            self._send(c, p, 100.0 + 0.1 * (k + 1))
        time.sleep(30)

    def _rpc(self, c):
        recv_exact(c, 8)
        n = struct.unpack("<i", recv_exact(c, 4))[0]
        recv_exact(c, n)
        c.sendall(carrier.yarp_number(1))
        while True:
            assert recv_exact(c, 8) == b"YA\x0a\0\0\0RP"
            info = recv_exact(c, 10)
            lens = struct.unpack(f"<{info[0] + info[1]}i", recv_exact(c, 4 * (info[0] + info[1])))
            m = carrier.split_message(recv_exact(c, sum(lens)))
            cmd = decode(m.payload)
            self.rpc_seen.append(cmd)
            if cmd[:2] == [Vocab("get"), Vocab("axes")]:      # as RPCMessagesParser answers
                c.sendall(encode([Vocab("is"), Vocab("axes"), 6, [1, 100.0], Vocab("ok")])
                          + carrier.ack())
            else:
                c.sendall(encode([Vocab("ok")]) + carrier.ack())

    def close(self):
        for s in self.socks:
            s.close()


def _robot_on(fake):
    t = PureTransport("127.0.0.1", fake.ns_port, timeout=1.0, reconnects=2)
    return YarpRobot(PREFIX, transport=t, timeout=1.0)


def _sound(speech, k, sr=48000, n=4800):
    return messages.encode_sound(_to_int16(speech[0][:, k * n:(k + 1) * n]), sr)


def test_pure_client_sound_at_unsupported_rate(speech):
    fake = RawICub([_sound(speech, 0, sr=8000, n=800)])
    try:
        r = _robot_on(fake)
        try:
            assert r.transport.peer_version == "3.5.0" and r.transport.wire_version == 3
            with pytest.raises(YarpRateError, match="8000 Hz"):
                r.read(0.05)
            assert fake.rpc_seen[-1] == [Vocab("set"), Vocab("stog"), 3, [0, 1, 2]]
        finally:
            r.close()
    finally:
        fake.close()


def test_pure_client_malformed_sound_is_protocol_error(speech):
    fake = RawICub([b"\x00\x01\x00\x00garbage"])
    try:
        r = _robot_on(fake)
        try:
            with pytest.raises(YarpProtocolError, match="malformed sound|truncated sound"):
                r.read(0.05)
        finally:
            r.close()
    finally:
        fake.close()


def test_pure_client_reconnects_when_the_peer_drops(speech, caplog):
    fake = RawICub([_sound(speech, k) for k in range(6)], drop_audio_after=2)
    try:
        r = _robot_on(fake)
        try:
            with caplog.at_level("WARNING", logger="speakerloc.yarp"):
                obs = r.read(0.2)                     # the first two blocks, before the drop
                obs2 = r.read(0.2)                    # after the reconnect
            assert obs.audio.samples.shape == (2, 9600)
            assert fake.audio_connections == 2
            assert any("reconnect" in m for m in caplog.messages)
            assert obs2.audio.sr == 48000
        finally:
            r.close()
    finally:
        fake.close()


def test_yarp_probe_cli_reports_ports_and_rates(speech, capsys):
    from speakerloc.cli import main

    fake = RawICub([_sound(speech, k) for k in range(3)])
    try:
        rc = main(["yarp-probe", "--prefix", PREFIX, "--server", f"127.0.0.1:{fake.ns_port}",
                   "--timeout", "1", "--json"])
        out = capsys.readouterr().out
    finally:
        fake.close()
    assert rc == 0
    import json

    rep = json.loads(out)
    assert rep["peer_version"] == "3.5.0" and rep["wire_version"] == 3
    assert rep["ports"][f"{PREFIX}/microphone/audio:o"]["data"] == {
        "sr": 48000, "channels": 2, "samples": 4800}
    assert len(rep["ports"][f"{PREFIX}/head/state:o"]["data"]) == 6
    assert rep["ports"][f"{PREFIX}/head/rpc:i"]["registered"]


def test_yarp_probe_cli_unreachable_server(capsys):
    from speakerloc.cli import main

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    assert main(["yarp-probe", "--server", f"127.0.0.1:{port}", "--timeout", "0.3"]) == 2
    assert "cannot reach the YARP name server" in capsys.readouterr().err
