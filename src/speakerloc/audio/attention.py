"""Audio attention: a Bayesian allocentric azimuth map from gammatone ITD beams (the iCub's).

Per frame (85 ms by default) the binaural signal goes through a gammatone filterbank
(:mod:`.gammatone`) and a bank of delay-and-sum ITD beams per band (:mod:`.beams`). Each band's
beam power is interpolated across lags (Lanczos, sub-lag) onto a 1° grid of front-hemifield ego
azimuths through the head model, and turned into a log-likelihood ``sharpness * log(salience)``
(the lab's "probability proportional to beam RMS", in the log domain so that nothing is ever
divided by zero). A two-ear head cannot tell front from back, so each front value is mirrored to
its back image (``180° - θ``). The head pan turns ego angles into world angles
(``world = ego + pan``, positive left), and each band keeps a sliding window of frames whose
log-likelihoods are summed (the product of the frames' likelihoods); each band is normalised
(softmax over 360 bins) and the bands are averaged into ``p(θ)``, the map. When the head turns,
the true source stays at the same world angle from frame to frame while its mirror image moves
by twice the turn, so the product over the window suppresses the mirror.

Improvements over the lab's C++: filter state is kept across frames (streaming = batch), the
beams are computed exactly (direct cross-correlation) with real samples across frame edges, the
salience is interpolated between lags (integer lags are ~2.4° apart near ±90°), the map is kept
in the log domain, and a speech-activity / onset signal is produced per frame.

Speed: each frame runs gammatone and beams band group by group (:data:`BAND_GROUP` bands, the
kernels' SIMD width), time-major, so that a group's band signals are still in cache when the
beams read them; the map step is one compiled pass over the bands (:func:`.attention_kernels.map_frame`: Lanczos
interpolation, its own vectorised log and exp, the world frame, a sliding-window sum in blocks,
softmax and band mean) with no allocation but the returned arrays. Nothing goes through BLAS
(whose threads cost more than small products on a shared machine). ``benchmarks/attention.py``
measures it beside pyroomacoustics SRP-PHAT and says which stage limits it; the compiled path
equals a plain numpy/scipy reference of the whole attention to 1e-9
(``tests/attention_reference.py``).

A one-frame, still-head estimate (:func:`estimate_azimuth`) sums the bands' log-likelihoods over
the whole segment instead of averaging their normalised maps: on real HRIRs this measured more
accurate (see ``tests/test_attention.py``).

References
----------
A. Kothig, M. Ilievski, L. Grasse, F. Rea, M. Tata, "A Bayesian system for noise-robust binaural
sound localisation for humanoid robots", IEEE ROSE 2019.
J. Gonzalez-Billandon, L. Grasse, A. Sciutti, M. Tata, F. Rea, "Self-supervised reinforcement
learning for speaker localisation with the iCub humanoid robot", 2020 (Fig. 1 and Fig. 2).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..config import FMAX_HZ, FMIN_HZ, FRAME_MS, N_BANDS, SR
from ..errors import AudioInputError, InputError
from ..inputs import finite_number
from .attention_kernels import group_frame, map_frame
from .attention_result import AttentionResult, MapFrame
from .beams import BeamBank
from .gammatone import LANES, GammatoneFilterbank
from .headmodel import FreeFieldHead, HeadModel, mirror_to_front
from .io import validate_audio, validate_sr

#: World azimuths of the map's 360 bins (deg, 1° apart, -180..179).
MAP_AZIMUTH_DEG = np.arange(-180.0, 180.0)
#: Default sliding window of the map (frames): about 1 s at 85 ms frames.
WINDOW_FRAMES = 12
#: Half-width (deg) of the arc around the map's peak whose probability is the frame's confidence.
CONFIDENCE_HALF_WIDTH_DEG = 10
#: Speech activity: frame energy above the running noise floor by this much (dB) ...
ACTIVITY_THRESHOLD_DB = 6.0
#: ... where the floor follows the energy down at once and rises at most this much per frame (dB).
FLOOR_RISE_DB = 0.5
#: Energy (dB re full scale) below which a frame is never active (digital silence).
SILENCE_DB = -100.0
#: Bands filtered and beamed together per frame: the compiled kernels' SIMD row width.
BAND_GROUP = LANES


def _wrap1(a: float) -> float:
    """:func:`wrap_deg` of one float, without numpy's per-call overhead (the same numbers)."""
    a = (float(a) + 180.0) % 360.0 - 180.0
    return 180.0 if a == -180.0 else a


