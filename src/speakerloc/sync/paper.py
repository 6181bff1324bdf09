"""The paper's R_corr: correlation of a face's mouth area with the speech envelope.

For a window of mouth samples (timestamps ``mouth_t``, values ``mouth_area``) and the audio
around it, :func:`r_corr` returns Pearson's r between the mouth area and the Hilbert envelope of
each audio channel, keeps the channel with the smaller p (the paper's rule), optionally searching
the audio-video lag, and gives two p-values:

- ``p``: the textbook one (Student t with n - 2 degrees of freedom). It assumes independent
  samples; mouth area and envelope are smooth, so at 25 Hz it fires on far more than 5% of
  non-matching windows. Reported because it is what papers report.
- ``p_calibrated``: the same t test with the effective sample size of two autocorrelated series
  (Bartlett 1935; Pyper & Peterman 1998), shrunk when both signals carry their variance at the
  same times (:func:`nonstationary_factor`), then a Šidák correction for the number of
  effectively independent lags searched and channels compared. This is the one to threshold.

Both signals are first detrended by subtracting a Gaussian-weighted moving average (a
high-pass at about ``detrend_hz``, computed on the timestamps so variable frame rates need no
resampling). Without it, the shared slow structure of speech (silence, talk, silence) makes any
two recordings correlate: on the 11 GRID clips, mouth vs. *another* clip's audio gives r = 0.25
on average instead of 0; after it, 0.01, while own-audio r rises from 0.44 to 0.49
(``python benchmarks/mouth.py``).

Cost: :func:`r_corr` computes the Hilbert envelope of the chunk it is given (the expensive
part, one FFT per channel). When several faces are scored against the same audio, compute
:func:`~speakerloc.audio.envelope.hilbert_envelope` once and call :func:`r_corr_env` per face
(about 2 ms for a 2 s window at 25 Hz).

Undefined results: a mouth that never moves (zero variance), silent or constant audio, too few
valid samples or too little overlap return ``CorrResult(defined=False, r=0.0, p=1.0,
p_calibrated=1.0, channel=-1, reason=...)``. r = 0 with ``defined=False`` was chosen over NaN so
that a reward summing R_corr stays a finite number; callers that must tell "no evidence" from
"r = 0" read ``defined``.

References
----------
Gonzalez-Billandon et al. (2020), Sec. III-B: Pearson r between mouth area and the envelopes E1,
E2, the channel with the smaller p; 10 s windows.
Pyper, B. J. & Peterman, R. M. (1998). Comparison of methods to account for autocorrelation in
correlation analyses of fish data. Can. J. Fish. Aquat. Sci. 55, 2127-2140.
Chung, J. S. & Zisserman, A. (2016). Out of time: automated lip sync in the wild (AV offsets of
a few hundred ms in real recordings).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..audio.envelope import CUTOFF_HZ, ENV_RATE, hilbert_envelope, resample_envelope
from ..errors import InputError

#: High-pass (Hz) applied to both signals before correlating (see module docstring).
DETREND_HZ = 1.5
#: Mouth-area standard deviation (normalised units) below which the mouth is "not moving":
#: about the landmark jitter of a still face; a talking mouth is 0.01-0.05.
MIN_MOUTH_STD = 1e-4
#: Envelope standard deviation below which a channel counts as silent.
MIN_ENV_STD = 1e-6


@dataclass(frozen=True)
class CorrResult:
    """Correlation of one face's mouth with the audio over one window.

    Attributes
    ----------
    r : float
        Pearson r at the chosen lag and channel; 0.0 when ``defined`` is False.
    p : float
        Textbook two-sided p (n - 2 dof); 1.0 when undefined.
    p_calibrated : float
        Effective-sample-size p, Šidák-corrected for the lags and channels searched; 1.0 when
        undefined.
    channel : int
        Audio channel used (0 = left); -1 when undefined.
    lag_s : float
        Audio-video lag (s): the audio was read at ``mouth_t + lag_s``; positive = audio late.
    n : int
        Samples correlated.
    n_eff : float
        Effective sample size.
    defined : bool
    reason : str
        Why it is undefined ("" when defined).
    """

    r: float
    p: float
    p_calibrated: float
    channel: int
    lag_s: float = 0.0
    n: int = 0
    n_eff: float = 0.0
    defined: bool = True
    reason: str = ""

    def significant(self, alpha: float = 0.05) -> bool:
        """Defined, positive r and ``p_calibrated < alpha``."""
        return bool(self.defined and self.r > 0 and self.p_calibrated < alpha)


def _undefined(reason: str, *, lag_s: float = 0.0, n: int = 0) -> CorrResult:
    return CorrResult(0.0, 1.0, 1.0, -1, lag_s=lag_s, n=n, n_eff=0.0, defined=False, reason=reason)


def pearson_p(r, n) -> np.ndarray:
    """Two-sided p of Pearson's r with ``n`` (possibly effective, fractional) samples."""
    r = np.clip(np.asarray(r, dtype=np.float64), -1 + 1e-12, 1 - 1e-12)
    df = np.maximum(np.asarray(n, dtype=np.float64) - 2, 1.0)
    t = r * np.sqrt(df / (1 - r * r))
    return 2 * stats.t.sf(np.abs(t), df)


