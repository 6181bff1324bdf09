"""ITD beam bank: per gammatone band, delay-and-sum beams over integer interaural lags.

For band signals ``l(t)``, ``r(t)`` the beam at lag ``k`` (samples) is ``l(t) + r(t + k)`` and its
salience is the beam's RMS over a frame of ``N`` samples. Its square is, exactly,

    mean(l^2) + mean(r_k^2) + 2 xcorr(k) / N,      xcorr(k) = sum_t l(t) r(t + k),

where ``r_k`` is the right band signal shifted by ``k``. The cross-correlation is computed
directly in the time domain by a compiled kernel (numba) that correlates :data:`LAG_BLOCK` lags
per pass over the frame, vectorised over time: at the ~50 lags of a head it does fewer
operations per useful result than the sub-block FFT cross-correlation it replaced (9 FFTs of
~1080 points per band and frame plus copies and a cross-spectrum), and runs near the core's
multiply-add rate, 2.3x faster. The shifted energies come from the shared middle of the frame
plus short edge sums. The beams use real samples on both sides of the frame edges: the frame analysed
is delayed by ``L`` samples (``L`` = the largest lag, under a millisecond), so that ``r(t + k)``
for every lag is already in the past; the last ``2L`` band samples are kept as history between
frames. Streaming frames and batch processing therefore give the same numbers.

The attention uses a second, time-major kernel (:func:`_rows_power`): the gammatone writes each
group of :data:`~.gammatone.LANES` bands as rows of one sample per band, the bands are the SIMD
lanes, and each pass correlates 6 samples with 6 lags so that every right sample loaded serves up
to 6 products (the band-major kernel above, vectorised over time, reloads it for every lag, and
its unaligned loads split cache lines): 1.5x the multiply-add rate. It computes only the lags the
Lanczos grid reads (:attr:`BeamBank._lag_range`, whole 6-lag tiles), 48 of the 51 of the iCub
pair.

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

import numba
import numpy as np

from ..errors import AudioInputError, InputError
from .gammatone import LANES
from .headmodel import FreeFieldHead, HeadModel
from .io import validate_sr

#: Extra lags computed on each side of ±K so that sub-lag interpolation near ±90° has neighbours.
INTERP_MARGIN = 4
#: Lanczos kernel half-width (taps each side) for sub-lag interpolation.
LANCZOS_A = 3


#: Lags correlated together in one pass over the frame (each left sample is loaded once for all
#: of them; 6 accumulators, each vectorised over time, fill the AVX2 registers).
LAG_BLOCK = 6


@numba.njit(cache=True, fastmath={"contract", "reassoc"}, boundscheck=False, nogil=True)
def _xcorr_energy(lsrc, loff, rsrc, roff, n, m, power, energy):  # pragma: no cover - compiled
    """Beam power of one frame for lags ``0..m`` of ``right_ext``, directly in the time domain.

    ``left = lsrc[:, loff:loff + n]``, ``right_ext = rsrc[:, roff:roff + n + m]`` (C-contiguous
    rows). Writes ``power[r, k] = (sum l^2 + sum right_ext[k:k + n]^2 + 2 sum_t l(t)
    right_ext(t + k)) / n`` and ``energy[r] = power``'s energy part at ``k = m / 2``. The
    cross-correlation runs :data:`LAG_BLOCK` lags per pass, vectorised over time (about 12 GFMA/s
    on one AVX2 core: 2.3x the FFT route it replaced, which did ~3x the arithmetic it saved in
    overheads at these lags); the shifted right energies come from the shared middle of the frame
    plus short edge sums.
    """
    rows = lsrc.shape[0]
    heads = np.empty(m + 1)
    for r in range(rows):
        lft = lsrc[r, loff : loff + n]
        el = 0.0
        for t in range(n):
            el += lft[t] * lft[t]
        k0 = 0
        while k0 + 6 <= m + 1:
            rr = rsrc[r, roff + k0 : roff + k0 + n + 5]
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            a3 = 0.0
            a4 = 0.0
            a5 = 0.0
            for t in range(n):
                lv = lft[t]
                a0 += lv * rr[t]
                a1 += lv * rr[t + 1]
                a2 += lv * rr[t + 2]
                a3 += lv * rr[t + 3]
                a4 += lv * rr[t + 4]
                a5 += lv * rr[t + 5]
            power[r, k0] = a0
            power[r, k0 + 1] = a1
            power[r, k0 + 2] = a2
            power[r, k0 + 3] = a3
            power[r, k0 + 4] = a4
            power[r, k0 + 5] = a5
            k0 += 6
        for k in range(k0, m + 1):
            rr = rsrc[r, roff + k : roff + k + n]
            a0 = 0.0
            for t in range(n):
                a0 += lft[t] * rr[t]
            power[r, k] = a0
        mid = 0.0
        for i in range(roff + m, roff + n):
            mid += rsrc[r, i] * rsrc[r, i]
        # power[r, k] = (el + mid + head_k + tail_k + 2 xcorr_k) / n, where head_k = sum
        # right_ext[k:m]^2 (summed from the inside out, no cancellation) and tail_k = sum
        # right_ext[n:n + k]^2.
        head = 0.0
        for k in range(m, -1, -1):
            heads[k] = head
            if k > 0:
                head += rsrc[r, roff + k - 1] * rsrc[r, roff + k - 1]
        tail = 0.0
        for k in range(m + 1):
            if k > 0:
                tail += rsrc[r, roff + n + k - 1] * rsrc[r, roff + n + k - 1]
            e = (el + mid + heads[k] + tail) / n
            if k == m // 2:
                energy[r] = e
            power[r, k] = power[r, k] * (2.0 / n) + e


#: Lags correlated together per pass of the time-major kernel (and samples per pass): a 6 x 6
#: register tile, each left and right sample loaded once for up to 6 products.
_TILE = 6


@numba.njit(cache=True, fastmath={"contract"}, boundscheck=False, nogil=True, error_model="numpy")
def _sum_squares(x, r0, r1, nb, out):  # pragma: no cover - compiled
    """``out[b] += sum of x[r * LANES + b]^2`` over rows ``r0 .. r1``, 6 rows per pass."""
    W = LANES
    r = r0
    while r + 6 <= r1:
        v = x[r * W : (r + 6) * W]
        for b in range(nb):
            out[b] += (v[b] * v[b] + v[W + b] * v[W + b] + v[2 * W + b] * v[2 * W + b]
                       + v[3 * W + b] * v[3 * W + b] + v[4 * W + b] * v[4 * W + b] + v[5 * W + b] * v[5 * W + b])
        r += 6
    while r < r1:
        v = x[r * W : (r + 1) * W]
        for b in range(nb):
            out[b] += v[b] * v[b]
        r += 1


@numba.njit(cache=True, fastmath={"contract"}, boundscheck=False, nogil=True, error_model="numpy")
def _rows_xcorr(lx, rx, nb, half, t_start, t_end, k_lo, k_hi, acc):  # pragma: no cover - compiled
    """Add the products of left times ``t_start .. t_end`` to the cross-correlation ``acc``
    (flat ((2 half + 1) * LANES,), lag-major) for lag indices ``k_lo .. k_hi``: see
    :func:`_rows_power`. The bands are the SIMD lanes; each pass takes 6 samples and 6 lags, so
    that a right sample, loaded once, serves up to 6 products."""
    W = LANES
    t_full = t_end - (t_end - t_start) % _TILE
    for t0 in range(t_start, t_full, _TILE):
        lv = lx[(half + t0) * W : (half + t0 + 6) * W]
        k0 = k_lo
        while k0 + _TILE <= k_hi:
            rv = rx[(t0 + k0) * W : (t0 + k0 + 11) * W]
            av = acc[k0 * W : (k0 + 6) * W]
            for b in range(nb):
                l0, l1, l2 = lv[b], lv[W + b], lv[2 * W + b]
                l3, l4, l5 = lv[3 * W + b], lv[4 * W + b], lv[5 * W + b]
                r0, r1, r2, r3 = rv[b], rv[W + b], rv[2 * W + b], rv[3 * W + b]
                r4, r5, r6, r7 = rv[4 * W + b], rv[5 * W + b], rv[6 * W + b], rv[7 * W + b]
                r8, r9, r10 = rv[8 * W + b], rv[9 * W + b], rv[10 * W + b]
                av[b] += l0 * r0 + l1 * r1 + l2 * r2 + l3 * r3 + l4 * r4 + l5 * r5
                av[W + b] += l0 * r1 + l1 * r2 + l2 * r3 + l3 * r4 + l4 * r5 + l5 * r6
                av[2 * W + b] += l0 * r2 + l1 * r3 + l2 * r4 + l3 * r5 + l4 * r6 + l5 * r7
                av[3 * W + b] += l0 * r3 + l1 * r4 + l2 * r5 + l3 * r6 + l4 * r7 + l5 * r8
                av[4 * W + b] += l0 * r4 + l1 * r5 + l2 * r6 + l3 * r7 + l4 * r8 + l5 * r9
                av[5 * W + b] += l0 * r5 + l1 * r6 + l2 * r7 + l3 * r8 + l4 * r9 + l5 * r10
            k0 += _TILE
        for k in range(k0, k_hi):
            rv = rx[(t0 + k) * W : (t0 + k + 6) * W]
            av = acc[k * W : (k + 1) * W]
            for b in range(nb):
                av[b] += (lv[b] * rv[b] + lv[W + b] * rv[W + b] + lv[2 * W + b] * rv[2 * W + b]
                          + lv[3 * W + b] * rv[3 * W + b] + lv[4 * W + b] * rv[4 * W + b]
                          + lv[5 * W + b] * rv[5 * W + b])
    for t in range(t_full, t_end):
        lv = lx[(half + t) * W : (half + t + 1) * W]
        for k in range(k_lo, k_hi):
            rv = rx[(t + k) * W : (t + k + 1) * W]
            av = acc[k * W : (k + 1) * W]
            for b in range(nb):
                av[b] += lv[b] * rv[b]


@numba.njit(cache=True, fastmath={"contract"}, boundscheck=False, nogil=True, error_model="numpy")
def _rows_power(lx, rx, nb, n, half, k_lo, k_hi, power, energy):  # pragma: no cover - compiled
    """Beam power of one frame of time-major band signals (rows of :data:`LANES` bands).

    ``lx``, ``rx``: flat (rows * LANES,) left and right band signals of the frame's buffer:
    the left sample of band ``b`` at time ``t`` is ``lx[(half + t) * LANES + b]`` (the frame
    delayed by ``half`` samples), the right one at lag index ``k`` (lag ``k - half``) is
    ``rx[(t + k) * LANES + b]``. Writes ``power[b, k]`` for lag indices ``k_lo .. k_hi``
    (0 elsewhere) as in :func:`_xcorr_energy`, and ``energy[b]`` (the lag-0 energy part).
    The bands are the SIMD lanes; each pass takes 6 samples and 6 lags, so that a right sample,
    loaded once, serves up to 6 products (the band-major kernel reloads it for every lag).
    """
    W = LANES
    m = 2 * half
    if lx.size != (n + m) * W or rx.size != lx.size or not 0 <= k_lo <= k_hi <= m + 1 or nb > W:
        # (also catches a cached compilation with another LANES than the buffers')
        raise ValueError("time-major beam buffers do not match the compiled row width")
    acc = np.zeros((m + 1) * W)
    _rows_xcorr(lx, rx, nb, half, 0, n, k_lo, k_hi, acc)
    _rows_finish(lx, rx, nb, n, half, k_lo, k_hi, acc, power, energy)


@numba.njit(cache=True, fastmath={"contract"}, boundscheck=False, nogil=True, error_model="numpy")
def _rows_finish(lx, rx, nb, n, half, k_lo, k_hi, acc, power, energy):  # pragma: no cover - compiled
    """The energies of :func:`_rows_power` and its power from the cross-correlation ``acc``."""
    W = LANES
    m = 2 * half
    # Energies: the left frame, the right frame's shared middle, and its edges per lag.
    el = np.zeros(W)
    mid = np.zeros(W)
    _sum_squares(lx, half, half + n, nb, el)
    _sum_squares(rx, m, n, nb, mid)
    heads = np.zeros((m + 1) * W)  # heads[k] = sum of right[k:m]^2, from the inside out
    for k in range(m - 1, -1, -1):
        rv = rx[k * W : (k + 1) * W]
        for b in range(nb):
            heads[k * W + b] = heads[(k + 1) * W + b] + rv[b] * rv[b]
    tail = np.zeros(W)
    for k in range(m + 1):
        if k > 0:
            rv = rx[(n + k - 1) * W : (n + k) * W]
            for b in range(nb):
                tail[b] += rv[b] * rv[b]
        inside = k_lo <= k < k_hi
        for b in range(nb):
            e = (el[b] + mid[b] + heads[k * W + b] + tail[b]) / n
            if k == half:
                energy[b] = e
            power[b, k] = acc[k * W + b] * (2.0 / n) + e if inside else 0.0


@numba.njit(cache=True, fastmath={"contract"}, boundscheck=False, nogil=True)
def _interp_taps(power, tap0, taps, out):  # pragma: no cover - compiled
    """``out[r, g] = max(sum_j power[r, tap0[g] + j] taps[g, j], 0)``: the sparse Lanczos product."""
    rows = power.shape[0]
    n_g, n_t = taps.shape
    for r in range(rows):
        for g in range(n_g):
            acc = 0.0
            i0 = tap0[g]
            for j in range(n_t):
                acc += power[r, i0 + j] * taps[g, j]
            out[r, g] = max(acc, 0.0)


def _beam_power(lsrc, loff: int, rsrc, roff: int, n: int, max_lag: int):
    """Core of :func:`beam_power`: ``left = lsrc[:, loff:loff + n]``,
    ``right_ext = rsrc[:, roff:roff + n + 2K]``.

    ``lsrc``, ``rsrc``: C-contiguous float64 (rows, ...). Returns ``(power, energy)``, shapes
    (rows, 2K+1) and (rows,).
    """
    m = 2 * int(max_lag)
    rows = lsrc.shape[0]
    power = np.empty((rows, m + 1))
    energy = np.empty(rows)
    _xcorr_energy(lsrc, int(loff), rsrc, int(roff), int(n), m, power, energy)
    return power, energy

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
        # The same weights as taps: each grid point reads 2a consecutive lags (the Lanczos kernel's
        # support), so the interpolation is ~9x fewer multiply-adds than the dense product, and
        # runs without BLAS (whose threads, on a shared machine, cost more than the product).
        nz = self._interp != 0.0
        self._tap0 = np.argmax(nz, axis=0).astype(np.int64)
        self._tap0 = np.minimum(self._tap0, self._interp.shape[0] - 2 * LANCZOS_A)
        cols = np.arange(self._interp.shape[1])
        self._taps = np.ascontiguousarray(
            np.stack([self._interp[self._tap0 + j, cols] for j in range(2 * LANCZOS_A)], axis=1)
        )
        if not np.allclose(np.add.reduce(self._taps, axis=1), 1.0) or np.count_nonzero(nz) > self._taps.size:
            raise RuntimeError("Lanczos weights reach beyond 2a consecutive lags")
        # The lags the grid reads (any non-zero Lanczos weight), widened to whole 6-lag tiles
        # where the lag range allows: the attention computes only these (see _rows_frame).
        used = np.flatnonzero(nz.any(axis=1))
        k_lo, k_hi = int(used[0]), int(used[-1]) + 1
        while (k_hi - k_lo) % _TILE and k_hi < self._interp.shape[0]:
            k_hi += 1
        while (k_hi - k_lo) % _TILE and k_lo > 0:
            k_lo -= 1
        self._lag_range = (k_lo, k_hi)
        self._history: np.ndarray | None = None
        self._row_buffers: dict = {}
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

    def _rows_buffer(self, lo: int, n: int) -> np.ndarray:
        """Time-major buffer (2, 2L + n, LANES) of the band group starting at band ``lo``: its
        first ``2L`` rows hold the group's history (zeros at the start of a stream), the caller
        writes the frame's band signals into rows ``2L:`` (the gammatone writes there directly)
        and then calls :meth:`_rows_frame`."""
        key = (lo, n)
        ext = self._row_buffers.get(key)
        if ext is None:
            if len(self._row_buffers) > 64:
                self._row_buffers.clear()
            ext = self._row_buffers[key] = np.zeros((2, self.history_length + n, LANES))
        return ext

    def _rows_frame(self, ext: np.ndarray, nb: int) -> tuple[np.ndarray, float]:
        """Beam power (nb, 2L+1) and in-band energy of the frame in ``ext`` (see
        :meth:`_rows_buffer`), the same numbers as :meth:`process` at the lags the grid reads
        (:attr:`_lag_range`; the other lags are 0); keeps the frame's last ``2L`` rows as the
        next frame's history."""
        h = self.history_length
        n = ext.shape[1] - h
        power = np.empty((nb, 2 * self._L + 1))
        energy = np.empty(nb)
        _rows_power(ext[0].reshape(-1), ext[1].reshape(-1), nb, n, self._L, *self._lag_range, power, energy)
        ext[:, :h] = ext[:, n:]
        return power, 0.5 * float(energy.sum())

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
        p = np.asarray(power, dtype=np.float64)
        if p.shape[-1] != self._interp.shape[0]:
            raise InputError(f"beam power must have {self._interp.shape[0]} lags on its last axis, got {p.shape}")
        lead = p.shape[:-1]
        rows = np.ascontiguousarray(p.reshape(-1, p.shape[-1]))
        out = np.empty((rows.shape[0], self._taps.shape[0]))
        _interp_taps(rows, self._tap0, self._taps, out)
        return out.reshape(lead + (self._taps.shape[0],))

    def reset(self) -> None:
        """Forget the stream history (the next frame starts from silence)."""
        self._history = None
        self._row_buffers = {}
