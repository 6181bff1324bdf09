"""Gammatone filterbank on the ERB-rate scale, with filter state kept across frames.

Each band is a 4th-order gammatone filter ``g(t) = t^3 exp(-2 pi b t) cos(2 pi fc t)`` with
``b = 1.019 ERB(fc)`` and ``ERB(f) = 24.7 (4.37e-3 f + 1)`` (Glasberg & Moore), realised as four
cascaded biquads (Slaney's impulse-invariant design) with their state carried between calls, so
that a signal cut into frames of any length and processed frame by frame gives the same output
as the whole signal processed at once (the Tata lab's C++ restarted the filters at every frame).
Each band is normalised to unit gain at its centre frequency. The recursion is compiled with
numba: each section in direct form II with its numerator divided by its leading coefficient (3
multiply-adds per section and sample; the four leading coefficients' product scales the output),
the bands in SIMD lanes and four samples per pass over the bands with the state in registers.
The state handed between calls is each section's ``w(n-1), w(n-2)``. The output equals
:func:`scipy.signal.sosfilt` of :attr:`GammatoneFilterbank.sos` to ~1e-13 of the band's peak
(``tests/test_gammatone.py``); about twice as fast as the direct-form-II-transposed kernel (bands
inner, one sample per pass, state in memory) it replaced.

References
----------
B. R. Glasberg, B. C. J. Moore, "Derivation of auditory filter shapes from notched-noise data",
Hearing Research 47, 1990 (ERB and ERB-rate scale).
M. Slaney, "An efficient implementation of the Patterson-Holdsworth auditory filter bank",
Apple Computer Technical Report 35, 1993 (the 4-biquad gammatone).
"""

from __future__ import annotations

import numba
import numpy as np

from ..config import FMAX_HZ, FMIN_HZ, N_BANDS
from ..errors import AudioInputError, InputError
from .io import validate_audio, validate_sr

#: Bandwidth factor of the 4th-order gammatone (its ERB then equals the auditory ERB).
BANDWIDTH_FACTOR = 1.019
#: Bands per pass of the compiled recursion and the row width of its time-major output: a
#: compile-time constant so that the compiler can prove rows apart and vectorise over bands.
#: The attention filters and beams its bands in groups of this many.
LANES = 16
#: Samples per step of the recursion (unrolled by hand: state in registers for _STEP samples).
_STEP = 4