def _autocorr(x: np.ndarray, kmax: int) -> np.ndarray:
    """Sample autocorrelation of a centred series at lags 1..kmax."""
    n = len(x)
    f = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[: kmax + 1]
    return ac[1:] / max(ac[0], 1e-300)


def effective_n(x, y) -> float:
    """Effective number of independent pairs for the correlation of two autocorrelated series.

    ``1/n_eff = 1/n + (2/n) * sum_k (n-k)/n * rho_x(k) * rho_y(k)``, k = 1..n/5
    (Pyper & Peterman 1998), clipped to [3, n].

    Parameters
    ----------
    x, y : array_like, shape (n,)
        Evenly sampled, finite.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = len(x)
    if n < 4:
        return float(n)
    kmax = max(1, n // 5)
    rx = _autocorr(x - x.mean(), kmax)
    ry = _autocorr(y - y.mean(), kmax)
    k = np.arange(1, kmax + 1)
    s = np.sum((n - k) / n * rx * ry)
    inv = 1.0 / n + 2.0 / n * s
    return float(np.clip(1.0 / max(inv, 1e-12), 3.0, n))


def nonstationary_factor(t, x, y, *, sigma_s: float = 0.25) -> float:
    """Shrink factor (<= 1) of the effective sample size when both signals are loud at the same times.

    ``mean(vx) * mean(vy) / mean(vx * vy)``, with ``vx, vy`` the local variances (Gaussian
    smoothing of ``x**2``, ``y**2`` over ``sigma_s``). It is 1 for stationary signals and drops
    when, as in GRID clips, every recording talks in the middle and is silent at the ends: the
    correlation is then carried by fewer samples than the stationary formula assumes.
    ``sigma_s`` = 0.25 s (about a syllable) was chosen on the shared GRID clips: 0.4 s left 7.3%
    false positives on non-matching GRID pairs, 0.25 s gives 5.5% with the same power.
    """
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    d = (t[:, None] - t[None, :]) / sigma_s
    w = np.exp(-0.5 * d * d)
    w /= w.sum(axis=1, keepdims=True)
    vx, vy = w @ (x * x), w @ (y * y)
    den = float(np.mean(vx * vy))
    if den <= 0:
        return 1.0
    return float(min(1.0, np.mean(vx) * np.mean(vy) / den))


def _detrend_matrix(t: np.ndarray, valid: np.ndarray, hz: float | None) -> np.ndarray | None:
    """Row-normalised Gaussian smoothing weights (n, n) over valid samples; None = no detrend."""
    if hz is None or hz <= 0:
        return None
    sigma = np.sqrt(np.log(2) / 2) / (np.pi * hz)  # -3 dB of the complementary high-pass at hz
    d = (t[:, None] - t[None, :]) / sigma
    w = np.exp(-0.5 * d * d) * valid[None, :]
    return w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)


def _prep_mouth(mouth_t, mouth_area):
    t = np.asarray(mouth_t, dtype=np.float64).ravel()
    m = np.asarray(mouth_area, dtype=np.float64).ravel()
    if t.shape != m.shape:
        raise InputError(f"mouth_t {t.shape} and mouth_area {m.shape} must have the same length")
    if t.size and not np.all(np.isfinite(t)):
        raise InputError("mouth_t contains NaN or inf; expected finite timestamps (s)")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise InputError("mouth_t must be strictly increasing (s)")
    return t, m


def _lag_core(t, m, env, env_rate, env_t0, lags, *, detrend_hz, min_samples, min_coverage, min_std, lag_s):
    """Detrended r at every lag and channel, or a :class:`CorrResult` saying why it is undefined.

    Returns ``(r (lags, channels), live (channels,), mz (n,), ez (lags, channels, n), tv (n,), n)``.
    """
    n_all = len(t)
    if n_all < min_samples:
        return _undefined(f"{n_all} mouth samples, need at least {min_samples}", lag_s=lag_s, n=n_all)
    # envelope at every lag: (lags, channels, n)
    e = np.stack([resample_envelope(t + lg, env, env_rate, env_t0) for lg in lags])
    valid = np.isfinite(m) & np.all(np.isfinite(e), axis=(0, 1))
    n = int(valid.sum())
    if n < max(min_samples, min_coverage * n_all):
        why = "face missing" if np.sum(np.isfinite(m)) < min_coverage * n_all else "audio does not cover the window"
        return _undefined(f"{n} of {n_all} samples usable ({why})", lag_s=lag_s, n=n)
    tv, mv, ev = t[valid], m[valid], e[:, :, valid]
    if np.std(mv) < min_std:
        return _undefined(f"mouth does not move (std {np.std(mv):.2g} < {min_std:g})", lag_s=lag_s, n=n)
    w = _detrend_matrix(tv, np.ones(n, bool), detrend_hz)
    if w is not None:
        mv = mv - w @ mv
        ev = ev - np.einsum("ij,lcj->lci", w, ev)
    mz = mv - mv.mean()
    ez = ev - ev.mean(axis=2, keepdims=True)
    sm = np.sqrt(np.sum(mz * mz))
    se = np.sqrt(np.sum(ez * ez, axis=2))  # (lags, channels)
    live = np.all(se / np.sqrt(n) >= MIN_ENV_STD, axis=0)  # channels that are not silent
    if sm / np.sqrt(n) < min_std * 0.1:
        return _undefined("mouth does not move once slow drift is removed", lag_s=lag_s, n=n)
    if not np.any(live):
        return _undefined("audio is silent or constant over the window", lag_s=lag_s, n=n)
    r = np.einsum("i,lci->lc", mz, ez) / (sm * np.maximum(se, 1e-300))
    r[:, ~live] = -np.inf
    return r, live, mz, ez, tv, n


def r_corr_env(
    mouth_t,
    mouth_area,
    env,
    env_rate: float,
    env_t0: float,
    *,
    lag_s: float = 0.0,
    max_lag_s: float = 0.0,
    lag_step_s: float = 0.01,
    detrend_hz: float | None = DETREND_HZ,
    min_samples: int = 10,
    min_coverage: float = 0.5,
    min_std: float = MIN_MOUTH_STD,
) -> CorrResult:
    """:func:`r_corr` on a precomputed envelope (from :func:`~speakerloc.audio.envelope.hilbert_envelope`).

    Parameters
    ----------
    env : ndarray, shape (channels, m)
        Envelope samples at ``env_rate`` Hz, the first at time ``env_t0`` (s).

    See :func:`r_corr` for the rest.
    """
    t, m = _prep_mouth(mouth_t, mouth_area)
    env = np.atleast_2d(np.asarray(env, dtype=np.float64))
    if env.ndim != 2 or env.shape[1] < 2:
        raise InputError(f"env must be (channels, samples) with >= 2 samples, got {env.shape}")
    if max_lag_s < 0 or lag_step_s <= 0:
        raise InputError(f"max_lag_s must be >= 0 and lag_step_s > 0, got {max_lag_s}, {lag_step_s}")
    n_all = len(t)
    if n_all < min_samples:
        return _undefined(f"{n_all} mouth samples, need at least {min_samples}", lag_s=lag_s, n=n_all)
    n_half = int(np.floor(max_lag_s / lag_step_s + 1e-9))
    lags = lag_s + lag_step_s * np.arange(-n_half, n_half + 1)
    core = _lag_core(t, m, env, env_rate, env_t0, lags, detrend_hz=detrend_hz, min_samples=min_samples,
                     min_coverage=min_coverage, min_std=min_std, lag_s=lag_s)
    if isinstance(core, CorrResult):
        return core
    r, live, mz, ez, tv, n = core
    best_lag = np.argmax(r, axis=0)  # per channel: the lag with the largest positive r
    r_ch = r[best_lag, np.arange(r.shape[1])]
    ch = int(np.argmax(np.where(live, np.abs(r_ch), -np.inf)))  # smaller p = larger |r| (same n)
    li = int(best_lag[ch])
    rr = float(np.clip(r_ch[ch], -1.0, 1.0))
    p = float(pearson_p(rr, n))
    n_eff = effective_n(mz, ez[li, ch]) * nonstationary_factor(tv, mz, ez[li, ch])
    n_eff = float(np.clip(n_eff, 3.0, n))
    p_eff = float(pearson_p(rr, n_eff))
    duration = max(tv[-1] - tv[0], 1e-9)
    # Lags closer than the decorrelation time (duration / n_eff) are not independent tries; the
    # factor 2 was calibrated on non-matching pairs of the shared clips (oscillatory
    # cross-correlations of band-passed signals decorrelate faster than the envelope).
    m_lags = 1.0 + 2.0 * (lags[-1] - lags[0]) * n_eff / duration if len(lags) > 1 else 1.0
    m_lags = min(m_lags, float(len(lags)))
    n_live = int(live.sum())
    if n_live > 1:
        cc = np.corrcoef(ez[li][live])
        rho = float(np.mean(np.abs(cc[np.triu_indices(n_live, 1)])))
        m_ch = 1.0 + (n_live - 1) * (1.0 - rho * rho)
    else:
        m_ch = 1.0
    p_cal = float(-np.expm1(m_lags * m_ch * np.log1p(-min(p_eff, 1 - 1e-16))))
    return CorrResult(rr, p, min(max(p_cal, p_eff), 1.0), ch, lag_s=float(lags[li]), n=n,
                      n_eff=n_eff, defined=True)


def r_corr(
    mouth_t,
    mouth_area,
    audio,
    sr: int,
    audio_t0: float = 0.0,
    *,
    lag_s: float = 0.0,
    max_lag_s: float = 0.0,
    lag_step_s: float = 0.01,
    cutoff_hz: float = CUTOFF_HZ,
    detrend_hz: float | None = DETREND_HZ,
    min_samples: int = 10,
    min_coverage: float = 0.5,
    min_std: float = MIN_MOUTH_STD,
) -> CorrResult:
    """R_corr of one face over one window: mouth area vs. the speech envelope.

    Parameters
    ----------
    mouth_t : array_like, shape (n,)
        Mouth sample times (s), strictly increasing, on the audio's clock.
    mouth_area : array_like, shape (n,)
        Normalised mouth area; NaN where the face was not measured (those samples are skipped).
    audio : array_like, shape (channels, samples) or (samples,)
        The audio around the window (binaural: channel 0 left), float in [-1, 1]. It should cover
        ``[mouth_t[0] + lag_s - max_lag_s, mouth_t[-1] + lag_s + max_lag_s]``; uncovered mouth
        samples are dropped.
    sr : int
        Audio sample rate (Hz).
    audio_t0 : float
        Time (s) of the first audio sample.
    lag_s : float
        Audio-video lag (s) to apply (positive = the audio is late), e.g. a calibrated constant.
    max_lag_s : float
        Also search lags in ``lag_s ± max_lag_s`` in steps of ``lag_step_s``; the p-values are
        corrected for the search. 0 (default) = no search, the cheap per-step call.
    cutoff_hz : float
        Envelope low-pass (Hz).
    detrend_hz : float or None
        High-pass both signals at about this frequency first (Hz); None to skip.
    min_samples, min_coverage : int, float
        Fewer usable samples than ``max(min_samples, min_coverage * n)`` -> undefined.
    min_std : float
        Mouth-area standard deviation under which the mouth counts as still -> undefined.

    Returns
    -------
    CorrResult
        ``defined=False`` (with r = 0.0, p = 1.0, and a ``reason``) for a still mouth, silent
        audio, a missing face or too little overlap; never NaN.

    Raises
    ------
    InputError, AudioInputError
        Malformed arrays (shape mismatch, NaN timestamps, NaN audio, bad sample rate).

    Examples
    --------
    >>> res = r_corr(frame_times, areas, chunk.samples, chunk.sr, chunk.t0)  # doctest: +SKIP
    >>> reward = res.r if res.defined else 0.0                              # doctest: +SKIP
    """
    env, env_rate, off = hilbert_envelope(audio, sr, cutoff_hz=cutoff_hz, rate=ENV_RATE)
    return r_corr_env(
        mouth_t, mouth_area, env, env_rate, audio_t0 + off, lag_s=lag_s, max_lag_s=max_lag_s,
        lag_step_s=lag_step_s, detrend_hz=detrend_hz, min_samples=min_samples,
        min_coverage=min_coverage, min_std=min_std,
    )


@dataclass(frozen=True)
class WindowCorr:
    """One window's result: ``[t0, t1)`` in s and its :class:`CorrResult`."""

    t0: float
    t1: float
    result: CorrResult


