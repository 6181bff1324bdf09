"""Perception: one robot Observation in, the paper's state and signals out (real rendered scenes)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from speakerloc.audio.streaming import StreamDecimator
from speakerloc.config import CameraConfig
from speakerloc.errors import InputError
from speakerloc.perception import (
    Percept,
    Perception,
    front_if_ambiguous,
    nearest_centre_face,
)
from speakerloc.rl.scenario import EpisodeSpec, PersonSpec, build_scene
from speakerloc.robot.sim import SimRobot


@pytest.fixture(scope="module", params=["lagged", "cca"])
def run(request):
    """A real talker at +25° world and a silent face at -20°, head still at pan 0, 4 s, perceived
    with each who-is-talking measure.

    Seed 0 draws clip lrs2/00024 for the talker, whose audio runs ~0.28 s behind its video (its
    own lag, measured on the clip alone) and whose mouth-envelope correlation is among the
    weakest of the shared clips (r 0.32 over 2 s windows at that lag).
    """
    people = (PersonSpec(25.0, 0.0, 1.4, "turns", True), PersonSpec(-20.0, 0.0, 1.4, "silent", True))
    spec = EpisodeSpec(seed=0, duration_s=4.2, people=people, turns=((0, 0.2, 4.2),), pan0_deg=0.0,
                       rt60_s=0.3, snr_db=15.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = build_scene(spec)
        robot = SimRobot(scene, pan_deg=0.0)
    perc = Perception(robot.sr, head_model=robot.head_model(), sync=request.param)
    out, lags = [], []
    for _ in range(20):
        out.append(perc.update(robot.read(0.2)))
        lags.append(perc.lags.get(0))
    return out, robot, lags, scene


def test_location_and_map_follow_the_talker(run):
    ps = run[0]
    late = [p for p in ps if p.t >= 1.2]
    assert all(isinstance(p, Percept) and p.map.shape == (360,) for p in late)
    assert all(abs(p.map.sum() - 1.0) < 1e-6 for p in late)
    heard = [p for p in late if p.speech_active]
    assert len(heard) >= 0.6 * len(late)
    # +25° ego is "left" (boundaries at ±15° and ±45°)
    labels = [p.label for p in heard]
    assert labels.count("left") >= 0.7 * len(labels), labels
    err = [abs(p.azimuth_world - 25.0) for p in heard]
    assert np.median(err) < 12.0, err


def test_face_grid_centre_and_r_corr(run):
    ps = run[0]
    p = ps[-1]
    # both faces are in view (±35.5°), neither at the centre
    assert {tid for tid, _ in p.faces} == {0, 1}
    assert p.face_grid.shape == (6, 8) and p.face_grid.sum() >= 2
    assert p.centre_face in (0, 1) and not p.centred
    t_from = 2.0
    if ps[-1].speaker is not None:
        # "cca" reads r at a lag estimated on earlier windows only (its p stays calibrated): r
        # means something once the talker's lag is found, the clip's own lag (the paper's lag
        # search over the whole clip, alone), which must happen within 3 s of talk
        from speakerloc.sync.evaluate import clip_lag, load_clip

        talker = next(pp for pp in run[3].people if pp.name.endswith("#0"))
        own = clip_lag(load_clip(talker.talker.source), max_lag_s=0.6)
        found = [p.t for p, lag in zip(ps, run[2], strict=True) if lag is not None and abs(lag - own) <= 0.05]
        assert found and found[0] <= 3.0 and all(abs(lag - own) <= 0.05 for lag in run[2][-5:]), (own, run[2])
        t_from = found[0]
        # and the decision ranks the talker above the silent face
        assert ps[-1].speaker.posterior[0] > ps[-1].speaker.posterior[1] + 0.2, ps[-1].speaker
    talk = [p.r_corr[0][0] for p in ps if p.t >= t_from and p.r_corr.get(0, (0, False))[1]]
    silent = [p.r_corr[1][0] for p in ps if p.t >= t_from and p.r_corr.get(1, (0, False))[1]]
    assert len(talk) >= 5
    # a silent face's mouth may not move at all (undefined R_corr); when defined, it is lower
    assert np.mean(talk) > 0.15 and (not silent or np.mean(talk) > np.mean(silent) + 0.1), (talk, silent)


def test_onset_flag_once_per_speech_start(run):
    ps = run[0]
    onsets = [p.t for p in ps if p.speech_onset]
    assert 1 <= len(onsets) <= 3 and onsets[0] <= 1.2


def test_front_mirror_when_ambiguous():
    post = np.full(360, 1e-4)
    # symmetric front (world 10°) and back (world 170°) images, head at pan 0
    post[190] = post[350] = 0.5
    w, e = front_if_ambiguous(post / post.sum(), 170.0, 170.0, 0.0)
    assert w == pytest.approx(10.0) and e == pytest.approx(10.0)
    # a clear back peak (the head turned and told them apart) stays
    post2 = np.full(360, 1e-4)
    post2[350] = 1.0
    post2[190] = 0.05
    w, e = front_if_ambiguous(post2 / post2.sum(), 170.0, 170.0, 0.0)
    assert w == pytest.approx(170.0)


def test_nearest_centre_face():
    cam = CameraConfig()
    faces = [(3, (10.0, 10.0, 30.0, 40.0)), (7, (145.0, 100.0, 30.0, 40.0))]
    assert nearest_centre_face(faces, cam) == (7, True)
    assert nearest_centre_face(faces[:1], cam) == (3, False)
    assert nearest_centre_face([], cam) == (None, False)


def test_decimator_streams_like_batch(rng):
    y = rng.standard_normal((2, 9600 * 3))
    whole = StreamDecimator(3)(y)
    d = StreamDecimator(3)
    parts = np.concatenate([d(y[:, :7001]), d(y[:, 7001:15000]), d(y[:, 15000:])], axis=1)
    assert parts.shape == whole.shape and np.allclose(parts, whole)


def test_bad_inputs():
    with pytest.raises(InputError, match="expected a speakerloc.robot.Observation"):
        Perception(48_000).update("audio")
    with pytest.raises(InputError, match="sr must be a positive integer"):
        Perception(0)
    with pytest.raises(InputError, match="window_s must be in"):
        Perception(48_000, window_s=0.1)
    with pytest.raises(InputError, match="the attention needs at least 16000 Hz"):
        Perception(8_000)
    with pytest.raises(InputError, match="must be a speakerloc.config.AttentionConfig"):
        Perception(48_000, attention={"sr": 16_000})
    from speakerloc.robot.base import AudioChunk, HeadPose, Observation

    obs = Observation(audio=AudioChunk(np.zeros((2, 3200)), 16_000, 0.0), frames=(), head=HeadPose(0.0, 0.0))
    with pytest.raises(InputError, match="audio at 16000 Hz but this Perception runs at 48000 Hz"):
        Perception(48_000).update(obs)
    mono = Observation(audio=AudioChunk(np.zeros((1, 9600)), 48_000, 0.0), frames=(), head=HeadPose(0.0, 0.0))
    with pytest.raises(InputError):
        Perception(48_000).update(mono)
