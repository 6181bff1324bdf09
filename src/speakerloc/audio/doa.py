"""Classic binaural localisation baselines behind one registry (pyroomacoustics-doa style).

Every method is a :class:`Localiser` subclass with a registry name; :func:`make_localiser` builds
one by name. All return an :class:`Estimate`: a front-hemifield ego azimuth (degrees, positive to
the LEFT), because two microphones cannot tell a source in front from its mirror image behind.

Methods
-------
``"gcc-phat"``  :class:`GccPhat` — band-limited GCC-PHAT (PHAT-β, β = 0.8 by default) interaural
                time difference, sub-sample peak, mapped to azimuth through a :class:`~speakerloc.audio.headmodel.HeadModel`.
``"srp-phat"``  :class:`SrpPhat` — pyroomacoustics ``doa.algorithms["SRP"]`` (steered response
                power with phase transform) on a two-microphone line array.
``"music"``     :class:`NormMusic` — pyroomacoustics ``doa.algorithms["NormMUSIC"]`` (MUSIC with
                frequency normalisation).
``"bayes"``     :class:`BayesMap` — the paper's Bayesian azimuth map over gammatone ITD beams
                (:mod:`speakerloc.audio.attention`), read out from a still head.

Head models and the pyroomacoustics adapters
--------------------------------------------
pyroomacoustics steers a free-field array. A two-microphone pair only measures one delay, so a
free-field steering direction is one-to-one with an ITD: ``itd = D sin(θ_ff) / c``. The adapters
therefore steer a virtual free-field pair whose aperture ``D = c · search_max_itd(head_model)``
(1.2 × the head's largest ITD, at least 1 ms) spans the head's whole ITD range, and map the winning direction back through the head model
(``head_model.azimuth(itd)``). With ``FreeFieldHead(0.145)`` this is exactly the textbook use of
pyroomacoustics on the iCub's two microphones; with a measured or spherical head, the same search
gives azimuths in that head's own geometry. The steering grid is uniform in ITD (``sin θ_ff``) so
resolution does not collapse towards the sides.

Extending the registry
----------------------
``register_method("name", factory)`` adds a method; ``register_method("model:", factory)`` adds a
prefix hook: ``make_localiser("model:runs/x/model.pt", ...)`` then calls
``factory("runs/x/model.pt", head_model=..., sr=..., **options)``. The ``"model:"`` prefix is
resolved lazily by importing :mod:`speakerloc.localiser`, which is expected to register it.

References
----------
C. Knapp, G. Carter, "The generalized correlation method for estimation of time delay",
IEEE Trans. ASSP 24(4), 1976 (GCC-PHAT).
K. D. Donohue, J. Hannemann, H. G. Dietz, "Performance of phase transform for detecting sound
sources with microphone arrays in reverberant and noisy environments", Signal Processing 87(7),
2007 (PHAT-β).
J. DiBiase, H. Silverman, M. Brandstein, "Robust localization in reverberant rooms", in
*Microphone Arrays*, Springer 2001 (SRP-PHAT).
R. Schmidt, "Multiple emitter location and signal parameter estimation", IEEE Trans. AP 34(3), 1986;
D. Salvati, C. Drioli, G. L. Foresti, "Incoherent frequency fusion for broadband steered response
power algorithms in noisy environments", IEEE SPL 21(5), 2014 (normalised MUSIC).
R. Scheibler, E. Bezzam, I. Dokmanić, "Pyroomacoustics", ICASSP 2018.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..config import SPEED_OF_SOUND, SR
from ..errors import AudioInputError, InputError
from .headmodel import FreeFieldHead, HeadModel, mirror_to_front, wrap_deg
from .io import validate_audio, validate_sr

__all__ = [
    "Estimate",
    "Localiser",
    "GccPhat",
    "SrpPhat",
    "NormMusic",
    "BayesMap",
    "gcc_phat",
    "methods",
    "register_method",
    "make_localiser",
    "available_methods",
]

#: Azimuth grid (deg) on which every method reports its spatial spectrum.
SPECTRUM_GRID_DEG = np.linspace(-90.0, 90.0, 181)

#: Every method searches delays up to at least this (s): wider than any human or dummy head, so
#: that a head model narrower than the real head saturates at ±90° instead of aliasing.
MIN_SEARCH_ITD_S = 1.0e-3

#: Below this RMS a segment is treated as silence (no direction can be read from it).
SILENCE_RMS = 1e-7


@dataclass(frozen=True, eq=False)
class Estimate:
    """One localisation result.

    Attributes
    ----------
    azimuth_ego_deg : float
        Direction relative to the head (deg, positive left). In [-90, 90] for front-only methods.
    confidence : float or None
        Method-specific score in [0, 1]; higher is more certain (not a calibrated probability).
        None for a method that gives no score ("bayes").
    elevation_deg : float or None
        Elevation (deg, positive up) for methods that estimate it; None otherwise.
    pan_deg : float
        Head pan (deg) when the audio was taken, so that ``azimuth_world_deg`` can be formed.
    front_only : bool
        True when the method cannot tell front from back (the estimate is folded to the front).
    spectrum : ndarray, shape (181,), optional
        The method's spatial score on :data:`SPECTRUM_GRID_DEG` (front azimuths, 1° steps),
        scaled to a maximum of 1.
    """

    azimuth_ego_deg: float
    confidence: float | None
    elevation_deg: float | None = None
    pan_deg: float = 0.0
    front_only: bool = True
    spectrum: np.ndarray | None = None

    @property
    def azimuth_world_deg(self) -> float:
        """Direction in the room (deg): ego azimuth plus head pan, wrapped to (-180, 180]."""
        return float(wrap_deg(self.azimuth_ego_deg + self.pan_deg))


class Localiser:
    """Base class of the localisation methods.

    Parameters
    ----------
    head_model : HeadModel, optional
        ITD ↔ azimuth mapping; default the iCub's free-field microphone pair.
    sr : int
        Expected sample rate (Hz). Other rates are accepted by :meth:`locate`; methods that
        precompute per rate cache one set of tables per rate.
    """

    #: Registry name.
    name: ClassVar[str] = "base"
    #: Whether estimates are folded onto the front hemifield.
    front_only: ClassVar[bool] = True
    #: Shortest input (s) the method accepts.
    min_duration_s: ClassVar[float] = 0.02

    def __init__(self, *, head_model: HeadModel | None = None, sr: int = SR) -> None:
        if head_model is None:
            head_model = FreeFieldHead()
        if not isinstance(head_model, HeadModel):
            raise InputError(
                f"head_model must be a HeadModel (see speakerloc.audio.headmodel), got "
                f"{type(head_model).__name__}"
            )
        self.head_model = head_model
        self.sr = validate_sr(sr)

    def locate(self, y, sr: int, *, pan_deg: float = 0.0) -> Estimate:
        """Localise the dominant source in a binaural segment.

        Parameters
        ----------
        y : array_like, shape (2, samples)
            Binaural audio, channel 0 = left ear, floats in [-1, 1].
        sr : int
            Sample rate (Hz).
        pan_deg : float
            Head pan (deg) at the time of the segment; only carried into the estimate.

        Returns
        -------
        Estimate

        Raises
        ------
        AudioInputError
            Wrong shape, non-finite, too short or silent audio.
        """
        sr = validate_sr(sr)
        y = validate_audio(
            y, sr, channels=2, min_samples=max(2, int(self.min_duration_s * sr)), name="binaural audio"
        )
        rms = float(np.sqrt(np.mean(y**2)))
        if rms < SILENCE_RMS:
            raise AudioInputError(
                f"binaural audio is silent (RMS {rms:.1e}); expected a segment with sound in it"
            )
        if not np.isfinite(pan_deg):
            raise InputError(f"pan_deg must be a finite angle in degrees, got {pan_deg}")
        return self._locate(y, sr, float(pan_deg))

    def _locate(self, y: np.ndarray, sr: int, pan_deg: float) -> Estimate:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(head_model={self.head_model!r})"


# --------------------------------------------------------------------------------------------
# GCC-PHAT


def gcc_phat(
    y,
    sr: int,
    *,
    fmin: float = 200.0,
    fmax: float = 7800.0,
    max_lag_s: float = 1.5e-3,
    frame: int = 2048,
    upsample: int = 4,
    beta: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Band-limited GCC-PHAT between the two ears.

    The cross-power spectrum is averaged over Hann frames (50 % overlap) before the phase
    transform, which keeps bins dominated by the source coherent and lets noise bins average out.

    Parameters
    ----------
    y : ndarray, shape (2, samples)
        Channel 0 = left.
    sr : int
    fmin, fmax : float
        Band (Hz) kept by the phase transform; ``fmax`` is clipped to 0.45 ``sr``.
    max_lag_s : float
        Lags (s) returned: ``-max_lag_s .. max_lag_s``.
    frame : int
        Frame length (samples); shortened to the signal when it is shorter.
    upsample : int
        Zero-padding factor of the inverse FFT (lag resolution ``1 / (sr · upsample)``).
    beta : float
        Exponent of the phase transform, ``|G|^-beta`` (1 = PHAT; 0.7–0.8 = "PHAT-β", which keeps
        some magnitude weighting and is more robust in noise, Donohue et al. 2007).

    Returns
    -------
    lags_s : ndarray, shape (n_lags,)
        Lag (s), ``t_right - t_left`` convention: a positive peak means the left ear leads.
    cc : ndarray, shape (n_lags,)
        Correlation, 1 at a lag where every band bin is in phase.
    """
    y = np.asarray(y, dtype=np.float64)
    n = y.shape[-1]
    frame = int(min(frame, 1 << int(np.floor(np.log2(n)))))
    hop = frame // 2
    n_frames = 1 + (n - frame) // hop
    idx = np.arange(frame)[None, :] + hop * np.arange(n_frames)[:, None]
    win = np.hanning(frame)
    nfft = 2 * frame
    spec = np.fft.rfft(y[:, idx] * win, n=nfft, axis=-1)  # (2, frames, bins)
    cross = np.mean(np.conj(spec[0]) * spec[1], axis=0)
    freqs = np.fft.rfftfreq(nfft, 1.0 / sr)
    band = (freqs >= fmin) & (freqs <= min(fmax, 0.45 * sr))
    n_band = int(band.sum())
    if n_band < 4:
        raise InputError(
            f"GCC-PHAT band {fmin}-{fmax} Hz keeps {n_band} frequency bins at {sr} Hz with frames "
            f"of {frame} samples; expected a wider band or longer audio"
        )
    mag = np.maximum(np.abs(cross), 1e-30)
    w = np.where(band, 1.0, 0.0) / mag**beta
    n_up = nfft * upsample
    # irfft normalises by n_up; rescale so that a perfectly coherent band peaks at 1.
    norm = 2.0 * float(np.sum(mag[band] ** (1.0 - beta)))
    cc = np.fft.irfft(cross * w, n=n_up) * (n_up / norm)
    k = int(np.ceil(max_lag_s * sr * upsample))
    cc = np.concatenate([cc[-k:], cc[: k + 1]])
    lags = np.arange(-k, k + 1) / (sr * upsample)
    return lags, cc


