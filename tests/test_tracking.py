"""Tracking talkers in the room's frame: Kalman + gating + GNN, on real speech through a measured head."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from speakerloc.audio.headmodel import MeasuredHead
from speakerloc.audio.hrir import load_sofa
from speakerloc.audio.io import load_audio
from speakerloc.data import data_path, noise_files, speech_files
from speakerloc.errors import InputError
from speakerloc.tracking import TalkerTracker, identity_switches, ospa
from speakerloc.tracking.scenes import Scene, Talker, render_scene, score_tracking, track_scene

SR = 16_000


@pytest.fixture(scope="module")
def kemar16():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_sofa(data_path("hrtf", "MIT_KEMAR_normal_pinna.sofa")).resampled(SR)


@pytest.fixture(scope="module")
def voices16():
    by = {p.name: p for p in speech_files()}
    names = ["sisec2011_dev1_female4_src_1.wav", "sisec2011_dev1_male4_src_2.wav", "vctk_p286_011.wav"]
    speech = [load_audio(by[n], sr=SR, channels=1)[0][0] for n in names]
    noise = [load_audio(p, sr=SR, channels=1)[0][0][: 20 * SR] for p in noise_files()]
    return speech, noise


def _run(scene, kemar16, voices16, method):
    y = render_scene(scene, kemar16, *voices16)
    frames = track_scene(y, SR, scene, head_model=MeasuredHead.from_hrir(kemar16), method=method)
    return frames, score_tracking(frames, scene)


def test_a_track_survives_a_silence_gap_and_dies_after_it(kemar16, voices16):
    # one real talker at 40°: 0-3 s, silent 3-5 s, 5-7 s, then gone; the head turns meanwhile
    scene = Scene(talkers=(Talker(((0, 40.0),), ((0.0, 3.0), (5.0, 7.0))),),
                  pan_deg=((0, 0.0), (4, 20.0), (8, 0.0)), seconds=13.0)
    tr = TalkerTracker(max_silence_s=4.0)
    y = render_scene(scene, kemar16, *voices16)
    # every confirmed track, however long silent (hold_s), to see births and deaths
    frames = track_scene(y, SR, scene, head_model=MeasuredHead.from_hrir(kemar16), tracker=tr, method="multi",
                         hold_s=1e9)
    ids_at = {round(t, 1): [i for i, _ in tracks] for t, tracks in frames}
    near = lambda t: ids_at[min(ids_at, key=lambda s: abs(s - t))]  # noqa: E731
    before, after_gap = near(2.5), near(6.5)
    assert before and after_gap, ids_at
    assert set(before) & set(after_gap), (before, after_gap)  # same id across the 2 s gap
    az = [a for t, tracks in frames if 5.5 < t < 7 for _, a in tracks]
    assert np.median(np.abs(np.asarray(az) - 40.0)) < 10.0
    assert near(12.9) == []  # 5.9 s after the last word (> max_silence_s): dead


def test_tracker_beats_the_single_map_maximum_on_turn_taking_with_a_turning_head(kemar16, voices16):
    scene = Scene(
        talkers=(Talker(((0, 40.0),), ((0.0, 4.0), (8.0, 11.0))),
                 Talker(((0, -35.0),), ((3.0, 7.5), (10.5, 14.0))),
                 Talker(((0, 110.0), (14, 60.0)), ((6.5, 9.0), (12.5, 14.0)))),
        pan_deg=((0, 0.0), (3, 25.0), (6, -20.0), (9, 20.0), (12, -10.0), (14, 0.0)), seconds=14.0,
    )
    _, multi = _run(scene, kemar16, voices16, "multi")
    _, single = _run(scene, kemar16, voices16, "single-max")
    assert multi["ospa_mean_deg"] < single["ospa_mean_deg"] - 3.0, (multi["ospa_mean_deg"], single["ospa_mean_deg"])
    assert multi["ospa_mean_deg"] < 15.0


def test_kalman_track_follows_a_moving_talker_and_gates_out_a_far_detection():
    tr = TalkerTracker()
    for k in range(40):
        t = 0.1 * k
        tracks = tr.update(t, [10.0 + 5.0 * t] + ([-120.0] if k == 20 else []), pan_deg=5.0)
    assert len(tracks) == 1
    assert abs(tracks[0].azimuth_world - (10.0 + 5.0 * 3.9)) < 2.0
    assert abs(tracks[0].velocity_deg_s - 5.0) < 1.5
    assert abs(tracks[0].azimuth_ego - (tracks[0].azimuth_world - 5.0)) < 1e-9
    # across the ±180° seam: one track, not two
    tr.reset()
    for k in range(10):
        tracks = tr.update(0.1 * k, [179.0 if k % 2 else -179.0])
    assert len(tracks) == 1 and abs(abs(tracks[0].azimuth_world) - 180.0) < 2.0


def test_faces_join_tracks_and_who_is_talking_sets_talking():
    tr = TalkerTracker()
    for k in range(5):
        tracks = tr.update(0.1 * k, [30.0, -40.0], faces=[(7, 32.0, 5.0), (9, -80.0, 0.0)], talking={7: False})
    by_az = {round(t.azimuth_world): t for t in tracks}
    assert by_az[30].face_id == 7 and by_az[30].elevation == 5.0 and not by_az[30].talking
    assert by_az[-40].face_id is None and by_az[-40].talking


def test_metrics_and_bad_input():
    assert ospa([], []) == 0.0 and ospa([10.0], []) == 30.0
    assert ospa([10.0, 50.0], [12.0]) == pytest.approx(16.0)
    assert ospa([178.0], [-178.0]) == pytest.approx(4.0)
    assert identity_switches([([(1, 10.0)], [("a", 11.0)]), ([(2, 10.0)], [("a", 11.0)])]) == 1
    with pytest.raises(InputError, match="time order"):
        tr = TalkerTracker()
        tr.update(1.0, [0.0])
        tr.update(0.5, [0.0])
    with pytest.raises(InputError, match="confirm_hits"):
        TalkerTracker(confirm_hits=0)


def test_live_loop_with_the_track_controller_logs_tracks_and_draws_them(tmp_path):
    import json

    from speakerloc.live import make_controller, run_live
    from speakerloc.robot.sim import SimRobot
    from speakerloc.world.random_scene import make_scene

    scene = make_scene(1, duration_s=4.0, seed=3, rt60_s=0.3, snr_db=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        body = SimRobot(scene, head="icub")
    ctl, cfg = make_controller("tracks")
    res = run_live(body, ctl, env_config=cfg, steps=15, run_dir=tmp_path / "r", truth=body.ground_truth)
    lines = [json.loads(x) for x in (tmp_path / "r" / "steps.jsonl").read_text().splitlines()]
    assert all("tracks" in r for r in lines)
    talker = scene.people[0].azimuth_deg
    late = [t["azimuth_world"] for r in lines[8:] for t in r["tracks"] if t["active"]]
    assert late and min(abs(a - talker) for a in late) < 10.0, (talker, late)
    assert (tmp_path / "r" / "tracks.png").stat().st_size > 10_000 and res["files"]["tracks"].endswith("tracks.png")
