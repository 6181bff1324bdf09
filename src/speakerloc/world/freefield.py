"""The iCub's free-field pair in an image-source shoebox room (:class:`FreeFieldRoomRenderer`,
head ``"icub"`` of :func:`speakerloc.world.acoustics.make_renderer`)."""

from __future__ import annotations

import math

import numpy as np

from ..audio.headmodel import FreeFieldHead
from ..audio.render import free_field_spectra
from ..config import MIC_DISTANCE_M, SPEED_OF_SOUND
from ..errors import InputError
from .geometry import head_rotation
from .renderer import EARLY_MS, FD_HALF, Renderer
from .scene import Scene


class FreeFieldRoomRenderer(Renderer):
    """The iCub's two omni microphones on the ear axis, in an image-source room.

    The microphones sit at ±``mic_distance_m``/2 on the head's y axis (left = +y, channel 0),
    which is also the pitch axis: tilt does not move them, pan rotates them about z.

    The image sources of a source do not depend on the head pose (only the microphones turn),
    so they are computed once per source (pyroomacoustics) and each response is a scatter of
    delays and gains from them to the turned microphones. The response has two parts: the
    *early* part (images whose path from the head centre is within :data:`EARLY_MS` ms of the
    direct path's) with windowed-sinc fractional delays at every ``yaw_step_deg`` of yaw, and
    the *late* part (the other images, linear-interpolated delays) at every ``late_step_deg``
    (5° by default: in 5° the microphones move by 6 mm, under one sample at 48 kHz, and the
    tail's directional detail is diffuse anyway). A moving head therefore rebuilds and
    re-convolves the long reverberant tail only every few degrees; :meth:`ir` is the sum of the
    two parts for the late step nearest to the yaw.

    Parameters
    ----------
    scene : Scene
    mic_distance_m : float
        Distance between the microphones (m).
    yaw_step_deg : float
        Yaw quantisation of the direct path and early reflections (deg).
    late_step_deg : float
        Yaw quantisation of the late reflections (deg).
    """

    name = "icub"

    def __init__(self, scene: Scene, *, mic_distance_m: float = MIC_DISTANCE_M, yaw_step_deg: float = 1.0,
                 late_step_deg: float = 5.0, c: float = SPEED_OF_SOUND):
        super().__init__(scene, yaw_step_deg=yaw_step_deg, c=c)
        if not (math.isfinite(mic_distance_m) and 0.01 <= mic_distance_m <= 1.0):
            raise InputError(f"mic_distance_m must be in [0.01, 1] m, got {mic_distance_m}")
        if not (math.isfinite(late_step_deg) and 0.05 <= late_step_deg <= 30.0):
            raise InputError(f"late_step_deg must be in [0.05, 30] degrees, got {late_step_deg}")
        self.mic_distance_m = float(mic_distance_m)
        self.late_step_deg = float(late_step_deg)
        self._split_cache: dict = {}

    def keys(self, i, poses):
        return self._pan_keys(poses).tolist()

    def late_key(self, key: int) -> int:
        """The late part's key for a yaw key (a function of the key, so parts and :meth:`ir` agree)."""
        return int(round(key * self.yaw_step_deg / self.late_step_deg))

    def parts(self, i, keys):
        keys = list(keys)
        if self._split(i)[1] is None:  # anechoic: everything is early
            return [("early", keys)]
        return [("early", keys), ("late", [self.late_key(k) for k in keys])]

    def mic_positions(self, pan_deg: float) -> np.ndarray:
        """Room coordinates (2, 3) of the left and right microphones for a head yaw."""
        rot = head_rotation(pan_deg, 0.0)
        half = self.mic_distance_m / 2
        local = np.array([[0.0, half, 0.0], [0.0, -half, 0.0]])
        return np.asarray(self.scene.head_position) + local @ rot.T

    def _split(self, i: int):
        """Source ``i``'s images split once, by path length from the head centre (pose-free):
        ``(early, late, late_offset)`` with ``early``/``late`` = (image xy from the head centre
        (2, n), squared distances (n,), wall gains (n,)),
        ``late`` None when there are no late images, and the late part's first sample."""
        got = self._split_cache.get(i)
        if got is not None:
            return got
        imgs, damp = self._images(i)
        head = np.asarray(self.scene.head_position)
        dc = np.linalg.norm(imgs - head[:, None], axis=0)
        early = dc <= dc.min() + EARLY_MS * 1e-3 * self.c
        v = imgs - head[:, None]
        late, off = None, 0
        if not early.all():
            late = (v[:2, ~early], dc[~early] ** 2, damp[~early])
            # every late delay, for any yaw, lies at or after this sample
            nearest = (dc[~early].min() - self.mic_distance_m / 2) / self.c * self.sr + FD_HALF
            off = max(0, int(np.floor(nearest)) - 1)
        got = self._split_cache[i] = ((v[:2, early], dc[early] ** 2, damp[early]), late, off)
        return got

    def _delays(self, part: tuple, pan_deg: float):
        """Delays (2, n) in samples (plus :data:`FD_HALF`) and gains (2, n) from a part's images
        to the mics: |v ∓ (d/2) u|² = |v|² ∓ d (v·u) + d²/4, with v the image seen from the head
        centre and u the (horizontal) ear axis, so a yaw costs one dot product per image."""
        v, v2, damp = part
        yaw = np.deg2rad(pan_deg)
        half = self.mic_distance_m / 2
        vu = -math.sin(yaw) * v[0] + math.cos(yaw) * v[1]  # left ear on +u
        dist = np.sqrt(np.maximum(v2 + half * half + np.stack([-2 * half * vu, 2 * half * vu]), 0.0))
        return dist * (self.sr / self.c) + FD_HALF, damp / np.maximum(dist, 0.1)

    def _build_part(self, i, part, key):
        early, late, off = self._split(i)
        if part == "early":
            tau, amp = self._delays(early, key * self.yaw_step_deg)
            n = int(np.ceil(tau.max())) + FD_HALF + 2
            k = np.floor(tau).astype(np.int64)
            f = (tau - k)[:, :, None]
            t = np.arange(-FD_HALF, FD_HALF + 1)
            win = np.hanning(2 * FD_HALF + 3)[1:-1]
            # sinc(t - f) = (-1)^(t+1) sin(pi f) / (pi (t - f)) at integer t: one sine per image
            den = np.pi * (t - f)
            exact = den == 0.0
            den[exact] = 1.0
            sinc = np.where(exact, 1.0, (np.where(t % 2 == 0, -1.0, 1.0) * np.sin(np.pi * f)) / den)
            h = sinc * (win * amp[:, :, None])  # (2, n, taps)
            pos = (np.arange(2)[:, None, None] * n + k[:, :, None] + t).ravel()
            return 0, np.bincount(pos, weights=h.ravel(), minlength=2 * n).reshape(2, n)
        if part == "late" and late is not None:
            tau, amp = self._delays(late, key * self.late_step_deg)
            tau = tau - off
            n = int(np.ceil(tau.max())) + 2
            k = np.floor(tau).astype(np.int64)
            f = tau - k
            idx = (np.arange(2)[:, None] * n + k).ravel()
            # linear split between the two nearest samples (a diffuse tail needs no more)
            flat = np.bincount(idx, weights=(amp * (1 - f)).ravel(), minlength=2 * n + 1)
            flat[1:] += np.bincount(idx, weights=(amp * f).ravel(), minlength=2 * n + 1)[:-1]
            return off, flat[: 2 * n].reshape(2, n)
        return super()._build_part(i, part, key)

    def _build(self, i, key):
        return self._sum_parts(i, key)

    def diffuse_spectra(self, freqs_hz: np.ndarray):
        return free_field_spectra(freqs_hz, mic_distance_m=self.mic_distance_m, c=self.c)

    def head_model(self):
        return FreeFieldHead(self.mic_distance_m, c=self.c)
