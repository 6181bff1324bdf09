"""The pure-Python client and YarpRobot against a REAL YARP 3.5 peer: ``yarpserver`` and ports
opened with the official bindings (tests/yarp/peer.py), on 127.0.0.1 in a private network
namespace (``make test-yarp``)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from speakerloc.errors import HeadLimitWarning
from speakerloc.robot import Robot
from speakerloc.robot.yarp import PureTransport, YarpRobot
from speakerloc.robot.yarp.bottle import Float32, Vocab, decode
from speakerloc.robot.yarp.errors import (
    PeerGoneError,
    PortNotFoundError,
    YarpProtocolError,
    YarpRateError,
)
from speakerloc.robot.yarp.nameserver import NameServer

pytestmark = pytest.mark.yarp
P = "/icubSim"


def commands(logfile):
    return [json.loads(line)["cmd"] for line in logfile.read_text().splitlines() if line]


def test_name_server_query_and_version(yarp_env, peer):
    host, port, _, _ = yarp_env
    ns = NameServer(host, port, timeout=2.0)
    c = ns.query(f"{P}/head/state:o")
    assert c.host == "127.0.0.1" and c.port > 0 and c.carrier == "tcp"
    assert ns.version() is None          # yarpserver 3.5 does not answer "version"
    with pytest.raises(PortNotFoundError):
        ns.query("/nobody/here")
    t = PureTransport(host, port)
    try:
        assert t.wire_version is None
        s = t.open_stream(f"{P}/head/state:o", "vector", local="/speakerloc/test/v:i")
        assert s.get(5.0) is not None
        assert t.wire_version == 3 and t.version_source == "vector tag"
        assert "YARP 3.x wire format (from the vector tag)" in t.describe()
    finally:
        t.close()


def test_pure_client_reads_vector_sound_image(yarp_env, peer, peer_data):
    host, port, _, _ = yarp_env
    _, audio, frame = peer_data
    t = PureTransport(host, port)
    try:
        state = t.open_stream(f"{P}/head/state:o", "vector", local="/speakerloc/test/state:i")
        sound = t.open_stream(f"{P}/microphone/audio:o", "sound", local="/speakerloc/test/audio:i")
        cam = t.open_stream(f"{P}/cam/left", "image", local="/speakerloc/test/cam:i")
        v = state.get(5.0)
        assert v.value.shape == (6,) and v.stamp is not None
        got = [sound.get(5.0) for _ in range(3)]
        for item in got:
            x, sr = item.value
            assert sr == 48000 and x.shape == (2, 4800)
            k = item.stamp.seq            # the peer sent block k of the real speech
            i0 = (k * 4800) % (audio.shape[1] - 4800)
            np.testing.assert_array_equal(x, audio[:, i0:i0 + 4800])
        img = cam.get(5.0)
        np.testing.assert_array_equal(img.value, frame)
        assert img.stamp.t > 0
    finally:
        t.close()


def test_bottle_round_trip_through_the_official_bindings(yarp_env, peer):
    """Our encoder -> yarp.Bottle (parsed by YARP) -> toString + re-serialised -> our decoder."""
    host, port, _, _ = yarp_env
    sent = [Vocab("set"), Vocab("posg"), 2, [0, 2], [10.5, -20.25], "hello world", -7,
            [1, "a", [2.5, Vocab("ok")]]]
    # floats travel with the peer's tags: the pure client refuses to guess them, so it is told
    # (this peer is YARP 3.5)
    t = PureTransport(host, port, version=3)
    try:
        reply = t.rpc(f"{P}/echo:i", sent, local="/speakerloc/test/echo")
    finally:
        t.close()
    text, back = reply[0], reply[1:]
    assert text == '[set] [posg] 2 (0 2) (10.5 -20.25) "hello world" -7 (1 a (2.5 [ok]))'
    assert back == sent


def test_float_tags_of_a_yarp3_peer(yarp_env, peer):
    """A Bottle written by YARP 3.5 (addFloat64, addFloat32) decodes with the 3.x tag table."""
    host, port, _, _ = yarp_env
    from speakerloc.robot.yarp.carrier import Connection

    c = NameServer(host, port).query(f"{P}/bottle:o")
    conn = Connection(c.host, c.port, name="/speakerloc/test/bottle:i", timeout=2.0)
    try:
        conn.reverse()
        msg = None
        while msg is None:
            msg = conn.read_message(timeout=2.0)
    finally:
        conn.close()
    values = decode(msg.payload, version=3)
    assert values[:5] == [0.1, 0.25, -7, "hello", Vocab("ok")]
    assert isinstance(values[1], Float32) and not isinstance(values[0], Float32)
    assert values[5] == [1.5, 2.5, 3.5]
    assert msg.payload[8:12] == (10).to_bytes(4, "little")      # float64 tag 10 on a 3.x wire
    assert msg.payload[20:24] == (128).to_bytes(4, "little")    # float32 tag 128
    with pytest.raises(YarpProtocolError):
        decode(msg.payload, version=4)                           # the 4.x table misreads it


def test_yarp_robot_pure_end_to_end(yarp_env, peer, peer_data):
    host, port, _, _ = yarp_env
    proc, logfile = peer
    _, audio, frame = peer_data
    t = PureTransport(host, port)
    r = YarpRobot(P, transport=t, timeout=3.0, watchdog_s=0.5)
    try:
        assert isinstance(r, Robot)
        obs = r.read(0.5)
        a = obs.audio
        assert a.sr == 48000 and a.samples.shape == (2, 24000)
        # the chunk is the peer's real speech, sample for sample, left and right kept apart:
        # find which block it starts with, then check every block of the chunk
        x = np.round(a.samples * 32768).astype(np.int16)
        n, period = 4800, audio.shape[1] - 4800
        starts = [k for k in range(period // n + 2)
                  if np.array_equal(x[:, :n], audio[:, (k * n) % period:(k * n) % period + n])]
        assert starts, "the chunk's first block is not a block of the source speech"
        k = starts[0]
        for j in range(5):
            i0 = ((k + j) * n) % period
            np.testing.assert_array_equal(x[:, j * n:(j + 1) * n], audio[:, i0:i0 + n])
        assert 8 <= len(obs.frames) <= 18                       # ~25 fps over 0.5 s
        assert all(a.t0 <= f.t <= a.t0 + 0.5 for f in obs.frames)
        np.testing.assert_array_equal(obs.frames[0].image, frame)
        assert obs.camera.width == frame.shape[1]
        with pytest.warns(HeadLimitWarning, match="clamped"):
            r.move(80.0, 0.0)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and r.head().pan_deg < 5.0:
            time.sleep(0.05)
        assert r.head().pan_deg >= 5.0                            # the peer's joint moved
        cmds = commands(logfile)
        assert "[set] [velg] 2 (0 2) (30.0 30.0)" in cmds
        assert "[set] [posg] 2 (0 2) (0.0 45.0)" in cmds          # clamped to +45 before sending
        n = len(cmds)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and "[set] [stog] 3 (0 1 2)" not in commands(logfile)[n:]:
            time.sleep(0.05)
        assert "[set] [stog] 3 (0 1 2)" in commands(logfile)[n:]   # watchdog stopped the head
    finally:
        r.close()
    assert commands(logfile)[-1] == "[set] [stog] 3 (0 1 2)"


def test_yarp_robot_through_the_official_bindings(yarp_env, peer, run_in_peer_python):
    host, port, _, _ = yarp_env
    out = run_in_peer_python(f"""
