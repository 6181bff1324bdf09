"""Static binaural rendering helpers: a source at a measured direction, diffuse noise, SNR mixing.

The world (``speakerloc.world``) builds moving heads and rooms on top of these; the localisation
evaluation uses them directly.
"""

from __future__ import annotations

import numpy as np
from scipy import signal
from scipy.spatial import cKDTree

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


#: Length (taps) of the diffuse-noise shaping filters.
NOISE_TAPS = 512


def diffuse_field_spectra(hrirs: HRIRSet, freqs_hz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A measured head's response to a spherically isotropic (diffuse) field.

    Averages over the set's measured directions, each weighted by the solid angle it stands for
    (1 / the number of measured directions within 7.5°: sets are denser in places). A set that
    covers only part of the sphere (the Surrey set: the frontal horizontal half-plane) gives
    the field of that part.

    Parameters
    ----------
    hrirs : HRIRSet
    freqs_hz : ndarray, shape (bins,)
        An ``rfftfreq`` grid at ``hrirs.sr``.

    Returns
    -------
    p_left, p_right : ndarray, shape (bins,)
        Power at each ear for unit-power noise from every direction.
    cross : ndarray, shape (bins,), complex
        Cross-spectrum E[L R*] between the ears.
    """

    az, el = np.deg2rad(hrirs.azimuth_deg), np.deg2rad(hrirs.elevation_deg)
    v = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)
    near = np.array([len(p) for p in cKDTree(v).query_ball_point(v, 2 * np.sin(np.radians(7.5)))])
    w = 1.0 / np.maximum(near, 1)
    nfft = 2 * (len(freqs_hz) - 1)
    H = np.fft.rfft(hrirs.ir, nfft, axis=-1)  # (dirs, 2, bins)
    pl = np.einsum("d,db->b", w, np.abs(H[:, 0]) ** 2)
    pr = np.einsum("d,db->b", w, np.abs(H[:, 1]) ** 2)
    c = np.einsum("d,db->b", w, H[:, 0] * np.conj(H[:, 1]))
    return pl / w.sum(), pr / w.sum(), c / w.sum()


def free_field_spectra(freqs_hz, *, mic_distance_m: float, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Diffuse field on two omni microphones ``mic_distance_m`` apart: unit power, coherence sinc(kd)."""
    freqs_hz = np.asarray(freqs_hz, dtype=np.float64)
    gamma = np.sinc(2.0 * freqs_hz * mic_distance_m / c)
    one = np.ones_like(freqs_hz)
    return one, one, gamma.astype(np.complex128)


def diffuse_filters(p_left, p_right, cross, *, taps: int = NOISE_TAPS) -> np.ndarray:
    """Three linear-phase FIRs (3, taps): left = f0 * x1, right = f1 * x1 + f2 * x2.

    With independent unit noises x1, x2 this gives each ear the field's power and the pair its
    cross-spectrum (a Cholesky factor per frequency; Habets & Gannot 2007). The spectra are on
    an ``rfftfreq(2 * taps)`` grid.

    References
    ----------
    E. A. P. Habets and S. Gannot, "Generating sensor signals in isotropic noise fields",
    J. Acoust. Soc. Am. 122(6), 2007.
    """
    n = 2 * taps
    pl, pr = np.maximum(p_left, 1e-12), np.maximum(p_right, 1e-12)
    a = np.sqrt(pl)
    b = np.conj(cross) / a
    cc = np.sqrt(np.maximum(pr - np.abs(b) ** 2, 0.0))
    win = np.hanning(taps + 1)[:taps]
    firs = []
    for spec in (a, b, cc):
        h = np.fft.fftshift(np.fft.irfft(np.asarray(spec, dtype=np.complex128), n))
        firs.append(h[n // 2 - taps // 2 : n // 2 + taps // 2] * win)
    return np.array(firs)


def diffuse_noise(
    noise,
    hrirs: HRIRSet,
    n_samples: int,
    *,
    rng: np.random.Generator | int | None = None,
    taps: int = NOISE_TAPS,
) -> np.ndarray:
    """A binaural diffuse noise field from real recordings, with the head's diffuse-field coherence.

    Two independent excerpts of the recordings (drawn at random) are shaped by
    :func:`diffuse_filters` designed from :func:`diffuse_field_spectra`: each ear gets the head's
    diffuse-field spectrum and the pair its interaural cross-spectrum. (A sum of a few point
    sources is coherent at those sources' delays, and GCC-PHAT locks onto them.)

    Parameters
    ----------
    noise : sequence of ndarray, each shape (samples,)
        Mono noise recordings at ``hrirs.sr``; shorter ones are looped.
    hrirs : HRIRSet
    n_samples : int
    rng : Generator, int or None
    taps : int
        Length of the shaping filters.

    Returns
    -------
    ndarray, shape (2, n_samples), RMS 1 over both ears.
    """
    rng = np.random.default_rng(rng)
    recs = [np.asarray(r, dtype=np.float64).ravel() for r in noise]
    if not recs:
        raise AudioInputError("no noise recordings given; expected at least one mono array")
    need = n_samples + taps - 1
    for i, r in enumerate(recs):
        if r.size == 0:
            raise AudioInputError(f"noise recording {i} is empty")
        if r.size < need:
            recs[i] = np.tile(r, int(np.ceil(need / r.size)))
    freqs = np.fft.rfftfreq(2 * taps, 1.0 / hrirs.sr)
    f = diffuse_filters(*diffuse_field_spectra(hrirs, freqs), taps=taps)

    def excerpt() -> np.ndarray:
        r = recs[rng.integers(len(recs))]
        start = rng.integers(0, r.size - need + 1)
        return r[start : start + need]

    x1, x2 = excerpt(), excerpt()
    left = signal.fftconvolve(x1, f[0], mode="valid")
    right = signal.fftconvolve(x1, f[1], mode="valid") + signal.fftconvolve(x2, f[2], mode="valid")
    out = np.stack([left, right])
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
