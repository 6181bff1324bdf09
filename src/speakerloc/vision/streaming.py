"""Faces frame by frame: the streaming form of :func:`speakerloc.vision.tracks.track_faces`.

:class:`StreamingFaceTracker` finds faces, 68 landmarks and the mouth area in one image at a time
with track ids that stay stable across frames; it is the ``face_detector`` of a
:class:`~speakerloc.robot.yarp.YarpRobot` (:func:`make_face_detector`).
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from ..errors import InputError
from .faces import make_backend
from .frames import Face
from .mouth import inter_ocular, mouth_area
from .tracks import TrackState, box_iou, match_detections

__all__ = ["StreamingFaceTracker", "make_face_detector"]


class StreamingFaceTracker:
    """Faces, 68 landmarks and mouth area in one image at a time, with stable track ids.

    The per-frame logic of :func:`speakerloc.vision.tracks.track_faces` (detector every
    ``detect_every`` frames, greedy IoU matching, landmarks on every frame, the detector box
    re-derived from the landmarks in between), kept alive between calls. What the batch tracker
    does after the fact, this one does at once: a track is *reported* only while a detection
    confirmed it within the last ``detect_every`` frames (the batch version deletes a finished
    track's frames after its last detection), and it keeps its id through ``max_missed``
    unconfirmed detection rounds, so a face missed once comes back under the same id.

    Parameters
    ----------
    backend : str or FaceBackend
        ``"dlib"`` (see :data:`speakerloc.vision.faces.BACKENDS`) or an instance.
    detect_every : int
        Run the detector on every ``detect_every``-th frame.
    max_faces : int
        At most this many faces tracked at once.
    max_missed : int
        Detection rounds a track survives without a match.

    Examples
    --------
    >>> det = StreamingFaceTracker()                     # doctest: +SKIP
    >>> YarpRobot("/icub", face_detector=det)            # doctest: +SKIP
    """

    def __init__(self, backend="dlib", *, detect_every: int = 5, max_faces: int = 8, max_missed: int = 3):
        for name, v, lo in (("detect_every", detect_every, 1), ("max_faces", max_faces, 1),
                            ("max_missed", max_missed, 0)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise InputError(f"{name} must be an integer >= {lo}, got {v!r}")
        self.backend = make_backend(backend) if isinstance(backend, str) else backend
        self.detect_every = int(detect_every)
        self.max_faces = int(max_faces)
        self.max_missed = int(max_missed)
        self.reset()

    def reset(self) -> None:
        """Forget every track (ids restart at 0)."""
        self._live: list = []
        self._i = 0
        self._next_id = 0
        self._size = None

    def __call__(self, image: np.ndarray) -> tuple[Face, ...]:
        """The faces in one RGB image ``(H, W, 3)`` uint8, as :class:`~speakerloc.robot.base.Face`.

        Raises
        ------
        InputError
            Not an ``(H, W, 3)`` uint8 image.
        """


        rgb = np.asarray(image)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise InputError(f"image must be (H, W, 3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
        h, w = rgb.shape[:2]
        if self._size is not None and self._size != (w, h):
            self.reset()  # the camera changed resolution: the boxes mean nothing any more
        self._size = (w, h)
        i = self._i
        self._i += 1
        gray = np.ascontiguousarray(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY))
        detected: dict[int, np.ndarray] = {}
        live = self._live
        if i % self.detect_every == 0:
            dets = self.backend.detect(gray)
            matched_t, matched_d, detected = match_detections(live, dets, i)
            keep = []
            for a, tr in enumerate(live):
                if a not in matched_t:
                    tr.missed += 1
                    if tr.missed > self.max_missed:
                        continue
                keep.append(tr)
            live = keep
            for b, d in enumerate(dets):
                if b in matched_d or len(live) >= self.max_faces:
                    continue
                if live and box_iou(d[None], np.stack([tr.box for tr in live])).max() > 0.1:
                    continue  # a second box on a face already tracked
                tr = TrackState(self._next_id, d.copy(), i)
                self._next_id += 1
                live.append(tr)
                detected[tr.id] = d
        out, keep = [], []
        for tr in live:
            lm = self.backend.landmarks(gray, tr.box)
            if tr.id in detected:
                tr.set_reference(detected[tr.id], lm)
            box = tr.box.copy()
            nb = tr.box_from(lm)
            cx, cy = nb[0] + nb[2] / 2, nb[1] + nb[3] / 2
            if not (0 <= cx < w and 0 <= cy < h) or nb[2] < 8 or inter_ocular(lm) < 2:
                continue  # the face left the image or collapsed: the track is lost
            tr.box = nb
            keep.append(tr)
            if i - tr.last_detected < self.detect_every:
                out.append(Face(track_id=int(tr.id), box=tuple(float(v) for v in box),
                                mouth_area=float(mouth_area(lm)), landmarks=lm))
        self._live = keep
        return tuple(out)


def make_face_detector(kind="dlib", **kwargs) -> Callable[[np.ndarray], tuple[Face, ...]] | None:
    """A ``face_detector`` for :class:`~speakerloc.robot.yarp.YarpRobot`.

    Parameters
    ----------
    kind : {"dlib", "none"} or callable
        ``"dlib"``: a :class:`StreamingFaceTracker`; ``"none"``/``None``: no faces (images only);
        a callable is returned as it is.
    """
    if kind is None or kind == "none":
        return None
    if callable(kind):
        return kind
    if kind == "dlib":
        return StreamingFaceTracker("dlib", **kwargs)
    raise InputError(f"face detector {kind!r}: expected 'dlib', 'none' or a callable image -> faces")