def _mirror1(a: float) -> float:
    """:func:`mirror_to_front` of one float (the same numbers)."""
    a = _wrap1(a)
    return 180.0 - a if a > 90.0 else (-180.0 - a if a < -90.0 else a)


def _refine_peak(values: np.ndarray, i: int, *, circular: bool) -> float:
    """Sub-bin offset (in bins, within ±0.5) of a peak by a parabola through its neighbours."""
    n = values.size
    if not circular and (i == 0 or i == n - 1):
        return 0.0
    a, b, c = float(values[(i - 1) % n]), float(values[i]), float(values[(i + 1) % n])
    den = a - 2.0 * b + c
    if not math.isfinite(den) or den >= 0:
        return 0.0
    return min(max(0.5 * (a - c) / den, -0.5), 0.5)


def _front_preferring_argmax(post: np.ndarray, pan: float, *, rel_tol: float = 0.05) -> int:
    """Argmax of the map; a maximum behind the head that (nearly) ties with its front mirror image
    (what a still or slowly turning head hears) gives way to the front one, where the camera can
    check it: the back wins only when it is ``rel_tol`` more probable than its mirror."""
    i = int(np.argmax(post))
    ego = _wrap1(MAP_AZIMUTH_DEG[i] - pan)
    if abs(ego) <= 90.0:
        return i
    c = int(round(_wrap1(_mirror1(ego) + pan))) + 180
    near = (np.arange(c - 2, c + 3)) % post.size
    j = int(near[np.argmax(post[near])])
    return j if post[j] >= post[i] * (1.0 - rel_tol) else i



def _band_loglik(power_grid: np.ndarray, sharpness: float) -> np.ndarray:
    """``sharpness * log(salience)`` per band, with a floor so that silence is flat, not -inf."""
    floor = 1e-12 * np.max(power_grid, axis=-1, keepdims=True) + 1e-300
    return 0.5 * sharpness * np.log(power_grid + floor)


