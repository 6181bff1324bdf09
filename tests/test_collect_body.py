"""Self-labelling on a body (the branch of ``speakerloc collect --robot yarp``), run on a body that
exposes nothing but the Robot protocol: no ``sr``, no ``remaining``, no ground truth.

The body is a simulated scene behind a proxy, so the test can measure, after the run, how right
the labels the collector wrote without any truth are.
"""

from __future__ import annotations

import warnings
from types import SimpleNamespace

import numpy as np
import pytest

from speakerloc.audio.headmodel import wrap_deg
from speakerloc.dataset import Dataset
from speakerloc.errors import HeadLimitWarning, InputError, RobotError
from speakerloc.robot.base import ProtocolOnly
from speakerloc.robot.sim import SimRobot
from speakerloc.selfsup import collect as C
from speakerloc.selfsup.quality import attach_truth

PROTOCOL = {"read", "move", "step_head", "head", "close", "camera", "limits"}
#: The collection config of the shared test scene (the stored evidence rate is NOT this sr:
#: on a body it is the rate of its sound stream).
SCENE_CFG = C.CollectConfig(scene_s=20.0, n_talkers=(2, 2))
CFG = C.CollectConfig(scene_s=20.0, n_talkers=(2, 2), sr=44_100)


class ProtocolBody(ProtocolOnly):
    """The Robot protocol of a SimRobot and nothing else; records calls and probes.

    ``fail_after``: the read after this many raises ``fail`` (a RobotError or Ctrl-C).
    """

    def __init__(self, robot, *, fail_after: int | None = None, fail=None):
        super().__init__(robot)
        self._fail_after, self._fail = fail_after, fail
        self.reads = 0

    def read(self, seconds):
        if self._fail_after is not None and self.reads >= self._fail_after:
            self.calls.append("read")
            raise self._fail
        self.reads += 1
        return super().read(seconds)


def _sim(seed: int = 13) -> SimRobot:
    scene, pan0, tilt0 = C.collection_scene(seed, SCENE_CFG)  # rendered at 16 kHz
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeadLimitWarning)  # a start pose at a neck limit
        return SimRobot(scene, head="icub", pan_deg=pan0, tilt_deg=tilt0)


@pytest.fixture(scope="module")
def body_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("body") / "d"
    sim = _sim()
    body = ProtocolBody(sim)
    # the body branch, not the teacher, is tested here: the paper's lagged R_corr gate confirms
    # within these 8 s segments; the cca decision needs each face's lag (~3 s of talk) and a
    # confident posterior first, and on this scene labelled none in 19 s of 8 s segments (10
    # chunks end_of_run), 3 in one 19 s segment
    res = C.collect(out, samples=10_000, robot=body, config=CFG, policy="scripted", seed=1,
                    seconds=19.0, segment_s=8.0, sync="lagged")
    return out, sim, body, res


def test_body_branch_labels_from_the_protocol_only(body_run):
    out, sim, body, res = body_run
    assert set(body.calls) <= PROTOCOL, set(body.calls) - PROTOCOL
    assert set(body.probes) <= {"head_model", "sr", "remaining"}, body.probes
    assert body.calls[-1] == "close"                       # the head was stopped at the end
    ds = Dataset.open(out, "r")
    assert len(ds) == res["samples"] == res["labelled"] > 0
    assert ds.sr == 16_000 == sim.sr                       # the stream's rate, not CFG.sr
    assert res["sr"] == 16_000 and ds.metadata.head == "body:ProtocolBody"
    assert ds.metadata.label_source == "self-supervised"
    assert res["segments"] == 3 and not res["interrupted"] and res["error"] is None
    assert res["kept"] == res["labelled"] + sum(res["dropped_by_reason"][k] for k in C.DROPPED_AFTER_KEEP)
    # no truth anywhere: quality null, with its reason, in the result and in the metadata
    q = res["quality"]
    assert q["n_with_truth"] == 0 and q["label_mae_deg"] is None and q["wrong_person_share"] is None
    assert "ground truth" in q["reason"]
    assert ds.metadata.config["quality"] is None and "ground truth" in ds.metadata.config["quality_reason"]
    assert not ds.arrays(fields=("truth",))["truth"]["present"].any()


def test_body_labels_are_right_measured_afterwards(body_run):
    """The truth is read only now, by the test: the blind labels point at the talker."""
    out, sim, body, res = body_run
    a = Dataset.open(out, "r").arrays(fields=("x", "t", "azimuth_deg"))
    ev = [SimpleNamespace(x=x, t=float(t), labelled_id=-1) for x, t in zip(a["x"], a["t"], strict=True)]
    truth = attach_truth(sim, ev, sr=16_000)
    m = np.isfinite(truth["azimuth_deg"])
    assert m.mean() >= 0.8                                  # someone was talking in the chunk
    err = np.abs(wrap_deg(a["azimuth_deg"][m] - truth["azimuth_deg"][m]))
    assert np.median(err) < 5.0, err


