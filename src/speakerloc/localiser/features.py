"""Binaural features for the deep localiser: per-band GCC-PHAT over interaural lags, plus ILD,
monaural spectral shape and interaural coherence per band.

Everything is averaged over the chunk, so a chunk of any length (one STFT frame or more) maps to
the same-sized feature and the network is independent of the chunk duration.

For a chunk with STFTs ``X_L(t, f)``, ``X_R(t, f)`` the time-smoothed phase transform is

    G(f) = Σ_t X_L X_R* / Σ_t |X_L X_R*|        (|G| ≤ 1: interaural coherence of bin f)

so loud frames dominate each bin and bins where the ears disagree (noise, reverberation) are
shrunk. Per ERB-spaced band b (triangular weights ``W[b, f]``) and interaural lag τ,

    gcc[b, τ] = Σ_f W[b, f] Re(G(f) e^{-j 2π f τ}) / Σ_f W[b, f]

which peaks at τ = ITD = t_right − t_left (positive when the source is on the left). The lag grid
is explicit (``n_lags`` points over ±``max_itd_s``), so its resolution does not depend on ``sr``.

References
----------
C. Knapp, G. Carter, "The generalized correlation method for estimation of time delay", IEEE
TASSP 24(4), 1976 (GCC-PHAT). B. Glasberg, B. Moore, "Derivation of auditory filter shapes from
notched-noise data", Hearing Research 47, 1990 (ERB scale). N. Ma, T. May, G. Brown, "Exploiting
deep neural networks and head movements for robust binaural localization of multiple sources in
reverberant environments", IEEE/ACM TASLP 25(12), 2017 (cross-correlation + ILD per band as DNN
input).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import scipy.fft

from ..audio.io import validate_audio, validate_sr
from ..errors import AudioInputError, InputError


@dataclass(frozen=True)
class FeatureConfig:
    """How features are computed (saved in every model file).

    Attributes
    ----------
    sr : int
        Rate (Hz) the audio must be at (the model's rate).
    frame_s : float
        STFT frame (s); rounded to a power-of-two FFT length at ``sr``.
    n_bands : int
        ERB-spaced bands between ``fmin_hz`` and ``fmax_hz``.
    max_itd_s, n_lags : float, int
        Lag grid of the GCC: ``n_lags`` points over [-max_itd_s, max_itd_s].
    """

    sr: int = 48_000
    frame_s: float = 0.02
    n_bands: int = 32
    fmin_hz: float = 150.0
    fmax_hz: float = 8000.0
    max_itd_s: float = 1.0e-3
    n_lags: int = 81

    def __post_init__(self):
        validate_sr(self.sr)
        if not 0 < self.fmin_hz < self.fmax_hz:
            raise InputError(f"need 0 < fmin_hz < fmax_hz, got {self.fmin_hz}, {self.fmax_hz}")
        if self.fmax_hz > self.sr / 2:
            raise InputError(f"fmax_hz {self.fmax_hz} is above Nyquist ({self.sr / 2} Hz at sr={self.sr})")
        if self.n_bands < 1 or self.n_lags < 3 or self.max_itd_s <= 0:
            raise InputError("need n_bands >= 1, n_lags >= 3 and max_itd_s > 0")

    @property
    def n_fft(self) -> int:
        return int(2 ** round(np.log2(self.frame_s * self.sr)))

    @property
    def hop(self) -> int:
        return self.n_fft // 2

    @property
    def lags_s(self) -> np.ndarray:
        """The lag grid (s), shape (n_lags,)."""
        return np.linspace(-self.max_itd_s, self.max_itd_s, self.n_lags)

    def to_dict(self) -> dict:
        return asdict(self)


#: Number of per-band cue rows in :attr:`Features.cues`: ILD, left shape, right shape, coherence.
N_CUES = 4


@dataclass(frozen=True)
class Features:
    """Network input for a batch of chunks.

    Attributes
    ----------
    gcc : ndarray, shape (..., n_bands, n_lags), float32
        Per-band GCC-PHAT over the lag grid, in [-1, 1].
    cues : ndarray, shape (..., 4, n_bands), float32
        Rows: ILD (dB / 10), left and right spectral shape (log10 band energy minus its mean over
        bands and ears; level-invariant), interaural coherence |Σ_band W G| in [0, 1].
    level_db : ndarray, shape (...)
        Chunk level (dB re full scale, mean over ears); not a network input.
    """

    gcc: np.ndarray
    cues: np.ndarray
    level_db: np.ndarray
    #: shape (...) bool: False where the chunk is silent in an ear (its gcc and cues are zeros and
    #: mean nothing); ``None`` when every chunk was defined (``allow_silent=False``).
    defined: np.ndarray | None = None


def erb_space(fmin_hz: float, fmax_hz: float, n: int) -> np.ndarray:
    """``n`` frequencies (Hz) equally spaced on the ERB-number scale (Glasberg & Moore 1990)."""
    e = np.linspace(_hz_to_erb(fmin_hz), _hz_to_erb(fmax_hz), n)
    return (10 ** (e / 21.4) - 1) / 4.37e-3


def _hz_to_erb(f):
    return 21.4 * np.log10(1 + 4.37e-3 * np.asarray(f, dtype=np.float64))


class FeatureExtractor:
    """Computes :class:`Features` from binaural chunks; precomputes band weights and lag kernels.

    Parameters
    ----------
    config : FeatureConfig
    """

    def __init__(self, config: FeatureConfig = FeatureConfig()):
        self.config = c = config
        n_fft = c.n_fft
        freqs = np.fft.rfftfreq(n_fft, 1.0 / c.sr)
        # Triangular bands whose centres are ERB-spaced; edges are the neighbouring centres.
        pts = erb_space(c.fmin_hz, c.fmax_hz, c.n_bands + 2)
        w = np.zeros((c.n_bands, freqs.size))
        for b in range(c.n_bands):
            lo, mid, hi = pts[b], pts[b + 1], pts[b + 2]
            w[b] = np.clip(np.minimum((freqs - lo) / (mid - lo), (hi - freqs) / (hi - mid)), 0, None)
        # Narrow low bands can fall between bins at small n_fft: give them their nearest bin.
        for b in np.flatnonzero(w.sum(1) == 0):
            w[b, np.argmin(np.abs(freqs - pts[b + 1]))] = 1.0
        keep = w.sum(0) > 0
        self._bins = np.flatnonzero(keep)
        self._w = np.ascontiguousarray(w[:, keep])
        self._wsum = self._w.sum(1)
        f = freqs[keep]
        ph = 2 * np.pi * f[:, None] * c.lags_s[None, :]
        self._cos, self._sin = np.cos(ph), np.sin(ph)  # (F, L)
        self._window = np.hanning(n_fft + 1)[:-1].astype(np.float32)

    @property
    def band_widths(self) -> np.ndarray:
        """Each band's width (n_bands,): its triangular weights summed over the FFT bins."""
        return self._wsum.copy()

    def _stft(self, x: np.ndarray) -> np.ndarray:
        """x (N, 2, n) float32 → (N, 2, frames, F_kept) complex64."""
        c = self.config
        n_fft, hop = c.n_fft, c.hop
        if x.shape[-1] < n_fft:
            x = np.pad(x, [(0, 0), (0, 0), (0, n_fft - x.shape[-1])])
        frames = np.lib.stride_tricks.sliding_window_view(x, n_fft, axis=-1)[..., ::hop, :]
        # float32 halves memory traffic; the features are averages, single precision is plenty.
        return scipy.fft.rfft(frames * self._window, axis=-1, workers=1)[..., self._bins]

    def __call__(self, x, sr: int | None = None, *, allow_silent: bool = False,
                 index_offset: int = 0) -> Features:
        """Features of one chunk ``(2, n)`` or a batch ``(N, 2, n)`` at the config's rate.

        Parameters
        ----------
        allow_silent : bool
            ``True``: a chunk silent in one ear (no interaural cue exists) gets zero features and
            ``defined=False`` instead of an error.
        index_offset : int
            Added to the chunk number in error messages (the batch's first index in the caller's
            count).

        Raises
        ------
        AudioInputError
            Wrong shape, another sample rate, NaN/inf, or (unless ``allow_silent``) a silent chunk.
        """
        c = self.config
        if sr is not None and validate_sr(sr) != c.sr:
            raise AudioInputError(f"features need audio at {c.sr} Hz, got {sr} Hz; resample first")
        xa = np.asarray(x)
        single = xa.ndim == 2
        if single:
            xa = validate_audio(xa, channels=2, name="chunk")[None].astype(np.float32)
        else:
            if xa.ndim != 3 or xa.shape[1] != 2:
                raise AudioInputError(f"chunks must have shape (2, n) or (batch, 2, n), got {xa.shape}")
            if xa.shape[-1] == 0 or not np.all(np.isfinite(xa)):
                raise AudioInputError("chunks are empty or contain NaN/inf samples")
            xa = np.asarray(xa, dtype=np.float32)
        spec = self._stft(xa)                                   # (N, 2, T, F)
        L, R = spec[:, 0], spec[:, 1]
        pl = (L.real**2 + L.imag**2).sum(1, dtype=np.float64)  # (N, F) energy per bin
        pr = (R.real**2 + R.imag**2).sum(1, dtype=np.float64)
        lr = L * np.conj(R)
        cross = lr.sum(1, dtype=np.complex128)                 # (N, F)
        mag = np.abs(lr).sum(1, dtype=np.float64)
        silent = (pl.sum(-1) <= 1e-20) | (pr.sum(-1) <= 1e-20)
        if np.any(silent) and not allow_silent:
            i = int(np.flatnonzero(silent)[0]) + int(index_offset)
            raise AudioInputError(
                f"chunk {i} is silent in one ear in {c.fmin_hz:.0f}-{c.fmax_hz:.0f} Hz; "
                "no interaural cue can be measured"
            )
        g = cross / np.maximum(mag, 1e-30)
        w, ws = self._w, self._wsum
        # Re(G e^{-j2πfτ}) summed with band weights = two (B,F)·(F,L) products per chunk.
        gcc = ((w[None] * g.real[:, None]) @ self._cos + (w[None] * g.imag[:, None]) @ self._sin)
        gcc /= ws[None, :, None]
        el = pl @ w.T + 1e-12                                   # (N, B) band energies
        er = pr @ w.T + 1e-12
        ild = np.clip(10 * np.log10(el / er), -30, 30) / 10.0
        lel, ler = np.log10(el), np.log10(er)
        mean = 0.5 * (lel.mean(-1, keepdims=True) + ler.mean(-1, keepdims=True))
        # Real products: a complex @ float matmul falls off numpy's BLAS path (30x slower).
        coh = np.hypot(g.real @ w.T, g.imag @ w.T) / ws[None]
        cues = np.stack([ild, lel - mean, ler - mean, coh], axis=1)
        level = 10 * np.log10(np.mean(np.square(xa, dtype=np.float64), axis=(1, 2)) + 1e-20)
        gcc, cues = gcc.astype(np.float32), cues.astype(np.float32)
        defined = None
        if allow_silent:
            defined = ~silent
            gcc[silent] = 0.0
            cues[silent] = 0.0
        out = Features(gcc, cues, level, defined)
        if single:
            out = Features(out.gcc[0], out.cues[0], out.level_db[0],
                           None if defined is None else defined[0])
        return out

    def batched(self, x: np.ndarray, batch_size: int = 64) -> Features:
        """Features of many chunks ``(N, 2, n)`` in batches (bounded memory)."""
        parts = [self(x[i : i + batch_size]) for i in range(0, x.shape[0], batch_size)]
        if not parts:
            c = self.config
            return Features(np.zeros((0, c.n_bands, c.n_lags), np.float32),
                            np.zeros((0, N_CUES, c.n_bands), np.float32), np.zeros(0))
        return Features(*(np.concatenate([getattr(p, k) for p in parts])
                          for k in ("gcc", "cues", "level_db")))
