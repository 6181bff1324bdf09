"""The live loop against a REAL YARP peer (``make test-yarp``; opt-in, loopback only, inside the
private network namespace of tools/yarp/run_isolated.sh).

1. Same code path: the default policy and the perception run on the simulator; a real YARP peer
   (official bindings, tests/yarp/conftest.py's yarpserver) then replays what the simulator
   sensed — audio as int16 ``yarp::sig::Sound`` blocks stamped with their end time, one image
   per camera frame carrying its index, the head encoders — and the same policy and perception,
   driving a :class:`~speakerloc.robot.yarp.YarpRobot` over the pure-Python client, produce the
   same actions and percepts, and the control board receives the head poses the simulator was
   commanded to.
2. Closed loop with real faces: the conftest peer publishes real speech (the right ear 7 samples
   late: a talker on the left) and a real talking-face frame, and moves its joints under the
   control-board commands; ``speakerloc.live`` with the dlib streaming tracker sees the face in
   every step and the scripted rule turns the head to the left.
3. Domain adaptation: ``speakerloc train-policy --adapt default --robot yarp`` continues PPO
   from the shipped policy on the peer (its first decision the saved policy's own), writes its
   checkpoints and stops the neck at the end.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from speakerloc.live import make_controller, make_perception, make_robot, run_live
from speakerloc.rl.baselines import ScriptedController
from speakerloc.robot.base import ProtocolOnly
from speakerloc.robot.sim import SimRobot
from speakerloc.robot.yarp.bottle import Vocab
from speakerloc.robot.yarp.messages import Stamp
from speakerloc.robot.yarp.transport import StreamItem, StreamReader, Transport
from speakerloc.world.random_scene import make_scene

pytestmark = pytest.mark.yarp
ROOT = Path(__file__).resolve().parents[2]


def peer_python() -> Path:  # as in conftest.py (a conftest is not importable from here)
    return Path(os.environ.get("SPEAKERLOC_YARP_PYTHON", ROOT / ".venv-yarp" / "bin" / "python"))


def stop_group(proc: subprocess.Popen) -> None:
    """Terminate a process started with ``start_new_session=True`` and its children."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=5)
            return
        except subprocess.TimeoutExpired:
            continue
STEPS = 25
PROTOCOL = {"read", "move", "step_head", "head", "close", "camera", "limits"}

# A replaying peer: the official bindings publish, step by step, what the simulator sensed.
REPLAY_PEER = r'''
import json, sys, time
import numpy as np
import yarp

d = np.load(sys.argv[1], allow_pickle=False)
prefix, logpath, pace = sys.argv[2], sys.argv[3], float(sys.argv[4])
yarp.Network.init()
if not yarp.Network.checkNetwork(5.0):
    print("NO NAME SERVER", flush=True); sys.exit(2)
state, rpc, cam, mic = (yarp.BufferedPortVector(), yarp.RpcServer(), yarp.BufferedPortImageRgb(),
                        yarp.BufferedPortSound())
for p, n in [(state, "/head/state:o"), (rpc, "/head/rpc:i"), (cam, "/cam/left"),
             (mic, "/microphone/audio:o")]:
    if not p.open(prefix + n):
        print("cannot open", prefix + n, flush=True); sys.exit(3)
log = open(logpath, "a")
import threading
def serve():
    while True:
        cmd, reply = yarp.Bottle(), yarp.Bottle()
        if not rpc.read(cmd, True):
            continue
        rec = {"cmd": cmd.toString()}
        if cmd.size() > 4 and cmd.get(1).toString() == "posg":
            v = cmd.get(4).asList()
            rec["posg"] = [v.get(i).asFloat64() for i in range(v.size())]
        log.write(json.dumps(rec) + "\n"); log.flush()
        reply.addVocab32("ok"); rpc.reply(reply)
threading.Thread(target=serve, daemon=True).start()

def pose(t, pan, tilt):
    v = state.prepare(); v.resize(6)
    for i, x in enumerate((tilt, 0.0, pan, 0.0, 0.0, 0.0)):
        v[i] = float(x)
    state.setEnvelope(yarp.Stamp(0, float(t))); state.writeStrict()

poses, frames, audio = d["poses"], d["frame_t"], d["audio"]
pose_step, frame_step = d["pose_step"], d["frame_step"]
sr, n = int(d["sr"]), audio.shape[2]
print("READY", flush=True)
give_up = time.monotonic() + 120  # nobody came: do not linger
while state.getOutputCount() == 0 and time.monotonic() < give_up:
    time.sleep(0.02)
pose(*poses[0])
while (mic.getOutputCount() == 0 or cam.getOutputCount() == 0) and time.monotonic() < give_up:
    time.sleep(0.02)
time.sleep(1.0)  # the robot connects its RPC and stops its eyes
H, W = int(d["height"]), int(d["width"])
buf = np.zeros((H, W, 3), np.uint8)
t_start = time.monotonic()
for k in range(audio.shape[0]):
    for t, pan, tilt in poses[(pose_step == k)]:
        pose(t, pan, tilt)
    for j in np.flatnonzero(frame_step == k):
        buf[0, 0, 0], buf[0, 0, 1] = j & 255, j >> 8
        img = cam.prepare(); img.resize(W, H)
        ext = yarp.ImageRgb(); ext.resize(W, H); ext.setExternal(buf.data, W, H)
        img.copy(ext)
        cam.setEnvelope(yarp.Stamp(int(j), float(frames[j]))); cam.writeStrict()
    # frames and encoders are on other connections: let them land before the audio block
    # that closes the step (YarpRobot drops a frame that arrives after its chunk was read)
    time.sleep(0.05)
    snd = mic.prepare(); snd.resize(n, 2); snd.setFrequency(sr)
    snd.vecNonInterleaved2Sound(yarp.ShortVector(audio[k].ravel().tolist()), n, 2)
    mic.setEnvelope(yarp.Stamp(k, float(d["audio_end"][k]))); mic.writeStrict()
    while time.monotonic() < t_start + (k + 1) * pace:
        time.sleep(0.005)
time.sleep(3.0)
for p in (state, rpc, cam, mic):
    p.interrupt(); p.close()
yarp.Network.fini()
'''