@numba.njit(cache=True, fastmath={"contract"}, boundscheck=False, nogil=True, error_model="numpy")
def _gammatone_cascade(x, i0, i1, gain, q, p1, p2, state, lo, nb, out, rows, row0):  # pragma: no cover - compiled
    """Run the gammatone cascades of bands ``lo .. lo + nb`` (``nb <= LANES``) over ``x[:, i0:i1]``.

    Each band is four direct-form-II biquads ``w(n) = u(n) - p2 w(n-2) - p1 w(n-1)``,
    ``y(n) = w(n) + q_s w(n-1)`` (Slaney's sections with their numerators divided by their
    leading coefficient; the product of those, ``gain``, scales the last section's output):
    3 multiply-adds per section and sample, the newest state last (the shortest dependency
    chain). The bands are the SIMD lanes of the inner loop and 4 samples are done per pass over
    the bands, so that a section's state stays in registers for those samples; the output is
    time-major with rows of :data:`LANES` (band ``b`` of sample ``i0 + i`` of channel ``c`` at
    ``out[(c * rows + row0 + i) * LANES + b]``), so that the lanes store straight into it.

    x : (channels, n); gain : (bands,); q : (4, bands); p1, p2 : (bands,); state : (bands, 4,
    channels, 2), ``[.., 0] = w(n-1)``, ``[.., 1] = w(n-2)``, advanced in place; out : flat
    (channels * rows * LANES,).
    """
    c_n = x.shape[0]
    n = i1 - i0
    W = LANES
    if out.size != c_n * rows * W or row0 + n > rows or nb > W or not 0 <= i0 <= i1 <= x.shape[1]:
        # (also catches a cached compilation with another LANES than the buffer's)
        raise ValueError("time-major gammatone buffer does not match the compiled row width")
    # workspace rows: 0-3 w(n-1) of the sections, 4-7 w(n-2), 8 p1, 9 p2, 10-13 q, 14 gain
    wk = np.empty(15 * W)
    for b in range(nb):
        k = lo + b
        wk[8 * W + b] = p1[k]
        wk[9 * W + b] = p2[k]
        wk[14 * W + b] = gain[k]
        for s in range(4):
            wk[(10 + s) * W + b] = q[s, k]
    for c in range(c_n):
        for b in range(nb):
            for s in range(4):
                wk[s * W + b] = state[lo + b, s, c, 0]
                wk[(4 + s) * W + b] = state[lo + b, s, c, 1]
        base = (c * rows + row0) * W
        i = 0
        while i + 4 <= n:
            x0 = x[c, i0 + i]
            x1 = x[c, i0 + i + 1]
            x2 = x[c, i0 + i + 2]
            x3 = x[c, i0 + i + 3]
            ov = out[base + i * W : base + (i + 4) * W]
            for b in range(nb):
                a1 = wk[8 * W + b]
                a2 = wk[9 * W + b]
                # section 0
                qs, z, zz = wk[10 * W + b], wk[0 * W + b], wk[4 * W + b]
                w = x0 - a2 * zz - a1 * z
                u0 = w + qs * z
                w, z, zz = x1 - a2 * z - a1 * w, w, z
                u1 = w + qs * z
                w, z, zz = x2 - a2 * z - a1 * w, w, z
                u2 = w + qs * z
                w, z, zz = x3 - a2 * z - a1 * w, w, z
                u3 = w + qs * z
                wk[0 * W + b], wk[4 * W + b] = w, z
                # section 1
                qs, z, zz = wk[11 * W + b], wk[1 * W + b], wk[5 * W + b]
                w = u0 - a2 * zz - a1 * z
                u0 = w + qs * z
                w, z, zz = u1 - a2 * z - a1 * w, w, z
                u1 = w + qs * z
                w, z, zz = u2 - a2 * z - a1 * w, w, z
                u2 = w + qs * z
                w, z, zz = u3 - a2 * z - a1 * w, w, z
                u3 = w + qs * z
                wk[1 * W + b], wk[5 * W + b] = w, z
                # section 2
                qs, z, zz = wk[12 * W + b], wk[2 * W + b], wk[6 * W + b]
                w = u0 - a2 * zz - a1 * z
                u0 = w + qs * z
                w, z, zz = u1 - a2 * z - a1 * w, w, z
                u1 = w + qs * z
                w, z, zz = u2 - a2 * z - a1 * w, w, z
                u2 = w + qs * z
                w, z, zz = u3 - a2 * z - a1 * w, w, z
                u3 = w + qs * z
                wk[2 * W + b], wk[6 * W + b] = w, z
                # section 3
                qs, z, zz = wk[13 * W + b], wk[3 * W + b], wk[7 * W + b]
                w = u0 - a2 * zz - a1 * z
                u0 = w + qs * z
                w, z, zz = u1 - a2 * z - a1 * w, w, z
                u1 = w + qs * z
                w, z, zz = u2 - a2 * z - a1 * w, w, z
                u2 = w + qs * z
                w, z, zz = u3 - a2 * z - a1 * w, w, z
                u3 = w + qs * z
                wk[3 * W + b], wk[7 * W + b] = w, z
                g = wk[14 * W + b]
                ov[b] = g * u0
                ov[W + b] = g * u1
                ov[2 * W + b] = g * u2
                ov[3 * W + b] = g * u3
            i += 4
        while i < n:  # the last n % 4 samples
            xv = x[c, i0 + i]
            ov = out[base + i * W : base + (i + 1) * W]
            for b in range(nb):
                a1 = wk[8 * W + b]
                a2 = wk[9 * W + b]
                u = xv
                for s in range(4):
                    z = wk[s * W + b]
                    w = u - a2 * wk[(4 + s) * W + b] - a1 * z
                    u = w + wk[(10 + s) * W + b] * z
                    wk[(4 + s) * W + b] = z
                    wk[s * W + b] = w
                ov[b] = wk[14 * W + b] * u
            i += 1
        for b in range(nb):
            for s in range(4):
                state[lo + b, s, c, 0] = wk[s * W + b]
                state[lo + b, s, c, 1] = wk[(4 + s) * W + b]


