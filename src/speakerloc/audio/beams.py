"""ITD beam bank: per gammatone band, delay-and-sum beams over integer interaural lags.

For band signals ``l(t)``, ``r(t)`` the beam at lag ``k`` (samples) is ``l(t) + r(t + k)`` and its
salience is the beam's RMS over a frame of ``N`` samples. Its square is, exactly,

    mean(l^2) + mean(r_k^2) + 2 xcorr(k) / N,      xcorr(k) = sum_t l(t) r(t + k),

where ``r_k`` is the right band signal shifted by ``k``. All lags come out of an exact FFT
cross-correlation per band and frame (no loop over lags): the frame is cut into sub-blocks of
about 1000 samples, each zero-padded sub-block is correlated with the ``S + 2L`` right-ear samples
it reaches (FFT size ``next_fast_len(S + 2L)``, no wrap-around), and the sub-blocks'
cross-spectra are summed before a single inverse FFT; ~1000-point FFTs cost less per sample than
one frame-long FFT and stay in cache. The shifted energies come from the shared middle of the
frame plus short edge sums. The compiled helpers (numba) only copy, sum and multiply; the FFTs
are :func:`numpy.fft.rfft` into reused buffers. The beams use real samples on both sides of the frame edges: the frame analysed
is delayed by ``L`` samples (``L`` = the largest lag, under a millisecond), so that ``r(t + k)``
for every lag is already in the past; the last ``2L`` band samples are kept as history between
frames. Streaming frames and batch processing therefore give the same numbers.

Sign convention: ``ITD = t_right - t_left = k / sr``. A positive lag means the right ear hears
the sound ``k`` samples after the left one: the source is on the LEFT (positive azimuth). Lags
become azimuths through a :class:`~speakerloc.audio.headmodel.HeadModel` (``lag_to_azimuth``);
the number of beams ``2K + 1`` with ``K = head_model.max_lag(sr)`` follows from the head: 43 for
the default free-field iCub pair at 48 kHz, more for a measured head (its ITD reaches further).

References
----------
L. A. Jeffress, "A place theory of sound localization", J. Comp. Physiol. Psychol. 41, 1948
(coincidence detection over internal delays, what a bank of delay-and-sum beams models).
A. Kothig, M. Ilievski, L. Grasse, F. Rea, M. Tata, "A Bayesian system for noise-robust binaural
sound localisation for humanoid robots", IEEE ROSE 2019 (the iCub audio attention's beams).
"""

from __future__ import annotations

import threading
from functools import lru_cache

import numba
import numpy as np
import scipy.fft as sfft

from ..errors import AudioInputError, InputError
from .headmodel import FreeFieldHead, HeadModel
from .io import validate_sr

#: Extra lags computed on each side of ±K so that sub-lag interpolation near ±90° has neighbours.
INTERP_MARGIN = 4
#: Lanczos kernel half-width (taps each side) for sub-lag interpolation.
LANCZOS_A = 3


#: Target length (samples) of the sub-blocks a frame is cut into for the FFT cross-correlation.
SUB_BLOCK = 1024