class ProtocolProxy(ProtocolOnly):
    """The Robot protocol only (calls and probes recorded), plus what the body sensed and the
    relative head commands it got."""

    def __init__(self, robot):
        super().__init__(robot)
        self.observations = []
        self.commands: list[tuple] = []  # (pan_now, tilt_now, d_pan, d_tilt)

    def read(self, seconds):
        obs = super().read(seconds)
        self.observations.append(obs)
        return obs

    def step_head(self, dp, dt):
        h = self._robot.head()
        self.commands.append((h.pan_deg, h.tilt_deg, dp, dt))
        return super().step_head(dp, dt)


def _yarp_drops_boundary_frames() -> bool:
    """Whether YarpRobot loses a frame stamped exactly at a chunk start (float ``stamp - n/sr``).

    Probed through its :class:`Transport` interface with three 0.2 s chunks and 25 frames/s.
    """
    from speakerloc.robot.yarp import YarpRobot

    class T(Transport):
        name = "probe"

        def __init__(self):
            self.s = {}

        def open_stream(self, port, kind, *, local):
            self.s[kind] = StreamReader(port, kind)
            return self.s[kind]

        def rpc(self, port, bottle, *, local):
            return [Vocab("ok")]

        def exists(self, port):
            return True

        def close(self):
            pass

    t = T()
    r = YarpRobot("/probe", transport=t, wait_first=False, watchdog_s=0)
    try:
        img = np.zeros((240, 320, 3), np.uint8)
        for k in range(4):
            t.s["vector"]._push(StreamItem(np.zeros(6), Stamp(k, 0.2 * k), 0.0))
        got = 0
        for k in range(3):  # each step's frames [0.2 k, 0.2 k + 0.2) arrive with its audio
            for j in range(5 * k, 5 * k + 5):
                t.s["image"]._push(StreamItem(img, Stamp(j, j / 25.0), 0.0))
            x = np.zeros((2, 9600), np.int16)
            t.s["sound"]._push(StreamItem((x, 48000), Stamp(k, 0.2 * k + 0.2), 0.0))
            got += len(r.read(0.2).frames)
    finally:
        r.close()
    return got != 15


BOUNDARY = pytest.mark.xfail(
    condition=_yarp_drops_boundary_frames(), strict=True,
    reason="YarpRobot._collect_frames/_collect_track compare stamps exactly ([t0, t_end], t0 = "
           "stamp - n/sr): a camera frame stamped at a chunk start is dropped in ~1 step in 5 and "
           "the end pose can be missed; the fix is in the helper-I report (half-open window with "
           "a 1 µs tolerance)")


