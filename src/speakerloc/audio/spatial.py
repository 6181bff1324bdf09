"""Spatial filtering of a binaural pair in the STFT domain: pure array functions.

Three pieces, used by :mod:`speakerloc.enhance` (the attended voice):

* :class:`SteeringTable` — the head's relative transfer functions (RTFs) ``d(f, θ)`` for every whole
  degree of azimuth, relative to a reference ear, from a head model (phase only: the ITD of a
  free-field pair or Woodworth's sphere) or from a measured HRIR set (magnitude and phase of its
  own horizontal-plane responses, interpolated between measured directions).
* :func:`direction_posterior` — per time-frequency bin, the probability that the bin is dominated
  by a source within ``±width`` of the target direction rather than by one elsewhere in the
  front, from how well the bin's interaural vector matches each direction's RTF (a von
  Mises–Fisher-like likelihood on the normalised array vector; equal priors on the two regions).
* :func:`mvdr_weights` — the minimum-variance distortionless-response beamformer of a 2×2 noise
  covariance per bin, closed form.

Conventions: azimuth in degrees, positive to the LEFT; channel 0 = left ear; a source on the
left reaches the left ear first, so the right ear's RTF is ``exp(-2πj f itd)`` with
``itd = t_right - t_left > 0``.

References
----------
S. Gannot, D. Burshtein, E. Weinstein, "Signal enhancement using beamforming and nonstationarity
with applications to speech", IEEE Trans. SP 49(8), 2001 (RTF-steered MVDR). Ö. Yılmaz, S. Rickard,
"Blind separation of speech mixtures via time-frequency masking", IEEE Trans. SP 52(7), 2004
(interaural time-frequency masks). J. Heymann, L. Drude, R. Haeb-Umbach, "Neural network based
spectral mask estimation for acoustic beamforming", ICASSP 2016 (mask-weighted covariances).
"""

from __future__ import annotations

import numpy as np

from ..errors import HeadModelError
from .headmodel import HeadModel, mirror_to_front, wrap_deg
from .hrir import HRIRSet, interaural_delays

#: Largest RTF magnitude (dB) kept from a measured set: deeper pinna notches of the reference ear
#: would make the ratio explode.
MAX_ILD_DB = 30.0
#: Gap (deg) between measured directions on the horizontal ring beyond which a direction is
#: taken from its front mirror image instead (sets that measured the front half only).
MAX_GAP_DEG = 20.0


def sqrt_hann(n: int) -> np.ndarray:
    """Periodic square-root Hann window (n,): analysis and synthesis window of the STFT."""
    return np.sqrt(0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n))


