"""Camera geometry of the label: from a face box to a direction relative to a past head pose.

The fixated face's box centre is turned into a direction through the pinhole camera model
(:class:`~speakerloc.config.CameraConfig`), rotated into the room by the head pose at fixation,
and rotated back into the head frame of the pose at recording time:
``Y = R(pose_rec)^T R(pose_fix) d(box)``, as azimuth (positive left) and elevation (positive up).
"""

from __future__ import annotations

import math

import numpy as np

from ..angles import wrap_deg
from ..config import CameraConfig
from ..world.geometry import direction_vector, head_rotation, vector_direction

__all__ = ["box_direction", "relative_direction", "mean_direction", "pose_at"]


def box_direction(box, camera: CameraConfig) -> tuple[float, float]:
    """Ego direction (azimuth, elevation) in degrees of a face box's centre, by the pinhole model.

    Parameters
    ----------
    box : (x, y, w, h)
        Pixels, origin top-left (a face on the robot's left is on the left of the image).
    camera : CameraConfig
        Image size (px) and field of view (deg); focal lengths ``(W/2)/tan(hfov/2)``, ``(H/2)/tan(vfov/2)``.
    """
    x, y, w, h = (float(v) for v in box)
    W, H = float(camera.width), float(camera.height)
    fx = (W / 2) / math.tan(math.radians(camera.hfov_deg) / 2)
    fy = (H / 2) / math.tan(math.radians(camera.vfov_deg) / 2)
    u, v = x + w / 2, y + h / 2
    dy, dz = (W / 2 - u) / fx, (H / 2 - v) / fy  # per unit depth along the optical axis
    return math.degrees(math.atan2(dy, 1.0)), math.degrees(math.atan2(dz, math.hypot(1.0, dy)))


def relative_direction(azimuth_ego: float, elevation_ego: float, pose_now: tuple[float, float],
                       pose_then: tuple[float, float]) -> tuple[float, float]:
    """A direction seen at head pose ``pose_now`` (pan, tilt), expressed in the head frame of
    ``pose_then``: (azimuth, elevation) in degrees, azimuth wrapped to (-180, 180]."""
    v = head_rotation(*pose_now) @ direction_vector(azimuth_ego, elevation_ego)
    az, el, _ = vector_direction(head_rotation(*pose_then).T @ v)
    return float(wrap_deg(az)), float(el)


def mean_direction(directions) -> tuple[float, float]:
    """Mean (azimuth, elevation) in degrees of directions ``[(az, el), ...]``, as unit vectors."""
    v = np.mean([direction_vector(a, e) for a, e in directions], axis=0)
    az, el, _ = vector_direction(v)
    return float(az), float(el)


def pose_at(obs, t: float) -> tuple[float, float]:
    """Head pose (pan, tilt) in degrees at time ``t`` of an Observation's head track."""
    tr = obs.head_track or (obs.head,)
    ts = np.array([h.t for h in tr])
    return (float(np.interp(t, ts, [h.pan_deg for h in tr])), float(np.interp(t, ts, [h.tilt_deg for h in tr])))