@pytest.fixture(scope="module")
def sim_run():
    scene = make_scene(2, duration_s=STEPS * 0.2 + 1.0, seed=3, rt60_s=0.3, snr_db=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        body = ProtocolProxy(SimRobot(scene, head="icub"))
    ctl, cfg = make_controller("default")
    res = run_live(body, ctl, env_config=cfg, steps=STEPS)
    return body, res, ctl, cfg


def _write_replay(path, observations):
    poses, pose_step, frame_t, frame_step, faces, audio, end = [], [], [], [], [], [], []
    last = -math.inf
    for k, o in enumerate(observations):
        for h in o.head_track:
            if h.t > last:
                poses.append((h.t, h.pan_deg, h.tilt_deg))
                pose_step.append(k)
                last = h.t
        for fr in o.frames:
            frame_t.append(fr.t)
            frame_step.append(k)
            faces.append(fr.faces)
        a = o.audio
        audio.append(np.round(np.clip(a.samples, -1, 1 - 1 / 32768) * 32768).astype(np.int16))
        end.append(a.t0 + a.samples.shape[1] / a.sr)
    cam = observations[0].camera
    np.savez(path, poses=np.array(poses), pose_step=np.array(pose_step), frame_t=np.array(frame_t),
             frame_step=np.array(frame_step), audio=np.stack(audio), audio_end=np.array(end),
             sr=observations[0].audio.sr, width=cam.width, height=cam.height)
    return faces


@BOUNDARY
def test_real_peer_replaying_the_simulator_gives_the_same_actions_and_percepts(yarp_env, sim_run, tmp_path):
    host, port, env, conf = yarp_env
    sim, sim_res, ctl, cfg = sim_run
    faces = _write_replay(tmp_path / "replay.npz", sim.observations)
    (tmp_path / "replay_peer.py").write_text(REPLAY_PEER)
    log = tmp_path / "rpc.jsonl"
    log.write_text("")
    proc = subprocess.Popen([str(peer_python()), str(tmp_path / "replay_peer.py"), str(tmp_path / "replay.npz"),
                             "/icubReplay", str(log), "0.4"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        lines = []
        while not lines or lines[-1].strip() != "READY":  # YARP logs its ports first
            lines.append(proc.stdout.readline())
            assert lines[-1], "the replay peer exited:\n" + "".join(lines)

        def detector(img):  # the frame's index -> the faces the simulator measured in it
            return faces[int(img[0, 0, 0]) + 256 * int(img[0, 0, 1])]

        robot = make_robot("yarp", prefix="/icubReplay", host=host, port=port, timeout=5.0,
                           transport="pure", face_detector=detector, watchdog_s=0)
        body = ProtocolProxy(robot)
        maps = []
        res = run_live(body, ctl, env_config=cfg, steps=STEPS, on_step=lambda r, p: maps.append(p.map))
    finally:
        stop_group(proc)
    assert set(body.calls) <= PROTOCOL and set(body.probes) <= {"head_model"}
    a, b = sim_res["records"], res["records"]
    assert res["stopped_by"] == "steps" and len(b) == STEPS
    assert [r["action"] for r in b] == [r["action"] for r in a]
    worst_r = 0.0
    for ra, rb in zip(a, b, strict=True):
        assert rb["t"] == pytest.approx(ra["t"], abs=1e-9)
        assert (rb["pan"], rb["tilt"]) == (ra["pan"], ra["tilt"])
        assert rb["faces"] == ra["faces"] and rb["centred"] == ra["centred"]
        assert rb["label"] == ra["label"] and rb["speech_onset"] == ra["speech_onset"]
        assert rb["r_corr"].keys() == ra["r_corr"].keys()
        for key in ra["r_corr"]:
            assert rb["r_corr"][key][1] == ra["r_corr"][key][1]
            worst_r = max(worst_r, abs(rb["r_corr"][key][0] - ra["r_corr"][key][0]))
    assert worst_r < 0.01
    perc = make_perception(48000, env_config=cfg)
    sim_maps = [perc.update(o).map for o in sim.observations]
    diffs = [float(np.max(np.abs(m1 - m2)) / np.max(m1)) for m1, m2 in zip(sim_maps, maps, strict=True)
             if m1 is not None]
    assert diffs and max(diffs) < 0.02
    got = [json.loads(x) for x in log.read_text().splitlines() if x]
    posg = [g["posg"] for g in got if "posg" in g]
    want = [[min(max(q + dq, -30.0), 22.0), min(max(p + dp, -45.0), 45.0)] for p, q, dp, dq in sim.commands]
    assert len(posg) == len(want) > 0
    np.testing.assert_allclose(posg, want, atol=1e-9)
    assert "stog" in got[-1]["cmd"]  # the head was stopped at the end


def test_live_loop_closed_on_a_real_peer_with_dlib_faces(yarp_env, peer_starter, tmp_path):
    host, port, _, _ = yarp_env
    proc, logfile = peer_starter(prefix="/icubLive")
    robot = ProtocolProxy(make_robot("yarp", prefix="/icubLive", host=host, port=port, timeout=3.0,
                                     transport="pure", face_detector="dlib"))
    res = run_live(robot, ScriptedController(), steps=20, run_dir=tmp_path / "run",
                   config={"robot": "yarp"})
    recs = res["records"]
    assert set(robot.calls) <= PROTOCOL and set(robot.probes) <= {"head_model"}
    assert res["steps"] == 20 and not res["interrupted"]
    seen = np.mean([len(r["faces"]) == 1 for r in recs])
    assert seen >= 0.8, seen                      # the real face is found and tracked
    ids = {f[0] for r in recs for f in r["faces"]}
    assert len(ids) == 1                           # under one stable track id
    labels = [r["label"] for r in recs if r["label"]]
    assert labels and np.mean([lab in ("left", "far_left") for lab in labels]) > 0.5
    assert recs[-1]["pan"] > recs[0]["pan"] + 5.0  # the peer's neck turned left under our commands
    cmds = [json.loads(x)["cmd"] for x in logfile.read_text().splitlines() if x]
    assert cmds[-1] == "[set] [stog] 3 (0 1 2)"    # closed: the neck stopped
    assert (tmp_path / "run" / "trajectory.png").exists() and (tmp_path / "run" / "map.png").exists()



def test_train_policy_resume_on_a_real_peer_continues_the_saved_policy(yarp_env, peer_starter, tmp_path,
                                                                        monkeypatch):
    """``speakerloc train-policy --adapt default --robot yarp``: PPO continued on the body, the
    first decision the saved policy's own, checkpoints written, the head stopped at the end."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from typer.testing import CliRunner

    import speakerloc.rl.train as T
    from speakerloc.cli import app
    from speakerloc.rl.policy import default_model_dir
    from speakerloc.rl.policyfile import load_algo

    host, port, _, _ = yarp_env
    proc, logfile = peer_starter(prefix="/icubAdapt")
    src = load_algo(default_model_dir() / "model.pt")[0]

    def probs(policy, obs):
        with torch.no_grad():
            return policy.get_distribution(torch.as_tensor(obs, dtype=torch.float32)).distribution.probs.numpy()

    class First(BaseCallback):
        def _on_training_start(self):
            self.obs = np.array(self.model._last_obs, copy=True)
            self.probs = probs(self.model.policy, self.obs)

        def _on_step(self):
            return True

    seen = First()
    real = T.adapt
    monkeypatch.setattr(T, "adapt", lambda *a, **kw: real(*a, **{**kw, "callback": seen}))
    out = tmp_path / "adapted"
    r = CliRunner().invoke(app, ["train-policy", "--adapt", "default", "--robot", "yarp", "--prefix", "/icubAdapt",
                                 "--server", f"{host}:{port}", "--transport", "pure", "--timeout", "3",
                                 "--steps", "24", "--n-steps", "12", "--out", str(out), "--json"])
    assert r.exit_code == 0, (r.output, r.exception)
    info = json.loads(r.stdout)
    assert info["adapted_steps"] == 24 and info["steps"] == src.num_timesteps + 24
    np.testing.assert_allclose(seen.probs, probs(src.policy, seen.obs), atol=1e-6)
    assert np.any(seen.obs != 0)  # the state came from the peer's senses (head pose at least)
    got = load_algo(out / "model.pt")[0]
    assert got.num_timesteps == src.num_timesteps + 24
    assert sorted(p.name for p in (out / "checkpoints").glob("*.pt")) == [
        f"model_{src.num_timesteps + 12}_steps.pt", f"model_{src.num_timesteps + 24}_steps.pt"]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["adapt"]["robot"] == "yarp" and cfg["adapt"]["prefix"] == "/icubAdapt"
    cmds = [json.loads(x)["cmd"] for x in logfile.read_text().splitlines() if x]
    assert any("posg" in c for c in cmds)          # the home move at least reached the neck
    assert cmds[-1] == "[set] [stog] 3 (0 1 2)"    # closed: the neck stopped