import json, warnings
from speakerloc.robot.yarp import YarpRobot, BindingsTransport
r = YarpRobot("{P}", transport=BindingsTransport("{host}", {port}), local_prefix="/speakerloc/b",
              timeout=3.0)
obs = r.read(0.3)
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    r.move(-70.0, 10.0)
print(json.dumps(dict(kind=r.transport.name, sr=obs.audio.sr, shape=list(obs.audio.samples.shape),
                      t0=obs.audio.t0, frames=len(obs.frames), pan=obs.head.pan_deg,
                      img=list(obs.frames[0].image.shape))))
r.close()
""")
    res = json.loads([ln for ln in out.splitlines() if ln.startswith("{")][-1])
    assert res["kind"] == "yarp-bindings"
    assert res["sr"] == 48000 and res["shape"] == [2, 14400]
    assert res["frames"] >= 4 and res["img"][2] == 3


def test_missing_ports_on_a_real_server(yarp_env, peer):
    host, port, _, _ = yarp_env
    with pytest.raises(PortNotFoundError, match="/icubNone/head/state:o"):
        YarpRobot("/icubNone", transport=PureTransport(host, port), timeout=1.0)


def test_peer_gone_mid_stream(yarp_env, peer_data, peer_starter):
    host, port, _, _ = yarp_env
    proc, _ = peer_starter(prefix="/dying", lifetime=1.5)
    t = PureTransport(host, port, reconnects=2)
    try:
        s = t.open_stream("/dying/microphone/audio:o", "sound", local="/speakerloc/test/dying:i")
        assert s.get(5.0) is not None
        with pytest.raises(PeerGoneError):
            for _ in range(200):
                s.get(1.0)
    finally:
        t.close()


def test_rate_is_read_from_a_real_stream(yarp_env, peer_starter):
    """YARP's default 44.1 kHz is taken as sent; 8 kHz (below the gammatone bank) is refused."""
    host, port, _, _ = yarp_env
    peer_starter(prefix="/icub44", sr=44100)
    with YarpRobot("/icub44", transport=PureTransport(host, port), timeout=3.0) as r:
        obs = r.read(0.3)
        assert obs.audio.sr == 44100 and obs.audio.samples.shape == (2, 13230)
    _, logfile = peer_starter(prefix="/icub8k", sr=8000)
    with YarpRobot("/icub8k", transport=PureTransport(host, port), timeout=3.0) as r:
        with pytest.raises(YarpRateError, match="8000 Hz"):
            r.read(0.3)
    assert commands(logfile)[-1] == "[set] [stog] 3 (0 1 2)"      # the head was stopped