class SteeringTable:
    """RTFs of a head for every whole degree of azimuth in [-180, 180).

    Parameters
    ----------
    head : HeadModel or HRIRSet
        A head model (phase-only RTFs from its ITD; front/back mirror images share them) or a
        measured set (its horizontal-plane responses, resampled to ``sr``).
    sr : int
        Sample rate (Hz) of the STFT.
    nfft : int
        STFT frame length (samples); the table has ``nfft // 2 + 1`` bins.

    Attributes
    ----------
    rtf : ndarray, shape (360, 2, bins), complex
        ``rtf[k, e]``: ear ``e``'s response over the left ear's at azimuth ``k - 180`` deg.
        Relative to the right ear: divide by ``rtf[k, 1]``.
    freqs : ndarray, shape (bins,)
    """

    def __init__(self, head, *, sr: int, nfft: int):
        self.sr, self.nfft = int(sr), int(nfft)
        self.freqs = np.fft.rfftfreq(self.nfft, 1.0 / self.sr)
        az = np.arange(-180, 180, dtype=np.float64)
        if isinstance(head, HeadModel):
            itd = head.itd(az)
            right = np.exp(-2j * np.pi * self.freqs[None, :] * itd[:, None])
            self.source = f"{head.name} head model"
        elif isinstance(head, HRIRSet):
            right = self._measured(head, az)
            self.source = f"measured set {head.name}"
        else:
            raise HeadModelError(
                f"head must be a HeadModel or an HRIRSet, got {type(head).__name__}"
            )
        self.rtf = np.stack([np.ones_like(right), right], axis=1)

    def _measured(self, hrirs: HRIRSet, az: np.ndarray) -> np.ndarray:
        h = hrirs.resampled(self.sr) if hrirs.sr != self.sr else hrirs
        el0 = h.elevation_deg[np.argmin(np.abs(h.elevation_deg))]
        ring = h.subset(np.abs(h.elevation_deg - el0) <= 1e-6)
        if len(ring) < 3:
            raise HeadModelError(f"{h.name}: fewer than 3 directions on the horizontal plane")
        order = np.argsort(ring.azimuth_deg)
        ring = ring.subset(order)
        ir = ring.ir[..., : self.nfft]
        H = np.fft.rfft(ir, n=self.nfft, axis=-1)
        itd = interaural_delays(ring.ir, ring.sr)
        mag = np.clip(np.abs(H[:, 1]) / np.maximum(np.abs(H[:, 0]), 1e-12),
                      10 ** (-MAX_ILD_DB / 20), 10 ** (MAX_ILD_DB / 20))
        phase = np.angle(H[:, 1] * np.conj(H[:, 0]))
        # the ITD's linear phase is taken out before interpolating (it wraps many times at high
        # frequencies) and put back at the interpolated ITD
        lin = 2.0 * np.pi * self.freqs[None, :] * itd[:, None]
        resid = mag * np.exp(1j * (phase + lin))
        ra = ring.azimuth_deg
        out = np.empty((az.size, self.freqs.size), np.complex128)
        for k, a in enumerate(az):
            a = float(wrap_deg(a))
            lo, hi, w = _neighbours(ra, a)
            if _circ_gap(ra[lo], ra[hi]) > MAX_GAP_DEG:
                lo, hi, w = _neighbours(ra, float(mirror_to_front(a)))
            r = (1 - w) * resid[lo] + w * resid[hi]
            t = (1 - w) * itd[lo] + w * itd[hi]
            out[k] = r * np.exp(-2j * np.pi * self.freqs * t)
        return out

    def index(self, azimuth_deg) -> np.ndarray:
        """Row of the table nearest to each azimuth (deg, any range)."""
        return (np.round(np.asarray(azimuth_deg, dtype=np.float64)).astype(np.int64) + 180) % 360

    def vectors(self, azimuth_deg, *, reference: int = 0) -> np.ndarray:
        """RTFs (..., 2, bins) at the azimuths, relative to ear ``reference`` (its entry is 1)."""
        d = self.rtf[self.index(azimuth_deg)]
        return d / d[..., reference : reference + 1, :]


def _circ_gap(a: float, b: float) -> float:
    return float(abs(wrap_deg(b - a)))


def _neighbours(ring_az: np.ndarray, a: float) -> tuple[int, int, float]:
    """Indices of the measured azimuths on either side of ``a`` (circularly) and the weight of the upper."""
    n = ring_az.size
    j = int(np.searchsorted(ring_az, a))
    lo, hi = (j - 1) % n, j % n
    span = float(wrap_deg(ring_az[hi] - ring_az[lo])) % 360.0
    if span == 0.0:
        return lo, hi, 0.0
    w = (float(wrap_deg(a - ring_az[lo])) % 360.0) / span
    return lo, hi, float(np.clip(w, 0.0, 1.0))