def search_max_itd(head_model: HeadModel) -> float:
    """Largest |delay| (s) the methods search: 1.2 × the head's largest ITD, at least 1 ms.

    The margin keeps a lateral peak whole; the floor keeps the search physical when the head
    model is narrower than the head that made the sound (delays beyond the model map to ±90°).
    """
    return max(1.2 * head_model.max_itd, MIN_SEARCH_ITD_S)


def _parabolic_peak(x: np.ndarray, v: np.ndarray, i: int) -> tuple[float, float]:
    """Vertex of the parabola through the peak sample ``i`` and its neighbours (x uniform)."""
    if i <= 0 or i >= v.size - 1:
        return float(x[i]), float(v[i])
    a, b, c = v[i - 1], v[i], v[i + 1]
    den = a - 2 * b + c
    if den >= 0:  # flat or not a maximum: keep the sample
        return float(x[i]), float(b)
    d = 0.5 * (a - c) / den
    return float(x[i] + d * (x[i + 1] - x[i])), float(b - 0.25 * (a - c) * d)


def _spectrum_on_grid(head_model: HeadModel, itd_s: np.ndarray, score: np.ndarray) -> np.ndarray:
    """A score over ITD resampled onto the front azimuth grid, scaled to max 1."""
    s = np.interp(head_model.itd(SPECTRUM_GRID_DEG), itd_s, score)
    s = s - min(0.0, float(s.min()))
    m = float(s.max())
    return s / m if m > 0 else s