def windows(t_start: float, t_end: float, *, window_s: float, hop_s: float) -> list[tuple[float, float]]:
    """Window edges ``[(t0, t1), ...]`` covering ``[t_start, t_end]``.

    A window longer than the span gives one window, the whole span.
    """
    if window_s <= 0 or hop_s <= 0:
        raise InputError(f"window_s and hop_s must be positive, got {window_s}, {hop_s}")
    span = t_end - t_start
    if window_s >= span:
        return [(t_start, t_end)]
    out = []
    k = 0
    while True:
        a = t_start + k * hop_s
        if a + window_s > t_end + 1e-9:
            break
        out.append((a, a + window_s))
        k += 1
    return out


def correlate_windows(
    mouth_t,
    mouth_area,
    env,
    env_rate: float,
    env_t0: float,
    *,
    window_s: float = 10.0,
    hop_s: float = 1.0,
    lag_s: float = 0.0,
    max_lag_s: float = 0.0,
    **kwargs,
) -> list[WindowCorr]:
    """:func:`r_corr_env` over sliding windows of the mouth signal.

    Windows are placed on the mouth timestamps (``[t0, t1)``); a window longer than the signal is
    the whole signal. Extra keywords go to :func:`r_corr_env`.
    """
    t, m = _prep_mouth(mouth_t, mouth_area)
    if t.size == 0:
        raise InputError("no mouth samples to correlate")
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.04
    out = []
    for a, b in windows(float(t[0]), float(t[-1]) + dt, window_s=window_s, hop_s=hop_s):
        sel = (t >= a - 1e-9) & (t < b - 1e-9)
        res = r_corr_env(t[sel], m[sel], env, env_rate, env_t0, lag_s=lag_s, max_lag_s=max_lag_s, **kwargs)
        out.append(WindowCorr(a, b, res))
    return out


