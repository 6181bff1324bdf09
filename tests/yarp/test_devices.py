"""YarpRobot on REAL YARP peers driving their own ``yarpdev`` fake devices (no emulation).

Opt-in (marker ``yarp``), in a private network namespace (tools/yarp/run_isolated.sh), with
``SPEAKERLOC_YARP_PEERS`` naming YARP trees (built under /tmp from robotology/yarp, e.g.
4.0.0 and 3.12.3; see tests/yarp/devices.py). For each peer and each transport (the pure
client in this process; the peer's own Python bindings in a subprocess):

- the board's protocol is detected (thrift ``ControlBoardMsgs`` on ``head/nws/rpc:i`` for 4.x,
  vocab on ``head/rpc:i`` for 3.x), the head moves to a commanded pose and both the state
  stream and the board's encoders read it back;
- ``read(0.5)`` gives (2, 24000) samples at 48 kHz and the camera's frames in that span;
- the watchdog stops the head when commands stop;
- a device that disappears gives a typed error within the timeout.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from devices import start_icub

pytestmark = pytest.mark.yarp
HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def run_scenario(peer, transport: str, prefix: str = "/icubSim", kill_pgid: int | None = None,
                 audio_port: str | None = None) -> dict:
    if transport == "pure":
        from scenario import run

        return run("pure", peer["host"], peer["port"], prefix, kill_pgid=kill_pgid,
                   audio_port=audio_port)
    tree = peer["tree"]
    if tree.bindings is None:
        pytest.skip(f"{tree.root} has no Python bindings")
    env = dict(peer["env"], PYTHONPATH=f"{tree.bindings}:{ROOT / 'src'}")
    cmd = [sys.executable, str(HERE / "scenario.py"), "--transport", "bindings", "--port",
           str(peer["port"]), "--prefix", prefix]
    if kill_pgid is not None:
        cmd += ["--kill-pgid", str(kill_pgid)]
    if audio_port is not None:
        cmd += ["--audio-port", audio_port]
    out = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=120)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
    if out.returncode != 0 or not lines:
        raise AssertionError(f"bindings scenario failed ({out.returncode}):\n{out.stdout[-3000:]}\n"
                             f"{out.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT "):])


def version_of(peer) -> tuple[int, int]:
    a, b = peer["version"].split(".")[:2]
    return int(a), int(b)


def sound_layout_of(peer) -> str:
    """The Sound layout that version's Sound.cpp writes (see robot/yarp/messages.py)."""
    v = version_of(peer)
    return "flat6" if v >= (4, 0) else "flat5" if v >= (3, 10) else "flat4" if v >= (3, 9) else "pair"


@pytest.mark.parametrize("transport", ["pure", "bindings"])
def test_head_senses_and_watchdog_on_real_devices(device_peer, transport):
    res = run_scenario(device_peer, transport)
    major = version_of(device_peer)[0]
    print("SCENARIO", device_peer["version"], transport, json.dumps(
        {k: res.get(k) for k in ("bindings", "open_s", "protocol", "rpc_port", "axes", "wire_version",
                                 "pose", "pose_s", "encoders", "commands", "audio_shape", "sr",
                                 "frames", "frame_shape", "head_track", "sound_layout",
                                 "watchdog_commands", "moving_after_watchdog",
                                 "pose_after_watchdog")}))
    if transport == "bindings":
        # the peer's own bindings, not some other yarp module
        assert (res["bindings"]["version"] or "").split("~")[0] == device_peer["version"], res
    # the protocol the board really answered
    assert res["protocol"] == ("thrift" if major >= 4 else "vocab")
    assert res["rpc_port"].endswith("/head/nws/rpc:i" if major >= 4 else "/head/rpc:i")
    assert res["axes"] == 6
    # commanded (pan 20, tilt -10): joint 2 (yaw) and joint 0 (pitch) of the fake board
    assert abs(res["pose"][0] - 20.0) < 0.1 and abs(res["pose"][1] + 10.0) < 0.1, res
    assert abs(res["encoders"][2] - 20.0) < 0.1 and abs(res["encoders"][0] + 10.0) < 0.1
    # half a second of the fake microphone and the fake camera's frames of that span
    assert res["audio_shape"] == [2, 24000] and res["sr"] == 48000
    assert res["frames"] >= 5 and res["frame_shape"] == [240, 320, 3]
    # the head poses of that half second (state:o runs at 50-100 Hz on every version; 3.5's
    # envelopes carry time 0 and are aligned by arrival)
    assert res["head_track"] >= 10, res
    if transport == "pure":
        assert res["sound_layout"] == sound_layout_of(device_peer)
        assert res["wire_version"] == (4 if major >= 4 else 3)
    # the watchdog sent a stop of the neck, which the board accepted, and nothing else
    stop = "stopGroupRPC (0 1 2)" if major >= 4 else "[set] [stog] 3 (0 1 2)"
    wd = res["watchdog_commands"]
    if version_of(device_peer) < (3, 10):
        # 3.5's fakeMotionControl refuses every stop ([fail]: its stopRaw(j) returns false);
        # the robot then holds the neck at the angles the board measures
        assert wd[:2] == [stop, "[get] [encs]"] and len(wd) == 3, wd
        assert wd[2].startswith("[set] [posg] 3 (0 1 2) ("), wd
    else:
        assert wd == [stop], wd
    assert res["moving_after_watchdog"] is False
    # the neck stays at the last commanded pose (the fake boards reach a reference at once)
    assert res["pose_after_watchdog"] == [-15.0, 5.0], res


