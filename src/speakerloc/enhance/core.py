"""The attended voice: a spatial filter steered by a direction, block by block.

``Enhancer`` keeps an STFT (square-root Hann, 75 % overlap) running over a binaural stream and,
frame by frame, for the azimuth it is told (``azimuth_ego``, the head's frame), computes a
time-frequency mask from the interaural cues: a short-time covariance of the two ears per bin
(smoothed over ``smooth_ms`` and a few neighbouring bins, so that a coherent direct sound is told
from diffuse reverberation) is matched against the head's own relative transfer functions
(:class:`speakerloc.audio.spatial.SteeringTable`: measured HRIRs, or a head model's ITD) over the
front hemifield, and the mask is the posterior that the bin comes from within ``±width_deg`` of
the target rather than from another direction or the diffuse field
(:func:`speakerloc.audio.spatial.direction_posterior`). Then, by ``method``:

``"learned"`` (default) the reference ear times the mask of a small network
            (:mod:`speakerloc.enhance.learned`) that reads the same evidence relative to the
            target direction: interaural phase and level residuals, coherence, the direction
            mask, the ear's level; trained on self-made two-talker mixtures of the tuning head.
``"learned-mvdr"`` that mask weights both a target and a noise covariance; Souden's MVDR of the
            two (its relative transfer function includes early reflections), then the mask.
``"mask"``  the reference ear times the floored direction mask: binaural time-frequency masking.
``"mvdr"``  the mask weights a running estimate of the noise-and-interferer covariance (bins the
            mask gives to others, forgotten with time constant ``tau_s``); an MVDR beamformer
            steered by the head's RTF at the target (distortionless for the reference ear's
            target) is applied, and, with ``postfilter``, the floored mask after it.
``"ds"``    the matched (delay-and-sum) filter of the head's RTF, then (``postfilter``) the mask.

With two ears in a reverberant room the mask does most of the work: even an MVDR given the true
noise covariance gains only 1-3 dB SI-SDR there (measured on the tuning set), so a mask is the
default and the beamformers are kept for comparison and for drier rooms.

The reference ear is the one on the target's side (``reference="auto"``: chosen from the first
azimuth). Output is mono, at the input's rate, delayed by :attr:`Enhancer.latency_samples`
(one frame minus one hop: 24 ms at the default 32 ms frames); :func:`enhance` removes that delay.

The same code runs batch and streaming: :func:`enhance` feeds the whole signal to one
:class:`Enhancer`, so how a stream is cut into blocks does not change the output.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..audio.headmodel import FreeFieldHead, HeadModel, SphericalHead, mirror_to_front
from ..audio.hrir import HRIRSet, load_sofa
from ..audio.io import validate_audio, validate_sr
from ..audio.spatial import (
    SteeringTable,
    direction_match,
    direction_posterior,
    grid_terms,
    mvdr_weights,
    sqrt_hann,
)
from ..errors import AudioInputError, HeadModelError, InputError

#: Methods by name.
METHODS = ("learned", "learned-mvdr", "mvdr", "mask", "ds")
#: Methods that need the learned mask model.
LEARNED = ("learned", "learned-mvdr")


@dataclass(frozen=True)
class EnhanceConfig:
    """How the attended voice is computed (travels into every result's JSON).

    The defaults of the mask (``kappa``, ``width_deg``, ``prior_tau_s``) are the best of the grid
    in ``benchmarks/enhance.py`` on its tuning set (MIT KEMAR, one room, SiSec voices); the
    other heads, room and voices there are held out.

    Attributes
    ----------
    method : str
        One of :data:`METHODS`.
    frame_ms : float
        STFT frame (ms); the FFT length is the next power of two. Hop = a quarter frame.
    kappa : float
        Concentration of the direction likelihood (larger: sharper masks).
    width_deg : float
        Half-width (deg) of the target region of the mask.
    grid_step_deg : float
        Spacing (deg) of the candidate directions over the front hemifield.
    tau_s : float
        Time constant (s) of the running noise covariance.
    mask_floor : float
        Smallest gain of the mask (post-filter and ``"mask"`` method).
    postfilter : bool
        Apply the floored mask after the MVDR beamformer.
    loading : float
        Diagonal loading of the covariance, relative to its mean power.
    prior_tau_s : float
        Time constant (s) of the learned direction weights of the mask (where the other talkers
        are); 0 keeps them uniform.
    prior_floor : float
        Smallest weight of a direction, relative to uniform (so a new talker can appear).
    smooth_ms : float
        Time constant (ms) of the short-time covariance the mask's cues come from (0: each
        frame alone). Smoothing tells a coherent direct sound from diffuse reverberation.
    diffuse : float
        Weight of the diffuse (reverberation and noise) component of the mask's model.
    freq_smooth : int
        Half-width (bins) of the triangular smoothing of that covariance across frequency.
    mask_power : float
        The mask is raised to this power before flooring (> 1: sharper; the learned mask has its
        own floor and is only raised).
    model : str
        The learned mask model (folder or ``mask.pt``) of the ``"learned*"`` methods; empty:
        the shipped one (:func:`speakerloc.enhance.learned.default_model_dir`).
    """

    method: str = "learned"
    frame_ms: float = 32.0
    kappa: float = 20.0
    width_deg: float = 15.0
    grid_step_deg: float = 5.0
    tau_s: float = 1.0
    mask_floor: float = 0.1
    postfilter: bool = True
    loading: float = 1e-3
    prior_tau_s: float = 1.0
    prior_floor: float = 0.05
    smooth_ms: float = 40.0
    diffuse: float = 0.3
    freq_smooth: int = 3
    mask_power: float = 1.0
    model: str = ""

    def __post_init__(self):
        if self.method not in METHODS:
            raise InputError(f"unknown enhancement method {self.method!r}; expected one of {list(METHODS)}")
        for k, lo, hi in (("frame_ms", 4.0, 500.0), ("kappa", 0.1, 1000.0), ("width_deg", 1.0, 60.0),
                          ("grid_step_deg", 0.5, 30.0), ("tau_s", 0.01, 60.0), ("mask_floor", 0.0, 1.0),
                          ("loading", 0.0, 1.0), ("prior_tau_s", 0.0, 60.0), ("prior_floor", 0.0, 1.0),
                          ("smooth_ms", 0.0, 1000.0), ("diffuse", 0.0, 0.99),
                          ("freq_smooth", 0, 16), ("mask_power", 0.1, 10.0)):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise InputError(f"{k} must be in [{lo}, {hi}], got {v!r}")
        if not isinstance(self.model, str):
            raise InputError(f"model must be a path (str) or '' for the shipped one, got {self.model!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def check_azimuth(az, *, name: str = "azimuth_ego") -> np.ndarray:
    """Azimuths (deg) as float64; refuses NaN/inf and values outside [-180, 180]."""
    try:
        a = np.asarray(az, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a number of degrees, got {az!r}") from exc
    if a.size == 0:
        raise InputError(f"{name} is empty; expected degrees in [-180, 180]")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or inf; expected degrees in [-180, 180]")
    if np.any(np.abs(a) > 180.0):
        bad = float(a.ravel()[np.argmax(np.abs(a.ravel()))])
        raise InputError(f"{name} {bad:g}° is outside [-180, 180] degrees (positive = left)")
    return a


@lru_cache(maxsize=8)
def _sofa(path: str) -> HRIRSet:
    return load_sofa(path)


def resolve_head(head) -> HeadModel | HRIRSet:
    """A head for steering: ``"icub"`` / ``"free-field"`` (the iCub's 0.145 m pair),
    ``"spherical"``, a :class:`HeadModel`, an :class:`HRIRSet`, or the path of a SOFA set."""
    if isinstance(head, (HeadModel, HRIRSet)):
        return head
    if isinstance(head, (str, Path)):
        s = str(head)
        if s in ("icub", "free-field"):
            return FreeFieldHead()
        if s == "spherical":
            return SphericalHead()
        if s.lower().endswith(".sofa"):
            return _sofa(str(Path(s).resolve()))
    raise HeadModelError(
        f"unknown head {head!r}: expected 'icub', 'free-field', 'spherical', a HeadModel, "
        "an HRIRSet or the path of a .sofa file"
    )


def head_label(head) -> str:
    """Short name of a head for reports."""
    if isinstance(head, HRIRSet):
        return head.name
    if isinstance(head, HeadModel):
        return head.name
    return Path(str(head)).name


class Enhancer:
    """Streaming spatial filter for the talker at ``azimuth_ego``.

    Parameters
    ----------
    sr : int
        Sample rate (Hz) of the binaural stream.
    head : str, HeadModel, HRIRSet or path
        Whose transfer functions steer the filter (:func:`resolve_head`).
    config : EnhanceConfig, optional
    reference : {"auto", 0, 1}
        Output ear (its target image is what the beamformer keeps undistorted); ``"auto"``
        takes the ear on the side of the first azimuth given.

    Examples
    --------
    >>> enh = Enhancer(48000, head="icub")
    >>> out = [enh.process(block, azimuth_ego=30.0) for block in blocks]  # doctest: +SKIP
    >>> out.append(enh.flush())                                          # doctest: +SKIP
    """

    def __init__(self, sr: int, *, head="icub", config: EnhanceConfig | None = None, reference="auto"):
        self.sr = validate_sr(sr)
        self.config = config or EnhanceConfig()
        if reference not in ("auto", 0, 1):
            raise InputError(f"reference must be 'auto', 0 (left) or 1 (right), got {reference!r}")
        self._reference = reference
        self.head = resolve_head(head)
        cfg = self.config
        if cfg.method in LEARNED:
            # the network was trained on 32 ms / 8 ms frames: keep their length in time (and so
            # the bins' spacing in Hz) at any rate rather than the next power of two
            self.nfft = 2 * int(round(cfg.frame_ms * 1e-3 * self.sr / 2))
        else:
            self.nfft = int(2 ** math.ceil(math.log2(cfg.frame_ms * 1e-3 * self.sr)))
        self.hop = self.nfft // 4
        self.table = SteeringTable(self.head, sr=self.sr, nfft=self.nfft)
        self.window = sqrt_hann(self.nfft)
        # overlap-add of analysis x synthesis windows is constant: divide by it
        self._ola_gain = float(np.sum(self.window**2) / self.hop)
        gaz = np.arange(-90.0, 90.0 + 1e-9, cfg.grid_step_deg)
        g = self.table.vectors(gaz, reference=0)
        self._grid_az = gaz
        self._grid = grid_terms(g / np.sqrt(np.sum(np.abs(g) ** 2, axis=1, keepdims=True)))
        self._prior = np.full(gaz.size, 1.0 / gaz.size)
        self._beta = math.exp(-self.hop / (cfg.prior_tau_s * self.sr)) if cfg.prior_tau_s > 0 else 1.0
        self._alpha = math.exp(-self.hop / (cfg.tau_s * self.sr))
        nb = self.nfft // 2 + 1
        self._cov = np.zeros((nb, 2, 2), np.complex128)
        self._rs = np.zeros((nb, 2, 2), np.complex128)
        self._gamma = math.exp(-self.hop / (cfg.smooth_ms * 1e-3 * self.sr)) if cfg.smooth_ms > 0 else 0.0
        self._wsum = np.full(nb, 1e-9)
        self._scov = np.zeros((nb, 2, 2), np.complex128)
        self._ssum = np.full(nb, 1e-9)
        self._inbuf = np.zeros((2, self.nfft - self.hop))
        self._acc = np.zeros(self.nfft)
        self._frames = 0
        self._last_az: float | None = None
        self.masks: list[np.ndarray] | None = None  # set to [] to keep every frame's mask (analysis)
        # set to [] to keep every frame's (features, reference-ear spectrum, RTF-aligned sum of
        # both ears): training data
        self.features: list[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
        self._fstate = None
        self._net = None
        if cfg.method in LEARNED:
            from .learned import MaskStream, load_model

            net, ncfg = load_model(cfg.model or None)
            self._net = MaskStream(net, ncfg)

    @property
    def latency_samples(self) -> int:
        """Delay (samples) of the output behind the input."""
        return self.nfft - self.hop

    @property
    def reference(self) -> int:
        """The output ear (0 = left); decided by the first azimuth when ``"auto"``."""
        if self._reference == "auto":
            return 0 if self._last_az is None or mirror_to_front(self._last_az) >= 0 else 1
        return int(self._reference)

    def _az_for_frame(self, azimuth_ego) -> float:
        if callable(azimuth_ego):
            start = self._frames * self.hop - (self.nfft - self.hop)
            t = (start + self.nfft / 2) / self.sr
            az = float(check_azimuth(azimuth_ego(t)))
        elif azimuth_ego is None:
            if self._last_az is None:
                raise InputError("no azimuth_ego given yet; pass the attended talker's direction (deg)")
            az = self._last_az
        else:
            az = float(check_azimuth(azimuth_ego))
        if self._last_az is None and self._reference == "auto":
            self._reference = 0 if mirror_to_front(az) >= 0 else 1
        self._last_az = az
        return az

    def _frame(self, frame: np.ndarray, az: float) -> np.ndarray:
        cfg, ref = self.config, self.reference
        X = np.fft.rfft(frame * self.window, axis=-1)
        d = self.table.vectors(az, reference=ref)
        target = np.abs(self._grid_az - float(mirror_to_front(az))) <= cfg.width_deg
        if not target.any():
            target[np.argmin(np.abs(self._grid_az - float(mirror_to_front(az))))] = True
        outer = X.T[:, :, None] * np.conj(X.T[:, None, :])  # (bins, 2, 2)
        self._rs = self._gamma * self._rs + (1.0 - self._gamma) * outer
        R = self._rs
        if cfg.freq_smooth > 0:
            k = np.r_[np.arange(1, cfg.freq_smooth + 2), np.arange(cfg.freq_smooth, 0, -1)].astype(float)
            k /= k.sum()
            pad = cfg.freq_smooth
            Rp = np.concatenate([R[pad:0:-1], R, R[-2 : -pad - 2 : -1]], axis=0)
            R = sum(k[j] * Rp[j : j + R.shape[0]] for j in range(k.size))
        c = direction_match(R, self._grid)
        prior = self._prior if cfg.prior_tau_s > 0 else None
        m, post = direction_posterior(c, target, kappa=cfg.kappa, prior=prior, diffuse=cfg.diffuse)
        if cfg.prior_tau_s > 0:
            # where the sound comes from lately (energy-weighted posteriors): the other talkers'
            # directions get weight, so their bins are told from the target's more sharply
            e = np.sum(np.abs(X) ** 2, axis=0)
            h = post @ e / max(float(e.sum()), 1e-30)
            p = self._beta * self._prior + (1.0 - self._beta) * h
            p = np.maximum(p / p.sum(), cfg.prior_floor / p.size)
            self._prior = p / p.sum()
        if self._net is not None or self.features is not None:
            from .learned import FeatureState, frame_features

            if self._fstate is None:
                self._fstate = FeatureState(X.shape[1], self.hop, self.sr, self.table.freqs)
            feat = frame_features(self._fstate, X, R, d, c, m, self._grid_az, float(mirror_to_front(az)), ref)
            if self.features is not None:
                self.features.append((feat, X[ref].copy(), rtf_sum(X, d)))
            if self._net is not None:
                m = self._net.step(feat)
        if self.masks is not None:
            self.masks.append(m)
        # the network's mask has its own trained floor
        gain = m**cfg.mask_power if self._net is not None else np.maximum(m**cfg.mask_power, cfg.mask_floor)
        if cfg.method == "learned" and self._net.cfg.masked == "rtf-sum":
            Y = rtf_sum(X, d) * gain
        elif cfg.method in ("mask", "learned"):
            Y = X[ref] * gain
        elif cfg.method == "ds":
            Y = rtf_sum(X, d)
            if cfg.postfilter:
                Y = Y * gain
        else:  # mvdr, learned-mvdr: the mask weights the noise covariance
            a, wn = self._alpha, 1.0 - m
            self._cov = a * self._cov + wn[:, None, None] * outer
            self._wsum = a * self._wsum + wn
            phi_n = self._cov / self._wsum[:, None, None]
            if cfg.method == "learned-mvdr":
                # the target's covariance from the mask too (Souden's MVDR): its relative transfer
                # function then includes the early reflections the head's RTF lacks
                self._scov = a * self._scov + m[:, None, None] * outer
                self._ssum = a * self._ssum + m
                w = souden_weights(phi_n, self._scov / self._ssum[:, None, None], ref, loading=cfg.loading)
            else:
                w = mvdr_weights(phi_n, d, loading=cfg.loading)
            Y = np.sum(np.conj(w) * X, axis=0)
            if cfg.postfilter:
                Y = Y * gain
        return np.fft.irfft(Y, n=self.nfft) * self.window / self._ola_gain

    def process(self, block, *, azimuth_ego: float | Callable | None = None) -> np.ndarray:
        """Feed a block of the binaural stream; returns the enhanced samples now complete.

        Parameters
        ----------
        block : ndarray, shape (2, samples)
            Channel 0 = left ear, floats in [-1, 1], at :attr:`sr`.
        azimuth_ego : float, callable or None
            Attended direction (deg, head frame, [-180, 180], positive left) for this block, or
            ``f(t)`` giving it at stream time ``t`` (s, 0 = first sample fed); ``None`` keeps
            the last one.

        Returns
        -------
        ndarray, shape (k * hop,)
            Mono output, :attr:`latency_samples` behind the input.
        """
        x = validate_audio(block, channels=2, name="binaural block")
        buf = np.concatenate([self._inbuf, x], axis=1)
        n_frames = max(0, (buf.shape[1] - self.nfft) // self.hop + 1)
        out = np.empty(n_frames * self.hop)
        for k in range(n_frames):
            s = k * self.hop
            az = self._az_for_frame(azimuth_ego)
            self._acc += self._frame(buf[:, s : s + self.nfft], az)
            out[k * self.hop : (k + 1) * self.hop] = self._acc[: self.hop]
            self._acc = np.concatenate([self._acc[self.hop :], np.zeros(self.hop)])
            self._frames += 1
        self._inbuf = buf[:, n_frames * self.hop :]
        return out

    def flush(self, *, azimuth_ego: float | Callable | None = None) -> np.ndarray:
        """Push zeros through so that every sample fed so far comes out (its last ``latency_samples``)."""
        if self._frames == 0 and self._last_az is None and azimuth_ego is None:
            return np.zeros(0)
        pending = self._inbuf.shape[1] - (self.nfft - self.hop)
        out = self.process(np.zeros((2, self.nfft)), azimuth_ego=azimuth_ego)
        return out[: max(0, pending + self.nfft - self.hop)]


def rtf_sum(X: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Both ears summed after aligning them by the RTF ``d`` (the matched, delay-and-sum filter).

    Parameters
    ----------
    X : ndarray, shape (2, bins), complex
        One frame's spectra.
    d : ndarray, shape (2, bins), complex
        The head's RTF at the target relative to the reference ear (``d[ref] = 1``).

    Returns
    -------
    ndarray, shape (bins,), complex
        ``d^H X / d^H d``: the reference ear's image of a source with that RTF passes unchanged.
    """
    return np.sum(np.conj(d) * X, axis=0) / np.sum(np.abs(d) ** 2, axis=0)


def souden_weights(phi_n, phi_s, ref: int, *, loading: float = 1e-3) -> np.ndarray:
    """MVDR weights from a noise and a target covariance per bin, ``w = Φn⁻¹Φs e_ref / tr(Φn⁻¹Φs)``
    (Souden, Benesty, Affes 2010), shape (2, bins); apply as ``sum(conj(w) * X, axis=0)``."""
    a, c, b = phi_n[:, 0, 0].real, phi_n[:, 1, 1].real, phi_n[:, 0, 1]
    load = loading * 0.5 * (a + c) + 1e-20
    a, c = a + load, c + load
    det = a * c - np.abs(b) ** 2
    inv = np.empty_like(phi_n)
    inv[:, 0, 0], inv[:, 1, 1] = c / det, a / det
    inv[:, 0, 1], inv[:, 1, 0] = -b / det, -np.conj(b) / det
    num = inv @ phi_s
    tr = np.trace(num, axis1=1, axis2=2)
    tr = np.where(np.abs(tr) > 1e-20, tr, 1e-20)
    return (num[:, :, ref] / tr[:, None]).T


def azimuth_function(times_s, azimuth_deg) -> Callable[[float], float]:
    """Direction over time from samples: the last value at or before ``t`` (first before it).

    Parameters
    ----------
    times_s : array_like, shape (n,), increasing
    azimuth_deg : array_like, shape (n,)
    """
    t = np.asarray(times_s, dtype=np.float64).ravel()
    a = check_azimuth(azimuth_deg).ravel()
    if t.shape != a.shape or t.size == 0:
        raise InputError(f"times ({t.size}) and azimuth_ego ({a.size}) must be non-empty and of equal length")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise InputError("times must be finite and non-decreasing (s)")

    def f(tq: float) -> float:
        j = int(np.searchsorted(t, tq, side="right")) - 1
        return float(a[max(j, 0)])

    return f


def enhance(
    audio,
    sr: int,
    *,
    azimuth_ego,
    times=None,
    head="icub",
    method: str | None = None,
    config: EnhanceConfig | None = None,
    reference="auto",
    block_s: float = 1.0,
    progress: Callable[[int, int], None] | None = None,
) -> np.ndarray:
    """The enhanced speech of the talker at ``azimuth_ego`` in a binaural recording.

    Parameters
    ----------
    audio : ndarray, shape (2, samples)
        Channel 0 = left ear, float in [-1, 1].
    sr : int
        Sample rate (Hz).
    azimuth_ego : float or array_like
        Attended direction (deg, head frame, positive left, [-180, 180]); an array gives it over
        time, with ``times`` (s) of the same length (each value holds until the next).
    head : str, HeadModel, HRIRSet or path
        Whose transfer functions steer the filter (:func:`resolve_head`; default the iCub pair).
    method : str, optional
        Overrides ``config.method`` (:data:`METHODS`).
    config : EnhanceConfig, optional
    reference : {"auto", 0, 1}
        Output ear.
    block_s : float
        Block length (s) fed to the streaming filter (the output does not depend on it).
    progress : callable, optional
        ``progress(done_samples, total_samples)`` after each block.

    Returns
    -------
    ndarray, shape (samples,)
        Mono enhanced signal aligned with the input.

    Raises
    ------
    AudioInputError
        Not (2, samples) floats, NaN/inf, unsupported rate.
    InputError
        Azimuth outside [-180, 180] or NaN; times and azimuths of different lengths.
    """
    sr = validate_sr(sr)
    x = validate_audio(audio, sr, channels=2, name="binaural audio")
    cfg = config or EnhanceConfig()
    if method is not None and method != cfg.method:
        cfg = EnhanceConfig(**{**cfg.to_dict(), "method": method})
    if times is None:
        az = check_azimuth(azimuth_ego)
        if az.ndim != 0 and az.size != 1:
            raise InputError("azimuth_ego over time needs times= (s) of the same length")
        steer: float | Callable = float(az.ravel()[0])
    else:
        steer = azimuth_function(times, azimuth_ego)
    enh = Enhancer(sr, head=head, config=cfg, reference=reference)
    n = x.shape[1]
    step = max(enh.hop, int(block_s * sr))
    parts = []
    for s in range(0, n, step):
        parts.append(enh.process(x[:, s : s + step], azimuth_ego=steer))
        if progress is not None:
            progress(min(n, s + step), n)
    parts.append(enh.flush(azimuth_ego=steer))
    y = np.concatenate(parts)
    L = enh.latency_samples
    y = y[L : L + n]
    if y.size != n:
        raise AudioInputError(f"internal: enhanced {y.size} samples for {n}")  # pragma: no cover
    return y
