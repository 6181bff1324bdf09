"""Mouth opening from 68-point landmarks: inner-lip polygon area over the face scale squared.

The inner lip contour is landmarks 60-67 (0-based, iBUG 300-W order). Its area (shoelace
formula) divided by the squared inter-ocular distance (between the two eye centres, landmarks
36-41 and 42-47) is dimensionless, so a face twice as far away gives the same value.

References
----------
Gonzalez-Billandon et al. (2020), Sec. III-B: mouth area from DLIB landmarks as the visual
speech signal correlated with the audio envelope.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

INNER_LIPS = np.arange(60, 68)
OUTER_LIPS = np.arange(48, 60)
LEFT_EYE = np.arange(36, 42)  # the subject's right eye, on the image's left
RIGHT_EYE = np.arange(42, 48)


def _check(landmarks) -> np.ndarray:
    lm = np.asarray(landmarks, dtype=np.float64)
    if lm.ndim < 2 or lm.shape[-2:] != (68, 2):
        raise InputError(f"landmarks must have shape (..., 68, 2), got {lm.shape}")
    return lm


def polygon_area(points) -> np.ndarray:
    """Shoelace area of polygons ``(..., k, 2)``; returns ``(...)`` (absolute value, px²)."""
    p = np.asarray(points, dtype=np.float64)
    x, y = p[..., 0], p[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y, axis=-1))


def inter_ocular(landmarks) -> np.ndarray:
    """Distance (px) between the two eye centres, ``(...)`` for landmarks ``(..., 68, 2)``."""
    lm = _check(landmarks)
    le = lm[..., LEFT_EYE, :].mean(axis=-2)
    re = lm[..., RIGHT_EYE, :].mean(axis=-2)
    return np.linalg.norm(re - le, axis=-1)


def inner_lip_area(landmarks) -> np.ndarray:
    """Inner-lip polygon area (px²), ``(...)`` for landmarks ``(..., 68, 2)``."""
    return polygon_area(_check(landmarks)[..., INNER_LIPS, :])


def mouth_area(landmarks) -> np.ndarray:
    """Normalised mouth opening: inner-lip area / inter-ocular distance².

    Parameters
    ----------
    landmarks : array_like, shape (..., 68, 2)
        Pixel coordinates; NaN rows (a missing face) give NaN.

    Returns
    -------
    ndarray, shape (...)
        Dimensionless; about 0 for a closed mouth and 0.1-0.4 for a wide-open one. NaN where the
        face is missing or degenerate (eyes on top of each other).
    """
    lm = _check(landmarks)
    iod = inter_ocular(lm)
    area = inner_lip_area(lm)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = area / iod**2
    out = np.where(iod > 1e-6, out, np.nan)
    return out if out.ndim else float(out)
