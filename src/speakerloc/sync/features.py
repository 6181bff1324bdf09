"""Mouth and audio features for the synchrony measure, and the beam that listens where a face is.

Mouth (:func:`mouth_features`, from the 68 iBUG landmarks of each frame, scale-free: divided by
the inter-ocular distance):

====  ==========================================================================
0     inner-lip height (mean of the three vertical gaps 61-67, 62-66, 63-65)
1     inner-lip width (60-64)
2     inner-lip area / inter-ocular² (the paper's mouth area)
3     outer-lip height (51-57)
4     outer-lip width (48-54)
5     lip-landmark speed: mean frame-to-frame displacement of the 20 lip points
      relative to the nose tip (30), per second
6     d/dt of the inner-lip height (1/s)
7     d/dt of the inner-lip area (1/s)
====  ==========================================================================

Where only the mouth area is known (a body that sends no landmarks), :func:`area_features`
gives features 2 and 7 and the rest NaN; :class:`~speakerloc.sync.model.SyncModel` then uses
its area-only projection.

Audio (:func:`band_envelopes`): the short-time power in :data:`N_BANDS` log-spaced bands
(150-5000 Hz), cube-root compressed, low-passed at 8 Hz, at 100 Hz, plus an onset strength (the
half-wave rectified time derivative of the compressed bands, summed). Reverberation smears
the low bands' envelope most; the upper bands and the onsets keep the syllable rhythm that the
lips make.

Beam (:func:`face_beam_spectrum`): a per-bin delay-and-sum of the two ears steered at a face's
azimuth with the head model's ITD. It is computed in the STFT domain, so each band's envelope
is taken of the sound from that direction rather than of the mixture both ears hear.

All times are seconds on the audio's clock; arrays of audio are (channels, samples) with
channel 0 the left ear.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from ..errors import InputError

#: Mouth features from landmarks (see the module table).
MOUTH_FEATURES = ("inner_h", "inner_w", "inner_area", "outer_h", "outer_w", "lip_speed", "d_inner_h", "d_area")
#: Indices of :data:`MOUTH_FEATURES` available from the mouth area alone.
AREA_ONLY = (2, 7)
#: Audio bands (Hz): edges of :data:`N_BANDS` log-spaced bands.
N_BANDS = 6
BAND_EDGES_HZ = tuple(float(x) for x in np.geomspace(150.0, 5000.0, N_BANDS + 1))
#: Audio feature rate (Hz) and STFT frame (s).
FEAT_RATE = 100.0
FRAME_S = 0.032
#: Envelope low-pass (Hz): syllable rates are 2-8 Hz.
ENV_LP_HZ = 8.0

_INNER = np.arange(60, 68)
_LIPS = np.arange(48, 68)


def _io(lm: np.ndarray) -> np.ndarray:
    left = lm[..., 36:42, :].mean(axis=-2)
    right = lm[..., 42:48, :].mean(axis=-2)
    return np.linalg.norm(left - right, axis=-1)


def _shoelace(p: np.ndarray) -> np.ndarray:
    x, y = p[..., 0], p[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y, axis=-1))


def _ddt(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Central-difference derivative on (possibly uneven) timestamps; NaN where a neighbour is."""
    d = np.full_like(x, np.nan)
    if x.shape[0] < 3:
        return d
    d[1:-1] = (x[2:] - x[:-2]) / np.maximum(t[2:] - t[:-2], 1e-6)[:, None] if x.ndim == 2 else \
        (x[2:] - x[:-2]) / np.maximum(t[2:] - t[:-2], 1e-6)
    return d


def mouth_features(t, landmarks) -> np.ndarray:
    """Scale-free mouth features of each frame (module table).

    Parameters
    ----------
    t : array_like, shape (n,)
        Frame times (s), increasing.
    landmarks : array_like, shape (n, 68, 2)
        68 iBUG landmarks per frame, in any unit (pixels or face-box units); NaN where the face
        was missed.

    Returns
    -------
    ndarray, shape (n, 8)
        NaN rows where the landmarks are missing (and derivatives next to them).
    """
    t = np.asarray(t, dtype=np.float64).ravel()
    lm = np.asarray(landmarks, dtype=np.float64)
    if lm.ndim != 3 or lm.shape[1:] != (68, 2) or lm.shape[0] != t.size:
        raise InputError(f"landmarks must be (n, 68, 2) with n = len(t) = {t.size}, got {lm.shape}")
    io = _io(lm)
    io = np.where(io > 0, io, np.nan)
    s = lm / io[:, None, None]
    inner_h = (np.linalg.norm(s[:, 61] - s[:, 67], axis=-1) + np.linalg.norm(s[:, 62] - s[:, 66], axis=-1)
               + np.linalg.norm(s[:, 63] - s[:, 65], axis=-1)) / 3
    inner_w = np.linalg.norm(s[:, 60] - s[:, 64], axis=-1)
    area = _shoelace(s[:, _INNER])
    outer_h = np.linalg.norm(s[:, 51] - s[:, 57], axis=-1)
    outer_w = np.linalg.norm(s[:, 48] - s[:, 54], axis=-1)
    rel = s[:, _LIPS] - s[:, 30:31]
    speed = np.full(t.size, np.nan)
    if t.size > 1:
        step = np.linalg.norm(np.diff(rel, axis=0), axis=-1).mean(axis=-1) / np.maximum(np.diff(t), 1e-6)
        speed[1:] = step
    return np.stack([inner_h, inner_w, area, outer_h, outer_w, speed, _ddt(t, inner_h), _ddt(t, area)], axis=1)


