"""The decision's lag trackers keep a face's audio-video offset for the track and learn it from the
windows where that face is the one talking (speakerloc.sync.decision: talk_weights, sync_lag_tracker)."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from speakerloc.data import data_path
from speakerloc.sync.decision import peak_z, sync_lag_tracker, talk_weights
from speakerloc.sync.evaluate import composite, load_clip
from speakerloc.sync.features import band_envelopes
from speakerloc.sync.model import default_model, sync_lag_curve


def _grid(name: str, offset_s: float):
    """A GRID clip (own lag within 0.04 s of sync) with its audio shifted ``offset_s`` late."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = load_clip(data_path("av", "grid", f"{name}.mpg"))
    return dataclasses.replace(c, audio=np.roll(c.audio, int(round(offset_s * c.sr))))


def _replay(sc, model):
    """Each step's tracked lags of the scene's faces (1.6 s curves every 0.2 s, as sync_evidence)."""
    e, rate, e0 = band_envelopes(sc.audio, sc.sr)
    trs = [sync_lag_tracker() for _ in sc.feats]
    rows = []
    for te in np.arange(1.6, 15.0, 0.2):
        lsel = (sc.times >= te - 1.6 - 1e-9) & (sc.times < te - 1e-9)
        cur = [sync_lag_curve(model, sc.times[lsel], f[lsel], e, rate, e0, tr.lags) for f, tr in zip(sc.feats, trs, strict=True)]
        ws = talk_weights([peak_z(*c) for c in cur])
        rows.append((te, *[tr.update(te, *c, weight=w) for tr, c, w in zip(trs, cur, ws, strict=True)]))
    return np.array(rows)


@pytest.mark.parametrize("names, offsets", [(("swiz3n", "lbax4n"), (0.2, -0.16)), (("bbaf2n", "lrwp9a"), (0.3, 0.1))])
def test_each_face_keeps_its_own_offset(names, offsets):
    """Two GRID faces side by side, both moving, with different audio offsets; A talks 0-5 s, B
    5-10 s, A again 10-15 s. A's lag is found within its first turn and kept through B's turn
    (the curves of A's mouth against B's voice weigh little), B's is found 3 s into its turn.
    The 20 s unweighted tracker of before had B's lag 0.07 s off at 8.6 s in the first scene."""
    model = default_model()
    sc = composite([_grid(n, d) for n, d in zip(names, offsets, strict=True)], [(0, 5, 0), (5, 10, 1), (10, 15, 0)],
                   rng=np.random.default_rng(1))
    rows = _replay(sc, model)
    t = rows[:, 0]
    a_err = np.abs(rows[t >= 4.0, 1] - offsets[0])
    b_err = np.abs(rows[t >= 8.0, 2] - offsets[1])
    # GRID clips sit within 0.04 s of sync themselves, the grid step is 0.02 s
    assert a_err.max() <= 0.06, (rows[t >= 4.0, 1].min(), rows[t >= 4.0, 1].max())
    assert b_err.max() <= 0.06, (rows[t >= 8.0, 2].min(), rows[t >= 8.0, 2].max())


def test_talk_weights_favour_the_clear_peak():
    """At most one face makes the sound: the face whose curve peaks highest takes most of the weight,
    faces with no defined curve none, and a window where no curve stands out weighs little."""
    w = talk_weights([4.0, 0.5, -np.inf])
    assert w[0] > 0.99 and w[1] < 0.01 and w[2] == 0.0
    quiet = talk_weights([0.2, 0.1])
    assert max(quiet) < 0.25
    assert peak_z(np.full(5, np.nan), 40) == -np.inf
    # the peak of a curve of r = 0.5 over 40 samples is about 2.5 (atanh(0.5) * sqrt(37) / 2)
    assert peak_z(np.array([0.1, 0.5, 0.2]), 40) == pytest.approx(np.arctanh(0.5) * np.sqrt(37) / 2)
