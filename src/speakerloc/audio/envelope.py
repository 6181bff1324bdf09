"""Speech envelope: magnitude of the analytic signal per channel, low-passed, resampled to given times.

The envelope is what the mouth opening is correlated with (the paper's E1, E2: one per ear).
|hilbert(y)| is computed at the audio rate, averaged into short blocks (an anti-aliasing boxcar,
which also makes it cheap), low-passed with a zero-phase Butterworth filter below the video's
Nyquist rate, and linearly interpolated at the requested timestamps (the mouth samples' times).

References
----------
Gonzalez-Billandon et al. (2020), Sec. III-B (Hilbert envelope of each channel).
Chandrasekaran et al. (2009), "The natural statistics of audiovisual speech", PLoS Comput Biol
5(7): mouth area and the acoustic envelope are correlated in the 2-7 Hz range.
"""

from __future__ import annotations

import numpy as np
from scipy import fft, signal

from ..errors import AudioInputError
from .io import validate_audio, validate_sr

#: Low-pass cutoff (Hz) of the envelope: speech's syllabic modulations are below it, and it sits
#: under the Nyquist rate of a 25 fps camera (12.5 Hz).
CUTOFF_HZ = 8.0
#: Rate (Hz) the envelope is kept at before interpolation.
ENV_RATE = 200.0


def hilbert_envelope(
    y,
    sr: int,
    *,
    cutoff_hz: float | None = CUTOFF_HZ,
    rate: float = ENV_RATE,
) -> tuple[np.ndarray, float, float]:
    """Low-passed Hilbert envelope at a reduced rate.

    Parameters
    ----------
    y : array_like, shape (channels, samples) or (samples,)
        Audio, float in [-1, 1].
    sr : int
        Sample rate (Hz).
    cutoff_hz : float or None
        Low-pass cutoff (Hz); ``None`` keeps the block-averaged envelope unfiltered.
    rate : float
        Envelope rate (Hz) before interpolation; rounded so that a block is a whole number of samples.

    Returns
    -------
    env : ndarray, shape (channels, blocks), float64
        Envelope (same units as ``y``), one value per block.
    env_rate : float
        Blocks per second (Hz).
    offset : float
        Time (s) of the first block's centre relative to the first audio sample.
    """
    sr = validate_sr(sr)
    y = np.asarray(y)
    if y.ndim == 1:
        y = y[None, :]
    y = validate_audio(y, sr, channels=None, name="audio")
    n = y.shape[1]
    block = max(1, int(round(sr / rate)))
    if n < 2 * block:
        raise AudioInputError(
            f"audio has {n} samples ({n / sr * 1000:.1f} ms); the envelope needs at least "
            f"{2 * block} samples ({2 * block / sr * 1000:.1f} ms)"
        )
    nfft = fft.next_fast_len(n, real=True)
    y = y - y.mean(axis=1, keepdims=True)
    mag = np.abs(signal.hilbert(y, N=nfft, axis=1)[:, :n])
    m = n // block
    env = mag[:, : m * block].reshape(y.shape[0], m, block).mean(axis=2)
    env_rate = sr / block
    if cutoff_hz is not None:
        if not 0 < cutoff_hz < env_rate / 2:
            raise AudioInputError(f"cutoff_hz={cutoff_hz} must be in (0, {env_rate / 2}) Hz")
        sos = signal.butter(4, cutoff_hz, btype="low", fs=env_rate, output="sos")
        padlen = min(3 * (2 * len(sos) + 1), m - 1)
        env = signal.sosfiltfilt(sos, env, axis=1, padlen=padlen)
    return env, env_rate, (block - 1) / 2 / sr


def envelope_at(
    times,
    y,
    sr: int,
    t0: float = 0.0,
    *,
    cutoff_hz: float | None = CUTOFF_HZ,
    rate: float = ENV_RATE,
) -> np.ndarray:
    """Envelope of every channel sampled at ``times``.

    Parameters
    ----------
    times : array_like, shape (n,)
        Times (s) on the audio's clock (e.g. mouth-sample timestamps, plus a lag).
    y : array_like, shape (channels, samples)
    sr : int
    t0 : float
        Time (s) of the first audio sample.

    Returns
    -------
    ndarray, shape (channels, n)
        NaN at times outside the audio (the caller decides what to do with them).
    """
    env, env_rate, off = hilbert_envelope(y, sr, cutoff_hz=cutoff_hz, rate=rate)
    return resample_envelope(times, env, env_rate, t0 + off)


def resample_envelope(times, env: np.ndarray, env_rate: float, env_t0: float) -> np.ndarray:
    """Linear interpolation of an envelope ``(channels, m)`` (first value at ``env_t0``) at ``times``.

    Returns ``(channels, n)``; NaN outside the envelope's time span.
    """
    times = np.asarray(times, dtype=np.float64)
    pos = (times - env_t0) * env_rate
    m = env.shape[1]
    i0 = np.clip(np.floor(pos).astype(np.int64), 0, m - 2)
    frac = pos - i0
    out = env[:, i0] * (1 - frac) + env[:, i0 + 1] * frac
    out[:, (pos < -1e-9) | (pos > m - 1 + 1e-9)] = np.nan
    return out