def erb(f_hz):
    """Equivalent rectangular bandwidth (Hz) of the auditory filter at ``f_hz``: 24.7 (4.37e-3 f + 1)."""
    return 24.7 * (4.37e-3 * np.asarray(f_hz, dtype=np.float64) + 1.0)


def hz_to_erb_rate(f_hz):
    """ERB-rate (number of ERBs below ``f_hz``): 21.4 log10(4.37e-3 f + 1)."""
    return 21.4 * np.log10(4.37e-3 * np.asarray(f_hz, dtype=np.float64) + 1.0)


def erb_rate_to_hz(erb_rate):
    """Inverse of :func:`hz_to_erb_rate` (Hz)."""
    return (10.0 ** (np.asarray(erb_rate, dtype=np.float64) / 21.4) - 1.0) / 4.37e-3


def erb_space(fmin_hz: float = FMIN_HZ, fmax_hz: float = FMAX_HZ, n: int = N_BANDS) -> np.ndarray:
    """``n`` centre frequencies (Hz), equally spaced on the ERB-rate scale from fmin to fmax inclusive.

    Returns
    -------
    ndarray, shape (n,), increasing.
    """
    n = _check_n_bands(n)
    fmin_hz, fmax_hz = float(fmin_hz), float(fmax_hz)
    if not (np.isfinite(fmin_hz) and np.isfinite(fmax_hz)) or not 0 < fmin_hz < fmax_hz:
        raise InputError(f"need 0 < fmin < fmax (Hz), got fmin={fmin_hz}, fmax={fmax_hz}")
    if n == 1:
        return np.array([erb_rate_to_hz(0.5 * (hz_to_erb_rate(fmin_hz) + hz_to_erb_rate(fmax_hz)))])
    return erb_rate_to_hz(np.linspace(hz_to_erb_rate(fmin_hz), hz_to_erb_rate(fmax_hz), n))


def _check_n_bands(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"number of bands must be a positive integer, got {n!r}")
    return int(n)


def gammatone_sos(centre_hz, sr: int) -> np.ndarray:
    """Second-order sections of 4th-order gammatone filters (Slaney 1993), unit gain at fc.

    Parameters
    ----------
    centre_hz : array_like, shape (bands,)
    sr : int

    Returns
    -------
    ndarray, shape (bands, 4, 6)
        ``sos[b]`` is a valid :func:`scipy.signal.sosfilt` cascade for band ``b``.
    """
    cf = np.atleast_1d(np.asarray(centre_hz, dtype=np.float64))
    t = 1.0 / sr
    bw = 2.0 * np.pi * BANDWIDTH_FACTOR * erb(cf)
    arg = 2.0 * np.pi * cf * t
    e = np.exp(bw * t)
    cos_e, sin_e = np.cos(arg) / e, np.sin(arg) / e
    b1 = -2.0 * cos_e
    b2 = np.exp(-2.0 * bw * t)
    r_p, r_m = np.sqrt(3.0 + 2.0**1.5), np.sqrt(3.0 - 2.0**1.5)
    a1s = [
        -(t * cos_e + r_p * t * sin_e),
        -(t * cos_e - r_p * t * sin_e),
        -(t * cos_e + r_m * t * sin_e),
        -(t * cos_e - r_m * t * sin_e),
    ]
    sos = np.zeros((cf.size, 4, 6))
    for s, a1 in enumerate(a1s):
        sos[:, s, 0] = t
        sos[:, s, 1] = a1
        sos[:, s, 3] = 1.0
        sos[:, s, 4] = b1
        sos[:, s, 5] = b2
    # Unit gain at the centre frequency, measured on the cascade itself (exact, no closed form):
    # the product of the sections' responses at z = exp(i 2 pi fc / sr), all bands at once.
    zi = np.exp(-1j * arg)[:, None]  # z^-1, one per band
    num = sos[:, :, 0] + sos[:, :, 1] * zi + sos[:, :, 2] * zi**2
    den = sos[:, :, 3] + sos[:, :, 4] * zi + sos[:, :, 5] * zi**2
    sos[:, 0, :3] /= np.abs(np.prod(num / den, axis=1))[:, None]
    return sos


