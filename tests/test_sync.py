"""Mouth-envelope correlation, calibrated significance, lag, active speaker on real clips."""

from __future__ import annotations

import numpy as np
import pytest
from av_fixtures import *  # noqa: F403
from av_fixtures import first_track

from speakerloc.audio.envelope import hilbert_envelope
from speakerloc.data import data_path
from speakerloc.errors import InputError
from speakerloc.sync import active_speaker, correlate_windows, estimate_lag, r_corr, r_corr_env
from speakerloc.vision import read_frames, track_faces
from speakerloc.vision.compose import side_by_side


def _pairs(grid_data):
    own, mis = [], []
    for a, (ft, _) in grid_data.items():
        tr = first_track(ft)
        for b, (_, env) in grid_data.items():
            res = r_corr_env(tr.t, tr.mouth_area, *env)
            assert res.defined
            (own if a == b else mis).append(res)
    return own, mis


def test_grid_own_audio_correlates_and_others_do_not(grid_data):
    own, mis = _pairs(grid_data)
    assert np.mean([r.r for r in own]) >= 0.35  # paper: 0.37-0.52
    assert abs(np.mean([r.r for r in mis])) <= 0.1
    # calibrated test: <= 7% false positives at 5%, while the textbook p fires far more often
    fp_cal = np.mean([r.p_calibrated < 0.05 for r in mis])
    fp_txt = np.mean([r.p < 0.05 for r in mis])
    assert fp_cal <= 0.07
    assert fp_txt > 0.15
    assert np.mean([r.p_calibrated < 0.05 for r in own]) > 0.4


def test_lag_search_keeps_calibration(grid_data):
    _, mis = _pairs(grid_data)
    names = list(grid_data)
    fp = []
    for a in names[:6]:
        tr = first_track(grid_data[a][0])
        for b in names[6:]:
            res = r_corr_env(tr.t, tr.mouth_area, *grid_data[b][1], max_lag_s=0.3)
            fp.append(res.p_calibrated < 0.05)
    assert np.mean(fp) <= 0.1


def test_known_delay_is_recovered(lrs2_19):
    ft, y, sr, t0 = lrs2_19
    tr = first_track(ft)
    env, rate, off = hilbert_envelope(y, sr)
    lag0, _, _ = estimate_lag(tr.t, tr.mouth_area, env, rate, t0 + off, max_lag_s=0.3, window_s=5)
    # the same audio presented 200 ms late
    lag, _, curve = estimate_lag(tr.t, tr.mouth_area, env, rate, t0 + off + 0.2, max_lag_s=0.45, window_s=5)
    assert abs((lag - lag0) - 0.2) <= 0.04
    assert abs(lag - 0.2) <= 0.06
    assert np.nanmax(curve) > 0.3


def test_r_corr_on_raw_binaural_audio(lrs2_19):
    ft, y, sr, t0 = lrs2_19
    tr = first_track(ft)
    sel = (tr.t >= 2.0) & (tr.t < 4.0)
    chunk = np.stack([y[0], 0.5 * y[0]])[:, int(1.9 * sr): int(4.1 * sr)]
    res = r_corr(tr.t[sel], tr.mouth_area[sel], chunk, sr, 1.9 + t0)
    assert res.defined and res.channel in (0, 1) and np.isfinite(res.r)
    assert res.n == sel.sum() and 3 <= res.n_eff <= res.n
    assert 0 <= res.p <= res.p_calibrated <= 1


def test_undefined_results_are_explicit(lrs2_19):
    ft, y, sr, t0 = lrs2_19
    tr = first_track(ft)
    # a still frame repeated: the mouth never moves
    times = tr.t[:60]
    _, frames = read_frames(data_path("av", "lrs2", "00019.mp4"))
    still = track_faces(zip(times, np.repeat(frames[10:11], len(times), axis=0), strict=True))
    m = first_track(still).mouth_area
    res = r_corr(times, m, y, sr, t0)
    assert not res.defined and res.r == 0.0 and res.p == 1.0 and "does not move" in res.reason
    # silent audio
    res = r_corr(tr.t[:60], tr.mouth_area[:60], np.zeros((2, 3 * sr)), sr, 0.0)
    assert not res.defined and "silent" in res.reason
    # the face missing
    res = r_corr(tr.t[:60], np.full(60, np.nan), y, sr, t0)
    assert not res.defined and "face missing" in res.reason and not np.isnan(res.r)
    # audio that does not cover the window
    res = r_corr(tr.t[:60] + 100.0, tr.mouth_area[:60], y, sr, t0)
    assert not res.defined and "audio does not cover" in res.reason
    with pytest.raises(InputError, match="same length"):
        r_corr(tr.t[:10], tr.mouth_area[:11], y, sr)
    with pytest.raises(InputError, match="increasing"):
        r_corr(tr.t[:10][::-1], tr.mouth_area[:10], y, sr)


def test_two_speaker_scene_active_face():
    av = data_path("av")
    scene = side_by_side(av / "grid" / "bbaf2n.mpg", av / "lrs2" / "00019.mp4", turn_s=10.0, n_turns=2)
    assert scene.talker_at(np.array([1.0, 11.0, 25.0])).tolist() == [0, 1, -1]
    ft = track_faces(scene.iter_frames(), max_faces=4)
    assert len(ft.tracks) == 2
    sides = [scene.side_of(tr.median_box()) for tr in ft.tracks]
    assert sorted(sides) == [0, 1]
    env, rate, off = hilbert_envelope(scene.audio, scene.sr)
    per = [correlate_windows(tr.t, tr.mouth_area, env, rate, off, window_s=2.0, hop_s=2.0) for tr in ft.tracks]
    right = []
    for wi, w in enumerate(per[0]):
        k = active_speaker([p[wi].result for p in per], require_significant=False)
        right.append(k is not None and sides[k] == scene.talker_at(np.array([(w.t0 + w.t1) / 2]))[0])
    assert len(right) == 10
    assert np.mean(right) >= 0.7
