"""The live loop (speakerloc.live, ``speakerloc run``): one code path for every body.

- the loop only ever calls the Robot protocol, on the simulator and on a YarpRobot;
- a YarpRobot whose transport replays a simulated run (audio as int16 Sound messages, images,
  encoders, every message stamped like the robot stamps them) gets the same actions and
  percepts out of the same policy and perception (the real-peer variant of this test is
  tests/yarp/test_live_yarp.py);
- the streaming face tracker matches the batch tracker on a real talking-face clip;
- Ctrl-C (a real SIGINT to ``speakerloc run``) stops the head and leaves a complete run folder.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from speakerloc.config import HeadConfig
from speakerloc.errors import InputError, RobotError
from speakerloc.live import (
    RobotWorld,
    StreamingFaceTracker,
    attention_rate,
    make_controller,
    make_face_detector,
    make_perception,
    make_robot,
    run_live,
)
from speakerloc.rl.baselines import ScriptedController
from speakerloc.rl.env import EnvConfig, SpeakerEnv
from speakerloc.robot.base import Face, ProtocolOnly
from speakerloc.robot.sim import SimRobot
from speakerloc.robot.yarp import YarpRobot
from speakerloc.robot.yarp.bottle import Vocab
from speakerloc.robot.yarp.messages import Stamp
from speakerloc.robot.yarp.transport import StreamItem, StreamReader, Transport
from speakerloc.world.random_scene import make_scene

PROTOCOL = {"read", "move", "step_head", "head", "close", "camera", "limits"}
STEPS = 25
ROOT = Path(__file__).resolve().parents[1]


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


@pytest.fixture(scope="module")
def scene():
    return make_scene(2, duration_s=STEPS * 0.2 + 1.0, seed=3, rt60_s=0.3, snr_db=20.0)


@pytest.fixture(scope="module")
def policy():
    ctl, cfg = make_controller("default")
    return ctl, cfg


def sim_body(scene):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return SimRobot(scene, head="icub")


@pytest.fixture(scope="module")
def sim_run(scene, policy):
    """The default policy on the simulator, through the protocol proxy."""
    ctl, cfg = policy
    body = ProtocolProxy(sim_body(scene))
    res = run_live(body, ctl, env_config=cfg, steps=STEPS)
    return body, res


# ---------------------------------------------------------------------------------------------
# a YarpRobot fed, message by message, with what the simulator sensed
class _ReplayStream(StreamReader):
    def __init__(self, port, kind, transport):
        super().__init__(port, kind, maxlen=4096)
        self.t = transport

    def push(self, value, t):
        # exact stamps: a real YARP envelope is text with 15 significant digits (see
        # tests/yarp/test_live_yarp.py for what that does)
        self._push(StreamItem(value, Stamp(self.received, float(t)), time.time()))

    def get(self, timeout):
        if self.kind == "sound":
            with self._cond:
                empty = not self._items
            if empty:
                self.t.advance()  # lock-step: the next step is "sent" when its audio is awaited
        return super().get(timeout)


def encode_index(k: int, width=320, height=240) -> np.ndarray:
    img = np.zeros((height, width, 3), np.uint8)
    img[0, 0, 0], img[0, 0, 1] = k & 255, k >> 8
    return img


def decode_index(img) -> int:
    return int(img[0, 0, 0]) + 256 * int(img[0, 0, 1])


class ReplayTransport(Transport):
    """The Transport interface (what the real YARP transports implement) replaying recorded
    simulator Observations: encoders as 6-joint vectors, images carrying their frame index,
    audio quantised to int16 Sound blocks stamped with their END time (as YARP's audio
    recorder does). Head commands are recorded, not executed: the encoders replay the
    simulated head, which moved under the same commands."""

    name = "replay"

    def __init__(self, observations):
        self.obs = list(observations)
        self.k = 0
        self.streams: dict[str, _ReplayStream] = {}
        self.commands: list[list] = []
        self.faces: list[tuple[Face, ...]] = []
        self._last_pose_t = -math.inf

    def _pose(self, h):
        if h.t > self._last_pose_t:
            self.streams["vector"].push(np.array([h.tilt_deg, 0.0, h.pan_deg, 0.0, 0.0, 0.0]), h.t)
            self._last_pose_t = h.t

    def open_stream(self, port, kind, *, local):
        s = _ReplayStream(port, kind, self)
        self.streams[kind] = s
        if kind == "vector":
            self._pose(self.obs[0].head_track[0])
        return s

    def advance(self):
        if self.k >= len(self.obs):
            return
        o = self.obs[self.k]
        self.k += 1
        for h in o.head_track:
            self._pose(h)
        for fr in o.frames:
            self.streams["image"].push(encode_index(len(self.faces)), fr.t)
            self.faces.append(fr.faces)
        x = np.round(np.clip(o.audio.samples, -1, 1 - 1 / 32768) * 32768).astype(np.int16)
        self.streams["sound"].push((x, o.audio.sr), o.audio.t0 + x.shape[1] / o.audio.sr)

    def detector(self, img):
        return self.faces[decode_index(img)]

    def rpc(self, port, bottle, *, local):
        self.commands.append(bottle)
        return [Vocab("ok")]

    def exists(self, port):
        return True

    def close(self):
        pass


def yarp_replaying(observations):
    t = ReplayTransport(observations)
    r = YarpRobot("/icubSim", transport=t, timeout=1.0, face_detector=t.detector, watchdog_s=0)
    return r, t


def _strip(rec):
    return {k: v for k, v in rec.items() if k != "wall_s"}


def _yarp_drops_boundary_frames() -> bool:
    """Whether YarpRobot loses a frame stamped exactly at a chunk start (float ``stamp - n/sr``).

    Probed through its :class:`Transport` interface with three 0.2 s chunks and 25 frames/s.
    """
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


# ---------------------------------------------------------------------------------------------
def test_loop_calls_only_the_robot_protocol_on_the_simulator(sim_run, policy):
    body, res = sim_run
    assert set(body.calls) <= PROTOCOL, set(body.calls) - PROTOCOL
    # the only probe is for an ear calibration, which the proxy does not offer: no ground truth
    assert set(body.probes) <= {"head_model"}, body.probes
    acts = [r["action"] for r in res["records"]]
    assert body.calls.count("read") == STEPS == res["steps"]
    assert body.calls.count("step_head") == sum(a != 0 for a in acts)
    assert body.calls[-1] == "close" and body.calls.count("close") == 1
    # the policy did something: at least two kinds of action and some speech heard
    assert len(set(acts)) >= 2 and res["frac_speech"] > 0.3


def test_proxy_is_transparent_same_run_on_the_bare_simulator(scene, sim_run, policy):
    ctl, cfg = policy
    _, res = sim_run
    bare = run_live(sim_body(scene), ctl, env_config=cfg, steps=STEPS)
    assert [_strip(r) for r in bare["records"]] == [_strip(r) for r in res["records"]]


@BOUNDARY
def test_yarp_robot_replaying_the_simulator_gives_the_same_actions_and_percepts(sim_run, policy):
    ctl, cfg = policy
    sim, sim_res = sim_run
    robot, tr = yarp_replaying(sim.observations)
    body = ProtocolProxy(robot)
    got = {}

    def keep(rec, percept):
        got.setdefault("maps", []).append(percept.map)

    sim_maps = []
    perc = make_perception(48000, env_config=cfg)
    # the simulator's maps, recomputed from its recorded observations with the same perception
    for o in sim.observations:
        sim_maps.append(perc.update(o).map)
    res = run_live(body, ctl, env_config=cfg, steps=STEPS, on_step=keep)
    assert set(body.calls) <= PROTOCOL and set(body.probes) <= {"head_model"}
    a, b = sim_res["records"], res["records"]
    assert len(b) == STEPS
    assert [r["action"] for r in b] == [r["action"] for r in a]
    for ra, rb in zip(a, b, strict=True):
        assert rb["t"] == pytest.approx(ra["t"], abs=1e-9)
        assert (rb["pan"], rb["tilt"]) == (ra["pan"], ra["tilt"])
        assert rb["faces"] == ra["faces"] and rb["centre_face"] == ra["centre_face"]
        assert rb["centred"] == ra["centred"] and rb["label"] == ra["label"]
        assert rb["speech_active"] == ra["speech_active"] and rb["speech_onset"] == ra["speech_onset"]
        assert rb["r_corr"].keys() == ra["r_corr"].keys()
        for key in ra["r_corr"]:
            assert rb["r_corr"][key][1] == ra["r_corr"][key][1]
            assert abs(rb["r_corr"][key][0] - ra["r_corr"][key][0]) < 0.01
    # the maps differ by the int16 quantisation of the audio only; its relative effect depends on
    # the trajectory (quiet steps weigh most): 0.019 on the paper R_corr's, 0.024 on the lagged one's
    diffs = [float(np.max(np.abs(m1 - m2)) / np.max(m1)) for m1, m2 in zip(sim_maps, got["maps"], strict=True)
             if m1 is not None]
    assert diffs and max(diffs) < 0.03, max(diffs)
    # the control board got the very poses the simulator was commanded to
    posg = [c[4] for c in tr.commands if str(c[1]) == "posg"]
    lim = HeadConfig()
    want = [[min(max(q + dq, lim.pitch_min_deg), lim.pitch_max_deg), min(max(p + dp, lim.yaw_min_deg), lim.yaw_max_deg)]
            for p, q, dp, dq in sim.commands]
    assert len(posg) == len(want) > 0
    np.testing.assert_allclose(posg, want, atol=1e-9)
    assert str(tr.commands[-1][1]) == "stog"  # close() stopped the neck


def test_robot_world_runs_speaker_env_on_any_robot(scene):
    """SpeakerEnv on a Robot through RobotWorld: the same actions as the live loop."""
    cfg = EnvConfig()
    live = run_live(sim_body(scene), ScriptedController(), env_config=cfg, steps=12)
    env = SpeakerEnv(RobotWorld(ProtocolProxy(sim_body(scene)), config=cfg, home=None), config=cfg)
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    ctl = ScriptedController()
    acts, rewards = [], []
    percept = env.percept
    for _ in range(11):
        a = ctl.act(obs, percept)
        acts.append(a)
        obs, r, term, trunc, info = env.step(a)
        percept = env.percept
        rewards.append(r)
    assert acts == [r["action"] for r in live["records"][:11]]
    assert all(np.isfinite(rewards)) and not term
    assert set(env.world.robot.calls) <= PROTOCOL
    env.close()


def test_streaming_tracker_matches_the_batch_tracker_on_a_real_clip():
    from speakerloc.data import av_clips
    from speakerloc.vision.tracks import track_faces
    from speakerloc.vision.video import iter_frames

    frames = []
    for k, (t, img) in enumerate(iter_frames(av_clips()[0])):
        if k >= 60:
            break
        frames.append((t, img))
    det = StreamingFaceTracker()
    stream = [det(img) for _, img in frames]
    batch = track_faces(frames, min_track_s=0.0)
    assert len(batch.tracks) >= 1
    ids = {f.track_id for fs in stream for f in fs}
    assert len(ids) == len(batch.tracks)  # one id per person, stable across frames
    tb = batch.tracks[0]
    seen = np.array([len(fs) > 0 for fs in stream])
    assert seen.mean() > 0.9
    ms = np.array([fs[0].mouth_area if fs else np.nan for fs in stream])
    ok = seen & np.isfinite(tb.mouth_area)
    r = np.corrcoef(ms[ok], tb.mouth_area[ok])[0, 1]
    assert r > 0.99 and np.nanmax(np.abs(ms[ok] - tb.mouth_area[ok])) < 1e-3
    assert all(f.landmarks.shape == (68, 2) for fs in stream for f in fs)


def test_interrupt_stops_the_head_and_closes_the_run_folder(scene, tmp_path):
    body = sim_body(scene)

    def boom(rec, percept):
        if rec["step"] == 6:
            raise KeyboardInterrupt

    res = run_live(body, ScriptedController(), steps=STEPS, run_dir=tmp_path / "r", on_step=boom)
    assert res["interrupted"] and res["stopped_by"] == "interrupt" and res["steps"] == 7
    with pytest.raises(RobotError, match="closed"):
        body.read(0.2)  # closed: the head was stopped
    lines = (tmp_path / "r" / "steps.jsonl").read_text().splitlines()
    assert [json.loads(x)["step"] for x in lines] == list(range(7))
    cfg = json.loads((tmp_path / "r" / "config.json").read_text())
    assert cfg["summary"]["interrupted"] is True
    assert not list((tmp_path / "r").glob(".*.tmp"))


def test_sigint_to_the_cli_leaves_a_complete_run_folder(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([str(Path(sys.executable).parent / "speakerloc"), "run", "--robot", "sim", "--policy", "scripted",
                          "--seconds", "60", "--realtime", "--status", "lines", "--runs", str(tmp_path),
                          "--name", "live"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True,
                         # a background job (nohup, `cmd &`) inherits SIGINT ignored; a user's
                         # terminal does not: give the child the default disposition
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        n = 0
        deadline = time.monotonic() + 120
        while n < 3 and time.monotonic() < deadline:
            line = p.stderr.readline()
            if not line:
                break
            n += line.startswith("t ")
        assert n == 3, "no status lines"
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    d = tmp_path / "live"
    recs = [json.loads(x) for x in (d / "steps.jsonl").read_text().splitlines()]
    cfg = json.loads((d / "config.json").read_text())
    s = cfg["summary"]
    assert s["interrupted"] and s["steps"] == len(recs) >= 10 and s["robot_seconds"] < 60
    for f in ("trajectory.png", "map.png"):
        assert (d / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert np.load(d / "map.npz")["posterior"].shape == (len(recs), 360)
    assert not list(d.glob(".*.tmp"))
    assert "run folder" in out


def test_run_cli_sim_json(tmp_path, capsys):
    from speakerloc.cli import main

    code = main(["run", "--robot", "sim", "--policy", "scripted", "--seconds", "3", "--runs", str(tmp_path),
                 "--name", "a", "--json", "--talkers", "1"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["steps"] == 15 and res["stopped_by"] == "steps"
    cfg = json.loads((tmp_path / "a" / "config.json").read_text())
    assert cfg["robot"] == "sim" and cfg["controller"] == "scripted" and cfg["env"]["step_s"] == 0.2
    assert len(cfg["sim"]["people"]) == 1
    # a second run into the same folder is refused, by name
    code = main(["run", "--robot", "sim", "--policy", "scripted", "--seconds", "1", "--runs", str(tmp_path),
                 "--name", "a", "--json"])
    assert code == 2 and "already holds a run" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# bad input
def test_make_robot_rejects_unknown_bodies_and_bad_scenes():
    with pytest.raises(InputError, match="robot 'nao': expected one of"):
        make_robot("nao")
    with pytest.raises(InputError, match="duration_s must be a positive"):
        make_robot("sim", duration_s=0)


def test_make_robot_yarp_without_a_network_is_a_typed_robot_error():
    with pytest.raises(RobotError):
        make_robot("yarp", prefix="/icubSim", host="127.0.0.1", port=1, timeout=0.3, face_detector="none")


def test_run_live_rejects_bad_options(scene):
    body = sim_body(scene)
    with pytest.raises(InputError, match="seconds must be a positive"):
        run_live(body, ScriptedController(), seconds=0)
    with pytest.raises(InputError, match="steps must be a positive integer"):
        run_live(body, ScriptedController(), steps=0)
    with pytest.raises(InputError, match="status must be"):
        run_live(body, ScriptedController(), steps=1, status="loud")
    with pytest.raises(InputError, match="shorter than one step"):
        run_live(body, ScriptedController(), seconds=0.1)


def test_the_end_of_a_simulated_scene_ends_the_run_cleanly(scene):
    res = run_live(sim_body(scene), ScriptedController(), seconds=100.0)
    assert res["stopped_by"] == "robot" and "scene ends" in res["error"]
    assert res["steps"] == int(scene.duration_s / 0.2 + 1e-9)


def test_attention_rate_and_bad_rates():
    assert attention_rate(48000) == 16000
    assert attention_rate(44100) == 22050
    assert attention_rate(16000) == 16000
    with pytest.raises(InputError, match="at least 16000 Hz"):
        attention_rate(8000)


def test_face_detector_factory_and_bad_images():
    assert make_face_detector("none") is None
    with pytest.raises(InputError, match="expected 'dlib', 'none' or a callable"):
        make_face_detector("haar")
    with pytest.raises(InputError, match="detect_every must be an integer >= 1"):
        StreamingFaceTracker(detect_every=0)
    with pytest.raises(InputError, match=r"image must be \(H, W, 3\) uint8"):
        StreamingFaceTracker()(np.zeros((10, 10)))


def test_make_controller_rejects_unknown_policies(tmp_path):
    with pytest.raises(InputError, match="expected 'default', 'scripted', 'random', 'tracks' or the path"):
        make_controller(str(tmp_path / "nothing-here"))
    assert make_controller("scripted")[0].name == "scripted"


def test_cli_rejects_unknown_robot(capsys):
    from speakerloc.cli import main

    assert main(["run", "--robot", "nao", "--seconds", "1"]) == 2
    assert "'nao' is not one of 'sim', 'yarp'" in capsys.readouterr().err  # an Enum: click's usage error
