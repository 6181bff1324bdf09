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


@pytest.fixture(scope="module")
def run():
    """A real talker at +25° world and a silent face at -20°, head still at pan 0, 4 s.

    Seed 0 draws clip lrs2/00016, whose mouth-envelope correlation over 1.6 s windows is clear
    (most windows r > 0.2); on some other clips it is near zero at this window length.
    """
    people = (PersonSpec(25.0, 0.0, 1.4, "turns", True), PersonSpec(-20.0, 0.0, 1.4, "silent", True))
    spec = EpisodeSpec(seed=0, duration_s=4.2, people=people, turns=((0, 0.2, 4.2),), pan0_deg=0.0,
                       rt60_s=0.3, snr_db=15.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = build_scene(spec)
        robot = SimRobot(scene, pan_deg=0.0)
    perc = Perception(robot.sr, head_model=robot.head_model())
    out = [perc.update(robot.read(0.2)) for _ in range(20)]
    return out, robot


def test_location_and_map_follow_the_talker(run):
    ps, _ = run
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
    ps, _ = run
    p = ps[-1]
    # both faces are in view (±35.5°), neither at the centre
    assert {tid for tid, _ in p.faces} == {0, 1}
    assert p.face_grid.shape == (6, 8) and p.face_grid.sum() >= 2
    assert p.centre_face in (0, 1) and not p.centred
    talk = [p.r_corr[0][0] for p in ps if p.t >= 2.0 and p.r_corr.get(0, (0, False))[1]]
    silent = [p.r_corr[1][0] for p in ps if p.t >= 2.0 and p.r_corr.get(1, (0, False))[1]]
    assert len(talk) >= 5
    # a silent face's mouth may not move at all (undefined R_corr); when defined, it is lower
    assert np.mean(talk) > 0.15 and (not silent or np.mean(talk) > np.mean(silent) + 0.1), (talk, silent)


def test_onset_flag_once_per_speech_start(run):
    ps, _ = run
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


def test_bad_inputs(run):
    _, robot = run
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
