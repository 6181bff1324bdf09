"""Binaural rendering of a scene for a moving head, chunk by chunk, faster than real time.

Three heads (a registry, :data:`renderers`; pick one with :func:`make_renderer`):

``"icub"``       the iCub's free-field pair: two omni microphones 0.145 m apart on the head's
                 ear axis, in a pyroomacoustics image-source shoebox room (anechoic when RT60 = 0);
                 early reflections (first :data:`EARLY_MS` ms) with exact fractional delays at
                 every 1° of yaw, the late tail at every 5°.
``"sofa"``       a measured HRIR/BRIR set (SOFA), nearest measured direction, anechoic: the
                 direct path with 1/r gain and propagation delay.
``"sofa+room"``  a measured set plus image-source reflections: the direct path and every early
                 reflection (first :data:`EARLY_MS` ms) through the measured HRIR of its own
                 arrival direction; the late reflections grouped into 30° azimuth sectors on the
                 horizontal plane, each sector through one HRIR (a documented approximation of the
                 diffuse tail: its interaural cues are those of its sector, its spectrum that of
                 the horizontal plane). Reflections follow the head pose in 5° steps, the
                 direct path in the measured set's own steps.

The head rotates, so every response depends on the head pose. A renderer maps (source, pose) to a
*key* (the quantised yaw — 1° by default — or the nearest measured direction) and caches one
response per key. The mixer (:class:`SceneAudio`) cuts time into hops of :data:`HOP` samples on
the absolute sample clock, takes the pose at each hop, and where the key changes from one hop to
the next it crossfades the two responses' outputs over that hop (raised-cosine, the weights sum to
one): head motion never clicks. A response may come in *parts* keyed at different pose steps
(:meth:`Renderer.parts`: the free-field pair's early part and late tail, the measured head's direct
path and reflections); a moving head is mixed part by part, each crossfaded at its own key
changes, which equals crossfading the whole responses (the weights of a part that does not change
sum to one) but convolves the long reverberant tail once per stretch of its coarse key instead of
at every change of the direct path. Image sources depend on the source only (the head turns the
microphones, not the room), so they are computed once per source. Each output range is computed as the *valid* part of an FFT
convolution of the source's dry signal including the response's length of history, and the dry
signal is a pure function of the scene; so a chunk's output does not depend on how time was cut
into chunks, and for a still head chunked output equals one long render.

Diffuse noise: two independent excerpts of one real noise recording, shaped by filters designed
from the head's own diffuse-field response (:meth:`Renderer.diffuse_spectra`: each ear's power
and the interaural cross-spectrum of a spherically isotropic field, sinc(kd) coherence for the
free-field pair, the average over all measured directions for a SOFA set), so the ears receive
noise with the coherence of a real diffuse field. (A sum of a few point sources, as
:func:`speakerloc.audio.render.diffuse_noise` once built, is coherent at its few directions' delays:
GCC-PHAT locks onto them at 20 dB SNR; hence this construction, shared with that function.) The field is scaled once per
scene so that the talker-to-noise ratio at the ears is the scene's ``snr_db``: SNR = mean over
talkers of one talker's power at the ears while it speaks (both ears, head at rest) over the
noise field's power, :func:`speakerloc.audio.render.mix_at_snr`'s definition computed once per
scene instead of per chunk so that chunks mix with the same gain.

References
----------
J. B. Allen, D. A. Berkley, "Image method for efficiently simulating small-room acoustics",
JASA 65(4), 1979. R. Scheibler et al., "Pyroomacoustics", ICASSP 2018 (image sources, Sabine
inversion). T. I. Laakso et al., "Splitting the unit delay", IEEE SP Mag. 1996 (windowed-sinc
fractional delays). E. A. P. Habets, S. Gannot, "Generating sensor signals in isotropic noise
fields", JASA 122(6), 2007 (coherence-shaped noise).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy import signal
from scipy.spatial import cKDTree

from ..audio.headmodel import FreeFieldHead, HeadModel, MeasuredHead
from ..audio.hrir import HRIRSet, load_sofa
from ..audio.render import NOISE_TAPS, diffuse_field_spectra, diffuse_filters, free_field_spectra
from ..config import MIC_DISTANCE_M, SPEED_OF_SOUND
from ..errors import HeadModelError, InputError, SofaConventionWarning
from .scene import Scene, direction_vector, head_rotation, vector_direction

#: Hop (samples) at which the head pose is sampled; responses crossfade over one hop (5 ms at 48 kHz).
HOP = 240
#: Early part (ms after the direct path) rendered with exact fractional delays / per-image HRIRs.
EARLY_MS = 50.0
#: Half-length of the windowed-sinc fractional-delay filter (taps), as in pyroomacoustics.
FD_HALF = 40
#: Highest image-source order accepted (about 290 000 images); beyond it the room is refused.
MAX_ORDER = 60
#: Responses and response parts kept per renderer at most (least recently used dropped; the
#: memory bound :data:`RESPONSE_BYTES` usually binds first).
MAX_CACHED = 4096
#: Memory (bytes) for the cached responses per renderer (least recently used dropped): about 500
#: whole reverberant responses, or the early parts and late tails of 4 talkers over the neck's range.
RESPONSE_BYTES = 128 * 2**20
#: Memory (bytes) for the cached spectra of responses in the mixer (about 100 reverberant
#: responses at a 0.5 s read's FFT size).
SPECTRA_BYTES = 64 * 2**20


def _nbytes(entry) -> int:
    """Memory of a cached response: an array, or a part's (offset, array)."""
    return entry[1].nbytes if isinstance(entry, tuple) else entry.nbytes


