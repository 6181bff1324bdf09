"""Audio validation, loading and resampling.

Audio arrays are ``(channels, samples)`` floats in [-1, 1] with ``sr`` in Hz beside them;
channel 0 is the LEFT ear.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
import soundfile as sf
from scipy import signal

from ..atomic import atomic_path
from ..config import SR
from ..errors import AudioInputError
from ..inputs import input_file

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

    path = input_file(path, what="audio file", expected="a WAV or FLAC file", error=AudioInputError)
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


@dataclass(frozen=True)
class AudioInfo:
    """What an audio file holds, read from its header (no samples are decoded).

    Attributes
    ----------
    path : Path
    sr : int
        The file's sample rate (Hz), checked with :func:`validate_sr`.
    channels : int
    frames : int
        Samples per channel.
    """

    path: Path
    sr: int
    channels: int
    frames: int

    @property
    def duration_s(self) -> float:
        return self.frames / self.sr


def audio_info(path, *, channels: int | None = None) -> AudioInfo:
    """Header of an audio file, checked: a regular file, a supported rate, ``channels`` if given.

    Raises
    ------
    AudioInputError
        Missing, a FIFO or directory, unreadable, empty, an unsupported rate or channel count.
    """

    path = input_file(path, what="audio file", expected="a WAV or FLAC file", error=AudioInputError)
    try:
        info = sf.info(str(path))
    except Exception as exc:  # soundfile raises its own LibsndfileError / RuntimeError
        raise AudioInputError(f"cannot read audio file {path}: {exc}") from exc
    sr = validate_sr(info.samplerate, name=f"sample rate of {path.name}")
    if info.frames <= 0:
        raise AudioInputError(f"audio file {path.name} is empty (0 samples)")
    if channels is not None and info.channels != channels:
        raise AudioInputError(f"audio file {path.name} has {info.channels} channel(s), expected {channels}")
    return AudioInfo(path, sr, int(info.channels), int(info.frames))


def resampled_length(frames: int, sr_in: int, sr_out: int) -> int:
    """Samples :func:`resample` makes of ``frames`` samples at ``sr_in`` when going to ``sr_out``."""
    if sr_in == sr_out:
        return int(frames)
    frac = Fraction(sr_out, sr_in).limit_denominator(10_000)
    return -(-int(frames) * frac.numerator // frac.denominator)


def iter_audio_blocks(path, *, sr: int | None = None, block_s: float = 10.0,
                      info: AudioInfo | None = None):
    """Read a long audio file block by block, resampled to ``sr``, in bounded memory.

    The blocks joined are the same samples as :func:`load_audio` (to float rounding): each block
    is resampled with margins of real neighbouring samples wider than the filter, and cut at
    input positions where the rate ratio falls on whole output samples.

    Parameters
    ----------
    path : str or Path
    sr : int or None
        Target rate (Hz); ``None`` keeps the file's.
    block_s : float
        Input seconds per block (memory is about ``block_s * sr * channels * 8`` bytes, times 3).
    info : AudioInfo, optional
        The file's checked header (read again when not given).

    Yields
    ------
    ndarray, shape (channels, samples), float64
        Consecutive blocks at ``sr``.

    Raises
    ------
    AudioInputError
        Unreadable file, or NaN/inf samples (raised at the block holding them).
    """

    info = audio_info(path) if info is None else info
    sr_out = info.sr if sr is None else validate_sr(sr)
    if sr_out == info.sr:
        up = down = 1
    else:
        frac = Fraction(sr_out, info.sr).limit_denominator(10_000)
        up, down = frac.numerator, frac.denominator
    # Block starts are multiples of `down` so that each falls on a whole output sample; the
    # margins (real samples on both sides) are far wider than resample_poly's filter
    # (10 * max(up, down) taps at the upsampled rate, i.e. ~10 input samples).
    block = max(down, int(block_s * info.sr) // down * down)
    margin = 0 if up == down else down * -(-2048 // down)
    name = info.path.name
    try:
        with sf.SoundFile(str(info.path)) as fh:
            for a in range(0, info.frames, block):
                lo, hi = max(0, a - margin), min(info.frames, a + block + margin)
                fh.seek(lo)
                x = fh.read(hi - lo, dtype="float64", always_2d=True).T
                if x.shape[1] < hi - lo:  # the header promised more than the file holds
                    if x.shape[1] <= a - lo:
                        return
                    hi = lo + x.shape[1]
                if not np.all(np.isfinite(x)):
                    raise AudioInputError(
                        f"audio file {name} contains NaN or inf sample(s) near {a / info.sr:.2f} s")
                if up == down:
                    yield np.ascontiguousarray(x[:, a - lo : min(hi, a + block) - lo])
                    continue
                yy = signal.resample_poly(x, up, down, axis=-1, window=("kaiser", 8.0))
                o0 = (a - lo) * up // down
                n_out = resampled_length(min(hi, a + block) - a, info.sr, sr_out)
                yield np.ascontiguousarray(yy[:, o0 : o0 + n_out])
    except AudioInputError:
        raise
    except Exception as exc:  # soundfile raises its own LibsndfileError / RuntimeError
        raise AudioInputError(f"cannot read audio file {info.path}: {exc}") from exc


def save_audio(path, y, sr: int) -> Path:
    """Write ``(channels, samples)`` float audio as 24-bit PCM WAV, atomically."""


    y = validate_audio(y, sr, channels=None)
    path = Path(path)
    with atomic_path(path) as tmp:
        sf.write(str(tmp), np.clip(y, -1.0, 1.0).T, int(sr), subtype="PCM_24", format="WAV")
    return path
