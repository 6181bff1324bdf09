"""Interaural time difference (ITD) ↔ azimuth: the head model.

A two-microphone head hears only the front hemifield: an ITD gives an azimuth in [-90°, 90°] and its
mirror behind the head. Conventions: azimuth in degrees, positive to the LEFT; ITD in seconds,
``itd = t_right - t_left`` (positive when the left ear leads, i.e. the source is on the left).

Models
------
``FreeFieldHead``  two omni microphones ``D`` apart: ``itd = D sin(θ) / c``.
``SphericalHead``  Woodworth's rigid sphere of radius ``a``: ``itd = a (θ + sin θ) / c``.
``MeasuredHead``   a lookup from a measured HRIR/BRIR set's own interaural delays.

References
----------
R. S. Woodworth, *Experimental Psychology*, 1938 (the spherical-head ITD formula).
"""

from __future__ import annotations

import numpy as np

from ..angles import mirror_to_front, wrap_deg  # noqa: F401  (re-exported: the historical home)
from ..config import MIC_DISTANCE_M, SPEED_OF_SOUND
from ..errors import HeadModelError
from .hrir import interaural_delays, load_sofa


class HeadModel:
    """Base class: maps front-hemifield azimuth (deg) to ITD (s) and back.

    Subclasses implement :meth:`_itd_front`; the inverse is tabulated on a fine grid.
    """

    name = "base"

    def _itd_front(self, az_deg: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def __init__(self) -> None:
        grid = np.linspace(-90.0, 90.0, 3601)
        itd = np.maximum.accumulate(self._itd_front(grid))
        self._grid, self._itd_grid = grid, itd

    @property
    def max_itd(self) -> float:
        """Largest ITD (s), reached at +90° (left)."""
        return float(self._itd_grid[-1])

    def itd(self, azimuth_deg):
        """ITD (s) of a source at ``azimuth_deg`` (any angle; back sources fold to the front)."""
        return np.interp(mirror_to_front(azimuth_deg), self._grid, self._itd_grid)

    def azimuth(self, itd_s):
        """Front-hemifield azimuth (deg, [-90, 90]) for an ITD (s); beyond the head's range, ±90."""
        itd_s = np.asarray(itd_s, dtype=np.float64)
        # Plateaus in a measured table make ``interp`` pick an edge: fine, they are flat anyway.
        return np.interp(itd_s, self._itd_grid, self._grid)

    def lag_to_azimuth(self, lags, sr: int):
        """Front azimuth (deg) of integer or fractional sample lags ``lags`` at rate ``sr``."""
        return self.azimuth(np.asarray(lags, dtype=np.float64) / float(sr))

    def max_lag(self, sr: int) -> int:
        """K = ceil(max ITD · sr): beams over lags -K..K cover the whole front hemifield."""
        return int(np.ceil(self.max_itd * sr - 1e-9))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(max_itd={self.max_itd * 1e6:.0f} µs)"


class FreeFieldHead(HeadModel):
    """Two omni microphones ``mic_distance_m`` apart in free field (the iCub pair by default)."""

    name = "free-field"

    def __init__(self, mic_distance_m: float = MIC_DISTANCE_M, *, c: float = SPEED_OF_SOUND):
        if not mic_distance_m > 0 or not c > 0:
            raise HeadModelError(f"mic distance and speed of sound must be > 0, got {mic_distance_m}, {c}")
        self.mic_distance_m, self.c = float(mic_distance_m), float(c)
        super().__init__()

    def _itd_front(self, az_deg):
        return self.mic_distance_m * np.sin(np.deg2rad(az_deg)) / self.c


class SphericalHead(HeadModel):
    """Woodworth's rigid spherical head of radius ``radius_m`` (default: half the iCub mic distance)."""

    name = "spherical"

    def __init__(self, radius_m: float = MIC_DISTANCE_M / 2, *, c: float = SPEED_OF_SOUND):
        if not radius_m > 0 or not c > 0:
            raise HeadModelError(f"radius and speed of sound must be > 0, got {radius_m}, {c}")
        self.radius_m, self.c = float(radius_m), float(c)
        super().__init__()

    def _itd_front(self, az_deg):
        th = np.deg2rad(az_deg)
        return self.radius_m * (th + np.sin(th)) / self.c


class MeasuredHead(HeadModel):
    """A lookup from measured (azimuth, ITD) pairs of the front horizontal plane.

    Parameters
    ----------
    azimuth_deg : array_like, shape (n,)
        Front-hemifield azimuths (deg, positive left), at least 3 distinct values.
    itd_s : array_like, shape (n,)
        Measured ITDs (s), ``t_right - t_left``.
    """

    name = "measured"

    def __init__(self, azimuth_deg, itd_s, *, source: str = ""):
        az = np.asarray(azimuth_deg, dtype=np.float64).ravel()
        itd = np.asarray(itd_s, dtype=np.float64).ravel()
        if az.shape != itd.shape or az.size < 3:
            raise HeadModelError(
                f"measured head needs >= 3 (azimuth, itd) pairs of equal length, got {az.size} and {itd.size}"
            )
        if not (np.all(np.isfinite(az)) and np.all(np.isfinite(itd))):
            raise HeadModelError("measured azimuths/ITDs contain NaN or inf")
        az = mirror_to_front(az)
        order = np.argsort(az)
        az, itd = az[order], itd[order]
        if np.corrcoef(az, itd)[0, 1] <= 0:
            raise HeadModelError(
                "measured ITDs fall as azimuth grows: the set's azimuth sign or ear order is reversed "
                "(expected positive azimuth = left, receiver 0 = left ear)"
            )
        az_u, inv = np.unique(az, return_inverse=True)
        itd_u = np.bincount(inv, weights=itd) / np.bincount(inv)
        self._az, self._itd, self.source = az_u, itd_u, source
        super().__init__()

    def _itd_front(self, az_deg):
        return np.interp(az_deg, self._az, self._itd)

    @classmethod
    def from_hrir(cls, hrirs) -> MeasuredHead:
        """Build from an :class:`speakerloc.audio.hrir.HRIRSet` (its horizontal plane, front)."""

        sub = hrirs.horizontal_front()
        return cls(sub.azimuth_deg, interaural_delays(sub.ir, sub.sr), source=sub.name)

    @classmethod
    def from_sofa(cls, path) -> MeasuredHead:
        """Build from a SOFA HRIR/BRIR file's own interaural delays."""

        return cls.from_hrir(load_sofa(path))


#: Registry of head models by CLI name.
head_models: dict[str, type[HeadModel]] = {
    "free-field": FreeFieldHead,
    "spherical": SphericalHead,
    "measured": MeasuredHead,
}


def make_head_model(name: str = "free-field", *, sofa=None, hrirs=None, **kwargs) -> HeadModel:
    """Head model by name. ``"measured"`` needs ``sofa`` (a path) or ``hrirs`` (an HRIRSet)."""
    if name not in head_models:
        raise HeadModelError(f"unknown head model {name!r}; expected one of {sorted(head_models)}")
    if name == "measured":
        if hrirs is not None:
            return MeasuredHead.from_hrir(hrirs)
        if sofa is None:
            raise HeadModelError("the measured head model needs a SOFA file (sofa=PATH)")
        return MeasuredHead.from_sofa(sofa)
    return head_models[name](**kwargs)