def room_absorption(room, *, c: float = SPEED_OF_SOUND) -> tuple[float, int]:
    """Wall energy absorption and image order that give ``room.rt60_s`` in ``room.size_m``
    (Sabine's formula, :func:`pyroomacoustics.inverse_sabine`).

    Raises
    ------
    InputError
        The RT60 is too short for the room: even fully absorbing walls reverberate longer.
    """
    import pyroomacoustics as pra

    try:
        return pra.inverse_sabine(room.rt60_s, list(room.size_m), c=c)
    except ValueError as exc:
        raise InputError(
            f"RT60 {room.rt60_s} s cannot be reached in a {room.size_m} m room "
            f"(pyroomacoustics: {exc}): even fully absorbing walls reverberate longer; "
            "use a longer RT60, a smaller room, or RT60 0 (anechoic)"
        ) from exc


class Renderer:
    """Base class: binaural impulse responses of the scene's sources for any head pose.

    Subclasses implement :meth:`keys`, :meth:`_build`, :meth:`diffuse_spectra` and :meth:`head_model`;
    those whose response splits into parts that follow the pose at different steps also
    implement :meth:`parts` and :meth:`_build_part` (and build the whole as :meth:`_sum_parts`).

    Parameters
    ----------
    scene : Scene
    yaw_step_deg : float
        Quantisation of the head pose (deg) for the responses' cache.
    """

    name = "base"

    def __init__(self, scene: Scene, *, yaw_step_deg: float = 1.0, c: float = SPEED_OF_SOUND):
        if not isinstance(scene, Scene):
            raise InputError(f"scene must be a Scene, got {type(scene).__name__}")
        if not (math.isfinite(yaw_step_deg) and 0.05 <= yaw_step_deg <= 10.0):
            raise InputError(f"yaw_step_deg must be in [0.05, 10] degrees, got {yaw_step_deg}")
        self.scene, self.sr, self.c = scene, scene.sr, float(c)
        self.yaw_step_deg = float(yaw_step_deg)
        self._cache: OrderedDict = OrderedDict()
        self._cache_bytes = 0
        self._images_cache: dict = {}

    # -- interface -------------------------------------------------------------------------
    def keys(self, i: int, poses: np.ndarray) -> list:
        """Cache keys of source ``i`` for head poses ``poses`` (n, 2) = (pan, tilt) in degrees."""
        raise NotImplementedError

    def _build(self, i: int, key) -> np.ndarray:
        raise NotImplementedError

    def diffuse_spectra(self, freqs_hz: np.ndarray):
        """The head's response to a spherically isotropic (diffuse) field at frequencies (Hz).

        Returns
        -------
        p_left, p_right : ndarray, shape (bins,)
            Power at each ear (for unit-power noise from every direction).
        cross : ndarray, shape (bins,), complex
            Cross-spectrum E[L R*] between the ears.
        """
        raise NotImplementedError

    def head_model(self) -> HeadModel:
        """The ITD model of this head (what the audio attention should be given)."""
        raise NotImplementedError

    # -- shared ----------------------------------------------------------------------------
    def ir(self, i: int, key) -> np.ndarray:
        """Binaural response (2, taps) of source ``i`` for pose key ``key`` (cached)."""
        k = (i, ("full", key))
        h = self._cache.get(k)
        if h is None:
            h = self._build(i, key)
            self._store(i, ("full", key), h)
        self._cache.move_to_end(k)
        return h

    def _store(self, i: int, key, h) -> None:
        self._cache[(i, key)] = h
        self._cache_bytes += _nbytes(h)
        # least recently used goes first
        while (len(self._cache) > MAX_CACHED or self._cache_bytes > RESPONSE_BYTES) and len(self._cache) > 1:
            self._cache_bytes -= _nbytes(self._cache.popitem(last=False)[1])

    def parts(self, i: int, keys: list) -> list[tuple[str, list]]:
        """The response split into parts that change at different pose steps, for a moving head.

        Parameters
        ----------
        i : int
            Source index.
        keys : list
            Full-response keys (from :meth:`keys`) at successive hops.

        Returns
        -------
        list of (part, part_keys)
            Each part's own keys at the same hops; the parts' responses
            (:meth:`part_ir`) sum to :meth:`ir`. The base class has one part, the whole response.
        """
        return [("full", list(keys))]

    def part_ir(self, i: int, part: str, key) -> tuple[int, np.ndarray]:
        """One part of source ``i``'s response: (offset in samples, response (2, taps)), cached."""
        if part == "full":
            return 0, self.ir(i, key)
        k = ("part", part, key)
        got = self._cache.get((i, k))
        if got is None:
            got = self._build_part(i, part, key)
            self._store(i, k, got)
        self._cache.move_to_end((i, k))
        return got

    def _build_part(self, i: int, part: str, key) -> tuple[int, np.ndarray]:
        raise InputError(f"{self.name} renderer has no response part {part!r}")

    def _sum_parts(self, i: int, key) -> np.ndarray:
        """The whole response for ``key`` as the sum of its parts (so that both ways agree)."""
        parts = [self.part_ir(i, p, k) for p, (k,) in self.parts(i, [key])]
        out = np.zeros((2, max(o + h.shape[-1] for o, h in parts)))
        for o, h in parts:
            out[:, o : o + h.shape[-1]] += h
        return out


    def ir_at(self, i: int, pan_deg: float = 0.0, tilt_deg: float = 0.0) -> np.ndarray:
        """Binaural response (2, taps) of source ``i`` for one head pose."""
        return self.ir(i, self.keys(i, np.array([[pan_deg, tilt_deg]], dtype=np.float64))[0])

    def _images(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Image sources of source ``i`` (3, n) and their wall damping (n,), within the response length."""
        if i in self._images_cache:
            return self._images_cache[i]
        import pyroomacoustics as pra

        room, sc = self.scene.room, self.scene
        src = sc.position(i)
        head = np.asarray(sc.head_position)
        if room.rt60_s <= 0:
            imgs, damp = src[:, None], np.ones(1)
        else:
            e_abs, max_order = room_absorption(room, c=self.c)
            # images beyond direct + RT60 are cut anyway: no need for higher orders
            needed = int(np.ceil(room.rt60_s * self.c / min(room.size_m))) + 1
            max_order = min(int(max_order), needed)
            if max_order > MAX_ORDER:
                raise InputError(
                    f"RT60 {room.rt60_s} s in a {room.size_m} m room needs image sources of order "
                    f"{max_order} (> {MAX_ORDER}, about {4 * max_order**3 // 3:,} images); "
                    "use a shorter RT60 or a larger room"
                )
            r = pra.ShoeBox(list(room.size_m), fs=self.sr, materials=pra.Material(e_abs),
                            max_order=int(max_order), air_absorption=False)
            r.add_source(src)
            r.add_microphone(head)
            r.image_source_model()
            s = r.sources[0]
            imgs, damp = np.asarray(s.images, dtype=np.float64), np.asarray(s.damping, dtype=np.float64)[0]
            dist = np.linalg.norm(imgs - head[:, None], axis=0)
            # beyond direct + RT60 the tail is 60 dB down: cut it there
            keep = dist <= dist.min() + room.rt60_s * self.c
            imgs, damp = imgs[:, keep], damp[keep]
        self._images_cache[i] = (imgs, damp)
        return imgs, damp

    def _pan_keys(self, poses: np.ndarray) -> np.ndarray:
        return np.round(np.asarray(poses, dtype=np.float64)[:, 0] / self.yaw_step_deg).astype(np.int64)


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


@lru_cache(maxsize=8)
def _load_sofa_cached(path: str, sr: int) -> HRIRSet:
    import warnings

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


#: Registry of heads by name.
renderers: dict[str, type[Renderer]] = {
    "icub": FreeFieldRoomRenderer,
    "sofa": HRIRRenderer,
    "sofa+room": HybridRenderer,
}


def make_renderer(scene: Scene, head="icub", *, yaw_step_deg: float = 1.0, **kwargs) -> Renderer:
    """The renderer for a head: ``"icub"`` (free-field pair in the room), or a SOFA path / HRIRSet
    (``"sofa"`` when the room is anechoic, ``"sofa+room"`` otherwise).

    Raises
    ------
    HeadModelError
        Unknown head name, or a SOFA file that cannot be read.
    """
    if isinstance(head, str) and head in renderers and head != "icub":
        raise HeadModelError(f"head {head!r} needs a SOFA set: pass the SOFA path or an HRIRSet instead")
    if isinstance(head, str) and head == "icub":
        return FreeFieldRoomRenderer(scene, yaw_step_deg=yaw_step_deg, **kwargs)
    if isinstance(head, str) and not Path(head).suffix.lower() == ".sofa":
        raise HeadModelError(f"unknown head {head!r}: expected 'icub' or the path of a .sofa file")
    cls = HRIRRenderer if scene.room.rt60_s <= 0 else HybridRenderer
    return cls(scene, head, yaw_step_deg=yaw_step_deg, **kwargs)


def _fade_in(n: int) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(np.pi * (np.arange(n) + 0.5) / n)


class SceneAudio:
    """The binaural audio of a scene for a head trajectory, rendered on demand by sample range.

    Parameters
    ----------
    scene : Scene
    renderer : Renderer
    hop : int
        Pose sampling hop and crossfade length (samples).
    """

    def __init__(self, scene: Scene, renderer: Renderer, *, hop: int = HOP):
        if renderer.scene is not scene:
            raise InputError("the renderer was built for another scene")
        self.scene, self.renderer, self.hop = scene, renderer, int(hop)
        self._noise_firs = None
        self._spec: OrderedDict = OrderedDict()
        self._spec_bytes = 0
        self._noise_gain = None

    # -- noise ------------------------------------------------------------------------------
    def _diffuse_filters(self) -> np.ndarray:
        """The shaping FIRs (3, taps) of :func:`speakerloc.audio.render.diffuse_filters` for this head."""
        freqs = np.fft.rfftfreq(2 * NOISE_TAPS, 1.0 / self.scene.sr)
        return diffuse_filters(*self.renderer.diffuse_spectra(freqs), taps=NOISE_TAPS)

    def _noise(self, n0: int, n1: int) -> np.ndarray:
        """The unit diffuse noise field at the ears over ``[n0, n1)`` (before the SNR gain)."""
        sc = self.scene
        if sc.snr_db is None:
            return np.zeros((2, n1 - n0))
        if self._noise_firs is None:
            self._noise_firs = self._diffuse_filters()
        f = self._noise_firs
        L = f.shape[-1]
        x1 = sc.noise_stream(0, n0 - L + 1, n1)
        x2 = sc.noise_stream(1, n0 - L + 1, n1)
        y1 = self._valid_conv(x1, f[:2], "noise-1")  # (2, n): left, and x1's part of right
        y2 = self._valid_conv(x2, f[2:3], "noise-2")[0]
        return np.stack([y1[0], y1[1] + y2])

    def noise_field(self, n0: int, n1: int) -> np.ndarray:
        """The unit diffuse noise field at the ears (2, n1 - n0) over samples ``[n0, n1)``, before
        any SNR gain (for callers that mix at an SNR of their own definition)."""
        if self.scene.snr_db is None or not self.scene.noise:
            raise InputError("the scene has no noise recordings (snr_db None); no noise field to render")
        return self._noise(int(n0), int(n1))

    @property
    def noise_gain(self) -> float:
        """Gain applied to the unit noise field so that the talker-to-noise ratio is ``snr_db``."""
        if self._noise_gain is None:
            self._noise_gain = self._calibrate()
        return self._noise_gain

    def _calibrate(self) -> float:
        sc = self.scene
        if sc.snr_db is None:
            return 0.0
        powers = []
        for i, p in enumerate(sc.people):
            if not p.speaks:
                continue
            # the whole voice loop (up to 15 s): its power, not a lucky excerpt's
            x = p.talker.audio[: 15 * sc.sr]
            y = signal.fftconvolve(x[None, :], self.renderer.ir_at(i, 0.0, 0.0), axes=-1)[:, : x.size]
            powers.append(np.mean(y**2))
        if not powers:
            # nobody speaks (silent faces only): relative to a voice at its normal level at 1 m
            from .voices import LEVEL_RMS

            powers = [LEVEL_RMS**2]
        pn = float(np.mean(self._noise(0, 5 * sc.sr) ** 2))
        if not pn > 0:
            raise InputError("the noise recording is silent; cannot mix it at an SNR")
        return float(np.sqrt(np.mean(powers) / (pn * 10 ** (sc.snr_db / 10))))

    # -- sources ----------------------------------------------------------------------------
    def _stretches(self, keys: list, j0: int, n0: int, n1: int) -> list:
        """Where each key sounds over [n0, n1), hop by hop: ``(key, s, e, w)`` with ``[s, e)``
        relative to ``n0`` and ``w`` its weights there (1 in its hops, raised-cosine ramps at
        changes; ``None`` when all ones). ``keys[0]`` is the key of the hop before ``n0``'s."""
        H = self.hop
        if all(k == keys[0] for k in keys):  # still head (the common case): one response
            return [(keys[0], 0, n1 - n0, None)]
        ramp = _fade_in(H)
        done, live = [], {}  # live: key -> [start, length, ramps as (position, weights)]

        def close(key):
            s0, n, ramps = live.pop(key)
            w = None
            if ramps:
                w = np.ones(n)
                for pos, r in ramps:
                    w[pos : pos + r.size] = r
            done.append((key, s0, s0 + n, w))

        for jj in range(1, len(keys)):
            j = j0 + jj - 1
            a, b = max(j * H, n0), min((j + 1) * H, n1)
            if b <= a:
                continue
            k, kp = keys[jj], keys[jj - 1]
            if k == kp:
                active = {k: None}
            else:
                r = ramp[a - j * H : b - j * H]
                active = {k: r, kp: 1.0 - r}
            for key in [q for q in live if q not in active]:
                close(key)
            for key, r in active.items():
                st = live.get(key)
                if st is None:
                    st = live[key] = [a - n0, 0, []]
                if r is not None:
                    st[2].append((st[1], r))
                st[1] += b - a
        for key in list(live):
            close(key)
        return done

    def _valid_conv(self, x: np.ndarray, h: np.ndarray, ckey) -> np.ndarray:
        """Valid part of ``x (n,) * h (k, L)``: (k, n - L + 1). Response spectra are cached
        (least recently used dropped beyond :data:`SPECTRA_BYTES`): a still head convolves every
        chunk with the same response at the same FFT size, and a head sweeping back and forth
        meets the same poses again. FFT sizes are rounded up to a multiple of 1024 so that
        stretches of slightly different lengths share them."""
        from scipy import fft as sfft

        L = h.shape[-1]
        m = x.size - L + 1
        nfft = sfft.next_fast_len(-(-x.size // 1024) * 1024, real=True)
        k = (ckey, nfft)
        H = self._spec.get(k)
        if H is None:
            H = self._spec[k] = sfft.rfft(h, nfft, axis=-1)
            self._spec_bytes += H.nbytes
            while self._spec_bytes > SPECTRA_BYTES and len(self._spec) > 1:
                self._spec_bytes -= self._spec.pop(next(iter(self._spec))).nbytes
        else:
            self._spec.move_to_end(k)
        return sfft.irfft(sfft.rfft(x, nfft) * H, nfft, axis=-1)[:, L - 1 : L - 1 + m]

    def render_source(self, i: int, n0: int, n1: int, pose_fn) -> np.ndarray:
        """Binaural image (2, n1 - n0) of source ``i`` over samples ``[n0, n1)`` (no noise).

        A head that keeps one pose key over the range (and the hop before it) is rendered with
        the whole response in one convolution. A moving head is rendered part by part
        (:meth:`Renderer.parts`), each part crossfaded at its own key changes, so a part that
        changes rarely (the long late tail) is convolved once per stretch of its key instead of
        once per change of the direct path. The parts sum to the whole response, so the two
        ways agree to rounding and a head that stops or starts does not click.
        """
        sc, H = self.scene, self.hop
        out = np.zeros((2, n1 - n0))
        if not sc.people[i].sounds or n1 <= n0:
            return out
        j0, j1 = n0 // H, -(-n1 // H)
        times = np.arange(j0 - 1, j1) * H / sc.sr
        poses = np.asarray(pose_fn(times), dtype=np.float64).reshape(-1, 2)
        keys = self.renderer.keys(i, poses)
        if all(k == keys[0] for k in keys):
            parts = [("full", keys)]
        else:
            parts = self.renderer.parts(i, keys)
        jobs = []  # (out slice start, end, part, key, dry start, response, weights)
        for part, pkeys in parts:
            for key, s, e, w in self._stretches(pkeys, j0, n0, n1):
                off, h = self.renderer.part_ir(i, part, key)
                a = n0 + s - off  # the dry sample the part's first tap hears at the stretch start
                if sc.is_silent(i, a - h.shape[-1] + 1, a + (e - s)):
                    continue
                jobs.append((s, e, part, key, a, h, w))
        if not jobs:
            return out
        # one read of the dry signal for all stretches (a pure function of the scene: slices of
        # it equal separate reads)
        lo = min(a - h.shape[-1] + 1 for _, _, _, _, a, h, _ in jobs)
        hi = max(a + (e - s) for s, e, _, _, a, _, _ in jobs)
        dry = sc.dry(i, lo, hi)
        for s, e, part, key, a, h, w in jobs:
            x = dry[a - h.shape[-1] + 1 - lo : a + (e - s) - lo]
            y = self._valid_conv(x, h, (i, part, key))
            out[:, s:e] += y if w is None else y * w
        return out

    def render(self, n0: int, n1: int, pose_fn, *, noise: bool = True) -> np.ndarray:
        """The ears' signals (2, n1 - n0) over samples ``[n0, n1)``: every source plus the noise.

        Parameters
        ----------
        n0, n1 : int
            Absolute sample range (sample 0 = scene time 0).
        pose_fn : callable
            ``pose_fn(times)`` → (n, 2) head (pan, tilt) in degrees at times (s).
        noise : bool
            Add the diffuse noise (when the scene has some).
        """
        n0, n1 = int(n0), int(n1)
        if n1 < n0:
            raise InputError(f"sample range [{n0}, {n1}) is reversed")
        out = np.zeros((2, n1 - n0))
        for i in range(len(self.scene.people)):
            out += self.render_source(i, n0, n1, pose_fn)
        if noise and self.scene.snr_db is not None and n1 > n0:
            g = self.noise_gain
            if g > 0:
                out += g * self._noise(n0, n1)
        return out