def estimate_lag(
    mouth_t,
    mouth_area,
    env,
    env_rate: float,
    env_t0: float,
    *,
    max_lag_s: float = 0.3,
    lag_step_s: float = 0.01,
    window_s: float = 10.0,
    hop_s: float | None = None,
    detrend_hz: float | None = DETREND_HZ,
) -> tuple[float, np.ndarray, np.ndarray]:
    """Audio-video lag maximising the mean r over windows.

    Returns
    -------
    lag_s : float
        Best lag (s), refined by a parabola through the peak and its neighbours; positive =
        audio late.
    lags : ndarray, shape (k,)
    mean_r : ndarray, shape (k,)
        Mean r over windows (best channel) at each lag; NaN where no window was defined.
    """
    t, m = _prep_mouth(mouth_t, mouth_area)
    n_half = int(np.floor(max_lag_s / lag_step_s + 1e-9))
    lags = lag_step_s * np.arange(-n_half, n_half + 1)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.04
    edges = windows(float(t[0]), float(t[-1]) + dt, window_s=window_s, hop_s=hop_s or window_s)
    rs = np.full((len(edges), len(lags)), np.nan)
    for wi, (a, b) in enumerate(edges):
        sel = (t >= a - 1e-9) & (t < b - 1e-9)
        for li, lg in enumerate(lags):
            res = r_corr_env(t[sel], m[sel], env, env_rate, env_t0, lag_s=float(lg), detrend_hz=detrend_hz)
            if res.defined:
                rs[wi, li] = res.r
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean_r = np.nanmean(rs, axis=0)
    if not np.any(np.isfinite(mean_r)):
        return 0.0, lags, mean_r
    i = int(np.nanargmax(mean_r))
    best = float(lags[i])
    if 0 < i < len(lags) - 1 and np.all(np.isfinite(mean_r[i - 1 : i + 2])):
        y0, y1, y2 = mean_r[i - 1 : i + 2]
        den = y0 - 2 * y1 + y2
        if den < 0:
            best += float(0.5 * (y0 - y2) / den) * lag_step_s
    return best, lags, mean_r


