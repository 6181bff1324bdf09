"""Fuzzy location of a sound: five linguistic labels over the ego azimuth, their memberships, one-hot.

The five sets ``far_left, left, center, right, far_right`` form a Ruspini partition (memberships
sum to 1 at every azimuth) of triangles peaking at the five breakpoints, with shoulders beyond the
outer ones. With the default breakpoints (-60, -30, 0, 30, 60):

- ``center`` is 1 at 0° and falls to 0 at ±30°;
- ``left`` peaks at +30° (azimuth is positive to the LEFT), ``right`` at -30°;
- ``far_left`` is 1 from +60° on, ``far_right`` from -60° down.

The crisp location ``L`` is the label of largest membership, so the label boundaries lie halfway
between breakpoints: ±15° and ±45° by default.

Azimuths behind the head (beyond ±90°) are handled by ``behind``: ``"saturate"`` (default) wraps
the angle to (-180, 180] and clips it to ±90°, so anything behind-left is ``far_left`` (the way
to turn); ``"fold"`` maps it to its front mirror image (180° - θ), what a still two-ear head
hears.

References
----------
E. H. Ruspini, "A new approach to clustering", Information and Control 15, 1969 (the partition).
J. Gonzalez-Billandon et al., "Self-supervised reinforcement learning for speaker localisation
with the iCub humanoid robot", 2020 (the five-label location L in the state).
"""

from __future__ import annotations

import numpy as np

from .angles import mirror_to_front, wrap_deg
from .errors import InputError

#: The five labels, from the robot's left to its right (index order of memberships and one-hot).
LOCATIONS: tuple[str, ...] = ("far_left", "left", "center", "right", "far_right")
#: Default breakpoints (deg, increasing): the peaks of far_right, right, center, left, far_left.
BREAKPOINTS: tuple[float, ...] = (-60.0, -30.0, 0.0, 30.0, 60.0)
BEHIND_MODES = ("saturate", "fold")


def _check_breakpoints(breakpoints) -> np.ndarray:
    bp = np.asarray(breakpoints, dtype=np.float64).ravel()
    if bp.size != 5 or not np.all(np.isfinite(bp)) or not np.all(np.diff(bp) > 0):
        raise InputError(
            f"breakpoints must be 5 finite, strictly increasing angles (deg), got {list(np.ravel(breakpoints))}"
        )
    if bp[0] < -90 or bp[-1] > 90:
        raise InputError(f"breakpoints must lie within [-90, 90] deg, got {bp.tolist()}")
    return bp


def _front(azimuth_ego_deg, behind: str) -> np.ndarray:
    az = np.asarray(azimuth_ego_deg, dtype=np.float64)
    if not np.all(np.isfinite(az)):
        raise InputError("azimuth contains NaN or inf; expected finite degrees")
    if behind not in BEHIND_MODES:
        raise InputError(f"behind must be one of {BEHIND_MODES}, got {behind!r}")
    if behind == "fold":
        return mirror_to_front(az)
    return np.clip(wrap_deg(az), -90.0, 90.0)


def memberships(
    azimuth_ego_deg,
    *,
    breakpoints=BREAKPOINTS,
    behind: str = "saturate",
) -> np.ndarray:
    """Membership of each of the five :data:`LOCATIONS` at the given ego azimuth(s).

    Parameters
    ----------
    azimuth_ego_deg : float or array_like, shape (...)
        Azimuth relative to the head (deg, positive left).
    breakpoints : sequence of 5 floats
        Increasing peak angles of far_right, right, center, left, far_left (deg).
    behind : {"saturate", "fold"}
        How azimuths beyond ±90° are treated (see the module docstring).

    Returns
    -------
    ndarray, shape (..., 5)
        In the order of :data:`LOCATIONS` (far_left first); each row sums to 1.
    """
    bp = _check_breakpoints(breakpoints)
    a = _front(azimuth_ego_deg, behind)
    # Memberships of the sets peaking at bp[0..4] (right to left), by piecewise-linear interpolation
    # of the identity: a Ruspini partition of hat functions.
    eye = np.eye(5)
    m = np.stack([np.interp(a, bp, eye[i]) for i in range(5)], axis=-1)
    return m[..., ::-1]  # far_left first


def location_index(azimuth_ego_deg, *, breakpoints=BREAKPOINTS, behind: str = "saturate"):
    """Index into :data:`LOCATIONS` of the largest membership (int, or int array of shape (...))."""
    m = memberships(azimuth_ego_deg, breakpoints=breakpoints, behind=behind)
    idx = np.argmax(m, axis=-1)
    return int(idx) if idx.ndim == 0 else idx


def location(azimuth_ego_deg, *, breakpoints=BREAKPOINTS, behind: str = "saturate"):
    """The crisp label ``L`` (str, or an array of str for array input)."""
    idx = location_index(azimuth_ego_deg, breakpoints=breakpoints, behind=behind)
    if isinstance(idx, int):
        return LOCATIONS[idx]
    return np.asarray(LOCATIONS, dtype=object)[idx]


def one_hot(azimuth_ego_deg, *, breakpoints=BREAKPOINTS, behind: str = "saturate") -> np.ndarray:
    """One-hot code of ``L``: shape (..., 5), float, in the order of :data:`LOCATIONS`."""
    idx = np.asarray(location_index(azimuth_ego_deg, breakpoints=breakpoints, behind=behind))
    return np.eye(5)[idx]


def boundaries(breakpoints=BREAKPOINTS) -> np.ndarray:
    """The four crisp label boundaries (deg, increasing): midpoints between breakpoints."""
    bp = _check_breakpoints(breakpoints)
    return 0.5 * (bp[1:] + bp[:-1])
