"""Angles in degrees, the project's one place for wrapping and folding them.

Conventions (``../shared/DESIGN.md``): degrees at every boundary, azimuth positive to the LEFT,
``azimuth_world = azimuth_ego + pan``. Every wrap goes through :func:`wrap_deg`, so the whole
package agrees on the half-open interval (-180, 180].
"""

from __future__ import annotations

import numpy as np

__all__ = ["wrap_deg", "angle_diff_deg", "mirror_to_front"]


def wrap_deg(azimuth_deg):
    """Wrap angles (deg) to (-180, 180].

    Parameters
    ----------
    azimuth_deg : float or array_like
        Any angles in degrees.

    Returns
    -------
    ndarray
        Same shape, float64, in (-180, 180] (−180 itself maps to +180).
    """
    a = (np.asarray(azimuth_deg, dtype=np.float64) + 180.0) % 360.0 - 180.0
    return np.where(a == -180.0, 180.0, a)


def angle_diff_deg(a_deg, b_deg):
    """Signed shortest difference ``a − b`` (deg), wrapped to (-180, 180]; broadcasts."""
    return wrap_deg(np.asarray(a_deg, dtype=np.float64) - np.asarray(b_deg, dtype=np.float64))


def mirror_to_front(azimuth_deg):
    """Fold any azimuth onto the front hemifield [-90, 90] (its front/back mirror image).

    Two ears on a symmetric head hear a source at ``a`` and at ``180 − a`` alike; this returns
    the front one of the pair.
    """
    az = wrap_deg(azimuth_deg)
    return np.where(az > 90.0, 180.0 - az, np.where(az < -90.0, -180.0 - az, az))
