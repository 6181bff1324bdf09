"""The audio attention in plain numpy/scipy, straight from its definitions, for the tests.

Gammatone bands by :func:`scipy.signal.sosfilt` of the bank's sections (one whole-signal call per
band), beam power by the delay-and-sum definition (the frame delayed by ``L`` samples, real
samples across frame edges), the dense Lanczos product, the log-likelihood, linear interpolation
into the room's frame, the window's sum oldest first, a softmax per band and the mean over bands:
what the compiled kernels of :mod:`speakerloc.audio.attention` must reproduce.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import sosfilt

from speakerloc.audio.attention import (
    MAP_AZIMUTH_DEG,
    SILENCE_DB,
    BayesianAzimuthMap,
    _front_preferring_argmax,
    _refine_peak,
)
from speakerloc.audio.headmodel import mirror_to_front, wrap_deg


def reference_attend(y, att: BayesianAzimuthMap, pans) -> dict:
    """Per-frame posterior, world azimuth, front log-likelihood, energy (dB) and activity of
    ``att``'s configuration over ``y`` (2, samples) with head pans ``pans`` (one per frame)."""
    fb, bb = att.filterbank, att.beams
    n, L = att.frame_length, bb.history_length // 2
    n_frames = y.shape[1] // n
    bands = np.stack([np.stack([sosfilt(fb.sos[b], y[c, : n_frames * n]) for b in range(fb.n_bands)])
                      for c in range(2)])
    padded = np.concatenate([np.zeros((2, fb.n_bands, 2 * L)), bands], axis=-1)
    step = att.front_grid_deg[1] - att.front_grid_deg[0]
    window, out = [], {k: [] for k in ("posterior", "azimuth_world", "loglik_front", "energy_db", "active")}
    floor_db, was_active = None, False
    for f in range(n_frames):
        left = padded[0, :, L + f * n : L + (f + 1) * n]
        power = np.stack([np.mean((left + padded[1, :, L + f * n + k : L + (f + 1) * n + k]) ** 2, axis=-1)
                          for k in range(-L, L + 1)], axis=-1)
        right0 = padded[1, :, L + f * n : L + (f + 1) * n]
        energy = 0.5 * float(np.sum(np.mean(left**2, axis=-1) + np.mean(right0**2, axis=-1)))
        pg = np.maximum(power @ bb._interp, 0.0)
        ll = 0.5 * att.sharpness * np.log(pg + 1e-12 * pg.max(axis=-1, keepdims=True) + 1e-300)
        ego = mirror_to_front(MAP_AZIMUTH_DEG - pans[f])
        x = (ego + 90.0) / step
        i0 = np.clip(np.floor(x).astype(int), 0, att.front_grid_deg.size - 2)
        fr = x - i0
        window = (window + [ll[:, i0] * (1.0 - fr) + ll[:, i0 + 1] * fr])[-att.window_frames :]
        acc = np.sum(window, axis=0)
        pb = np.exp(acc - acc.max(axis=-1, keepdims=True))
        post = np.mean(pb / pb.sum(axis=-1, keepdims=True), axis=0)
        post /= post.sum()
        i = _front_preferring_argmax(post, pans[f])
        out["posterior"].append(post)
        out["azimuth_world"].append(float(wrap_deg(MAP_AZIMUTH_DEG[i] + _refine_peak(post, i, circular=True))))
        out["loglik_front"].append(ll.sum(axis=0))
        e_db = 10.0 * np.log10(energy + 1e-30)
        floor_db = e_db if floor_db is None else min(e_db, floor_db + att.floor_rise_db)
        active = bool(e_db > SILENCE_DB and e_db > floor_db + att.activity_threshold_db)
        out["energy_db"].append(e_db)
        out["active"].append(active)
        was_active = active
    del was_active
    return {k: np.array(v) for k, v in out.items()}
