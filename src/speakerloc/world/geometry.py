"""The room's geometry: the head's rotation, and directions to and from unit vectors (azimuth
positive left from +x toward +y, elevation positive up; see :mod:`.scene` for the frames)."""

from __future__ import annotations

import math

import numpy as np


def head_rotation(pan_deg, tilt_deg) -> np.ndarray:
    """Rotation (3, 3) from the head frame to the room frame: yaw ``pan`` about z, then pitch ``tilt``.

    Positive tilt raises the head's forward (+x) axis toward +z; the ears (±y) stay on the pitch axis.
    """
    p, q = math.radians(pan_deg), math.radians(tilt_deg)
    rz = np.array([[math.cos(p), -math.sin(p), 0.0], [math.sin(p), math.cos(p), 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[math.cos(q), 0.0, -math.sin(q)], [0.0, 1.0, 0.0], [math.sin(q), 0.0, math.cos(q)]])
    return rz @ ry


def direction_vector(azimuth_deg, elevation_deg) -> np.ndarray:
    """Unit vector(s) (..., 3) for azimuth (+ left, from +x toward +y) and elevation (+ up)."""
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)


def vector_direction(v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Azimuth (deg, + left), elevation (deg, + up) and length of vector(s) ``v`` (..., 3)."""
    v = np.asarray(v, dtype=np.float64)
    r = np.linalg.norm(v, axis=-1)
    az = np.rad2deg(np.arctan2(v[..., 1], v[..., 0]))
    el = np.rad2deg(np.arcsin(np.clip(v[..., 2] / np.maximum(r, 1e-12), -1.0, 1.0)))
    return az, el, r