@pytest.mark.parametrize("transport", ["pure", "bindings"])
def test_a_device_that_disappears_is_a_typed_error_within_the_timeout(device_peer, transport,
                                                                      tmp_path):
    from conftest import stop_group

    # a second microphone of our own (the session's devices stay up for the other tests)
    prefix = f"/gone{transport}"
    devs = start_icub(device_peer["tree"], device_peer["env"], tmp_path, prefix=prefix,
                      ns=device_peer["ns"], stop_group=stop_group, which=("microphone",))
    try:
        mic = devs.procs["microphone"]
        res = run_scenario(device_peer, transport, kill_pgid=mic.pid,
                           audio_port=f"{prefix}/microphone/audio:o")
    finally:
        for pr in devs.procs.values():
            stop_group(pr)
    print("GONE", transport, res["gone_error"], round(res["gone_s"], 3), res["gone_message"])
    assert res["gone_error"] in ("PeerGoneError", "YarpConnectionError"), res
    # read(0.5) with timeout 2 s: the error comes within seconds + timeout (+ reconnect tries)
    assert res["gone_s"] < 0.5 + 2.0 + 2.0, res


def test_yarp_probe_reports_version_protocol_ports_and_layout(device_peer):
    from typer.testing import CliRunner

    from speakerloc.cli import app

    res = CliRunner().invoke(app, ["yarp-probe", "--prefix", "/icubSim", "--server",
                                   f"127.0.0.1:{device_peer['port']}", "--json"])
    assert res.exit_code == 0, res.output
    rep = json.loads(res.output)
    major = version_of(device_peer)[0]
    assert rep["control_board"]["protocol"] == ("thrift" if major >= 4 else "vocab")
    assert rep["sound_layout"]["layout"] == sound_layout_of(device_peer)
    assert rep["wire_version"] == (4 if major >= 4 else 3)
    assert "/icubSim/head/command:i" in rep["registered"]
    assert rep["ports"]["/icubSim/microphone/audio:o"]["data"]["sr"] == 48000


def test_speakerloc_run_and_collect_end_to_end(device_peer, tmp_path):
    """``speakerloc run --robot yarp --prefix /icubSim --seconds 20`` and ``speakerloc collect
    --robot yarp`` on the real devices (a sine from the fake microphone, no faces)."""
    env = dict(device_peer["env"], PYTHONPATH=str(ROOT / "src"))
    t0 = time.monotonic()
    run = subprocess.run(
        [sys.executable, "-m", "speakerloc", "run", "--robot", "yarp", "--prefix", "/icubSim",
         "--seconds", "20", "--transport", "pure", "--faces", "none", "--server",
         f"127.0.0.1:{device_peer['port']}", "--runs", str(tmp_path / "runs"), "--name", "r",
         "--status", "none", "--json"], env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    summary = json.loads(run.stdout)
    run_s = time.monotonic() - t0
    print("RUN", device_peer["version"], round(run_s, 1), json.dumps(
        {k: v for k, v in summary.items() if not isinstance(v, (dict, list))})[:600])
    assert summary["steps"] > 0
    assert run_s >= 20.0
    col = subprocess.run(
        [sys.executable, "-m", "speakerloc", "collect", "--robot", "yarp", "--prefix", "/icubSim",
         "--seconds", "8", "--segment-seconds", "4", "--transport", "pure", "--faces", "none",
         "--server", f"127.0.0.1:{device_peer['port']}", "--out", str(tmp_path / "ds"), "--json"],
        env=env, capture_output=True, text=True, timeout=300)
    assert col.returncode == 0, col.stdout[-2000:] + col.stderr[-3000:]
    try:
        rep = json.loads(col.stdout)
        rep = {k: v for k, v in rep.items() if not isinstance(v, (dict, list))}
    except ValueError:
        rep = col.stdout.strip()[-600:]
    print("COLLECT", device_peer["version"], json.dumps(rep)[:600])
    assert (tmp_path / "ds").exists()
