"""ITD beam bank: per gammatone band, delay-and-sum beams over integer interaural lags.

For band signals ``l(t)``, ``r(t)`` the beam at lag ``k`` (samples) is ``l(t) + r(t + k)`` and its
salience is the beam's RMS over a frame of ``N`` samples. Its square is, exactly,

    mean(l^2) + mean(r_k^2) + 2 xcorr(k) / N,      xcorr(k) = sum_t l(t) r(t + k),

where ``r_k`` is the right band signal shifted by ``k``. All lags come out of one FFT
cross-correlation per band and frame (no loop over lags); the shifted energies come from a
cumulative sum. The beams use real samples on both sides of the frame edges: the frame analysed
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

import numpy as np
import scipy.fft as sfft

from ..errors import AudioInputError, InputError
from .headmodel import FreeFieldHead, HeadModel
from .io import validate_sr

#: Extra lags computed on each side of ±K so that sub-lag interpolation near ±90° has neighbours.
INTERP_MARGIN = 4
#: Lanczos kernel half-width (taps each side) for sub-lag interpolation.
LANCZOS_A = 3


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
    nfft = sfft.next_fast_len(n + m, real=True)
    lf = sfft.rfft(left, nfft, axis=-1)
    rf = sfft.rfft(right_ext, nfft, axis=-1)
    # Circular correlation of zero-padded arrays: no wrap-around for lags 0..m because nfft >= n + m.
    xc = sfft.irfft(np.conj(lf) * rf, nfft, axis=-1)[..., : m + 1]
    e_l = np.einsum("...i,...i->...", left, left) / n
    # Shifted right-ear energies: a shared middle part plus the two edges (cumulative sums of 2L).
    r2 = right_ext * right_ext
    mid = r2[..., m:n].sum(axis=-1, keepdims=True)
    zero = np.zeros(r2.shape[:-1] + (1,))
    head = np.cumsum(r2[..., m - 1 :: -1] if m else zero, axis=-1)[..., ::-1]  # sum r2[j:m]
    tail = np.cumsum(r2[..., n : n + m], axis=-1)  # sum r2[n:n+j]
    e_r = (mid + np.concatenate([head, zero], axis=-1) + np.concatenate([zero, tail], axis=-1)) / n
    power = e_l[..., None] + e_r + 2.0 * xc / n
    if return_energy:
        return power, e_l + e_r[..., m // 2]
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
        out = np.empty((n_frames, bands.shape[1], 2 * L + 1))
        energy = np.empty(n_frames)
        for j in range(n_frames):
            # Only the first frame needs the stored history; later ones read their past in place.
            if j == 0:
                ext = np.concatenate([self._history, bands[:, :, :n]], axis=-1)
            else:
                ext = bands[:, :, j * n - h : (j + 1) * n]
            out[j], e = beam_power(ext[0, :, L : L + n], ext[1], L, return_energy=True)
            energy[j] = 0.5 * float(e.sum())
        self._history = bands[:, :, -h:].copy() if n_frames * n >= h else ext[:, :, -h:].copy()
        self.last_energy = energy
        return out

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