def test_body_resume_appends_and_ctrl_c_keeps_committed_segments(body_run, tmp_path):
    out, _, _, first = body_run
    n1 = len(Dataset.open(out, "r"))
    t1 = Dataset.open(out, "r").arrays(fields=("t",))["t"]
    # Ctrl-C during the third segment of this session: two segments committed, the body closed
    body = ProtocolBody(_sim(14), fail_after=int(2 * 6.0 / 0.2) + 3, fail=KeyboardInterrupt())
    r = C.collect(out, samples=10_000, robot=body, resume=True, seconds=19.0, segment_s=6.0)
    assert r["interrupted"] and body.calls[-1] == "close"
    ds = Dataset.open(out, "r")
    assert len(ds) == r["samples"] >= n1 and r["segments"] == first["segments"] + 2
    np.testing.assert_array_equal(ds.arrays(fields=("t",))["t"][:n1], t1)   # old samples untouched
    assert r["onsets"] >= first["onsets"]


def test_body_that_goes_away_ends_the_run_cleanly(tmp_path):
    body = ProtocolBody(_sim(), fail_after=40, fail=RobotError("no sound for 2 s"))
    r = C.collect(tmp_path / "d", samples=10_000, robot=body, config=CFG, seconds=19.0, segment_s=19.0)
    assert r["error"] == "no sound for 2 s" and r["segments"] == 1 and body.calls[-1] == "close"
    assert Dataset.open(tmp_path / "d", "r").sr == 16_000


def test_body_bad_input(tmp_path, body_run):
    out = body_run[0]
    with pytest.raises(InputError, match="seconds"):
        C.collect(tmp_path / "a", samples=5, robot=ProtocolBody(_sim()), seconds=-1.0)
    with pytest.raises(InputError, match="robot 'mars'"):
        C.collect(tmp_path / "b", samples=5, robot="mars")
    with pytest.raises(InputError, match="already exists"):
        C.collect(out, samples=5, robot=ProtocolBody(_sim()))
    with pytest.raises(InputError, match="head"):        # a body dataset is not continued by another
        C.collect(out, samples=5, robot="yarp", resume=True)
    with pytest.raises(InputError, match="no meta.json"):
        C.collect(tmp_path / "c", samples=5, robot="yarp", resume=True)
    with pytest.raises(InputError, match="seconds"):
        C.collect(tmp_path / "e", samples=5, robot="yarp", seconds=0.0)
    assert not (tmp_path / "a").exists() and not (tmp_path / "e").exists()


def test_cli_collect_yarp_option_errors():
    from speakerloc.cli import main

    assert main(["collect", "--out", "/tmp/never_x", "--robot", "mars"]) == 2
    assert main(["collect", "--out", "/tmp/never_x", "--robot", "yarp", "--server", "nohost"]) == 2
    assert main(["collect", "--out", "/tmp/never_x", "--robot", "yarp", "--faces", "x"]) == 2


class WatchdogBody(ProtocolBody):
    """A neck that stops 0.4 s after its last command (YarpRobot's watchdog does after 1 s)."""

    def __init__(self, robot):
        super().__init__(robot)
        self._last_cmd_t = None
        self.watchdog_stops = 0

    def read(self, seconds):
        h = self._robot.head()
        if self._last_cmd_t is not None and h.t - self._last_cmd_t >= 0.4:
            self._robot.move(h.pan_deg, h.tilt_deg)  # the watchdog: stop where it is
            self._last_cmd_t = None
            self.watchdog_stops += 1
        return super().read(seconds)

    def move(self, pan, tilt):
        self._last_cmd_t = self._robot.head().t
        return super().move(pan, tilt)

    def step_head(self, dp, dt):
        self._last_cmd_t = self._robot.head().t
        return super().step_head(dp, dt)


def test_a_glance_stopped_by_a_watchdog_does_not_stall_the_collector():
    """Glances are long moves with no command meanwhile: a real neck's watchdog stops them
    short. The collector re-sends them, then gives up; it keeps hearing onsets either way."""
    sim = _sim(13)
    body = WatchdogBody(sim)
    ctl, ecfg = C.make_collection_controller("scripted")
    res = C.collect_scene(body, ctl, config=SCENE_CFG, env_config=ecfg, rng=0, max_seconds=19.8)
    assert body.watchdog_stops >= 2                        # the watchdog did cut glances short
    assert res.onsets >= 3 and len(res.labelled) > 0, (res.onsets, res.dropped)