class BayesianAzimuthMap:
    """Streaming audio attention: frames in, allocentric azimuth map out.

    Parameters
    ----------
    sr : int
        Sample rate (Hz), > 2 * fmax.
    head_model : HeadModel, optional
        Lag-to-azimuth mapping; default the iCub free-field pair.
    n_bands, fmin, fmax
        Gammatone filterbank (64 bands, 380-7800 Hz by default).
    frame_ms : float
        Frame length (ms); the map is updated once per frame.
    window_frames : int
        Frames whose evidence the map multiplies (sliding window).
    sharpness : float
        Exponent of the per-frame likelihood ``salience ** sharpness`` (1 = the lab's).
    activity_threshold_db, floor_rise_db : float
        Speech activity: energy above a running noise floor by ``activity_threshold_db``; the
        floor drops with the energy and rises at most ``floor_rise_db`` per frame.

    Examples
    --------
    >>> att = BayesianAzimuthMap(48000)
    >>> for frame, pan in zip(frames, pans):     # frame: (2, att.frame_length)
    ...     m = att.update(frame, pan)
    ...     print(m.t, m.azimuth_world, m.confidence)
    """

    def __init__(
        self,
        sr: int = SR,
        *,
        head_model: HeadModel | None = None,
        n_bands: int = N_BANDS,
        fmin: float = FMIN_HZ,
        fmax: float = FMAX_HZ,
        frame_ms: float = FRAME_MS,
        window_frames: int = WINDOW_FRAMES,
        sharpness: float = 1.0,
        activity_threshold_db: float = ACTIVITY_THRESHOLD_DB,
        floor_rise_db: float = FLOOR_RISE_DB,
    ):
        self.sr = validate_sr(sr)
        self.head_model = FreeFieldHead() if head_model is None else head_model
        self.filterbank = GammatoneFilterbank(self.sr, n_bands=n_bands, fmin=fmin, fmax=fmax)
        self.beams = BeamBank(self.sr, head_model=self.head_model)
        self.frame_length = _frame_length(frame_ms, self.sr, self.beams)
        self.frame_ms = 1000.0 * self.frame_length / self.sr
        if isinstance(window_frames, bool) or not isinstance(window_frames, (int, np.integer)) or window_frames < 1:
            raise InputError(f"window_frames must be a positive integer, got {window_frames!r}")
        self.window_frames = int(window_frames)
        if not (np.isfinite(sharpness) and sharpness > 0):
            raise InputError(f"sharpness must be a positive number, got {sharpness}")
        self.sharpness = float(sharpness)
        self.activity_threshold_db = float(activity_threshold_db)
        self.floor_rise_db = float(floor_rise_db)
        self.front_grid_deg = self.beams.grid_deg_values
        grid_step = self.front_grid_deg[1] - self.front_grid_deg[0]
        self._grid_step = float(grid_step)
        nb, g = self.filterbank.n_bands, self.front_grid_deg.size
        self._work = np.empty((self.beams.history_length + 1 + 2 * g + MAP_AZIMUTH_DEG.size + 2) * nb)
        self.reset()

    @classmethod
    def from_config(cls, config, *, sr: int | None = None, head_model: HeadModel | None = None) -> BayesianAzimuthMap:
        """The map of an :class:`~speakerloc.config.AttentionConfig`: its bands, band edges, frame and window.

        Parameters
        ----------
        config : AttentionConfig
        sr : int, optional
            Rate (Hz) of the audio the map is fed (already decimated); default ``config.sr``.
        head_model : HeadModel, optional
            The ears (``config.head_model`` is resolved by the caller, who knows the body).
        """
        return cls(config.sr if sr is None else sr, head_model=head_model, n_bands=config.n_bands,
                   fmin=config.fmin_hz, fmax=config.fmax_hz, frame_ms=config.frame_ms,
                   window_frames=config.window_frames)

    def reset(self) -> None:
        """Start a new stream: filter state, beam history, window and noise floor forgotten."""
        self._gt_state = self.filterbank.initial_state(2)
        self.beams.reset()
        # The window's per-band world log-likelihoods, a ring of (window_frames, 360, bands)
        # holding the current block's frames and the last block's suffix sums (see attention_kernels.map_frame).
        self._ring: np.ndarray | None = None
        self._world_pan: float | None = None
        self._floor_db: float | None = None
        self._was_active = False
        self._n_frames = 0

    @property
    def n_beams(self) -> int:
        return self.beams.n_beams

    def update(self, frame, pan_deg: float = 0.0, *, t: float | None = None) -> MapFrame:
        """Add one frame of binaural audio heard with the head at ``pan_deg``.

        Parameters
        ----------
        frame : array_like, shape (2, frame_length)
            Float audio at ``sr``, channel 0 = left.
        pan_deg : float
            Head pan during the frame (deg, positive left).
        t : float, optional
            Centre time of the frame (s); default counts frames from 0.

        Returns
        -------
        MapFrame
        """
        frame = validate_audio(frame, self.sr, channels=2, name="frame")
        if frame.shape[1] != self.frame_length:
            raise AudioInputError(
                f"frame has {frame.shape[1]} samples, expected exactly {self.frame_length} "
                f"({self.frame_ms:g} ms at {self.sr} Hz)"
            )
        pan = finite_number(pan_deg, "pan_deg")
        power, energy = self._frame_power(frame)
        if t is None:
            t = (self._n_frames + 0.5) * self.frame_length / self.sr
        return self._step(power, energy, pan, float(t))

    def _frame_power(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Beam power (bands, 2L+1) and in-band energy of the next checked frame (2, N).

        Gammatone and beams run band group by band group, so that each group's band signals are
        still in cache when the beams read them (memory traffic, not arithmetic, limited the
        whole-bank version). :meth:`update` and :meth:`run` both come through here.
        """
        power, e = self._frame_power_bands(frame)
        return power, 0.5 * float(e.sum())

    def _frame_power_bands(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_frame_power` with the energy per band: beam power (bands, 2L+1) and each
        band's ``mean(l^2) + mean(r^2)`` over the frame, shape (bands,)."""
        nb = self.filterbank.n_bands
        bb = self.beams
        power = np.empty((nb, bb.history_length + 1))  # lags -L..L
        e = np.empty(nb)
        n = frame.shape[1]
        frame = np.ascontiguousarray(frame, dtype=np.float64)
        for lo in range(0, nb, BAND_GROUP):
            hi = min(nb, lo + BAND_GROUP)
            ext = bb._rows_buffer(lo, n)
            group_frame(frame, *self.filterbank._kernel_args, self._gt_state, lo, hi - lo, ext.reshape(-1),
                         ext.shape[1], bb._L, *bb._lag_range, power[lo:hi], e[lo:hi])
        return power, e

    def _step(self, power: np.ndarray, energy: float, pan: float, t: float) -> MapFrame:
        n_bands = power.shape[0]
        if self._ring is None or self._ring.shape[2] != n_bands:
            self._ring = np.empty((self.window_frames, MAP_AZIMUTH_DEG.size, n_bands))
            self._prefix = np.empty((MAP_AZIMUTH_DEG.size, n_bands))
        w_len = self.window_frames
        post = np.empty(MAP_AZIMUTH_DEG.size)
        llf = np.empty(self.front_grid_deg.size)  # ego front log-likelihood, summed over bands
        map_frame(
            np.ascontiguousarray(power, dtype=np.float64), self.beams._tap0, self.beams._taps,
            0.5 * self.sharpness, *self._world_index(pan), self._ring, self._prefix,
            self._n_frames % w_len, self._n_frames >= w_len, self._work, llf, post,
        )
        i = _front_preferring_argmax(post, pan)
        world = _wrap1(MAP_AZIMUTH_DEG[i] + _refine_peak(post, i, circular=True))
        hw = CONFIDENCE_HALF_WIDTH_DEG
        if hw <= i < post.size - hw:
            conf = float(post[i - hw : i + hw + 1].sum())
        else:
            conf = float(post[(np.arange(-hw, hw + 1) + i) % post.size].sum())
        energy_db = 10.0 * math.log10(energy + 1e-30)
        active, self._floor_db = speech_activity(energy_db, self._floor_db, threshold_db=self.activity_threshold_db,
                                                 rise_db=self.floor_rise_db)
        onset = active and not self._was_active
        self._was_active = active
        self._n_frames += 1
        return MapFrame(
            t=t, pan_deg=pan, posterior=post, azimuth_world=world,
            azimuth_ego=_wrap1(world - pan), confidence=conf, active=active, onset=onset,
            energy_db=energy_db, loglik_front=llf,
        )

    def _world_index(self, pan: float) -> tuple[np.ndarray, np.ndarray]:
        """For each world bin, the front-grid index below its front image and the fraction
        above it (linear interpolation), at head pan ``pan``; the last pan's are kept."""
        if self._world_pan != pan:
            ego = mirror_to_front(MAP_AZIMUTH_DEG - pan)  # front image of every world bin
            x = (ego + 90.0) / self._grid_step
            i0 = np.clip(np.floor(x).astype(np.int64), 0, self.front_grid_deg.size - 2)
            self._world_pan, self._world_i0f = pan, (i0, x - i0)
        return self._world_i0f

    def run(self, y, pan_deg=0.0, *, callback=None) -> AttentionResult:
        """Process a whole signal from a fresh stream; same numbers as :meth:`update` frame by frame.

        Parameters
        ----------
        y : array_like, shape (2, samples)
        pan_deg : float or array_like, shape (frames,)
            Head pan per frame (deg); a trailing partial frame of ``y`` is dropped.
        callback : callable, optional
            Called as ``callback(frames_done, frames_total)`` every 8 frames and at the end
            (progress bars).
        """
        y = validate_audio(y, self.sr, channels=2, name="audio")
        return self.run_stream([y], pan_deg, n_samples=y.shape[1], callback=callback)

    def run_stream(self, blocks, pan_deg=0.0, *, n_samples: int, callback=None,
                   max_map_rows: int | None = None) -> AttentionResult:
        """:meth:`run` over consecutive blocks of audio, in memory that does not grow with the
        length when ``max_map_rows`` is given.

        Parameters
        ----------
        blocks : iterable of ndarray, shape (2, k)
            Consecutive audio at ``sr`` (any block sizes), ``n_samples`` samples in all.
        pan_deg : float or array_like, shape (frames,)
        n_samples : int
            Total samples of the blocks (fixes the number of frames up front).
        max_map_rows : int, optional
            Keep at most this many rows of the map: each row is the mean of ``ceil(frames /
            max_map_rows)`` consecutive frames' posteriors (times in ``posterior_t``), and the
            per-frame ``loglik_front`` is not kept (shape ``(frames, 0)``). ``None`` keeps both in full.
        """
        n = self.frame_length
        n_frames = int(n_samples) // n
        if n_frames < 1:
            raise AudioInputError(
                f"audio has {n_samples} samples, shorter than one frame of {n} "
                f"({self.frame_ms:g} ms at {self.sr} Hz)"
            )
        pans = _pan_per_frame(pan_deg, n_frames)
        self.reset()
        dec = 1 if max_map_rows is None else max(1, -(-n_frames // int(max_map_rows)))
        rows = -(-n_frames // dec)
        scal = {k: np.empty(n_frames) for k in ("t", "pan_deg", "azimuth_world", "azimuth_ego",
                                                 "confidence", "energy_db")}
        flags = {k: np.empty(n_frames, bool) for k in ("active", "onset")}
        post = np.zeros((rows, MAP_AZIMUTH_DEG.size))
        ll = np.empty((n_frames, self.front_grid_deg.size if max_map_rows is None else 0))
        j = 0
        buf = np.zeros((2, 0))
        for blk in blocks:
            if j >= n_frames:
                break
            blk = validate_audio(blk, self.sr, channels=2, name="audio block")
            buf = np.concatenate([buf, blk], axis=1) if buf.shape[1] else blk
            k = 0
            while j < n_frames and k + n <= buf.shape[1]:
                power, energy = self._frame_power(np.ascontiguousarray(buf[:, k : k + n]))
                m = self._step(power, energy, float(pans[j]), (j + 0.5) * n / self.sr)
                for key, arr in scal.items():
                    arr[j] = getattr(m, key)
                for key, arr in flags.items():
                    arr[j] = getattr(m, key)
                post[j // dec] += m.posterior
                if ll.shape[1]:
                    ll[j] = m.loglik_front
                j += 1
                k += n
                if callback is not None and (j % 8 == 0 or j == n_frames):
                    callback(j, n_frames)
            buf = buf[:, k:]
        if j < n_frames:
            raise AudioInputError(f"the audio ended after {j} of {n_frames} frames")
        counts = np.minimum(dec, n_frames - np.arange(rows) * dec)
        post /= counts[:, None]
        post_t = None
        if dec > 1:
            post_t = ((np.arange(rows) * dec + counts / 2.0) * n / self.sr)
        return AttentionResult(
            **scal, **flags, posterior=post, loglik_front=ll,
            azimuth_grid_deg=MAP_AZIMUTH_DEG.copy(), front_grid_deg=self.front_grid_deg.copy(),
            sr=self.sr, frame_length=n, head_model=repr(self.head_model), posterior_t=post_t,
        )


def _frame_length(frame_ms, sr: int, beams: BeamBank) -> int:
    try:
        ms = float(frame_ms)
    except (TypeError, ValueError) as exc:
        raise InputError(f"frame_ms must be a number of milliseconds, got {frame_ms!r}") from exc
    if not np.isfinite(ms) or ms <= 0:
        raise InputError(f"frame_ms must be a positive number, got {frame_ms}")
    n = int(round(ms * sr / 1000.0))
    min_n = max(2 * beams.history_length, int(np.ceil(0.010 * sr)))
    if n < min_n:
        raise InputError(
            f"frame of {ms:g} ms ({n} samples) is too short: need at least {min_n} samples "
            f"({1000.0 * min_n / sr:.1f} ms at {sr} Hz: >= 10 ms and >= 4x the largest lag {beams.max_lag})"
        )
    return n


def _pan_per_frame(pan_deg, n_frames: int) -> np.ndarray:
    p = np.asarray(pan_deg, dtype=np.float64) if not isinstance(pan_deg, (int, float)) else None
    if p is None or p.ndim == 0:
        return np.full(n_frames, finite_number(pan_deg, "pan_deg"))
    if p.ndim != 1 or p.size != n_frames:
        raise InputError(f"pan_deg must be a number or one value per frame ({n_frames}), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("pan_deg contains NaN or inf; expected finite degrees per frame")
    return p


# Alias under the name the issue uses for the component.
AudioAttention = BayesianAzimuthMap


def attend(
    y,
    sr: int,
    *,
    pan_deg=0.0,
    head_model: HeadModel | None = None,
    n_bands: int = N_BANDS,
    fmin: float = FMIN_HZ,
    fmax: float = FMAX_HZ,
    frame_ms: float = FRAME_MS,
    window_frames: int = WINDOW_FRAMES,
    sharpness: float = 1.0,
) -> AttentionResult:
    """Audio attention over a whole binaural signal (batch form of :class:`BayesianAzimuthMap`).

    Parameters
    ----------
    y : array_like, shape (2, samples)
        Float audio, channel 0 = left.
    sr : int
    pan_deg : float or array_like, shape (frames,)
        Head pan (deg, positive left): constant, or one value per frame
        (``frames = samples // frame_length``; a trailing partial frame is dropped).
    head_model, n_bands, fmin, fmax, frame_ms, window_frames, sharpness
        See :class:`BayesianAzimuthMap`.

    Returns
    -------
    AttentionResult
    """
    att = BayesianAzimuthMap(
        sr, head_model=head_model, n_bands=n_bands, fmin=fmin, fmax=fmax, frame_ms=frame_ms,
        window_frames=window_frames, sharpness=sharpness,
    )
    return att.run(y, pan_deg)


@lru_cache(maxsize=8)
def _cached_filterbank(sr: int, n_bands: int, fmin: float, fmax: float) -> GammatoneFilterbank:
    return GammatoneFilterbank(sr, n_bands=n_bands, fmin=fmin, fmax=fmax)


_BEAM_CACHE: dict = {}


def speech_activity(energy_db: float, floor_db: float | None, *, threshold_db: float = ACTIVITY_THRESHOLD_DB,
                    rise_db: float = FLOOR_RISE_DB) -> tuple[bool, float]:
    """One frame of the attention's speech-activity test: ``(active, new floor)``.

    The noise floor (dB) follows the frame energy down at once and rises at most ``rise_db`` per
    frame; the frame is active when its energy is above :data:`SILENCE_DB` and above the floor by
    ``threshold_db``. ``floor_db`` is ``None`` before the first frame.
    """
    floor = min(energy_db, (energy_db if floor_db is None else floor_db) + rise_db)
    return bool(energy_db > SILENCE_DB and energy_db > floor + threshold_db), floor


def _cached_beams(sr: int, head_model: HeadModel) -> BeamBank:
    key = (sr, id(head_model))
    bb = _BEAM_CACHE.get(key)
    if bb is None or bb.head_model is not head_model:
        if len(_BEAM_CACHE) > 16:
            _BEAM_CACHE.clear()
        bb = _BEAM_CACHE[key] = BeamBank(sr, head_model=head_model)
    return bb


def front_loglik(
    y,
    sr: int,
    *,
    head_model: HeadModel | None = None,
    n_bands: int = N_BANDS,
    fmin: float = FMIN_HZ,
    fmax: float = FMAX_HZ,
) -> tuple[np.ndarray, np.ndarray]:
    """Ego front-hemifield log-likelihood of a still-head segment taken as one frame.

    The whole segment is one beam frame (beams over all its samples); each band's log beam power
    on the front grid is summed over bands (the product of the bands' likelihoods).

    Parameters
    ----------
    y : array_like, shape (2, samples)
    sr : int

    Returns
    -------
    grid_deg : ndarray, shape (G,)
        Front azimuths -90..90 (deg, positive left).
    loglik : ndarray, shape (G,)
        Up to a constant.
    """
    sr = validate_sr(sr)
    head_model = FreeFieldHead() if head_model is None else head_model
    fb = _cached_filterbank(sr, int(n_bands), float(fmin), float(fmax))
    bb = _cached_beams(sr, head_model)
    y = validate_audio(y, sr, channels=2, name="audio", min_samples=2 * bb.history_length)
    bands, _ = fb.process(y, validate=False)
    power = bb.batch_power(bands, bands.shape[-1])[0]
    return bb.grid_deg_values.copy(), _band_loglik(bb.on_grid(power), 1.0).sum(axis=0)


def estimate_azimuth(
    y,
    sr: int,
    *,
    head_model: HeadModel | None = None,
    n_bands: int = N_BANDS,
    fmin: float = FMIN_HZ,
    fmax: float = FMAX_HZ,
) -> float:
    """Front-hemifield ego azimuth (deg, positive left, in [-90, 90]) of a source heard by a still head.

    The maximum of :func:`front_loglik`, refined between grid points by a parabola. A still head
    cannot tell front from back: a source behind comes out at its front mirror image.

    Parameters
    ----------
    y : array_like, shape (2, samples)
        Float audio, channel 0 = left; at least a few ms (0.5 s segments are typical).
    sr : int
    head_model : HeadModel, optional
        Default the iCub free-field pair; pass ``MeasuredHead.from_hrir(...)`` for a measured head.
    """
    grid, ll = front_loglik(y, sr, head_model=head_model, n_bands=n_bands, fmin=fmin, fmax=fmax)
    if not np.all(np.isfinite(ll)):
        raise AudioInputError("beam powers are not finite; cannot estimate an azimuth")
    i = int(np.argmax(ll))
    step = grid[1] - grid[0]
    return float(np.clip(grid[i] + step * _refine_peak(ll, i, circular=False), -90.0, 90.0))
