"""Measured head-related / binaural room impulse responses from SOFA files.

Everything leaves this module in the project's convention: azimuth in degrees, positive to the
LEFT (counter-clockwise seen from above), in (-180, 180]; receiver 0 = left ear. A file's azimuth
sign is checked against its own data (at ±90° the nearer ear leads) and corrected with a warning:
the Surrey BRIR set labels azimuth clockwise.

References
----------
AES69-2022, the SOFA file format (``SimpleFreeFieldHRIR`` convention). Read with ``sofar``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..angles import wrap_deg
from ..errors import HeadModelError, SofaConventionWarning
from ..inputs import input_file
from .io import resample, validate_sr


@dataclass(frozen=True)
class HRIRSet:
    """A set of binaural impulse responses.

    Attributes
    ----------
    ir : ndarray, shape (directions, 2, taps)
        Impulse responses; ``ir[:, 0]`` is the left ear.
    sr : int
        Sample rate (Hz).
    azimuth_deg, elevation_deg, distance_m : ndarray, shape (directions,)
        Source directions in the project's convention (azimuth positive left, (-180, 180]).
    name : str
        Where it came from (file name).
    sign_corrected : bool
        True when the file's azimuth sign was reversed on loading.
    """

    ir: np.ndarray
    sr: int
    azimuth_deg: np.ndarray
    elevation_deg: np.ndarray
    distance_m: np.ndarray
    name: str = ""
    sign_corrected: bool = False
    _kd: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        check_impulse_responses(self.ir, self.name or "HRIR set")

    def __len__(self) -> int:
        return int(self.ir.shape[0])

    def subset(self, mask) -> HRIRSet:
        """A new set with the directions where ``mask`` is true."""
        m = np.asarray(mask)
        return HRIRSet(
            self.ir[m], self.sr, self.azimuth_deg[m], self.elevation_deg[m], self.distance_m[m],
            self.name, self.sign_corrected,
        )

    def horizontal_front(self, *, tol_deg: float = 1e-6) -> HRIRSet:
        """Directions on the elevation nearest 0° with azimuth in [-90, 90], sorted by azimuth."""
        el0 = self.elevation_deg[np.argmin(np.abs(self.elevation_deg))]
        m = (np.abs(self.elevation_deg - el0) <= tol_deg) & (np.abs(self.azimuth_deg) <= 90.0 + tol_deg)
        sub = self.subset(m)
        order = np.argsort(sub.azimuth_deg)
        return sub.subset(order)

    def nearest(self, azimuth_deg: float, elevation_deg: float = 0.0) -> int:
        """Index of the measured direction nearest (great-circle) to the given one."""
        v = _unit(self.azimuth_deg, self.elevation_deg)
        q = _unit(np.array([azimuth_deg]), np.array([elevation_deg]))[0]
        return int(np.argmax(v @ q))

    def resampled(self, sr: int) -> HRIRSet:
        """The same set at another sample rate (polyphase anti-aliasing resampler)."""
        sr = validate_sr(sr)
        if sr == self.sr:
            return self
        return HRIRSet(
            resample(self.ir, self.sr, sr), sr, self.azimuth_deg, self.elevation_deg,
            self.distance_m, self.name, self.sign_corrected,
        )


def _unit(az_deg, el_deg) -> np.ndarray:
    az, el = np.deg2rad(az_deg), np.deg2rad(el_deg)
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)


def interaural_delays(ir, sr: int, *, fmin: float = 200.0, fmax: float = 7800.0, upsample: int = 16) -> np.ndarray:
    """ITD (s, ``t_right - t_left``) of each impulse-response pair by band-limited GCC-PHAT.

    Parameters
    ----------
    ir : ndarray, shape (directions, 2, taps)
    sr : int
    fmin, fmax : float
        Band (Hz) used for the phase transform; clipped below Nyquist.
    upsample : int
        Zero-padding factor of the inverse FFT, for sub-sample resolution.

    Returns
    -------
    ndarray, shape (directions,)
    """
    ir = np.asarray(ir, dtype=np.float64)
    if ir.ndim != 3 or ir.shape[1] != 2:
        raise HeadModelError(f"impulse responses must have shape (directions, 2, taps), got {ir.shape}")
    n = 2 * ir.shape[-1]
    spec = np.fft.rfft(ir, n=n, axis=-1)
    cross = np.conj(spec[:, 0]) * spec[:, 1]
    freqs = np.fft.rfftfreq(n, 1.0 / sr)
    band = (freqs >= fmin) & (freqs <= min(fmax, 0.45 * sr))
    w = np.where(band, 1.0, 0.0) / np.maximum(np.abs(cross), 1e-20)
    cc = np.fft.irfft(cross * w, n=n * upsample, axis=-1)
    cc = np.fft.fftshift(cc, axes=-1)
    lags = (np.arange(cc.shape[-1]) - cc.shape[-1] // 2) / (sr * upsample)
    max_lag = 1.5e-3  # no head is wider than this
    keep = np.abs(lags) <= max_lag
    return lags[keep][np.argmax(cc[:, keep], axis=-1)]


def check_impulse_responses(ir: np.ndarray, name: str) -> None:
    """Refuse impulse responses no direction can be measured from: NaN/inf values, or an ear
    that is all zeros (these made the head model say the azimuth sign or ear order was reversed).

    Raises
    ------
    HeadModelError
    """
    ir = np.asarray(ir)
    if ir.ndim != 3 or ir.shape[1] != 2 or ir.shape[0] == 0 or ir.shape[2] == 0:
        raise HeadModelError(f"{name}: impulse responses have shape {ir.shape}, expected (M >= 1, 2 ears, N >= 1 taps)")
    bad = ~np.isfinite(ir)
    if bad.any():
        m = int(np.flatnonzero(bad.any(axis=(1, 2)))[0])
        raise HeadModelError(f"{name}: the impulse responses hold {int(bad.sum())} NaN/inf value(s) "
                             f"(first in measurement {m}); expected finite samples")
    silent = ~np.any(ir != 0, axis=2)  # (M, 2)
    if silent.any():
        m, ear = (int(v) for v in np.argwhere(silent)[0])
        raise HeadModelError(f"{name}: {int(silent.any(axis=1).sum())} of {ir.shape[0]} measurement(s) have an "
                             f"all-zero impulse response (first: measurement {m}, "
                             f"{'left' if ear == 0 else 'right'} ear); expected a response in both ears")


#: The 8-byte signature of HDF5 (and so of netCDF-4 and SOFA) files; it sits at offset 0 or at a
#: power of two from 512 bytes (a user block).
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(path: Path) -> bool:
    with open(path, "rb") as fh:
        for off in (0, 512, 1024, 2048, 4096):
            fh.seek(off)
            if fh.read(8) == _HDF5_MAGIC:
                return True
    return False


def load_sofa(path, *, check_sign: bool = True) -> HRIRSet:
    """Read a SOFA HRIR/BRIR file (``SimpleFreeFieldHRIR`` or any set with ``Data.IR``).

    Parameters
    ----------
    path : str or Path
    check_sign : bool
        Compare the azimuth labels with the data (the nearer ear leads at ±90°); when they
        disagree, negate the azimuths and warn.

    Raises
    ------
    HeadModelError
        The file is missing, unreadable, or not a two-receiver impulse-response set.
    """
    import sofar  # lazy: 0.14 s to import, needed only to read a SOFA file

    path = input_file(path, what="SOFA file", expected="a .sofa HRIR/BRIR set", error=HeadModelError)
    if not _is_hdf5(path):
        with open(path, "rb") as fh:
            head = fh.read(12)
        kind = " (it is a RIFF/WAVE audio file)" if head[:4] == b"RIFF" and head[8:12] == b"WAVE" else ""
        raise HeadModelError(f"cannot read SOFA file {path}: not a SOFA file{kind}, no HDF5/netCDF-4 "
                             "signature; expected a .sofa HRIR/BRIR set")
    if path.suffix.lower() != ".sofa":  # sofar reads NAME.sofa for any other name
        raise HeadModelError(f"{path} is not named .sofa; expected a .sofa HRIR/BRIR set")
    try:
        with warnings.catch_warnings():
            # sofar's own notes on optional fields; our checks of the content follow
            warnings.filterwarnings("ignore", module=r"sofar(\.|$)")
            sofa = sofar.read_sofa(str(path), verify=False, verbose=False)
    except Exception as exc:
        raise HeadModelError(f"cannot read SOFA file {path}: {exc}") from exc
    if not hasattr(sofa, "Data_IR"):
        raise HeadModelError(f"{path.name} has no Data.IR: expected an impulse-response SOFA set")
    ir = np.asarray(sofa.Data_IR, dtype=np.float64)
    if ir.ndim != 3 or ir.shape[1] != 2:
        raise HeadModelError(f"{path.name}: Data.IR has shape {ir.shape}, expected (M, 2 receivers, N)")
    check_impulse_responses(ir, path.name)
    try:
        sr = float(np.ravel(sofa.Data_SamplingRate)[0])
        pos = np.atleast_2d(np.asarray(sofa.SourcePosition, dtype=np.float64))
    except (AttributeError, IndexError, TypeError, ValueError) as exc:
        raise HeadModelError(f"{path.name}: sampling rate or source positions unreadable ({exc})") from exc
    if not np.isfinite(sr):
        raise HeadModelError(f"{path.name}: sampling rate {sr} is not a number of Hz")
    sr = validate_sr(sr, name=f"{path.name} sampling rate")
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] not in (1, ir.shape[0]) or not np.all(np.isfinite(pos)):
        raise HeadModelError(f"{path.name}: SourcePosition has shape {pos.shape} or non-finite values; "
                             f"expected ({ir.shape[0]}, 3) finite coordinates")
    if pos.shape[0] == 1 and ir.shape[0] > 1:
        pos = np.repeat(pos, ir.shape[0], axis=0)
    ptype = str(getattr(sofa, "SourcePosition_Type", "spherical")).lower()
    if ptype.startswith("cartesian"):
        x, y, z = pos.T
        r = np.sqrt(x**2 + y**2 + z**2)
        az, el = np.rad2deg(np.arctan2(y, x)), np.rad2deg(np.arcsin(z / np.maximum(r, 1e-12)))
    else:
        az, el, r = pos[:, 0], pos[:, 1], pos[:, 2]
    hr = HRIRSet(ir, sr, wrap_deg(az), np.asarray(el, float), np.asarray(r, float), path.name)
    if check_sign:
        hr = _check_azimuth_sign(hr)
    return hr


def _check_azimuth_sign(hr: HRIRSet) -> HRIRSet:
    lateral = (np.abs(np.abs(hr.azimuth_deg) - 90.0) <= 30.0) & (np.abs(hr.elevation_deg) <= 30.0)
    if lateral.sum() < 2:
        return hr
    itd = interaural_delays(hr.ir[lateral], hr.sr)
    agree = np.mean(np.sign(itd) == np.sign(hr.azimuth_deg[lateral]))
    if agree >= 0.5:
        return hr
    warnings.warn(
        f"{hr.name}: azimuth labels are clockwise (a source labelled +90° reaches the right ear "
        "first); negating them to the project's convention (positive = left)",
        SofaConventionWarning,
        stacklevel=3,
    )
    return HRIRSet(
        hr.ir, hr.sr, wrap_deg(-hr.azimuth_deg), hr.elevation_deg, hr.distance_m, hr.name, True
    )