def active_speaker(
    results: Sequence[CorrResult],
    *,
    alpha: float = 0.05,
    require_significant: bool = True,
) -> int | None:
    """Index of the face that is talking in one window, or None.

    The face with the largest positive r among the defined results; with
    ``require_significant`` that face must also have ``p_calibrated < alpha``, else nobody is
    talking (None).
    """
    best, best_r = None, 0.0
    for i, res in enumerate(results):
        if res.defined and res.r > best_r:
            best, best_r = i, res.r
    if best is not None and require_significant and not results[best].p_calibrated < alpha:
        return None
    return best


#: Lag search of the per-face lag tracker (s): real recordings and a robot's own camera and
#: microphones put the audio up to a few hundred ms off the video (Chung & Zisserman 2016).
TRACK_MAX_LAG_S = 0.3
#: Step (s) of the lag grid searched by the tracker: 20 ms, half a 25 frames/s video frame.
TRACK_LAG_STEP_S = 0.02
#: Forgetting time constant (s) of a tracker's accumulated r-vs-lag curve: a lag is a property
#: of a recording chain, constant over minutes, so the curve is averaged over many windows.
TRACK_TAU_S = 20.0


def lag_curve(
    mouth_t,
    mouth_area,
    env,
    env_rate: float,
    env_t0: float,
    lags,
    *,
    detrend_hz: float | None = DETREND_HZ,
    min_samples: int = 10,
    min_coverage: float = 0.5,
    min_std: float = MIN_MOUTH_STD,
) -> tuple[np.ndarray, int]:
    """Detrended r (best channel) of one window at every lag of ``lags``.

    Parameters
    ----------
    mouth_t, mouth_area : array_like, shape (n,)
        As in :func:`r_corr`.
    env : ndarray, shape (channels, m)
        Envelope at ``env_rate`` Hz from time ``env_t0`` (s).
    lags : array_like, shape (k,)
        Audio-video lags (s, positive = audio late) to evaluate.

    Returns
    -------
    r : ndarray, shape (k,)
        r at each lag, the larger over channels; all NaN when the window is undefined (still
        mouth, silent audio, too few samples).
    n : int
        Samples correlated (0 when undefined).
    """
    t, m = _prep_mouth(mouth_t, mouth_area)
    env = np.atleast_2d(np.asarray(env, dtype=np.float64))
    lags = np.asarray(lags, dtype=np.float64).ravel()
    core = _lag_core(t, m, env, env_rate, env_t0, lags, detrend_hz=detrend_hz, min_samples=min_samples,
                     min_coverage=min_coverage, min_std=min_std, lag_s=0.0)
    if isinstance(core, CorrResult):
        return np.full(lags.size, np.nan), 0
    r, _, _, _, _, n = core
    return np.clip(np.max(r, axis=1), -1.0, 1.0), int(n)