@lru_cache(maxsize=64)
def _sub_blocks(n: int, m: int) -> tuple[int, int, int]:
    """``(S, blocks, nfft)``: a frame of ``n`` samples as ``blocks`` sub-blocks of ``S`` samples.

    ``S`` divides ``n`` exactly (so no padding and no copy is needed) and is the divisor closest
    to :data:`SUB_BLOCK`; ``nfft >= S + m`` so that the circular correlation of a zero-padded
    sub-block with its ``S + m`` right-ear samples does not wrap for lags ``0..m``.
    """
    best = 1
    for k in range(1, max(1, n // 64) + 1):
        if n % k == 0 and abs(n / k - SUB_BLOCK) < abs(n / best - SUB_BLOCK):
            best = k
    s = n // best
    return s, best, sfft.next_fast_len(s + m, real=True)


@numba.njit(cache=True, fastmath={"contract", "reassoc"}, boundscheck=False, nogil=True)
def _fill_blocks(lsrc, loff, rsrc, roff, n, s, m, lb, rb, e_r):  # pragma: no cover - compiled
    """Zero-padded sub-blocks and the energies, in one pass over the band signals.

    ``left = lsrc[:, loff:loff + n]``, ``right_ext = rsrc[:, roff:roff + n + m]`` (C-contiguous
    sources, so that the loops vectorise). Writes ``lb[r, j] = left[r, js:(j+1)s]`` and
    ``rb[r, j] = right_ext[r, js:(j+1)s + m]`` zero-padded, and
    ``e_r[r, k] = mean(l^2) + mean(right_ext[r, k:k + n]^2)`` for ``k = 0..m``: the shared
    middle plus short edge sums (no long cumulative sum, whose differences would lose
    precision on a quiet frame after a loud one).
    """
    rows, nb, nfft = lb.shape
    for r in range(rows):
        el = 0.0
        for j in range(nb):
            o = j * s
            for i in range(s):
                v = lsrc[r, loff + o + i]
                lb[r, j, i] = v
                el += v * v
            for i in range(s, nfft):
                lb[r, j, i] = 0.0
            for i in range(s + m):
                rb[r, j, i] = rsrc[r, roff + o + i]
            for i in range(s + m, nfft):
                rb[r, j, i] = 0.0
        mid = 0.0
        for i in range(roff + m, roff + n):
            mid += rsrc[r, i] * rsrc[r, i]
        head = 0.0
        for k in range(m, -1, -1):  # e_r[k] holds sum right_ext[k:m]^2 for now
            e_r[r, k] = head
            if k > 0:
                head += rsrc[r, roff + k - 1] * rsrc[r, roff + k - 1]
        tail = 0.0
        for k in range(m + 1):
            if k > 0:
                tail += rsrc[r, roff + n + k - 1] * rsrc[r, roff + n + k - 1]
            e_r[r, k] = (el + mid + e_r[r, k] + tail) / n


@numba.njit(cache=True, fastmath={"contract", "reassoc"}, boundscheck=False, nogil=True)
def _cross_spectrum(lf, rf, out):  # pragma: no cover - compiled
    """``out[r, f] = sum_j conj(lf[r, j, f]) rf[r, j, f]`` (the frame's cross-spectrum)."""
    rows, nb, nf = lf.shape
    for r in range(rows):
        for f in range(nf):
            out[r, f] = 0.0
        for j in range(nb):
            for f in range(nf):
                a, b = lf[r, j, f], rf[r, j, f]
                out[r, f] += complex(
                    a.real * b.real + a.imag * b.imag, a.real * b.imag - a.imag * b.real
                )


_WORK = threading.local()
#: Largest FFT workspace (bytes) kept between calls; larger ones (long one-frame segments) are
#: allocated per call rather than held.
_WORK_KEEP_BYTES = 16 << 20


def _workspace(rows: int, nb: int, nfft: int) -> dict:
    """FFT buffers, reused between calls of the same shape (per thread): fresh large arrays cost
    page faults on every frame, as much as the FFTs themselves."""
    key = (rows, nb, nfft)
    cache = getattr(_WORK, "cache", None)
    if cache is None:
        cache = _WORK.cache = {}
    w = cache.get(key)
    if w is None:
        nf = nfft // 2 + 1
        w = {
            "lb": np.empty((rows, nb, nfft)), "rb": np.empty((rows, nb, nfft)),
            "lf": np.empty((rows, nb, nf), complex), "rf": np.empty((rows, nb, nf), complex),
            "cross": np.empty((rows, nf), complex), "xc": np.empty((rows, nfft)),
        }
        if 64 * rows * nb * nfft <= _WORK_KEEP_BYTES:
            if len(cache) >= 8:
                cache.clear()
            cache[key] = w
    return w


def _beam_power(lsrc, loff: int, rsrc, roff: int, n: int, max_lag: int):
    """Core of :func:`beam_power`: ``left = lsrc[:, loff:loff + n]``,
    ``right_ext = rsrc[:, roff:roff + n + 2K]``.

    ``lsrc``, ``rsrc``: C-contiguous float64 (rows, ...). Returns ``(power, energy)``, shapes
    (rows, 2K+1) and (rows,). The cross-correlation of the frame is the sum of the
    cross-correlations of its sub-blocks (each against the right-ear samples it can reach), and
    that sum is taken on the cross-spectra: one small inverse FFT per band and frame. Sub-block
    FFTs of about 1000 points cost less per sample than one FFT of the whole frame (and stay in
    cache), and every lag is still exact (zero-padded, no wrap-around).
    """
    m = 2 * int(max_lag)
    rows = lsrc.shape[0]
    s, nb, nfft = _sub_blocks(n, m)
    w = _workspace(rows, nb, nfft)
    e_r = np.empty((rows, m + 1))
    _fill_blocks(lsrc, loff, rsrc, roff, n, s, m, w["lb"], w["rb"], e_r)
    np.fft.rfft(w["lb"], axis=-1, out=w["lf"])
    np.fft.rfft(w["rb"], axis=-1, out=w["rf"])
    _cross_spectrum(w["lf"], w["rf"], w["cross"])
    xc = np.fft.irfft(w["cross"], nfft, axis=-1, out=w["xc"])
    power = xc[:, : m + 1] * (2.0 / n)
    power += e_r
    return power, e_r[:, m // 2].copy()


def beam_power(left, right_ext, max_lag: int, *, return_energy: bool = False):
    """Mean power of delay-and-sum beams ``l(t) + r(t + k)`` for every lag ``k`` in ``-max_lag..max_lag``.

    Parameters
    ----------
    left : ndarray, shape (..., N)
        Left band signals over the frame.
    right_ext : ndarray, shape (..., N + 2 * max_lag)
        Right band signals from ``max_lag`` samples before the frame to ``max_lag`` after it:
        ``right_ext[..., max_lag + i]`` is simultaneous with ``left[..., i]``.
    max_lag : int

    return_energy : bool
        Also return ``mean(l^2) + mean(r^2)`` over the frame (lag 0), shape (...).

    Returns
    -------
    ndarray, shape (..., 2 * max_lag + 1)
        Beam power (mean square) for lags ``-max_lag..max_lag`` (index ``max_lag`` = lag 0).
    """
    left = np.asarray(left, dtype=np.float64)
    right_ext = np.asarray(right_ext, dtype=np.float64)
    n = left.shape[-1]
    m = 2 * int(max_lag)
    if right_ext.shape[-1] != n + m or right_ext.shape[:-1] != left.shape[:-1]:
        raise InputError(
            f"right_ext must have shape {left.shape[:-1] + (n + m,)} for left {left.shape} and "
            f"max_lag={max_lag}, got {right_ext.shape}"
        )
    lead = left.shape[:-1]
    rows = int(np.prod(lead, dtype=np.int64))
    power, energy = _beam_power(
        np.ascontiguousarray(left.reshape(rows, n)), 0,
        np.ascontiguousarray(right_ext.reshape(rows, n + m)), 0, n, max_lag,
    )
    power, energy = power.reshape(lead + (m + 1,)), energy.reshape(lead)
    if return_energy:
        return power, energy
    return power


def lanczos_matrix(positions, n_taps: int, *, a: int = LANCZOS_A) -> np.ndarray:
    """Interpolation weights from samples at ``0..n_taps-1`` to fractional ``positions``.

    Returns
    -------
    ndarray, shape (n_taps, len(positions))
        Columns sum to 1 (the kernel is renormalised so a constant stays constant).
    """
    pos = np.asarray(positions, dtype=np.float64).ravel()
    if np.any(pos < a - 1) or np.any(pos > n_taps - a):
        raise InputError(f"interpolation positions must lie in [{a - 1}, {n_taps - a}] for a Lanczos-{a} kernel")
    k = np.arange(n_taps)[:, None]
    d = pos[None, :] - k
    w = np.where(np.abs(d) < a, np.sinc(d) * np.sinc(d / a), 0.0)
    return w / w.sum(axis=0, keepdims=True)


class BeamBank:
    """Delay-and-sum beams over interaural lags for every gammatone band, frame by frame.

    Parameters
    ----------
    sr : int
        Sample rate (Hz).
    head_model : HeadModel, optional
        Lag-to-azimuth mapping; default the iCub free-field pair (:class:`FreeFieldHead`).
    grid_deg : float
        Spacing (deg) of the front-hemifield azimuth grid the salience is interpolated onto.

    Attributes
    ----------
    max_lag : int
        ``K``; beams are at integer lags ``-K..K``.
    lags : ndarray, shape (2K+1,)
    azimuth_deg : ndarray, shape (2K+1,)
        Front azimuth (deg, positive left) of each beam, through the head model.
    grid_deg_values : ndarray, shape (G,)
        The front azimuth grid ``-90..90``.
    history_length : int
        Band samples kept between frames (``2 L``, ``L = K + margin``).
    """

    def __init__(self, sr: int, *, head_model: HeadModel | None = None, grid_deg: float = 1.0):
        self.sr = validate_sr(sr)
        self.head_model = FreeFieldHead() if head_model is None else head_model
        if not isinstance(self.head_model, HeadModel):
            raise InputError(f"head_model must be a HeadModel, got {type(self.head_model).__name__}")
        self.max_lag = self.head_model.max_lag(self.sr)
        if self.max_lag < 1:
            raise InputError(f"head model {self.head_model!r} gives no lag at {self.sr} Hz")
        self.lags = np.arange(-self.max_lag, self.max_lag + 1)
        self.azimuth_deg = self.head_model.lag_to_azimuth(self.lags, self.sr)
        self._L = self.max_lag + INTERP_MARGIN
        self.history_length = 2 * self._L
        n_grid = int(round(180.0 / grid_deg)) + 1
        if n_grid < 3 or not np.isclose((n_grid - 1) * grid_deg, 180.0):
            raise InputError(f"grid_deg must divide 180 (e.g. 1, 0.5, 2), got {grid_deg}")
        self.grid_deg_values = np.linspace(-90.0, 90.0, n_grid)
        tau = np.asarray(self.head_model.itd(self.grid_deg_values)) * self.sr  # fractional lags
        self._interp = lanczos_matrix(tau + self._L, 2 * self._L + 1)
        self._history: np.ndarray | None = None
        self._buffers: dict = {}
        #: Per-frame in-band energy of the last :meth:`process` call: mean square per ear, summed
        #: over bands, shape (frames,).
        self.last_energy = np.zeros(0)

    def __repr__(self) -> str:
        return f"BeamBank(sr={self.sr}, head_model={self.head_model!r}, beams={self.lags.size})"

    @property
    def n_beams(self) -> int:
        return int(self.lags.size)

    def _check_bands(self, bands) -> np.ndarray:
        bands = np.asarray(bands, dtype=np.float64)
        if bands.ndim != 3 or bands.shape[0] != 2:
            raise AudioInputError(
                f"band signals must have shape (2 ears, bands, samples), got {bands.shape}"
            )
        return bands

    def frame_power(self, bands) -> np.ndarray:
        """Beam power of the next frame of a stream (history kept inside the object).

        Parameters
        ----------
        bands : ndarray, shape (2, bands, N)
            Gammatone outputs of the frame, left ear first.

        Returns
        -------
        ndarray, shape (bands, 2L+1)
            Power at lags ``-L..L`` (``L = K + margin``); see :meth:`salience` and :meth:`on_grid`.
        """
        bands = self._check_bands(bands)
        return self.process(bands, bands.shape[-1])[0]

    def process(self, bands, frame_length: int) -> np.ndarray:
        """Beam power of consecutive frames continuing the stream (history kept inside the object).

        Parameters
        ----------
        bands : ndarray, shape (2, bands, frames * frame_length)
        frame_length : int
            Samples per frame (at least the history length, ``2L``).

        Returns
        -------
        ndarray, shape (frames, bands, 2L+1)
            The same numbers whether the frames come in one call or one per call.
        """
        bands = self._check_bands(bands)
        n = int(frame_length)
        if n < self.history_length:
            raise AudioInputError(
                f"frame of {n} samples is shorter than the beam history {self.history_length} "
                f"(2 x largest lag); use longer frames"
            )
        if bands.shape[-1] % n:
            raise AudioInputError(
                f"band signals of {bands.shape[-1]} samples are not a whole number of {n}-sample frames"
            )
        n_frames = bands.shape[-1] // n
        L, h = self._L, self.history_length
        if self._history is None or self._history.shape[1] != bands.shape[1]:
            self._history = np.zeros((2, bands.shape[1], h))
        nb = bands.shape[1]
        out = np.empty((n_frames, nb, 2 * L + 1))
        energy = np.empty(n_frames)
        if n_frames == 0:
            self.last_energy = energy
            return out
        # One frame at a time keeps the FFT buffers in cache (measured faster than all frames in
        # one call). Only the first frame needs the stored history; later ones read their past in
        # place.
        ext = np.concatenate([self._history, bands[:, :, :n]], axis=-1)
        out[0], e = _beam_power(ext[0], L, ext[1], 0, n, L)
        energy[0] = 0.5 * float(e.sum())
        if n_frames > 1:
            bl, br = np.ascontiguousarray(bands[0]), np.ascontiguousarray(bands[1])
            for j in range(1, n_frames):
                out[j], e = _beam_power(bl, j * n - L, br, j * n - h, n, L)
                energy[j] = 0.5 * float(e.sum())
        self._history = bands[:, :, -h:].copy() if n_frames * n >= h else ext[:, :, -h:].copy()
        self.last_energy = energy
        return out

    def _group_buffer(self, lo: int, hi: int, n_bands: int, n: int) -> np.ndarray:
        """Buffer (2, hi - lo, 2L + n) for one frame of bands ``lo:hi`` (of ``n_bands``).

        Its first ``2L`` samples hold these bands' history; the caller writes the frame's band
        signals into ``[..., 2L:]`` (the gammatone writes there directly, no concatenation) and
        then calls :meth:`_frame_rows_ext`. Per band the numbers are those of :meth:`process`
        (bands are independent), so filtering and beams can run band group by band group and
        keep the band signals in cache.
        """
        h = self.history_length
        if self._history is None or self._history.shape[1] != n_bands:
            self._history = np.zeros((2, n_bands, h))
        key = (lo, hi, n)
        ext = self._buffers.get(key)
        if ext is None:
            if len(self._buffers) > 64:
                self._buffers.clear()
            ext = self._buffers[key] = np.empty((2, hi - lo, h + n))
        ext[:, :, :h] = self._history[:, lo:hi]
        return ext

    def _frame_rows_ext(self, ext: np.ndarray, lo: int, hi: int) -> tuple[np.ndarray, float]:
        """Beam power (hi - lo, 2L+1) and in-band energy of the frame in ``ext`` (see
        :meth:`_group_buffer`); advances the history of bands ``lo:hi``."""
        L, h = self._L, self.history_length
        p, e = _beam_power(ext[0], L, ext[1], 0, ext.shape[-1] - h, L)
        self._history[:, lo:hi] = ext[:, :, -h:]
        return p, 0.5 * float(e.sum())

    def _frame_rows(self, bands: np.ndarray, lo: int, hi: int, n_bands: int) -> tuple[np.ndarray, float]:
        """One frame (2, hi - lo, N) of bands ``lo:hi``: :meth:`_group_buffer` + :meth:`_frame_rows_ext`."""
        ext = self._group_buffer(lo, hi, n_bands, bands.shape[-1])
        ext[:, :, self.history_length :] = bands
        return self._frame_rows_ext(ext, lo, hi)

    def batch_power(self, bands, frame_length: int) -> np.ndarray:
        """Beam power of the frames of a whole signal, from a fresh stream (starts from silence).

        A trailing partial frame is dropped. Returns shape (frames, bands, 2L+1).
        """
        bands = self._check_bands(bands)
        n = int(frame_length)
        self.reset()
        try:
            return self.process(bands[..., : (bands.shape[-1] // max(n, 1)) * n], n)
        finally:
            self.reset()

    def salience(self, power) -> np.ndarray:
        """Beam RMS at the integer lags ``-K..K``: shape (..., 2K+1)."""
        p = np.asarray(power)[..., INTERP_MARGIN : INTERP_MARGIN + self.n_beams]
        return np.sqrt(np.maximum(p, 0.0))

    def on_grid(self, power) -> np.ndarray:
        """Beam power interpolated (Lanczos, sub-lag) onto the front azimuth grid: (..., G)."""
        return np.maximum(np.asarray(power) @ self._interp, 0.0)

    def reset(self) -> None:
        """Forget the stream history (the next frame starts from silence)."""
        self._history = None
