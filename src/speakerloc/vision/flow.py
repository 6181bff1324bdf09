"""Mouth-region appearance and motion: dense optical flow in a small mouth crop (FaceSync's pixels).

The landmarks place a crop on the mouth (:func:`mouth_crop_transform`: centred on the 20 lip
points, turned with the eye line, :data:`CROP_W_IO` inter-ocular distances wide, resampled to
:data:`CROP_PX` square pixels), so every frame's crop has the same scale whatever the face's size.
Frame k-1 is cut with frame k's geometry, and Farneback's dense flow between the two crops
(OpenCV) measures how the pixels of the mouth moved, whether or not the landmark fitter followed
the lips.

Features (:func:`mouth_flow_features`, one row per frame; speeds in inter-ocular distances per
second):

====  ==========================================================================
0     opening speed: mean vertical flow of the crop's lower half minus its upper half
      (positive when the lips part)
1     divergence of the flow (1/s), the crop's mean
2     motion energy: mean magnitude of the flow minus its mean (the head's rigid motion)
3     opening from the flow: the opening speed integrated with a 1 s leak (io units)
4     darkness: 1 - (mean grey of the crop's central third) / (mean grey of the crop),
      dimensionless; the mouth cavity is darker than lips and skin
====  ==========================================================================

Only the crop is processed (48 x 32 px), so the cost per face hardly depends on the camera's
resolution (``benchmarks/mouth.py --teacher --flow`` measures the frames per second).

References
----------
Slaney, M. & Covell, M. (2000). FaceSync: A linear operator for measuring synchronization of
video facial images and audio tracks. NIPS 13.
Farnebäck, G. (2003). Two-frame motion estimation based on polynomial expansion. SCIA.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import InputError

#: Flow features (see the module table).
FLOW_FEATURES = ("flow_open", "flow_div", "flow_energy", "flow_open_int", "dark")
#: Crop size (px, width x height) and its width (inter-ocular distances); its pixels are square,
#: so it is CROP_W_IO * 32 / 48 = 0.87 io tall.
CROP_PX = (48, 32)
CROP_W_IO = 1.3
#: Inter-ocular distances per crop pixel.
PX_IO = CROP_W_IO / CROP_PX[0]
#: Leak of the integrated opening (s).
LEAK_S = 1.0

_LIPS = slice(48, 68)


def mouth_crop_transform(landmarks) -> np.ndarray | None:
    """The affine map (2, 3) from crop pixels to image pixels for one frame's 68 landmarks.

    None when the landmarks are missing or degenerate.
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    if lm.shape != (68, 2) or not np.all(np.isfinite(lm)):
        return None
    le, re = lm[36:42].mean(axis=0), lm[42:48].mean(axis=0)
    d = re - le
    io = float(np.hypot(*d))
    if io < 1e-3:
        return None
    c = lm[_LIPS].mean(axis=0)
    cw, ch = CROP_PX
    s = PX_IO * io
    cos, sin = d / io
    # crop x along the eye line, crop y perpendicular to it (down the face)
    a = s * np.array([[cos, -sin], [sin, cos]])
    off = c - a @ np.array([cw / 2, ch / 2])
    return np.concatenate([a, off[:, None]], axis=1)


def mouth_crop(frame: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The grey mouth crop, shape (CROP_PX[1], CROP_PX[0]) uint8, of an RGB (H, W, 3) or grey
    (H, W) uint8 frame under transform ``m`` (:func:`mouth_crop_transform`).

    The frame is cut before it is turned grey, so the cost does not grow with its size.
    """
    f = np.asarray(frame)
    if f.ndim not in (2, 3) or (f.ndim == 3 and f.shape[2] != 3):
        raise InputError(f"a frame must be (H, W) or (H, W, 3), got {f.shape}")
    c = cv2.warpAffine(f, m, CROP_PX, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                       borderMode=cv2.BORDER_REPLICATE)
    return cv2.cvtColor(c, cv2.COLOR_RGB2GRAY) if c.ndim == 3 else c


def _flow_row(prev: np.ndarray, cur: np.ndarray, scale: float) -> np.ndarray:
    """Features 0-2 and 4 of one crop pair (``scale``: crop px per frame -> io units per second)."""
    # a 2-level pyramid with 9 px windows: lip moves at 25 fps are a few crop pixels
    flow = cv2.calcOpticalFlowFarneback(prev, cur, None, 0.5, 2, 9, 3, 5, 1.1, 0) * scale
    ch = flow.shape[0]
    vy = flow[..., 1]
    open_v = float(vy[ch // 2:].mean() - vy[: ch // 2].mean())
    dvx = np.gradient(flow[..., 0], axis=1)
    dvy = np.gradient(vy, axis=0)
    # the gradient is per crop pixel; per io unit it is divided by the io per pixel
    div = float((dvx + dvy).mean() / PX_IO)
    res = flow - flow.reshape(-1, 2).mean(axis=0)
    energy = float(np.hypot(res[..., 0], res[..., 1]).mean())
    h, w = cur.shape
    mid = cur[h // 3: 2 * h // 3, w // 3: 2 * w // 3]
    dark = float(1.0 - mid.mean() / max(float(cur.mean()), 1e-6))
    return np.array([open_v, div, energy, dark])


def mouth_flow_features(t, frames, landmarks) -> np.ndarray:
    """Flow and appearance features of the mouth in each frame (module table).

    Parameters
    ----------
    t : array_like, shape (n,)
        Frame times (s), increasing.
    frames : sequence of ndarray, (H, W, 3) RGB or (H, W) grey uint8
        The n frames (any size; only the mouth crop is processed).
    landmarks : array_like, shape (n, 68, 2)
        Pixel coordinates of the 68 iBUG points; NaN where the face was missed.

    Returns
    -------
    ndarray, shape (n, len(FLOW_FEATURES))
        NaN where the face is missing (the frame before is cut with this frame's geometry, so
        its landmarks are not needed) and in the first frame.
    """
    t = np.asarray(t, dtype=np.float64).ravel()
    lm = np.asarray(landmarks, dtype=np.float64)
    if lm.shape != (t.size, 68, 2) or len(frames) != t.size:
        raise InputError(f"need n = len(t) = {t.size} frames and landmarks (n, 68, 2), got {len(frames)} "
                         f"frames and {lm.shape}")
    out = np.full((t.size, len(FLOW_FEATURES)), np.nan)
    for k in range(1, t.size):
        m = mouth_crop_transform(lm[k])
        if m is None:
            continue
        scale = PX_IO / max(t[k] - t[k - 1], 1e-3)
        out[k, [0, 1, 2, 4]] = _flow_row(mouth_crop(frames[k - 1], m), mouth_crop(frames[k], m), scale)
    out[:, 3] = _leaky_integral(t, out[:, 0])
    return out


def _leaky_integral(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """x' = v - x / LEAK_S on the frame clock; restarts at 0 after a missing frame (NaN there)."""
    x = np.full_like(v, np.nan)
    acc = 0.0
    for k in range(v.size):
        if not np.isfinite(v[k]):
            acc = 0.0
            continue
        dt = t[k] - t[k - 1] if k > 0 else 0.0
        acc = acc * np.exp(-dt / LEAK_S) + v[k] * dt
        x[k] = acc
    return x