class LagTracker:
    """Audio-video lag of one face (or one body), followed over time.

    Each window's r-vs-lag curve (:func:`lag_curve`) is Fisher-z transformed, weighted by its
    samples and added to an exponentially forgotten sum (time constant ``tau_s``); the lag is the
    peak of that sum, refined by a parabola. Averaging over windows is what makes the lag search
    honest: a single 1.6 s window's peak over ±300 ms is mostly chance (and searching it per
    window would hand every silent face a positive r), while the accumulated curve of a face
    that talks peaks at its true offset and stays there.

    Parameters
    ----------
    max_lag_s, step_s : float
        Lag grid ``-max_lag_s..max_lag_s`` (s).
    tau_s : float
        Forgetting time constant (s).
    prior_lag_s : float
        Lag (s) returned until some evidence has been accumulated.
    min_weight : float
        Accumulated weight (effective samples) before the curve's peak is trusted.
    switch_z : float
        Hysteresis: once a peak is followed, the lag moves to another peak of the curve only when
        that one's mean Fisher z is higher by this much. Speech has a syllable rhythm, so a
        face's curve has side peaks ~0.4 s from the true lag that chance lifts past it now and
        then (lrs2/00024 in the perception scene: +0.28 s, its own lag, and -0.13 s); a lag is a
        property of the recording chain and does not jump. 0 = always the highest peak.
    holdout_s : float
        A window's curve joins the sum only once it is this old (s), so the lag returned for
        a window was estimated on *earlier* data. With ``holdout_s`` >= the window length, the
        r read at that lag is not the maximum over lags of the same samples, and its null
        distribution is that of a single fixed lag: on non-matching pairs of the shared clips
        the in-window peak over ±300 ms raised z by 0.85 and the calibrated test fired in 20 %
        of the windows; held out, 4 %. 0 = use every curve at once (the lag of a talking face
        is found a window sooner, but its r is biased upward).
    """

    def __init__(self, *, max_lag_s: float = TRACK_MAX_LAG_S, step_s: float = TRACK_LAG_STEP_S,
                 tau_s: float = TRACK_TAU_S, prior_lag_s: float = 0.0, min_weight: float = 30.0,
                 holdout_s: float = 0.0, switch_z: float = 0.0):
        if not (max_lag_s >= 0 and step_s > 0 and tau_s > 0):
            raise InputError(f"max_lag_s >= 0, step_s > 0 and tau_s > 0 expected, got {max_lag_s}, {step_s}, {tau_s}")
        n_half = int(np.floor(max_lag_s / step_s + 1e-9))
        self.lags = prior_lag_s + step_s * np.arange(-n_half, n_half + 1)
        self.tau_s = float(tau_s)
        self.prior_lag_s = float(prior_lag_s)
        self.min_weight = float(min_weight)
        self.holdout_s = float(holdout_s)
        self.switch_z = float(switch_z)
        self._peak: int | None = None
        self._z = np.zeros(self.lags.size)
        self._w = 0.0
        self._t = None
        self._pending: list = []

    def update(self, t: float, r: np.ndarray, n: int, *, weight: float = 1.0) -> float:
        """Add one window's curve ``r`` (shape of :attr:`lags`, NaN = undefined) of ``n`` samples, ending at ``t`` (s).

        ``weight`` (in [0, 1]) scales the window's samples: how likely the face was talking in it
        (:func:`speakerloc.sync.decision.talk_weights`), so that the windows where it was silent
        or someone else talked add little to its curve.
        """
        r = np.asarray(r, dtype=np.float64)
        w = float(n) * float(weight)
        if w > 0 and np.all(np.isfinite(r)):
            self._pending.append((float(t), w * np.arctanh(np.clip(r, -0.999, 0.999)), w))
        while self._pending and float(t) - self._pending[0][0] >= self.holdout_s - 1e-9:
            tc, z, w = self._pending.pop(0)
            if self._t is not None and tc > self._t:
                decay = math.exp(-(tc - self._t) / self.tau_s)
                self._z *= decay
                self._w *= decay
            self._t = tc if self._t is None else max(self._t, tc)
            self._z += z
            self._w += w
        if self._w >= self.min_weight and self.lags.size > 1:
            c = self.curve
            i = int(np.argmax(c))
            if self._peak is not None and self.switch_z > 0:
                # the followed peak, wherever it drifted (a local maximum within two steps)
                lo, hi = max(0, self._peak - 2), min(c.size, self._peak + 3)
                j = lo + int(np.argmax(c[lo:hi]))
                if c[i] - c[j] < self.switch_z:
                    i = j
            self._peak = i
        return self.lag_s

    @property
    def weight(self) -> float:
        """Accumulated (forgotten) number of samples behind the curve."""
        return self._w

    @property
    def curve(self) -> np.ndarray:
        """Mean Fisher z at each lag (zeros before any evidence)."""
        return self._z / self._w if self._w > 0 else np.zeros_like(self._z)

    @property
    def lag_s(self) -> float:
        """Current lag estimate (s); ``prior_lag_s`` until ``min_weight`` samples were seen."""
        if self._w < self.min_weight or self.lags.size == 1:
            return self.prior_lag_s
        c = self.curve
        i = int(np.argmax(c)) if self._peak is None else self._peak
        best = float(self.lags[i])
        if 0 < i < c.size - 1:
            y0, y1, y2 = c[i - 1 : i + 2]
            den = y0 - 2 * y1 + y2
            if den < 0:
                best += float(0.5 * (y0 - y2) / den) * float(self.lags[1] - self.lags[0])
        return best