def area_features(t, area) -> np.ndarray:
    """:func:`mouth_features` layout from the mouth area alone (features 2 and 7; the rest NaN).

    Parameters
    ----------
    t, area : array_like, shape (n,)

    Returns
    -------
    ndarray, shape (n, 8)
    """
    t = np.asarray(t, dtype=np.float64).ravel()
    a = np.asarray(area, dtype=np.float64).ravel()
    if a.shape != t.shape:
        raise InputError(f"t {t.shape} and area {a.shape} must have the same length")
    out = np.full((t.size, len(MOUTH_FEATURES)), np.nan)
    out[:, 2] = a
    out[:, 7] = _ddt(t, a)
    return out


def _stft(y: np.ndarray, sr: int):
    nper = int(round(FRAME_S * sr))
    hop = int(round(sr / FEAT_RATE))
    f, tt, z = signal.stft(y, fs=sr, nperseg=nper, noverlap=nper - hop, boundary="even", padded=True)
    return f, tt, z  # z: (channels, freqs, frames)


def _bands(f: np.ndarray, power: np.ndarray) -> np.ndarray:
    """(..., freqs, frames) power -> (..., bands, frames) compressed band envelopes + onset row."""
    rows = []
    for lo, hi in zip(BAND_EDGES_HZ[:-1], BAND_EDGES_HZ[1:], strict=True):
        sel = (f >= lo) & (f < hi)
        rows.append(np.cbrt(np.mean(power[..., sel, :], axis=-2)))
    b = np.stack(rows, axis=-2)
    sos = signal.butter(2, ENV_LP_HZ / (FEAT_RATE / 2), output="sos")
    b = signal.sosfiltfilt(sos, b, axis=-1) if b.shape[-1] > 12 else b
    onset = np.maximum(np.diff(b, axis=-1, prepend=b[..., :1]), 0.0).sum(axis=-2, keepdims=True) * FEAT_RATE
    return np.concatenate([b, onset], axis=-2)


def band_envelopes(audio, sr: int, t0: float = 0.0, *, itd_s: float | None = None):
    """Per-band envelopes (+ onset strength) of a binaural chunk, optionally beamed at an ITD.

    Parameters
    ----------
    audio : array_like, shape (channels, samples)
        Channel 0 = left.
    sr : int
        Sample rate (Hz).
    t0 : float
        Time (s) of the first sample.
    itd_s : float, optional
        Steer a delay-and-sum beam at this interaural delay (s; positive = the sound reaches the
        left ear first, a source on the left). None: the two ears' band powers are averaged.

    Returns
    -------
    env : ndarray, shape (N_BANDS + 1, frames)
        Compressed band envelopes and the onset strength, at :data:`FEAT_RATE` Hz.
    rate : float
    env_t0 : float
        Time (s) of the first frame.
    """
    env, rate, e0 = band_envelopes_multi(audio, sr, t0, itds=[itd_s])
    return env[0], rate, e0


def band_envelopes_multi(audio, sr: int, t0: float = 0.0, *, itds=(None,)):
    """:func:`band_envelopes` for several beams (one STFT): ``([env per itd], rate, env_t0)``."""
    y = np.atleast_2d(np.asarray(audio, dtype=np.float64))
    if y.ndim != 2 or y.shape[1] < int(FRAME_S * sr):
        raise InputError(f"audio must be (channels, samples) with at least {FRAME_S} s, got {y.shape}")
    f, tt, z = _stft(y, int(sr))
    out, mix = [], None
    for itd in itds:
        if itd is not None and y.shape[0] == 2:
            out.append(_bands(f, np.abs(face_beam_spectrum(z, f, float(itd))) ** 2))
        else:
            if mix is None:
                mix = _bands(f, np.mean(np.abs(z) ** 2, axis=0))
            out.append(mix)
    return out, FEAT_RATE, float(t0 + tt[0])


def face_beam_spectrum(z: np.ndarray, f: np.ndarray, itd_s: float) -> np.ndarray:
    """Delay-and-sum of the two ears' STFT ``z`` (2, freqs, frames) steered at ``itd_s`` (s).

    The left ear hears a source on the left ``itd_s`` earlier, so the left channel is delayed by
    ``itd_s`` (multiplied by ``exp(-2πi f itd)``) before the two are averaged: sound from that
    direction adds in phase, sound from elsewhere partly cancels (in the bands where the two
    ITDs differ by a good fraction of a period).
    """
    ph = np.exp(-2j * np.pi * f * float(itd_s))[:, None]
    return 0.5 * (z[0] * ph + z[1])


def sample_at(times, env: np.ndarray, rate: float, env_t0: float) -> np.ndarray:
    """Linear interpolation of ``env`` (k, m) at ``times`` (n,) -> (n, k); NaN outside."""
    times = np.asarray(times, dtype=np.float64)
    x = (times - env_t0) * rate
    # a time an ulp either side of an envelope frame is that frame: at 25 frames/s and 100 Hz
    # envelopes, mouth samples (+ a lag on the 20 ms grid) fall on frames, and at the envelope's
    # last frame a floor() decided by rounding kept or dropped the sample (the YARP text stamps)
    i0 = np.floor(x + 1e-6).astype(np.int64)
    ok = (i0 >= 0) & (i0 + 1 < env.shape[1])
    i0c = np.clip(i0, 0, env.shape[1] - 2)
    w = (x - i0c)[:, None]
    out = env[:, i0c].T * (1 - w) + env[:, i0c + 1].T * w
    out[~ok] = np.nan
    return out
