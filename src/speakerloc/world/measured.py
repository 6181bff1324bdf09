"""Measured heads: a SOFA HRIR/BRIR set, anechoic (:class:`HRIRRenderer`, head ``"sofa"``) or with
image-source reflections through the measured responses (:class:`HybridRenderer`, ``"sofa+room"``)
(see :func:`speakerloc.world.acoustics.make_renderer`)."""

from __future__ import annotations

import math
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import signal
from scipy.spatial import cKDTree

from ..audio.headmodel import MeasuredHead
from ..audio.hrir import HRIRSet, load_sofa
from ..audio.render import diffuse_field_spectra
from ..config import SPEED_OF_SOUND
from ..errors import HeadModelError, InputError, SofaConventionWarning
from .geometry import direction_vector, head_rotation, vector_direction
from .renderer import EARLY_MS, Renderer
from .scene import Scene


@lru_cache(maxsize=8)
def _load_sofa_cached(path: str, sr: int) -> HRIRSet:
    with warnings.catch_warnings():
        # Surrey's clockwise labels are corrected by load_sofa; the warning is for humans
        warnings.simplefilter("ignore", SofaConventionWarning)
        return _normalised(load_sofa(path), sr)


def _as_hrirs(hrirs, sr: int) -> HRIRSet:
    if isinstance(hrirs, (str, Path)):
        return _load_sofa_cached(str(Path(hrirs).resolve()), int(sr))
    return _normalised(hrirs, sr)


def _normalised(hrirs, sr: int) -> HRIRSet:
    if not isinstance(hrirs, HRIRSet):
        raise HeadModelError(f"expected a SOFA path or an HRIRSet, got {type(hrirs).__name__}")
    hr = hrirs.resampled(sr)
    # level: the frontal direction's response has unit energy per ear (sets are comparable)
    e = np.mean(np.sum(hr.ir[hr.nearest(0.0, 0.0)] ** 2, axis=-1))
    if not e > 0:
        raise HeadModelError(f"{hr.name}: frontal response is silent")
    return HRIRSet(hr.ir / np.sqrt(e), hr.sr, hr.azimuth_deg, hr.elevation_deg, hr.distance_m,
                   hr.name, hr.sign_corrected)


class HRIRRenderer(Renderer):
    """A measured HRIR/BRIR set, nearest measured direction, anechoic (direct path only).

    Parameters
    ----------
    hrirs : HRIRSet or path of a SOFA file
        Resampled to the scene's rate; normalised so that the frontal response has unit energy.
    """

    name = "sofa"

    def __init__(self, scene: Scene, hrirs, *, yaw_step_deg: float = 1.0, c: float = SPEED_OF_SOUND):
        super().__init__(scene, yaw_step_deg=yaw_step_deg, c=c)
        self.hrirs = _as_hrirs(hrirs, self.sr)
        self._tree = cKDTree(direction_vector(self.hrirs.azimuth_deg, self.hrirs.elevation_deg))

    def nearest(self, az_deg, el_deg) -> np.ndarray:
        """Indices of the measured directions nearest to ego directions (deg)."""
        return self._tree.query(direction_vector(az_deg, el_deg))[1]

    def _ego(self, points: np.ndarray, poses: np.ndarray):
        """Ego (azimuth, elevation, distance) of room points (m, shape (n, 3)) for each pose."""
        head = np.asarray(self.scene.head_position)
        v = np.asarray(points) - head
        rots = np.stack([head_rotation(p, q) for p, q in poses])  # (m, 3, 3)
        ego = np.einsum("mji,nj->mni", rots, v)  # R^T v for each pose
        return vector_direction(ego)

    def keys(self, i, poses):
        poses = np.asarray(poses, dtype=np.float64)
        uniq, inv = np.unique(poses, axis=0, return_inverse=True)
        az, el, _ = self._ego(self.scene.position(i)[None, :], uniq)
        return self.nearest(az[:, 0], el[:, 0])[np.ravel(inv)].tolist()

    def _direct(self, idx: int, dist: float) -> np.ndarray:
        delay = int(round(dist / self.c * self.sr))
        h = self.hrirs.ir[idx]
        out = np.zeros((2, delay + h.shape[-1]))
        out[:, delay:] = h / max(dist, 0.1)
        return out

    def _build(self, i, key):
        return self._direct(int(key), float(np.linalg.norm(self.scene.position(i) - np.asarray(self.scene.head_position))))

    def diffuse_spectra(self, freqs_hz: np.ndarray):
        return diffuse_field_spectra(self.hrirs, freqs_hz)

    def head_model(self):
        return MeasuredHead.from_hrir(self.hrirs)


