"""Optical flow of the mouth crop (speakerloc.vision.flow) on real clips, and a CCA teacher that
weighs it (SyncModel with extra mouth columns): fitted on GRID, measured on other families."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from speakerloc.data import av_clips
from speakerloc.errors import InputError
from speakerloc.perception import Perception
from speakerloc.sync.evaluate import fit_on, load_clip
from speakerloc.sync.features import MOUTH_FEATURES, band_envelopes, mouth_features
from speakerloc.sync.model import SyncModel, mouth_matrix, sync_lag_curve, sync_window
from speakerloc.vision import cached_face_tracks, read_audio, read_frames
from speakerloc.vision.flow import FLOW_FEATURES, mouth_flow_features
from speakerloc.world.voices import speaker_track

LAGS = np.arange(-15, 16) * 0.02


def _frame_level_db(path, t):
    """Audio level (dB re the clip's loudest) in 80 ms around each frame time ``t``."""
    y, sr, t0 = read_audio(path, sr=16_000)
    y = y.mean(axis=0)
    idx = np.round((np.asarray(t) - t0) * sr).astype(int)
    h = int(0.04 * sr)
    rms = np.array([np.sqrt(np.mean(y[max(0, i - h):max(1, i + h)] ** 2) + 1e-12) for i in idx])
    return 20 * np.log10(rms / rms.max())


@pytest.fixture(scope="module")
def whole_clips():
    """GRID and retalking clips, whole (silences kept): flow, landmark features and audio level per frame."""
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for p in av_clips():
            if p.parent.name not in ("grid", "retalking"):
                continue
            tr, _ = speaker_track(cached_face_tracks(p))
            _, frames = read_frames(p)
            n = len(tr.t)
            out[f"{p.parent.name}/{p.stem}"] = (mouth_flow_features(tr.t, frames[:n], tr.landmarks),
                                                mouth_features(tr.t, tr.landmarks), _frame_level_db(p, tr.t))
    return out


def test_flow_energy_is_higher_while_voiced(whole_clips):
    """The mouth moves while the person talks: median motion energy of voiced frames (within 15 dB
    of the clip's peak) over that of silent ones (35 dB below) in each clip with >= 10 of both."""
    ratios = {}
    for name, (fl, _, db) in whole_clips.items():
        v, s = db > -15, db < -35
        if v.sum() >= 10 and s.sum() >= 10:
            ratios[name] = np.nanmedian(fl[v, 2]) / np.nanmedian(fl[s, 2])
    # measured: 11 clips, ratio 1.8-4.3 (median 2.7)
    assert len(ratios) >= 10, ratios
    assert min(ratios.values()) >= 1.5 and np.median(list(ratios.values())) >= 2.0, ratios


def test_flow_opening_follows_the_inner_lips(whole_clips):
    """The flow's opening speed (lower half down minus upper half) goes with the landmarks' d/dt of
    the inner-lip height: the sign and the crop's placement are right."""
    rs = {}
    for name, (fl, mf, _) in whole_clips.items():
        ok = np.isfinite(fl[:, 0]) & np.isfinite(mf[:, 6])
        rs[name] = float(np.corrcoef(fl[ok, 0], mf[ok, 6])[0, 1])
    # measured: r 0.48-0.94 (median 0.79) over 16 clips
    assert min(rs.values()) >= 0.4 and np.median(list(rs.values())) >= 0.65, rs


@pytest.fixture(scope="module")
def fitted():
    """A flow model and a landmark-only model fitted on GRID, and the held-out LRS2 + retalking clips."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        paths = av_clips()
        grid = [load_clip(p, flow=True) for p in paths if p.parent.name == "grid"]
        test = [load_clip(p, flow=True) for p in paths if p.parent.name in ("lrs2", "retalking")]
    return fit_on(grid, fitted_on=("grid",)), fit_on([_landmarks_only(c) for c in grid], fitted_on=("grid",)), test


def _landmarks_only(clip):
    n = len(MOUTH_FEATURES)
    return dataclasses.replace(clip, feats=clip.feats[:, :n], feature_names=clip.feature_names[:n])


def _own_beats_mismatched(model, clips) -> float:
    """Fraction of ordered pairs (face i, audio j != i) where face i's best r over ±300 ms with its
    own audio beats that with clip j's audio (looped to face i's length)."""
    wins = []
    for i, ci in enumerate(clips):
        best = []
        for cj in clips:
            y = cj.audio[np.arange(ci.audio.size) % cj.audio.size]
            r, _ = sync_lag_curve(model, ci.t, ci.feats, *band_envelopes(y[None], cj.sr), LAGS)
            best.append(np.nanmax(r) if np.any(np.isfinite(r)) else -np.inf)
        wins += [best[i] > best[j] for j in range(len(clips)) if j != i]
    return float(np.mean(wins))


def test_flow_cca_ranks_own_audio_on_heldout_families(fitted):
    """Fitted on GRID with the flow columns, on LRS2 and retalking faces: own audio above another
    clip's audio at least as often as the landmark-only model fitted on the same clips."""
    m_flow, m_lm, test = fitted
    assert m_flow.extra_features == FLOW_FEATURES and m_flow.n_mouth == len(MOUTH_FEATURES) + len(FLOW_FEATURES)
    # the flow columns carry weight (standardised units): not a landmark model with zeros appended
    assert np.abs(m_flow.wx[len(MOUTH_FEATURES):]).sum() > np.abs(m_flow.wx[:len(MOUTH_FEATURES)]).sum()
    flow = _own_beats_mismatched(m_flow, test)
    lm = _own_beats_mismatched(m_lm, [_landmarks_only(c) for c in test])
    # measured: 1.00 with flow, 0.93 landmarks only (90 pairs); flow weights 1.06 vs 0.34
    assert flow >= 0.95 and flow >= lm, (flow, lm)


def test_flow_model_file_and_callers_that_cannot_give_flow(fitted, tmp_path):
    """The flow model saves and loads its columns; an old file without the key is a landmark model;
    the callers that have landmarks only are refused clearly."""
    m_flow, _, test = fitted
    m_flow.save(tmp_path / "m.json")
    back = SyncModel.load(tmp_path / "m.json")
    assert back.mouth_features == m_flow.mouth_features and np.allclose(back.wx, m_flow.wx)
    old = fitted[1].to_dict()
    del old["mouth_features"]
    assert SyncModel.from_dict(old).mouth_features == MOUTH_FEATURES
    c = test[0]
    e = band_envelopes(c.audio[None], c.sr)
    assert sync_window(m_flow, c.t, c.feats, *e).defined
    with pytest.raises(InputError, match="must be"):
        sync_window(m_flow, c.t, c.feats[:, :len(MOUTH_FEATURES)], *e)
    lm = c.talker.landmarks
    with pytest.raises(InputError, match="flow"):
        mouth_matrix(m_flow, c.t, landmarks=lm)
    assert np.allclose(mouth_matrix(m_flow, c.t, landmarks=lm, extra=c.feats[:, len(MOUTH_FEATURES):]), c.feats,
                       equal_nan=True)
    with pytest.raises(InputError, match="landmarks only"):
        Perception(16_000, sync_model=m_flow)

