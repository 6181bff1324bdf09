"""Gammatone filterbank on the ERB-rate scale, with filter state kept across frames.

Each band is a 4th-order gammatone filter ``g(t) = t^3 exp(-2 pi b t) cos(2 pi fc t)`` with
``b = 1.019 ERB(fc)`` and ``ERB(f) = 24.7 (4.37e-3 f + 1)`` (Glasberg & Moore), realised as four
cascaded biquads (Slaney's impulse-invariant design) with their state carried between calls, so
that a signal cut into frames of any length and processed frame by frame gives the same output
as the whole signal processed at once (the Tata lab's C++ restarted the filters at every frame).
Each band is normalised to unit gain at its centre frequency. The recursion is the direct form II
transposed of :func:`scipy.signal.sosfilt` (same state convention), compiled with numba with the
bands in the inner loop so that independent filters share SIMD lanes: about 4x faster than one
``sosfilt`` call per band, which runs one latency-bound filter at a time.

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
#: Samples per chunk of the compiled recursion (its output is transposed chunk by chunk).
_CHUNK = 64


@numba.njit(cache=True, fastmath={"contract"}, boundscheck=False, nogil=True)
def _gammatone_cascade(x, t, g0, b1, a1, a2, state, lo, out):  # pragma: no cover - compiled
    """Run the 4-biquad gammatone cascades of bands ``lo .. lo + out.shape[1]`` over ``x``.

    The direct-form-II-transposed recursion of :func:`scipy.signal.sosfilt`, specialised to
    Slaney's sections (numerators ``[t, b1_s, 0]``, the same denominator ``[1, a1, a2]`` in all
    four, the centre-frequency gain on section 0) and with the bands in the inner loop, so that
    the compiler runs many independent filters in SIMD lanes (``sosfilt`` runs one filter at a
    time, latency-bound).

    x : (channels, n); t : sample period; g0 : (bands,) gain; b1 : (4, bands); a1, a2 :
    (bands,); state : (bands, 4, channels, 2), advanced in place; out : (channels, nb, n).
    """
    c_n, n = x.shape
    nb = out.shape[1]
    c0 = g0[lo : lo + nb] * t
    b10 = b1[0, lo : lo + nb].copy()
    b11 = b1[1, lo : lo + nb].copy()
    b12 = b1[2, lo : lo + nb].copy()
    b13 = b1[3, lo : lo + nb].copy()
    p1, p2 = a1[lo : lo + nb].copy(), a2[lo : lo + nb].copy()
    buf = np.empty((_CHUNK, nb))
    z1 = np.empty((4, nb))
    z2 = np.empty((4, nb))
    for c in range(c_n):
        for s in range(4):
            for b in range(nb):
                z1[s, b] = state[lo + b, s, c, 0]
                z2[s, b] = state[lo + b, s, c, 1]
        for n0 in range(0, n, _CHUNK):
            m = min(_CHUNK, n - n0)
            for i in range(m):
                xv = x[c, n0 + i]
                v = buf[i]
                for b in range(nb):
                    y = c0[b] * xv + z1[0, b]
                    z1[0, b] = b10[b] * xv - p1[b] * y + z2[0, b]
                    z2[0, b] = -p2[b] * y
                    u = y
                    y = t * u + z1[1, b]
                    z1[1, b] = b11[b] * u - p1[b] * y + z2[1, b]
                    z2[1, b] = -p2[b] * y
                    u = y
                    y = t * u + z1[2, b]
                    z1[2, b] = b12[b] * u - p1[b] * y + z2[2, b]
                    z2[2, b] = -p2[b] * y
                    u = y
                    y = t * u + z1[3, b]
                    z1[3, b] = b13[b] * u - p1[b] * y + z2[3, b]
                    z2[3, b] = -p2[b] * y
                    v[b] = y
            for b in range(nb):
                for i in range(m):
                    out[c, b, n0 + i] = buf[i, b]
        for s in range(4):
            for b in range(nb):
                state[lo + b, s, c, 0] = z1[s, b]
                state[lo + b, s, c, 1] = z2[s, b]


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
        self._kernel_args = (
            t, sos[:, 0, 0] / t, np.ascontiguousarray(sos[:, :, 1].T), sos[:, 0, 4].copy(), sos[:, 0, 5].copy()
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
            The state returned by the previous call; ``None`` starts from silence.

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
        if out is None:
            out = np.empty((y.shape[0], hi - lo, y.shape[1]))
        _gammatone_cascade(np.ascontiguousarray(y, dtype=np.float64), *self._kernel_args, state, lo, out)
        return out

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
