"""The base of the scene's binaural renderers (:class:`Renderer`): one binaural impulse response
per source and head pose, cached by pose key (least recently used dropped), with the image
sources of a room computed once per source.

The heads built on it are in :mod:`.freefield` (the iCub's pair in a room) and :mod:`.measured`
(SOFA sets, with or without a room); :mod:`.acoustics` picks one (:func:`~.acoustics.make_renderer`)
and mixes a moving head's audio (:class:`~.acoustics.SceneAudio`).
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from ..audio.headmodel import HeadModel
from ..config import SPEED_OF_SOUND
from ..errors import InputError
from .scene import Scene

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
    import pyroomacoustics as pra  # lazy: 0.26 s to import, needed by reverberant rooms only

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
            import pyroomacoustics as pra  # lazy: 0.26 s to import, needed by reverberant rooms only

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