def grid_terms(grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What :func:`direction_match` needs of a grid of steering vectors (G, 2, bins), computed once:
    ``|d0|²``, ``|d1|²`` and ``2 conj(d0) d1``, each (G, bins)."""
    g0, g1 = grid[:, 0], grid[:, 1]
    return np.abs(g0) ** 2, np.abs(g1) ** 2, 2.0 * np.conj(g0) * g1


def direction_match(R, grid) -> np.ndarray:
    """How much of each bin's power each candidate direction explains.

    Parameters
    ----------
    R : ndarray, shape (bins, 2, 2), complex Hermitian
        Short-time covariance of the two ears per bin (``X Xᴴ`` for one frame, or smoothed).
    grid : ndarray, shape (G, 2, bins), complex, or the tuple of :func:`grid_terms`
        Unit-norm steering vectors of the candidate directions.

    Returns
    -------
    ndarray, shape (G, bins), in [0, 1]
        ``dᴴ R d / tr R``: 1 where a single source from that direction dominates; about 1/2 for
        every direction in a diffuse (incoherent) field.
    """
    a, b, c = grid if isinstance(grid, tuple) else grid_terms(grid)
    r00, r11, r01 = R[:, 0, 0].real, R[:, 1, 1].real, R[:, 0, 1]
    tr = r00 + r11 + 1e-30
    # dᴴRd of a Hermitian 2×2 R = |d0|² R00 + |d1|² R11 + 2 Re(conj(d0) R01 d1): three products
    # instead of a complex einsum (this is the filter's inner loop)
    q = a * r00 + b * r11 + (c.real * r01.real - c.imag * r01.imag)
    return np.clip(q / tr[None, :], 0.0, 1.0)


def direction_posterior(c, target, *, kappa: float, prior=None, diffuse: float = 0.0):
    """Probability that each bin comes from the target region rather than from elsewhere.

    Each candidate direction ``g`` explains a bin with likelihood ``exp(kappa (c_g - 1))``
    (``c`` from :func:`direction_match`), a diffuse component (reverberation, noise) with the
    likelihood of a match of 1/2; they are mixed with weights ``prior`` and ``diffuse``.

    Parameters
    ----------
    c : ndarray, shape (G, bins)
    target : ndarray of bool, shape (G,)
        Which candidates lie in the target region.
    kappa : float
        Concentration: how sharply a bin's match decides between directions.
    prior : ndarray, shape (G,), optional
        Mixing weights of the directions (sum 1); default: the target region and the rest
        1/2 each, uniform inside each.
    diffuse : float
        Weight of the diffuse component (the directions share ``1 - diffuse``).

    Returns
    -------
    mask : ndarray, shape (bins,), in [0, 1]
        Where every direction fits equally (low frequencies of a small head) it is the target
        region's prior mass.
    post : ndarray, shape (G, bins)
        Posterior of each direction per bin (for learning the prior).
    """
    p = np.exp(kappa * (c - 1.0))  # shifted: exp never overflows
    if prior is None:
        prior = np.where(target, 0.5 / max(1, target.sum()), 0.5 / max(1, (~target).sum()))
    p = p * ((1.0 - diffuse) * np.asarray(prior, dtype=np.float64))[:, None]
    tot = p.sum(axis=0) + diffuse * np.exp(-0.5 * kappa) + 1e-300
    return p[target].sum(axis=0) / tot, p / tot


def mvdr_weights(phi, d, *, loading: float = 1e-3) -> np.ndarray:
    """MVDR weights ``w = Φ⁻¹d / (dᴴΦ⁻¹d)`` per bin for 2×2 covariances.

    Parameters
    ----------
    phi : ndarray, shape (bins, 2, 2), complex Hermitian
        Noise (and interference) covariance.
    d : ndarray, shape (2, bins), complex
        Steering vector (RTF relative to the reference ear: the output is that ear's target).
    loading : float
        Diagonal loading relative to the mean power, against ill-conditioned bins.

    Returns
    -------
    ndarray, shape (2, bins), complex — apply as ``y = sum(conj(w) * X, axis=0)``.
    """
    a = phi[:, 0, 0].real
    c = phi[:, 1, 1].real
    b = phi[:, 0, 1]
    load = loading * 0.5 * (a + c) + 1e-20
    a, c = a + load, c + load
    det = a * c - np.abs(b) ** 2
    # Φ⁻¹ = [[c, -b], [-b*, a]] / det
    d0, d1 = d[0], d[1]
    n0 = (c * d0 - b * d1) / det
    n1 = (-np.conj(b) * d0 + a * d1) / det
    den = np.conj(d0) * n0 + np.conj(d1) * n1
    den = np.where(np.abs(den) > 1e-30, den, 1e-30)
    return np.stack([n0 / den, n1 / den])
