"""What a camera image yields: the faces in it, at a time.

These small frozen types cross every layer above the signals (the simulator's camera, the YARP
body, perception), so they live here, beside the face and mouth code that fills them, and
:mod:`speakerloc.robot.base` re-exports them as part of the body interface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Face", "CameraFrame"]


@dataclass(frozen=True, eq=False)
class Face:
    """One face in one camera frame.

    Attributes
    ----------
    track_id : int
        Stable id of the person across frames (the tracker's or the simulator's).
    box : tuple of float
        ``(x, y, w, h)`` in pixels, origin top-left of the image.
    mouth_area : float
        Inner-lip area normalised by the face scale (dimensionless); NaN when not measurable.
    landmarks : ndarray, shape (68, 2), optional
        Pixel coordinates of the 68 landmarks, when the body measured them.
    """

    track_id: int
    box: tuple[float, float, float, float]
    mouth_area: float
    landmarks: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """The faces seen in one image at time ``t`` (s); ``image`` (H, W, 3) uint8 RGB when kept."""

    t: float
    faces: tuple[Face, ...] = ()
    image: np.ndarray | None = None
