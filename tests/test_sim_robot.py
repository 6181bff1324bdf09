"""SimRobot: the Robot interface over the world; ground truth kept apart; fast mode; errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from speakerloc.audio.doa import GccPhat
from speakerloc.errors import InputError, RobotError
from speakerloc.robot.base import Observation, Robot
from speakerloc.robot.sim import GroundTruth, SimRobot
from speakerloc.world.head import HeadLimitWarning
from speakerloc.world.random_scene import make_scene
from speakerloc.world.voices import LEVEL_RMS, available_clips

GRID = [p for p in available_clips() if p.parent.name == "grid"]


@pytest.fixture(scope="module")
def scene2():
    return make_scene(2, duration_s=8.0, seed=3, clips=GRID[2:4], azimuths_deg=[25.0, -30.0],
                      distances_m=[1.4, 1.6], elevations_deg=[0.0, 0.0], snr_db=25.0)


class TruthSpy:
    """Stands in for GroundTruth and records every access."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []

    def __getattr__(self, name):
        self.calls.append(name)
        return getattr(self.inner, name)


def test_simrobot_is_a_robot(scene2):
    sim = SimRobot(scene2)
    assert isinstance(sim, Robot)
    assert {f.name for f in dataclasses.fields(Observation)} == {"audio", "frames", "head", "head_track", "camera"}


def test_reads_are_contiguous_and_timestamped(scene2):
    sim = SimRobot(scene2)
    t_next = 0.0
    for seconds in (0.1, 0.25, 0.333, 0.5):
        obs = sim.read(seconds)
        a = obs.audio
        assert a.sr == 48_000 and a.samples.shape == (2, round(seconds * 48_000))
        assert a.t0 == pytest.approx(t_next, abs=1 / 48_000)
        assert np.all(np.abs(a.samples) <= 1.0) and np.all(np.isfinite(a.samples))
        ft = np.array([f.t for f in obs.frames])
        assert np.all((ft >= a.t0) & (ft < a.t0 + a.duration))
        assert np.allclose(np.round(ft * 25), ft * 25)  # on the 25 fps clock
        assert obs.head_track[0].t == pytest.approx(a.t0) and obs.head.t == pytest.approx(a.t0 + a.duration)
        t_next = a.t0 + a.duration
    assert sim.t == pytest.approx(t_next)


def test_audio_localises_the_speaker_the_truth_names(scene2):
    sim = SimRobot(scene2)
    gt = sim.ground_truth
    loc = GccPhat(sim.head_model())
    hits = 0
    tested = 0
    while sim.remaining >= 0.5:
        obs = sim.read(0.5)
        mid = obs.audio.t0 + 0.25
        st = gt.at(mid)
        spk = gt.speaking(obs.audio.times)
        sp = np.flatnonzero(spk.all(axis=0))
        level = gt.voice_level(obs.audio.t0, obs.audio.t0 + obs.audio.duration)
        if len(sp) != 1 or spk.any(axis=0).sum() != 1 or level[sp[0]] < 0.3 * LEVEL_RMS:
            continue  # pauses between turns, overlaps, silences between words
        tested += 1
        est = loc.locate(obs.audio.samples, obs.audio.sr, pan_deg=obs.head.pan_deg)
        hits += abs(est.azimuth_ego_deg - st.people[sp[0]].azimuth_ego) < 5.0
    assert tested >= 4 and hits / tested >= 0.9


def test_head_commands_limits_and_speed(scene2):
    sim = SimRobot(scene2, render_audio=False)
    with pytest.warns(HeadLimitWarning):
        sim.move(80.0, 0.0)
    obs = sim.read(1.0)
    assert obs.head.pan_deg == pytest.approx(30.0, abs=1e-6)  # 30 deg/s
    obs = sim.read(1.0)
    assert obs.head.pan_deg == pytest.approx(45.0)  # clamped at the limit
    pans = np.array([h.pan_deg for h in obs.head_track])
    assert pans.max() <= 45.0
    sim.step_head(-10.0, 5.0)
    sim.read(1.0)
    assert (sim.head().pan_deg, sim.head().tilt_deg) == pytest.approx((35.0, 5.0))
    with pytest.warns(HeadLimitWarning):
        sim.step_head(0.0, 30.0)


def test_truth_ego_follows_the_head_and_faces_move_in_the_image(scene2):
    sim = SimRobot(scene2, render_audio=False)
    o1 = sim.read(0.2)
    x1 = {f.track_id: f.box[0] for f in o1.frames[-1].faces}
    sim.move(20.0, 0.0)
    sim.read(1.0)
    o2 = sim.read(0.2)
    x2 = {f.track_id: f.box[0] for f in o2.frames[-1].faces}
    st = sim.truth()
    for p, ps in zip(scene2.people, st.people, strict=True):
        assert ps.azimuth_ego == pytest.approx(p.azimuth_deg - 20.0, abs=1e-6)
    # turning left moves every face to the right of the image
    for k in set(x1) & set(x2):
        assert x2[k] > x1[k]