class GammatoneFilterbank:
    """A bank of 4th-order gammatone filters on the ERB-rate scale.

    Parameters
    ----------
    sr : int
        Sample rate (Hz); must exceed ``2 * fmax``.
    n_bands : int
        Number of bands (the lab used 128 and 64).
    fmin, fmax : float
        Centre frequencies of the lowest and highest bands (Hz).

    Attributes
    ----------
    centre_hz : ndarray, shape (bands,)
    bandwidth_hz : ndarray, shape (bands,)
        ``1.019 ERB(fc)``, the gammatone's ``b`` parameter.
    sos : ndarray, shape (bands, 4, 6)

    Examples
    --------
    >>> fb = GammatoneFilterbank(48000)
    >>> out, state = fb.process(y)            # whole signal, y (channels, samples)
    >>> a, s = fb.process(y[:, :4080]); b, s = fb.process(y[:, 4080:], s)  # same result in pieces
    """

    def __init__(self, sr: int, *, n_bands: int = N_BANDS, fmin: float = FMIN_HZ, fmax: float = FMAX_HZ):
        self.sr = validate_sr(sr)
        n_bands = _check_n_bands(n_bands)
        if not float(fmax) < self.sr / 2:
            raise AudioInputError(
                f"sample rate {self.sr} Hz is too low for fmax={fmax} Hz: need sr > 2*fmax "
                f"(>= {int(2 * fmax) + 1} Hz) or a lower fmax"
            )
        self.centre_hz = erb_space(fmin, fmax, n_bands)
        self.bandwidth_hz = BANDWIDTH_FACTOR * erb(self.centre_hz)
        self.n_bands, self.fmin, self.fmax = n_bands, float(fmin), float(fmax)
        self.sos = gammatone_sos(self.centre_hz, self.sr)
        # The compiled recursion relies on the structure of Slaney's sections (checked here).
        t = 1.0 / self.sr
        sos = self.sos
        if not (np.all(sos[:, :, 2] == 0) and np.all(sos[:, 1:, 0] == t)
                and np.all(sos[:, :, 4] == sos[:, :1, 4]) and np.all(sos[:, :, 5] == sos[:, :1, 5])):
            raise RuntimeError("gammatone sections lost the structure the compiled recursion assumes")
        # Each section's numerator divided by its leading coefficient; their product scales the output.
        self._kernel_args = (
            np.prod(sos[:, :, 0], axis=1), np.ascontiguousarray((sos[:, :, 1] / sos[:, :, 0]).T),
            sos[:, 0, 4].copy(), sos[:, 0, 5].copy(),
        )
        self._state: np.ndarray | None = None

    def __repr__(self) -> str:
        return (
            f"GammatoneFilterbank(sr={self.sr}, n_bands={self.n_bands}, "
            f"fmin={self.fmin:g}, fmax={self.fmax:g})"
        )

    def initial_state(self, channels: int = 2) -> np.ndarray:
        """Zero filter state (a signal that was silent before its first sample).

        Returns
        -------
        ndarray, shape (bands, 4 sections, channels, 2)
        """
        return np.zeros((self.n_bands, 4, int(channels), 2))

    def process(self, y, state=None, *, validate: bool = True):
        """Filter a block of audio, continuing from ``state``.

        Parameters
        ----------
        y : array_like, shape (channels, samples)
            Float audio at ``self.sr``.
        state : ndarray, shape (bands, 4, channels, 2), optional
            The state returned by the previous call (each section's ``w(n-1), w(n-2)`` in
            direct form II); ``None`` starts from silence.

        Returns
        -------
        out : ndarray, shape (channels, bands, samples)
            Band signals.
        state : ndarray, shape (bands, 4, channels, 2)
            Pass it to the next call to continue the stream.
        """
        if validate:
            y = validate_audio(y, channels=None, name="audio")
        c, n = y.shape
        if state is None:
            state = self.initial_state(c)
        else:
            state = np.asarray(state, dtype=np.float64)
            if state.shape != (self.n_bands, 4, c, 2):
                raise InputError(
                    f"filter state has shape {state.shape}, expected {(self.n_bands, 4, c, 2)} "
                    "(bands, sections, channels, 2) for this bank and audio"
                )
        new_state = np.array(state, dtype=np.float64, order="C")
        return self._filter(y, new_state, 0, self.n_bands), new_state

    def _filter(self, y: np.ndarray, state: np.ndarray, lo: int, hi: int, out=None) -> np.ndarray:
        """Bands ``lo:hi`` of checked audio ``y`` (channels, n), advancing ``state`` in place.

        Returns ``out`` (channels, hi - lo, n), allocated if not given. Each band's numbers do
        not depend on which other bands are filtered in the same call (independent filters).
        """
        c, n = y.shape
        if out is None:
            out = np.empty((c, hi - lo, n))
        y = np.ascontiguousarray(y, dtype=np.float64)
        tmp = np.empty(c * n * LANES)
        for g0 in range(lo, hi, LANES):
            nb = min(LANES, hi - g0)
            _gammatone_cascade(y, 0, n, *self._kernel_args, state, g0, nb, tmp, n, 0)
            out[:, g0 - lo : g0 - lo + nb] = tmp.reshape(c, n, LANES)[:, :, :nb].transpose(0, 2, 1)
        return out

    def _filter_rows(self, y: np.ndarray, state: np.ndarray, lo: int, hi: int, out: np.ndarray, row0: int) -> None:
        """Bands ``lo:hi`` (at most :data:`LANES`) of checked audio ``y`` (channels, n), time-major,
        into rows ``row0 .. row0 + n`` of ``out`` (channels, rows, LANES; C-contiguous float64):
        ``out[c, row0 + i, b - lo]``. Advances ``state`` in place."""
        if hi - lo > LANES or out.ndim != 3 or out.shape[2] != LANES or not out.flags.c_contiguous:
            raise ValueError("time-major gammatone output needs (channels, rows, LANES) and at most LANES bands")
        y = np.ascontiguousarray(y, dtype=np.float64)
        _gammatone_cascade(y, 0, y.shape[1], *self._kernel_args, state, lo, hi - lo, out.reshape(-1),
                           out.shape[1], int(row0))

    def stream(self, frame) -> np.ndarray:
        """Filter the next frame of a stream, keeping the state inside the object.

        Returns
        -------
        ndarray, shape (channels, bands, samples)
        """
        frame = validate_audio(frame, channels=None, name="frame")
        if self._state is not None and self._state.shape[2] != frame.shape[0]:
            raise AudioInputError(
                f"frame has {frame.shape[0]} channel(s) but the stream started with "
                f"{self._state.shape[2]}; call reset() to start a new stream"
            )
        out, self._state = self.process(frame, self._state, validate=False)
        return out

    def reset(self) -> None:
        """Forget the stream state (the next :meth:`stream` call starts from silence)."""
        self._state = None


def gammatone(y, sr: int, *, n_bands: int = N_BANDS, fmin: float = FMIN_HZ, fmax: float = FMAX_HZ) -> np.ndarray:
    """Gammatone band signals of ``y`` (channels, samples): shape (channels, bands, samples)."""
    return GammatoneFilterbank(sr, n_bands=n_bands, fmin=fmin, fmax=fmax).process(y)[0]