class HybridRenderer(HRIRRenderer):
    """A measured HRIR set plus image-source reflections of the room.

    The direct path goes through the measured HRIR nearest to the source's ego direction (the
    same as :class:`HRIRRenderer`). Every reflection arriving within :data:`EARLY_MS` ms of the
    direct path is rendered through the measured HRIR nearest to its own arrival direction
    (integer-sample delay, 1/r gain, wall damping from pyroomacoustics); later reflections are
    binned into 12 azimuth sectors of 30° on the horizontal plane, and each sector's impulse train
    goes through the HRIR at its centre. Reflections are computed for the head pose quantised to
    ``reflection_step_deg`` (5° by default: their directions matter far less than the direct
    path's), which keeps the number of responses a moving head needs small. The direct path and
    the reflections are two parts (:meth:`parts`), cached and crossfaded apart, so a change of
    the direct path's measured direction does not rebuild or re-convolve the reflections.
    """

    name = "sofa+room"

    def __init__(self, scene: Scene, hrirs, *, yaw_step_deg: float = 1.0, reflection_step_deg: float = 5.0,
                 c: float = SPEED_OF_SOUND):
        super().__init__(scene, hrirs, yaw_step_deg=yaw_step_deg, c=c)
        if not (math.isfinite(reflection_step_deg) and 0.05 <= reflection_step_deg <= 30.0):
            raise InputError(f"reflection_step_deg must be in [0.05, 30] degrees, got {reflection_step_deg}")
        self.reflection_step_deg = float(reflection_step_deg)

    def keys(self, i, poses):
        poses = np.asarray(poses, dtype=np.float64)
        direct = HRIRRenderer.keys(self, i, poses)
        q = np.round(poses / self.reflection_step_deg).astype(np.int64)
        return [(int(d), int(a), int(b)) for d, (a, b) in zip(direct, q, strict=True)]

    def parts(self, i, keys):
        # the direct path follows the measured directions, the reflections the 5 deg steps
        return [("direct", [k[0] for k in keys]), ("reflections", [(k[1], k[2]) for k in keys])]

    def _build(self, i, key):
        return self._sum_parts(i, key)

    def _build_part(self, i, part, key):
        imgs, damp = self._images(i)
        head = np.asarray(self.scene.head_position)
        dc = np.linalg.norm(imgs - head[:, None], axis=0)
        direct = int(np.argmin(dc))  # the source itself (order 0)
        if part == "direct":  # its pose-exact HRIR
            delay = int(np.round(dc[direct] / self.c * self.sr))
            return delay, damp[direct] / max(dc[direct], 0.1) * self.hrirs.ir[int(key)]
        if part != "reflections":
            return super()._build_part(i, part, key)
        qp, qt = key
        pose = np.array([[qp * self.reflection_step_deg, qt * self.reflection_step_deg]])
        az, el, dist = (a[0] for a in self._ego(imgs.T, pose))
        delay = np.round(dist / self.c * self.sr).astype(np.int64)
        taps = self.hrirs.ir.shape[-1]
        amp = damp / np.maximum(dist, 0.1)
        refl = np.ones(dist.size, bool)
        refl[direct] = False
        if not refl.any():  # anechoic
            return 0, np.zeros((2, 1))
        off = int(delay[refl].min())
        out = np.zeros((2, int(delay.max()) - off + taps + 1))
        early = refl & (delay <= delay[direct] + EARLY_MS * 1e-3 * self.sr)
        idx = self.nearest(az[early], el[early])
        k = np.arange(taps)
        pos = (delay[early][:, None] - off + k[None, :]).ravel()
        for ch in range(2):
            w = (amp[early][:, None] * self.hrirs.ir[idx, ch, :]).ravel()
            out[ch] += np.bincount(pos, weights=w, minlength=out.shape[1])[: out.shape[1]]
        late = refl & ~early
        if late.any():
            sector = np.floor((az[late] + 180.0) / 30.0).astype(np.int64) % 12
            centres = -180.0 + 15.0 + 30.0 * np.arange(12)
            sidx = self.nearest(centres, np.zeros(12))
            n_tr = int(delay.max()) - off + 1
            for s in np.unique(sector):
                m = sector == s
                train = np.bincount(delay[late][m] - off, weights=amp[late][m], minlength=n_tr)
                y = signal.fftconvolve(train[None, :], self.hrirs.ir[sidx[s]], axes=-1)
                out[:, : y.shape[1]] += y[:, : out.shape[1]]
        return off, out
