"""``speakerloc collect --robot yarp`` against a REAL YARP peer (opt-in, loopback only, inside the
private network namespace of tools/yarp/run_isolated.sh; see conftest.py).

The collector first runs on a simulated scene behind a Robot-protocol-only proxy (the branch of
``collect`` a body takes), recording every Observation. A real peer (official yarp bindings,
the replay peer of test_live_yarp.py) then publishes exactly what the simulator sensed — 48 kHz
int16 sound blocks stamped with their end time, one image per camera frame carrying its index,
the head encoders — and ``speakerloc collect --robot yarp`` on that peer, through the
pure-Python client, must write the same self-labelled dataset: readable, at the peer's sample
rate, the same samples and labels, no ground truth (quality null with its reason), the same
head commands on the control board, and a final stop of the neck.
"""

from __future__ import annotations

import json
import subprocess
import warnings

import numpy as np
import pytest
from test_live_yarp import REPLAY_PEER, _write_replay, peer_python, stop_group

from speakerloc.dataset import Dataset
from speakerloc.errors import HeadLimitWarning
from speakerloc.robot.base import ProtocolOnly
from speakerloc.robot.sim import SimRobot
from speakerloc.selfsup import collect as C

pytestmark = pytest.mark.yarp

PROTOCOL = {"read", "move", "step_head", "head", "close", "camera", "limits"}
SR = 48_000          # the peer's rate (the iCub's); the CLI's --sr default is 16 kHz
SECONDS = 10.0       # of robot time collected
SCENE_SEED = 5       # a scene with labels within SECONDS (5 on this seed, none lost at the end)


class RecordingBody(ProtocolOnly):
    """The Robot protocol of a SimRobot only; records Observations and absolute head targets."""

    def __init__(self, robot):
        super().__init__(robot)
        self.observations, self.targets = [], []

    def _target(self, pan, tilt):
        lim = self._robot.limits
        self.targets.append([min(max(tilt, lim.pitch_min_deg), lim.pitch_max_deg),
                             min(max(pan, lim.yaw_min_deg), lim.yaw_max_deg)])

    def read(self, seconds):
        obs = super().read(seconds)
        self.observations.append(obs)
        return obs

    def move(self, pan, tilt):
        self._target(pan, tilt)
        return super().move(pan, tilt)

    def step_head(self, dp, dt):
        h = self._robot.head()
        self._target(h.pan_deg + dp, h.tilt_deg + dt)
        return super().step_head(dp, dt)


@pytest.fixture(scope="module")
def sim_collection(tmp_path_factory):
    """The body branch on the simulator, with the CLI's defaults (config, seed 0, scripted)."""
    scene, pan0, tilt0 = C.collection_scene(SCENE_SEED, C.CollectConfig(sr=SR, scene_s=SECONDS + 4.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeadLimitWarning)  # a start pose at a neck limit
        body = RecordingBody(SimRobot(scene, head="icub", pan_deg=pan0, tilt_deg=tilt0))
    out = tmp_path_factory.mktemp("simcollect") / "d"
    res = C.collect(out, samples=2000, robot=body, config=C.CollectConfig(), policy="scripted", seed=0,
                    seconds=SECONDS)
    return body, out, res


def test_collect_robot_yarp_on_a_real_peer_writes_the_same_dataset(yarp_env, sim_collection, tmp_path,
                                                                   monkeypatch):
    from typer.testing import CliRunner

    import speakerloc.robot.factory as factory
    from speakerloc.cli import app

    host, port, env, conf = yarp_env
    sim, sim_out, sim_res = sim_collection
    assert set(sim.calls) <= PROTOCOL and set(sim.probes) <= {"head_model", "sr", "remaining"}
    assert sim_res["samples"] > 0 and sim_res["sr"] == SR
    faces = _write_replay(tmp_path / "replay.npz", sim.observations)
    (tmp_path / "replay_peer.py").write_text(REPLAY_PEER)
    log = tmp_path / "rpc.jsonl"
    log.write_text("")

    def detector(img):  # the frame's index -> the faces the simulator measured in it
        return faces[int(img[0, 0, 0]) + 256 * int(img[0, 0, 1])]

    real = factory.make_face_detector
    monkeypatch.setattr(factory, "make_face_detector", lambda kind="dlib", **kw: detector if kind == "dlib"
                        else real(kind, **kw))
    proc = subprocess.Popen([str(peer_python()), str(tmp_path / "replay_peer.py"), str(tmp_path / "replay.npz"),
                             "/icubCollect", str(log), "0.3"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    out = tmp_path / "yarp-dataset"
    try:
        lines = []
        while not lines or lines[-1].strip() != "READY":  # YARP logs its ports first
            lines.append(proc.stdout.readline())
            assert lines[-1], "the replay peer exited:\n" + "".join(lines)
        r = CliRunner().invoke(app, ["collect", "--robot", "yarp", "--prefix", "/icubCollect",
                                     "--server", f"{host}:{port}", "--transport", "pure", "--timeout", "5",
                                     "--seconds", str(SECONDS), "--out", str(out), "--json"])
    finally:
        stop_group(proc)
    assert r.exit_code == 0, (r.output, r.exception)
    info = json.loads(r.stdout)
    assert info["error"] is None and not info["interrupted"]
    assert info["robot_seconds"] == pytest.approx(SECONDS, abs=0.21)
    # a readable dataset at the peer's rate, labelled without truth
    ds = Dataset.open(out, "r")
    assert ds.sr == SR == info["sr"] and ds.metadata.head == "icub-yarp:/icubCollect"
    assert ds.metadata.label_source == "self-supervised"
    assert ds.metadata.config["robot"] == "yarp" and ds.metadata.config["stream_sr"] == SR
    q = info["quality"]
    assert q["n_with_truth"] == 0 and q["label_mae_deg"] is None and "ground truth" in q["reason"]
    # the same samples and labels as on the simulator it replays
    a = ds.arrays(fields=("x", "t", "azimuth_deg", "elevation_deg", "pan_deg", "tilt_deg"))
    b = Dataset.open(sim_out, "r").arrays(fields=("x", "t", "azimuth_deg", "elevation_deg", "pan_deg",
                                                  "tilt_deg"))
    assert len(a["t"]) == len(b["t"]) == sim_res["samples"] == info["samples"]
    np.testing.assert_allclose(a["t"], b["t"], atol=1e-6)
    for k in ("azimuth_deg", "elevation_deg", "pan_deg", "tilt_deg"):
        np.testing.assert_allclose(a[k], b[k], atol=1e-6, err_msg=k)
    assert float(np.max(np.abs(a["x"] - b["x"]))) < 2.0 / 32768  # int16 on the wire
    # the control board got the collector's head commands, and a final stop
    got = [json.loads(x) for x in log.read_text().splitlines() if x]
    posg = [g["posg"] for g in got if "posg" in g]
    assert len(posg) == len(sim.targets) > 0
    np.testing.assert_allclose(posg, sim.targets, atol=1e-6)
    assert "stog" in got[-1]["cmd"]


def test_collect_robot_yarp_without_a_robot_fails_cleanly(yarp_env, tmp_path):
    """No ports under the prefix: one clear error, nothing written."""
    from speakerloc.cli import main

    host, port, _, _ = yarp_env
    out = tmp_path / "none"
    code = main(["collect", "--robot", "yarp", "--prefix", "/nobodyHere", "--server", f"{host}:{port}",
                 "--transport", "pure", "--timeout", "1", "--seconds", "2", "--out", str(out), "--quiet"])
    assert code == 2 and not out.exists()

