"""Static binaural rendering helpers: a source at a measured direction, diffuse noise, SNR mixing.

The world (``speakerloc.world``) builds moving heads and rooms on top of these; the localisation
evaluation uses them directly.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from ..errors import AudioInputError
from .hrir import HRIRSet
from .io import validate_audio


def render_direction(
    x,
    hrirs: HRIRSet,
    azimuth_deg: float,
    elevation_deg: float = 0.0,
    *,
    full: bool = False,
) -> np.ndarray:
    """Render a mono signal from the measured direction nearest to (azimuth, elevation).

    Parameters
    ----------
    x : array_like, shape (samples,)
        Mono source at ``hrirs.sr``.
    hrirs : HRIRSet
    azimuth_deg, elevation_deg : float
        Ego direction (deg, azimuth positive left).
    full : bool
        Return the full convolution (samples + taps - 1) instead of the first ``samples``.

    Returns
    -------
    ndarray, shape (2, samples)
        Channel 0 = left ear.
    """
    x = validate_audio(np.asarray(x)[None, :] if np.ndim(x) == 1 else x, hrirs.sr, channels=1, name="source")[0]
    ir = hrirs.ir[hrirs.nearest(azimuth_deg, elevation_deg)]
    y = signal.fftconvolve(x[None, :], ir, axes=-1)
    return y if full else y[:, : x.size]


def spread_directions(hrirs: HRIRSet, n: int) -> np.ndarray:
    """Indices of ``n`` measured directions spread evenly in azimuth over the set's horizontal plane."""
    el0 = hrirs.elevation_deg[np.argmin(np.abs(hrirs.elevation_deg))]
    idx = np.flatnonzero(np.abs(hrirs.elevation_deg - el0) < 1e-6)
    az = hrirs.azimuth_deg[idx]
    lo, hi = az.min(), az.max()
    span = hi - lo
    full_circle = span > 300
    targets = lo + (np.arange(n) + 0.5) * (360.0 if full_circle else span) / n
    d = np.abs(((az[None, :] - targets[:, None]) + 180.0) % 360.0 - 180.0)
    return idx[np.argmin(d, axis=1)]


def diffuse_noise(
    noise,
    hrirs: HRIRSet,
    n_samples: int,
    *,
    n_directions: int = 8,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """A diffuse-like binaural noise field from independent excerpts of real recordings.

    Each of ``n_directions`` excerpts (drawn at random from the given mono recordings) is rendered
    from its own direction, spread over the set's horizontal plane, and the renders are summed:
    the two ears then receive partly decorrelated noise, as in a real room.

    Parameters
    ----------
    noise : sequence of ndarray, each shape (samples,)
        Mono noise recordings at ``hrirs.sr``, each longer than ``n_samples``.
    hrirs : HRIRSet
    n_samples : int
    n_directions : int
    rng : Generator, int or None

    Returns
    -------
    ndarray, shape (2, n_samples), RMS 1 per channel on average.
    """
    rng = np.random.default_rng(rng)
    recs = [np.asarray(r, dtype=np.float64).ravel() for r in noise]
    if not recs:
        raise AudioInputError("no noise recordings given; expected at least one mono array")
    taps = hrirs.ir.shape[-1]
    need = n_samples + taps
    for i, r in enumerate(recs):
        if r.size < need:
            reps = int(np.ceil(need / max(r.size, 1)))
            if r.size == 0:
                raise AudioInputError(f"noise recording {i} is empty")
            recs[i] = np.tile(r, reps)
    out = np.zeros((2, n_samples))
    for d in spread_directions(hrirs, n_directions):
        r = recs[rng.integers(len(recs))]
        start = rng.integers(0, r.size - need + 1)
        ex = r[start : start + need]
        y = signal.fftconvolve(ex[None, :], hrirs.ir[d], axes=-1)[:, taps : taps + n_samples]
        out += y
    rms = np.sqrt(np.mean(out**2))
    if rms <= 0:
        raise AudioInputError("noise excerpts are silent; cannot build a noise field")
    return out / rms


def mix_at_snr(speech, noise, snr_db: float) -> np.ndarray:
    """Add ``noise`` to ``speech`` (both (2, n)) scaled to the given SNR (dB, power over both ears).

    Returns
    -------
    ndarray, shape (2, n)
    """
    speech = np.asarray(speech, dtype=np.float64)
    noise = np.asarray(noise, dtype=np.float64)
    if speech.shape != noise.shape:
        raise AudioInputError(f"speech {speech.shape} and noise {noise.shape} must have the same shape")
    ps, pn = np.mean(speech**2), np.mean(noise**2)
    if ps <= 0 or pn <= 0:
        raise AudioInputError("speech or noise is silent; SNR is undefined")
    return speech + noise * np.sqrt(ps / (pn * 10 ** (snr_db / 10)))