def test_fast_mode_gives_silence_of_the_right_length_and_the_same_camera(scene2):
    fast, full = SimRobot(scene2, render_audio=False), SimRobot(scene2)
    for sim in (fast, full):
        sim.move(15.0, -5.0)
    a, b = fast.read(0.6), full.read(0.6)
    assert a.audio.samples.shape == b.audio.samples.shape and a.audio.t0 == b.audio.t0
    assert not a.audio.samples.any() and b.audio.samples.any()
    assert a.head == b.head and [f.t for f in a.frames] == [f.t for f in b.frames]
    for fa, fb in zip(a.frames, b.frames, strict=True):
        assert [(x.track_id, x.box) for x in fa.faces] == [(x.track_id, x.box) for x in fb.faces]
        for xa, xb in zip(fa.faces, fb.faces, strict=True):
            assert np.array_equal(xa.mouth_area, xb.mouth_area, equal_nan=True)
            assert np.array_equal(xa.landmarks, xb.landmarks, equal_nan=True)
    assert fast.renderer is None


def test_a_policy_loop_never_touches_ground_truth(scene2):
    sim = SimRobot(scene2, render_audio=False)
    spy = TruthSpy(sim.ground_truth)
    sim._truth = spy  # everything that reads truth goes through this object

    def policy(obs):  # uses only the Observation
        faces = obs.frames[-1].faces if obs.frames else ()
        if not faces:
            return (5.0, 0.0)
        x, _, w, _ = faces[0].box
        return ((160 - (x + w / 2)) / 20.0, 0.0)

    for _ in range(20):
        sim.step_head(*policy(sim.read(0.2)))
    assert spy.calls == []
    sim.truth()  # and the evaluation path does go through it
    assert spy.calls == ["at"]
    assert isinstance(spy.inner, GroundTruth)


def test_ground_truth_turns_and_people(scene2):
    gt = SimRobot(scene2, render_audio=False).ground_truth
    turns = gt.turns()
    assert turns and all(0 <= d["start"] < d["end"] <= 8.0 for d in turns)
    for d in turns:
        mid = (d["start"] + d["end"]) / 2
        assert gt.at(mid).people[d["person"]].speaking
    people = gt.people()
    assert [p["azimuth_world"] for p in people] == [25.0, -30.0]


def test_errors_are_typed(scene2):
    sim = SimRobot(scene2, render_audio=False)
    for bad in (0, -1.0, float("nan"), "1s"):
        with pytest.raises(InputError, match="seconds"):
            sim.read(bad)
    with pytest.raises(InputError, match="shorter than one sample"):
        sim.read(1e-6)
    sim.read(7.5)
    with pytest.raises(RobotError, match="scene ends at 8.00 s"):
        sim.read(1.0)
    with pytest.raises(InputError, match="pan_deg"):
        sim.move(float("nan"), 0.0)
    sim.close()
    with pytest.raises(RobotError, match="closed"):
        sim.read(0.1)
    with pytest.raises(RobotError, match="closed"):
        sim.move(0.0, 0.0)
    with pytest.raises(InputError, match="Scene"):
        SimRobot("a room")


def test_attention_on_a_turning_head_keeps_the_talker_in_world_coordinates():
    from speakerloc.audio import attention as att
    from speakerloc.data import data_path
    from speakerloc.world.scene import Person, Room, Scene
    from speakerloc.world.voices import load_voice

    v = load_voice(data_path("speech", "sisec2011_dev1_female4_src_1.wav"))
    sc = Scene(Room((6.0, 5.0, 3.0), 0.0), (2.4, 2.5, 1.2), (Person("v", 20.0, 0.0, 1.5, v, False, "continuous"),),
               (), 4.0)
    sim = SimRobot(sc)
    sim.read(0.5)
    sim.move(30.0, 0.0)  # 1 s of motion at 30 deg/s
    obs = sim.read(2.0)
    y, sr = obs.audio.samples, obs.audio.sr
    hm = sim.head_model()
    probe = att.attend(y[:, : sr // 2], sr, head_model=hm)
    n_frames = y.shape[1] // probe.frame_length
    centres = obs.audio.t0 + (np.arange(n_frames) + 0.5) * probe.frame_length / sr
    track_t = np.array([h.t for h in obs.head_track])
    pan = np.interp(centres, track_t, [h.pan_deg for h in obs.head_track])
    res = att.attend(y, sr, pan_deg=pan, head_model=hm)
    assert pan[0] < 5.0 and pan[-1] == pytest.approx(30.0)
    late = res.t > res.t[0] + 1.2  # after the head stopped and the map settled on the source
    assert late.sum() >= 5
    assert np.median(np.abs(res.azimuth_world[late] - 20.0)) < 5.0
    assert np.median(np.abs(res.azimuth_ego[late] - (20.0 - pan[late]))) < 5.0
