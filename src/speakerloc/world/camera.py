"""A pinhole camera on the simulated head: face boxes, the face grid M and mouth areas.

The camera sits at the head centre and looks along the head's forward axis (the iCub's eyes are
a few centimetres off; at conversational distances that parallax is below a pixel's worth of
angle and is ignored). Image coordinates: origin top-left, x to the right, y down; a face on the
robot's LEFT (positive ego azimuth) appears on the LEFT of the image (small x).

Focal lengths follow from the field of view: ``fx = (W/2) / tan(hfov/2)``, ``fy = (H/2) / tan(vfov/2)``.
A face is a ``0.16 × 0.22`` m rectangle facing the robot, centred on the person's position; it is
visible when its centre projects inside the image (its box is then clipped to the image) and it
is in front of the camera. Mouth areas are the person's real measured track
(:meth:`speakerloc.world.scene.Scene.mouth_area`) sampled at the camera's frame times, and each
face carries the same frame's real 68 landmarks, scaled uniformly onto the projected face (so
:func:`speakerloc.vision.mouth.mouth_area` of them gives the frame's mouth area back).
"""

from __future__ import annotations

import math

import numpy as np

from ..config import CameraConfig
from ..errors import InputError
from ..vision.frames import CameraFrame, Face
from ..vision.grid import GRID, face_grid
from .scene import Scene

#: Size of a face (m): width, height.
FACE_SIZE_M = (0.16, 0.22)


class Camera:
    """Pinhole projection of the scene's faces.

    Parameters
    ----------
    config : CameraConfig
        Image size (px), field of view (deg) and frame rate (frames/s).
    face_size_m : (float, float)
        Face width and height (m).
    """

    def __init__(self, config: CameraConfig | None = None, *, face_size_m: tuple[float, float] = FACE_SIZE_M):
        cfg = config if config is not None else CameraConfig()
        if not isinstance(cfg, CameraConfig):
            raise InputError(f"config must be a CameraConfig, got {type(cfg).__name__}")
        if cfg.width <= 0 or cfg.height <= 0:
            raise InputError(f"image size must be positive, got {cfg.width}×{cfg.height}")
        if not (0 < cfg.hfov_deg < 180 and 0 < cfg.vfov_deg < 180):
            raise InputError(f"field of view must be in (0, 180) degrees, got {cfg.hfov_deg}×{cfg.vfov_deg}")
        if not cfg.fps > 0:
            raise InputError(f"camera rate must be > 0 frames/s, got {cfg.fps}")
        self.config = cfg
        self.face_size_m = (float(face_size_m[0]), float(face_size_m[1]))
        self.fx = (cfg.width / 2) / math.tan(math.radians(cfg.hfov_deg) / 2)
        self.fy = (cfg.height / 2) / math.tan(math.radians(cfg.vfov_deg) / 2)
        self.cx, self.cy = cfg.width / 2, cfg.height / 2

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.config.width, self.config.height

    def project_point(self, azimuth_ego: float, elevation_ego: float, distance_m: float = 1.0):
        """Pixel (u, v) of an ego direction, and its depth (m) along the optical axis.

        Returns ``None`` for a point behind (or beside) the camera.
        """
        az, el = math.radians(azimuth_ego), math.radians(elevation_ego)
        x = distance_m * math.cos(el) * math.cos(az)
        y = distance_m * math.cos(el) * math.sin(az)
        z = distance_m * math.sin(el)
        if x <= 0.05:
            return None
        return self.cx - self.fx * y / x, self.cy - self.fy * z / x, x

    def project_face(self, azimuth_ego: float, elevation_ego: float, distance_m: float):
        """Face box ``(x, y, w, h)`` (px) of a face at an ego direction, or ``None`` when not visible."""
        p = self.project_point(azimuth_ego, elevation_ego, distance_m)
        if p is None:
            return None
        u, v, depth = p
        W, H = self.image_size
        if not (0.0 <= u < W and 0.0 <= v < H):
            return None
        w = self.fx * self.face_size_m[0] / depth
        h = self.fy * self.face_size_m[1] / depth
        x0, y0 = max(0.0, u - w / 2), max(0.0, v - h / 2)
        x1, y1 = min(float(W), u + w / 2), min(float(H), v + h / 2)
        return (x0, y0, x1 - x0, y1 - y0)

    def frame_times(self, t0: float, t1: float) -> np.ndarray:
        """Frame times (s) ``k / fps`` in ``[t0, t1)``."""
        fps = self.config.fps
        k0, k1 = math.ceil(t0 * fps - 1e-9), math.ceil(t1 * fps - 1e-9)
        return np.arange(k0, k1) / fps

    def observe(self, scene: Scene, t: float, pan_deg: float, tilt_deg: float) -> CameraFrame:
        """The faces the camera sees at time ``t`` for a head pose: boxes and mouth areas."""
        faces = []
        for i, p in enumerate(scene.people):
            if not p.has_face:
                continue
            az, el, r = scene.ego_direction(i, pan_deg, tilt_deg)
            box = self.project_face(az, el, r)
            if box is None:
                continue
            area, lms = scene.mouth_sample(i, float(t))
            lm = None if lms is None else lms[0]
            if lm is not None:
                # the real landmarks, scaled uniformly to the projected face (the mouth area
                # computed from them equals mouth_area); the unclipped box sets the scale
                u, v, depth = self.project_point(az, el, r)
                lm = (np.array([u, v]) + lm.astype(np.float64) * (self.fx * self.face_size_m[0] / depth))
            faces.append(Face(track_id=i, box=box, mouth_area=float(area[0]), landmarks=lm))
        return CameraFrame(t=float(t), faces=tuple(faces))

    def grid(self, frame: CameraFrame, grid: tuple[int, int] = GRID) -> np.ndarray:
        """The face grid M (rows, cols) of one frame (see :func:`speakerloc.vision.grid.face_grid`)."""
        return face_grid([f.box for f in frame.faces], image_size=self.image_size, grid=grid)