class GccPhat(Localiser):
    """GCC-PHAT interaural time difference mapped to azimuth by the head model.

    Parameters
    ----------
    head_model : HeadModel, optional
    sr : int
    fmin, fmax : float
        Phase-transform band (Hz). Default 200–7800 Hz, the band the measured head model's own
        delays are computed in (most speech recordings here carry nothing above 8 kHz).
    frame : int
        Frame length (samples) of the cross-spectrum average.
    upsample : int
        Interpolation factor of the correlation before the parabolic peak refinement.
    beta : float
        Phase-transform exponent (see :func:`gcc_phat`). Default 0.8 ("PHAT-β"): with real diffuse
        noise at 10 dB SNR and 0.5 s segments, pure PHAT (``beta=1``) let noise peaks win (error
        > 10°) on 2–7 % of segments and gave front MAEs of 5.1° / 2.7° / 4.4° (NH898 / KEMAR / Surrey,
        measured head, 16 speech files, 10° steps) against 1.7° / 1.3° / 2.2° with 0.8.
    """

    name = "gcc-phat"

    def __init__(
        self,
        head_model: HeadModel | None = None,
        *,
        sr: int = SR,
        fmin: float = 200.0,
        fmax: float = 7800.0,
        frame: int = 2048,
        upsample: int = 4,
        beta: float = 0.8,
    ) -> None:
        super().__init__(head_model=head_model, sr=sr)
        if not 0 <= fmin < fmax:
            raise InputError(f"GCC-PHAT band must satisfy 0 <= fmin < fmax, got {fmin}, {fmax} Hz")
        if int(upsample) < 1 or int(frame) < 16:
            raise InputError(f"upsample must be >= 1 and frame >= 16, got {upsample}, {frame}")
        self.fmin, self.fmax = float(fmin), float(fmax)
        if not 0.0 <= beta <= 1.0:
            raise InputError(f"beta must be in [0, 1] (1 = PHAT), got {beta}")
        self.frame, self.upsample, self.beta = int(frame), int(upsample), float(beta)

    def _locate(self, y, sr, pan_deg):
        max_lag = search_max_itd(self.head_model) + 2.0 / sr
        lags, cc = gcc_phat(
            y, sr, fmin=self.fmin, fmax=self.fmax, max_lag_s=max_lag, frame=self.frame,
            upsample=self.upsample, beta=self.beta,
        )
        i = int(np.argmax(cc))
        itd, peak = _parabolic_peak(lags, cc, i)
        az = float(self.head_model.azimuth(itd))
        return Estimate(
            azimuth_ego_deg=az,
            confidence=float(np.clip(peak, 0.0, 1.0)),
            pan_deg=pan_deg,
            spectrum=_spectrum_on_grid(self.head_model, lags, cc),
        )


