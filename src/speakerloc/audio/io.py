"""Audio validation, loading and resampling.

Audio arrays are ``(channels, samples)`` floats in [-1, 1] with ``sr`` in Hz beside them;
channel 0 is the LEFT ear.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
from scipy import signal

from ..config import SR
from ..errors import AudioInputError

#: Sample rates (Hz) the pipeline accepts as input; anything else is refused with a clear error.
MIN_SR = 8_000
MAX_SR = 192_000


def validate_sr(sr, *, name: str = "sr") -> int:
    """Check a sample rate: a positive integer in [8 kHz, 192 kHz]. Returns it as ``int``."""
    if isinstance(sr, bool) or not isinstance(sr, (int, np.integer, float, np.floating)):
        raise AudioInputError(f"{name} must be a number of Hz, got {type(sr).__name__}")
    if float(sr) != int(sr):
        raise AudioInputError(f"{name} must be a whole number of Hz, got {sr}")
    sr = int(sr)
    if not MIN_SR <= sr <= MAX_SR:
        raise AudioInputError(
            f"unsupported sample rate {sr} Hz: expected {MIN_SR}..{MAX_SR} Hz (pipeline runs at {SR})"
        )
    return sr


def validate_audio(
    y,
    sr=None,
    *,
    channels: int | None = 2,
    min_samples: int = 1,
    name: str = "audio",
) -> np.ndarray:
    """Validate an audio array and return it as C-contiguous float64 ``(channels, samples)``.

    Parameters
    ----------
    y : array_like, shape (channels, samples) or (samples,) when ``channels == 1``
        Floating-point samples in [-1, 1]. Integer arrays are refused: scale them first
        (e.g. ``y / 32768``) so that a silent unit error cannot happen.
    sr : int, optional
        Sample rate (Hz); checked with :func:`validate_sr` when given.
    channels : int or None
        Required number of channels (2 = binaural, channel 0 left). ``None`` accepts any.
    min_samples : int
        Minimum number of samples per channel.

    Raises
    ------
    AudioInputError
        Not an array of floats, wrong shape or channel count, empty or too short, NaN or inf.
    """
    if sr is not None:
        validate_sr(sr)
    if y is None:
        raise AudioInputError(f"{name} is None; expected an array of shape (channels, samples)")
    arr = np.asarray(y)
    if arr.dtype == object or not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise AudioInputError(f"{name} must be a real float array, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.integer) or arr.dtype == bool:
        raise AudioInputError(
            f"{name} has integer dtype {arr.dtype}; expected float samples in [-1, 1] "
            "(divide PCM-16 by 32768)"
        )
    if arr.ndim == 1 and channels == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise AudioInputError(
            f"{name} must be 2-D (channels, samples), got shape {arr.shape}"
        )
    if channels is not None and arr.shape[0] != channels:
        hint = " (did you pass (samples, channels)? transpose it)" if arr.shape[1] == channels else ""
        raise AudioInputError(
            f"{name} has {arr.shape[0]} channel(s), expected {channels}{hint}"
        )
    if arr.shape[1] == 0:
        raise AudioInputError(f"{name} is empty (0 samples)")
    if arr.shape[1] < min_samples:
        raise AudioInputError(f"{name} has {arr.shape[1]} samples, expected at least {min_samples}")
    if not np.all(np.isfinite(arr)):
        n_bad = int(np.sum(~np.isfinite(arr)))
        raise AudioInputError(f"{name} contains {n_bad} NaN or inf sample(s)")
    return np.ascontiguousarray(arr, dtype=np.float64)


def resample(y, sr_in: int, sr_out: int, *, axis: int = -1) -> np.ndarray:
    """Resample with a polyphase anti-aliasing filter (Kaiser window, scipy ``resample_poly``).

    Parameters
    ----------
    y : ndarray, shape (..., samples)
    sr_in, sr_out : int
        Sample rates (Hz).

    Returns
    -------
    ndarray, shape (..., round(samples * sr_out / sr_in))
    """
    sr_in, sr_out = validate_sr(sr_in, name="sr_in"), validate_sr(sr_out, name="sr_out")
    y = np.asarray(y, dtype=np.float64)
    if sr_in == sr_out:
        return y.copy()
    frac = Fraction(sr_out, sr_in).limit_denominator(10_000)
    return signal.resample_poly(y, frac.numerator, frac.denominator, axis=axis, window=("kaiser", 8.0))


def load_audio(
    path,
    *,
    sr: int | None = SR,
    channels: int | None = None,
) -> tuple[np.ndarray, int]:
    """Read an audio file into ``(channels, samples)`` float64, resampled to ``sr``.

    Parameters
    ----------
    path : str or Path
    sr : int or None
        Target rate (Hz); ``None`` keeps the file's rate.
    channels : int or None
        Required channel count after loading; ``1`` downmixes by averaging.

    Returns
    -------
    y : ndarray, shape (channels, samples)
    sr : int
    """
    import soundfile as sf

    path = Path(path)
    if not path.exists():
        raise AudioInputError(f"audio file {path} does not exist")
    try:
        data, file_sr = sf.read(str(path), dtype="float64", always_2d=True)
    except Exception as exc:  # soundfile raises its own LibsndfileError / RuntimeError
        raise AudioInputError(f"cannot read audio file {path}: {exc}") from exc
    y = data.T
    if channels == 1 and y.shape[0] > 1:
        y = y.mean(axis=0, keepdims=True)
    y = validate_audio(y, file_sr, channels=channels, name=f"audio file {path.name}")
    if sr is not None and sr != file_sr:
        y = resample(y, file_sr, sr)
        file_sr = sr
    return y, int(file_sr)


def save_audio(path, y, sr: int) -> Path:
    """Write ``(channels, samples)`` float audio as 24-bit PCM WAV, atomically."""
    import soundfile as sf

    from ..atomic import atomic_path

    y = validate_audio(y, sr, channels=None)
    path = Path(path)
    with atomic_path(path) as tmp:
        sf.write(str(tmp), np.clip(y, -1.0, 1.0).T, int(sr), subtype="PCM_24", format="WAV")
    return path
