"""Enhancement metrics from the field's libraries.

* SI-SDR (scale-invariant signal-to-distortion ratio, Le Roux et al. 2019) by ``fast-bss-eval``;
* STOI (short-time objective intelligibility, Taal et al. 2011) by ``pystoi``;
* WER of an offline recogniser, PocketSphinx (its shipped US-English model), scored by ``jiwer``.

References
----------
J. Le Roux, S. Wisdom, H. Erdogan, J. R. Hershey, "SDR – half-baked or well done?", ICASSP 2019.
R. Scheibler, "SDR – medium rare with fast computations", ICASSP 2022 (fast-bss-eval).
C. H. Taal, R. C. Hendriks, R. Heusdens, J. Jensen, "An algorithm for intelligibility prediction
of time-frequency weighted noisy speech", IEEE TASLP 19(7), 2011. D. Huggins-Daines et al.,
"PocketSphinx: a free, real-time continuous speech recognition system for hand-held devices",
ICASSP 2006.
"""

from __future__ import annotations

import re
from functools import lru_cache

import jiwer
import numpy as np
from pocketsphinx import Decoder
from pystoi import stoi as _stoi

from ..audio.io import resample, validate_audio, validate_sr
from ..errors import AudioInputError

#: Largest shift (s) searched by :func:`align` (beamformers with a causal delay, e.g.
#: pyroomacoustics' time-domain MVDR with its 30 ms constraint delay).
MAX_SHIFT_S = 0.06


def _pair(ref, est, name: str) -> tuple[np.ndarray, np.ndarray]:
    r = validate_audio(np.atleast_2d(ref), channels=1, name=f"{name} reference")[0]
    e = validate_audio(np.atleast_2d(est), channels=1, name=f"{name} estimate")[0]
    if r.size != e.size:
        raise AudioInputError(f"{name}: reference has {r.size} samples, estimate {e.size}; expected equal")
    if not np.any(r):
        raise AudioInputError(f"{name}: the reference is silent")
    return r, e


def si_sdr(ref, est) -> float:
    """SI-SDR (dB) of ``est`` against ``ref`` (both mono, same length), by ``fast_bss_eval``."""
    import fast_bss_eval  # lazy: 1.3 s to import (it loads torch), needed by si_sdr only

    r, e = _pair(ref, est, "SI-SDR")
    return float(fast_bss_eval.si_sdr(r[None, :], e[None, :], zero_mean=True)[0])


def stoi(ref, est, sr: int) -> float:
    """STOI (0..1) of ``est`` against the clean ``ref`` (``pystoi``, resampled to 10 kHz inside)."""

    r, e = _pair(ref, est, "STOI")
    return float(_stoi(r, e, validate_sr(sr), extended=False))


def align(ref, est, sr: int, *, max_shift_s: float = MAX_SHIFT_S) -> np.ndarray:
    """``est`` shifted by the lag (within ±``max_shift_s``) that best correlates it with ``ref``.

    Every output is scored after this, ours included: SI-SDR is not shift-invariant, and a
    beamformer's causal delay is not an error.
    """
    r, e = _pair(ref, est, "align")
    n = r.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    cc = np.fft.irfft(np.fft.rfft(e, nfft) * np.conj(np.fft.rfft(r, nfft)), nfft)
    k = int(max_shift_s * sr)
    lags = np.r_[np.arange(0, k + 1), np.arange(-k, 0)]
    lag = int(lags[np.argmax(cc[lags])])
    out = np.zeros(n)
    if lag >= 0:
        out[: n - lag] = e[lag:]
    else:
        out[-lag:] = e[: n + lag]
    return out


#: The recogniser's input rate (Hz): PocketSphinx's default US-English model is 16 kHz.
ASR_SR = 16_000


@lru_cache(maxsize=1)
def _decoder():
    return Decoder(samprate=ASR_SR, loglevel="FATAL")


def transcribe(y, sr: int) -> str:
    """What PocketSphinx (its shipped US-English model) hears in mono ``y``; lower case words."""
    y = validate_audio(np.atleast_2d(y), sr, channels=1, name="speech")[0]
    if sr != ASR_SR:
        y = resample(y, sr, ASR_SR)
    peak = float(np.max(np.abs(y)))
    if peak <= 0:
        return ""
    pcm = np.round(y / peak * 0.9 * 32767).astype("<i2")  # level does not matter to the decoder
    d = _decoder()
    d.start_utt()
    d.process_raw(pcm.tobytes(), full_utt=True)
    d.end_utt()
    h = d.hyp()
    return h.hypstr.lower() if h is not None else ""


def normalise_text(s: str) -> str:
    """Lower case, letters, digits and apostrophes only, single spaces."""
    return " ".join(re.sub(r"[^a-z0-9' ]+", " ", s.lower()).split())


def wer(reference: str, hypothesis: str) -> float:
    """Word error rate of ``hypothesis`` against ``reference`` (``jiwer``), after :func:`normalise_text`."""

    r, h = normalise_text(reference), normalise_text(hypothesis)
    if not r:
        raise AudioInputError("WER: the reference transcript is empty")
    return float(jiwer.wer(r, h if h else ""))
