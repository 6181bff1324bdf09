"""The stronger who-is-talking teacher (speakerloc.sync: features, CCA model, lag tracker, HMM) on
real clips of families it was not fitted on (the shipped model is fitted on GRID only)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from speakerloc.data import av_clips
from speakerloc.errors import InputError
from speakerloc.sync import LagTracker
from speakerloc.sync.decision import SpeakerHMM
from speakerloc.sync.evaluate import (
    composite,
    load_clip,
    make_turns,
    mismatched_fpr,
    pool,
    run_teacher,
    score,
    unseen_voice_fpr,
)
from speakerloc.sync.features import band_envelopes, mouth_features
from speakerloc.sync.model import SyncModel, default_model, sync_lag_curve


@pytest.fixture(scope="module")
def clips():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {p.parent.name + "/" + p.stem: load_clip(p) for p in av_clips()}


def test_shipped_model_was_fitted_on_grid_only():
    m = default_model()
    assert m.fitted_on == ("grid",) and 0.3 < m.rho < 0.95


def test_heldout_lrs2_composites_beat_the_paper(clips):
    """Two LRS2 faces side by side, both moving, audio taking turns (5-7 s): the window ranking
    and the sequential decision of the GRID-fitted teacher against the paper's R_corr (2 s)."""
    lrs2 = [c for k, c in clips.items() if k.startswith("lrs2/")]
    rng = np.random.default_rng(3)
    sync, paper = [], []
    for _ in range(4):
        cs = [lrs2[i] for i in rng.choice(len(lrs2), 2, replace=False)]
        sc = composite(cs, make_turns(2, n_turns=4, turn_s=(5, 7), gap_s=0.0, rng=rng), rng=rng)
        sync.append(score(sc, run_teacher(sc, "sync", model=default_model())))
        paper.append(score(sc, run_teacher(sc, "paper")))
    s, p = pool(sync), pool(paper)
    assert s["n_talk"] >= 30
    # measured: ranked 0.82 vs 0.80, named 0.50 vs 0.25, wrong 0 vs 0 (face-kept lags; 0.80, 0.45 before)
    assert s["ranked_right"] >= 0.8 and s["ranked_right"] >= p["ranked_right"], (s, p)
    assert s["named_right"] >= p["named_right"] + 0.1 and s["named_wrong"] <= 0.03, (s, p)


def test_calibrated_on_mismatched_heldout_pairs(clips):
    """VoxCeleb2 faces with the audio of another VoxCeleb2 clip, the lag tracker searching ±300 ms
    on the wrong audio too: the p < 0.05 test fires in <= 5 % of the 2 s windows."""
    vox = [c for k, c in clips.items() if k.startswith("voxceleb2/")]
    res = mismatched_fpr(vox, default_model(), hop_s=1.0)
    assert res["n"] >= 250
    assert res["sync"] <= 0.05, res  # measured 0.015


def test_decision_rarely_names_a_face_for_an_unseen_voice(clips):
    """Two VoxCeleb2 faces, both moving, while a third VoxCeleb2 clip's voice talks: the sequential
    decision (GRID-tuned defaults) names one of the faces in <= 5 % of the reads."""
    vox = [c for k, c in clips.items() if k.startswith("voxceleb2/")]
    res = unseen_voice_fpr(vox, default_model(), n_scenes=4, seed=5)
    assert res["n"] >= 60
    assert res["named"] <= 0.05, res  # measured 0.010


def test_lag_tracker_finds_a_known_offset(clips):
    """GRID swiz3n (own lag ~0) with its audio delayed by 160 ms: the tracked lag ends near +0.16 s."""
    c = clips["grid/swiz3n"]
    times = np.arange(250) / 25.0
    f = c.feats[c.index(times)]
    delay = int(0.16 * c.sr)
    y = c.audio[(np.arange(int(10.0 * c.sr)) - delay) % c.audio.size][None]
    e, rate, e0 = band_envelopes(y, c.sr)
    tr = LagTracker(holdout_s=2.0)
    for te in np.arange(2.0, 10.01, 0.5):
        sel = (times >= te - 2.0) & (times < te)
        tr.update(te, *sync_lag_curve(default_model(), times[sel], f[sel], e, rate, e0, tr.lags))
    assert tr.lag_s == pytest.approx(0.16, abs=0.04)


def test_hmm_names_a_steady_talker_and_nobody_in_silence():
    hmm = SpeakerHMM(hop_s=0.2)  # over the default 1 s evidence windows
    d = None
    for _ in range(30):
        d = hmm.update({1: 2.0, 2: 0.1})
    assert d.who == 1 and d.confidence >= 0.9 and d.posterior[2] < 0.05
    for _ in range(30):
        d = hmm.update({1: None, 2: None})  # silence: nobody's mouth goes with the sound
    assert d.who is None and d.nobody > 0.8
    # a face that leaves hands its probability to nobody
    d = hmm.update({2: 0.0})
    assert set(d.posterior) == {2}


def test_bad_inputs():
    with pytest.raises(InputError, match="landmarks must be"):
        mouth_features(np.arange(3.0), np.zeros((3, 20, 2)))
    with pytest.raises(InputError, match="not a sync model"):
        SyncModel.from_dict({"wx": [1.0]})
    with pytest.raises(InputError, match="confidence"):
        SpeakerHMM(confidence=1.5)
    from speakerloc.perception import Perception
    from speakerloc.rl.env import EnvConfig, with_sync

    with pytest.raises(InputError, match="sync must be one of"):
        Perception(48_000, sync="nope")
    with pytest.raises(InputError, match="--sync 'x'"):
        with_sync(EnvConfig(), "x")
    assert with_sync(EnvConfig(), "paper").sync == "paper"