# --------------------------------------------------------------------------------------------
# pyroomacoustics adapters


class _PyroomacousticsDoa(Localiser):
    """Shared adapter: STFT, a virtual two-microphone line array on the y axis, ITD mapping.

    The left microphone sits at ``+y``: pyroomacoustics measures azimuth counter-clockwise from
    the x axis (the nose), so its positive azimuths are on the left, as ours.
    """

    pra_name: ClassVar[str] = ""
    #: Relative level of the white floor added to the STFT (0 = none); see ``_locate``.
    _loading: ClassVar[float] = 0.0

    def __init__(
        self,
        head_model: HeadModel | None = None,
        *,
        sr: int = SR,
        nfft: int = 512,
        fmin: float = 300.0,
        fmax: float = 6000.0,
        n_grid: int = 361,
        mic_distance_m: float | None = None,
        c: float = SPEED_OF_SOUND,
    ) -> None:
        super().__init__(head_model=head_model, sr=sr)
        if int(nfft) < 16 or int(nfft) & (int(nfft) - 1):
            raise InputError(f"nfft must be a power of two >= 16, got {nfft}")
        if not 0 <= fmin < fmax:
            raise InputError(f"frequency range must satisfy 0 <= fmin < fmax, got {fmin}, {fmax} Hz")
        if int(n_grid) < 3:
            raise InputError(f"n_grid must be >= 3, got {n_grid}")
        if not c > 0:
            raise InputError(f"speed of sound must be > 0, got {c}")
        self.nfft, self.fmin, self.fmax, self.n_grid, self.c = int(nfft), float(fmin), float(fmax), int(n_grid), float(c)
        if mic_distance_m is None:
            mic_distance_m = self.c * search_max_itd(self.head_model)
        if not mic_distance_m > 0:
            raise InputError(f"mic_distance_m must be > 0, got {mic_distance_m}")
        self.mic_distance_m = float(mic_distance_m)
        # Uniform in sin(θ) = uniform in ITD: equal delay resolution at every azimuth.
        self._grid_rad = np.arcsin(np.linspace(-1.0, 1.0, self.n_grid))
        self._grid_itd = self.mic_distance_m * np.sin(self._grid_rad) / self.c
        self._doa: dict[int, object] = {}

    def _doa_for(self, sr: int):
        if sr not in self._doa:
            import pyroomacoustics as pra  # lazy: 0.26 s to import, needed by srp-phat/music only

            d = self.mic_distance_m / 2
            mics = np.array([[0.0, 0.0], [d, -d]])  # columns: left (+y), right (-y)
            self._doa[sr] = pra.doa.algorithms[self.pra_name](
                mics, sr, self.nfft, c=self.c, num_src=1, azimuth=self._grid_rad, dim=2
            )
        return self._doa[sr]

    def _spatial_spectrum(self, X: np.ndarray, sr: int) -> np.ndarray:
        """The algorithm's score on the steering grid.

        Same set-up as pyroomacoustics ``DOA.locate_sources`` but without its peak picker, whose
        ``detect_peaks`` uses ``np.in1d`` (gone in NumPy 2.4) and which we replace by an argmax
        with parabolic refinement in ITD.
        """
        doa = self._doa_for(sr)
        fmax = min(self.fmax, 0.45 * sr)
        lo, hi = (int(np.round(f / sr * self.nfft)) for f in (self.fmin, fmax))
        bins = np.arange(lo, hi, dtype=np.int64)
        bins = bins[(bins >= 0) & (bins < self.nfft // 2 + 1)]
        if bins.size < 2:
            raise InputError(
                f"{self.name}: frequency range {self.fmin}-{fmax} Hz keeps {bins.size} STFT bin(s) "
                f"at nfft={self.nfft}, {sr} Hz; expected a wider range"
            )
        doa.num_snap = X.shape[2]
        doa.freq_bins = bins
        doa.freq_hz = bins * float(sr) / float(self.nfft)
        doa.num_freq = bins.size
        doa.grid.set_values(0.0)
        doa._process(X)
        return np.asarray(doa.grid.values, dtype=np.float64)

    def _locate(self, y, sr, pan_deg):
        import pyroomacoustics as pra  # lazy: 0.26 s to import, needed by srp-phat/music only

        if y.shape[1] < 2 * self.nfft:
            raise AudioInputError(
                f"{self.name} needs at least {2 * self.nfft} samples ({2 * self.nfft / sr * 1e3:.0f} ms "
                f"at {sr} Hz) for its STFT, got {y.shape[1]}"
            )
        X = pra.transform.stft.analysis(y.T, self.nfft, self.nfft // 2, win=np.hanning(self.nfft))
        X = np.transpose(X, (2, 1, 0))  # (mics, bins, frames)
        if self._loading > 0:
            # A noise-free segment has an exactly singular covariance (MUSIC's pseudo-spectrum
            # becomes inf): add a -60 dB white floor, the STFT-domain form of diagonal loading.
            rng = np.random.default_rng(0)
            eps = self._loading * np.sqrt(np.mean(np.abs(X) ** 2))
            X = X + eps * (rng.standard_normal(X.shape) + 1j * rng.standard_normal(X.shape))
        values = self._spatial_spectrum(X, sr)
        if not np.all(np.isfinite(values)):
            raise InputError(f"{self.name}: pyroomacoustics returned a non-finite spatial spectrum")
        i = int(np.argmax(values))
        itd, _ = _parabolic_peak(self._grid_itd, values, i)
        az = float(mirror_to_front(self.head_model.azimuth(itd)))
        peak, floor = float(values[i]), float(np.median(values))
        conf = (peak - floor) / peak if peak > 0 else 0.0
        return Estimate(
            azimuth_ego_deg=az,
            confidence=float(np.clip(conf, 0.0, 1.0)),
            pan_deg=pan_deg,
            spectrum=_spectrum_on_grid(self.head_model, self._grid_itd, values),
        )


class SrpPhat(_PyroomacousticsDoa):
    """SRP-PHAT (pyroomacoustics ``doa.algorithms["SRP"]``). Options as the shared adapter:
    ``nfft`` (512), ``fmin``/``fmax`` (300–6000 Hz), ``n_grid`` (361), ``mic_distance_m``
    (default ``c · search_max_itd(head_model)``), ``c``."""

    name = "srp-phat"
    pra_name = "SRP"


class NormMusic(_PyroomacousticsDoa):
    """Normalised MUSIC (pyroomacoustics ``doa.algorithms["NormMUSIC"]``); options as
    :class:`SrpPhat`."""

    name = "music"
    pra_name = "NormMUSIC"
    _loading = 1e-3


# --------------------------------------------------------------------------------------------
# The paper's Bayesian map


class BayesMap(Localiser):
    """The Bayesian azimuth map of :mod:`speakerloc.audio.attention`, from a still head.

    Wraps ``attention.estimate_azimuth`` (gammatone bands → ITD beams → per-band log-likelihood
    over front azimuths, summed over bands, maximum refined by a parabola). Options
    (``n_bands``, ``fmin``, ``fmax``) are passed to it unchanged. The attention module is
    imported on first use, so that this registry does not depend on it at import time.
    """

    name = "bayes"

    def __init__(self, head_model: HeadModel | None = None, *, sr: int = SR, **options) -> None:
        super().__init__(head_model=head_model, sr=sr)
        self.options = options

    def _locate(self, y, sr, pan_deg):
        # lazy: the attention's compiled kernels bring numba (about 60 MB and 0.4 s), which the
        # other localisers of this registry (and `localise` with a deep model) never need
        from . import attention

        try:
            az = attention.estimate_azimuth(y, sr, head_model=self.head_model, **self.options)
        except TypeError as exc:
            raise InputError(f"bad options for the 'bayes' localiser {sorted(self.options)}: {exc}") from exc
        az = float(az)
        if not np.isfinite(az):
            raise InputError("attention.estimate_azimuth returned a non-finite azimuth")
        # A still head: the ego estimate does not depend on the pan, which only rides along.
        # estimate_azimuth gives no score, so the confidence is left empty rather than invented.
        return Estimate(azimuth_ego_deg=float(mirror_to_front(az)), confidence=None, pan_deg=pan_deg)


# --------------------------------------------------------------------------------------------
# Registry

#: Localisation methods by registry name.
methods: dict[str, type[Localiser]] = {
    "gcc-phat": GccPhat,
    "srp-phat": SrpPhat,
    "music": NormMusic,
    "bayes": BayesMap,
}

#: Factories for prefixed names (``"model:PATH"``): called as ``factory(rest, head_model=, sr=, **options)``.
_prefix_factories: dict[str, Callable[..., Localiser]] = {}

#: Modules imported on first use of a prefix, expected to call :func:`register_method` for it.
_lazy_prefix_modules: dict[str, str] = {"model:": "speakerloc.localiser"}


def register_method(name_or_prefix: str, factory) -> None:
    """Add a localisation method to the registry.

    Parameters
    ----------
    name_or_prefix : str
        A plain name (``"my-method"``), or a prefix ending in ``":"`` (``"model:"``) for a family
        of methods parameterised by the rest of the name (e.g. a model path).
    factory : type[Localiser] or callable
        For a name: a :class:`Localiser` subclass (or a callable with the same signature
        ``factory(head_model=..., sr=..., **options)``). For a prefix: a callable
        ``factory(rest: str, *, head_model, sr, **options) -> Localiser``.
    """
    if not isinstance(name_or_prefix, str) or not name_or_prefix.strip():
        raise InputError(f"method name must be a non-empty string, got {name_or_prefix!r}")
    if not callable(factory):
        raise InputError(f"factory for {name_or_prefix!r} must be callable, got {type(factory).__name__}")
    if name_or_prefix.endswith(":"):
        _prefix_factories[name_or_prefix] = factory
    else:
        methods[name_or_prefix] = factory


def available_methods() -> list[str]:
    """Registered method names and prefixes (prefixes end in ``":"``)."""
    return sorted(methods) + sorted(set(_prefix_factories) | set(_lazy_prefix_modules))


def make_localiser(name: str, *, head_model: HeadModel | None = None, sr: int = SR, **options) -> Localiser:
    """Build a localiser by registry name.

    Parameters
    ----------
    name : str
        ``"gcc-phat"``, ``"srp-phat"``, ``"music"``, ``"bayes"``, any name added with
        :func:`register_method`, or ``"PREFIX:REST"`` for a registered prefix (``"model:PATH"``).
    head_model : HeadModel, optional
        Default: the iCub's free-field pair.
    sr : int
        Sample rate (Hz) the localiser will mostly see.
    **options
        Method options (see each class).

    Raises
    ------
    InputError
        Unknown name or prefix, or options the method does not take.
    """
    if not isinstance(name, str):
        raise InputError(f"method name must be a string, got {type(name).__name__}")
    if name in methods:
        factory = methods[name]
        try:
            return factory(head_model=head_model, sr=sr, **options)
        except TypeError as exc:
            raise InputError(f"bad options for localisation method {name!r}: {exc}") from exc
    if ":" in name:
        prefix, rest = name.split(":", 1)
        prefix += ":"
        if prefix not in _prefix_factories and prefix in _lazy_prefix_modules:
            try:
                importlib.import_module(_lazy_prefix_modules[prefix])
            except ImportError:
                pass
        if prefix in _prefix_factories:
            if not rest:
                raise InputError(f"method {name!r} names no target after {prefix!r} (expected {prefix}PATH)")
            return _prefix_factories[prefix](rest, head_model=head_model, sr=sr, **options)
        if prefix in _lazy_prefix_modules:
            raise InputError(
                f"no localiser is registered for {prefix!r} yet (importing "
                f"{_lazy_prefix_modules[prefix]} did not register one); expected one of "
                f"{sorted(methods)}"
            )
    raise InputError(
        f"unknown localisation method {name!r}; expected one of {sorted(methods)}"
        + (f" or a prefix {sorted(_prefix_factories)}" if _prefix_factories else "")
    )
