"""Face tracks over a video: boxes, 68 landmarks and mouth area per person, at the full frame rate.

Detection (the slow part) runs every ``detect_every`` frames on a downscaled image; in between,
each face's box is carried forward from its own landmarks (the shape predictor is fast and runs
on every frame inside the tracked box), so the mouth is measured at the camera's rate. Detections
are matched to tracks by box overlap (IoU), giving each person one ``track_id``.

A cache (:func:`cached_face_tracks`) stores the result as ``.npz`` keyed by the file's sha256
and the extractor version, because simulators reuse the same clips' tracks many times.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..atomic import atomic_path
from ..errors import InputError, VideoInputError
from .faces import DETECT_HEIGHT, FaceBackend, make_backend
from .mouth import inter_ocular, mouth_area
from .video import iter_frames, probe

#: Bumped whenever the extraction changes its output; part of the cache key. "3": frames shorter
#: than ``DETECT_HEIGHT`` are detected scaled up to it again (a "2" cache may hold either).
EXTRACTOR_VERSION = "3"
CACHE_ENV = "SPEAKERLOC_CACHE"


@dataclass(frozen=True, eq=False)
class FaceTrack:
    """One person across the video. Every array has one row per video frame.

    Attributes
    ----------
    track_id : int
    t : ndarray, shape (n,)
        Frame times (s), the same as :attr:`FaceTracks.times`.
    mouth_area : ndarray, shape (n,), float64
        Inner-lip area / inter-ocular distance² (dimensionless); NaN where the face is missing.
    boxes : ndarray, shape (n, 4), float64
        ``(x, y, w, h)`` px, origin top-left; NaN where missing.
    landmarks : ndarray, shape (n, 68, 2), float32
        ``(x, y)`` px of the 68 points; NaN where missing.
    """

    track_id: int
    t: np.ndarray
    mouth_area: np.ndarray
    boxes: np.ndarray
    landmarks: np.ndarray

    @property
    def present(self) -> np.ndarray:
        """Boolean mask ``(n,)``: frames where the face was measured."""
        return np.isfinite(self.mouth_area)

    @property
    def coverage(self) -> float:
        """Fraction of frames where the face was measured."""
        return float(np.mean(self.present)) if len(self.t) else 0.0

    def median_box(self) -> tuple[float, float, float, float]:
        """Median ``(x, y, w, h)`` px over the frames where the face was measured."""
        b = self.boxes[self.present]
        if len(b) == 0:
            return (float("nan"),) * 4
        return tuple(float(v) for v in np.median(b, axis=0))


@dataclass(frozen=True, eq=False)
class FaceTracks:
    """Every face track of one video.

    Attributes
    ----------
    frame_size : (int, int)
        ``(width, height)`` px.
    fps : float
        Mean frame rate measured from the timestamps (frames/s).
    times : ndarray, shape (n_frames,)
        Presentation time (s) of every frame.
    tracks : tuple of FaceTrack
        Ordered by first appearance; empty when no face was found.
    source : str
        What was processed (file name), for messages.
    meta : dict
        Extractor settings and version.
    """

    frame_size: tuple[int, int]
    fps: float
    times: np.ndarray
    tracks: tuple[FaceTrack, ...]
    source: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(len(self.times))

    def track(self, track_id: int) -> FaceTrack:
        for tr in self.tracks:
            if tr.track_id == track_id:
                return tr
        raise InputError(f"no face track {track_id} in {self.source or 'these tracks'}; "
                         f"ids are {[t.track_id for t in self.tracks]}")

    # -- persistence -------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write to ``path`` (.npz), atomically."""
        path = Path(path)
        k, n = len(self.tracks), self.n_frames
        meta = dict(self.meta, frame_size=list(self.frame_size), fps=self.fps, source=self.source)
        arrays = dict(
            meta=np.array(json.dumps(meta)),
            times=self.times,
            ids=np.array([t.track_id for t in self.tracks], dtype=np.int64),
            mouth=np.stack([t.mouth_area for t in self.tracks]) if k else np.zeros((0, n)),
            boxes=np.stack([t.boxes for t in self.tracks]) if k else np.zeros((0, n, 4)),
            landmarks=(np.stack([t.landmarks for t in self.tracks]) if k
                       else np.zeros((0, n, 68, 2), np.float32)),
        )
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path) -> FaceTracks:
        """Read what :meth:`save` wrote."""
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                times = z["times"]
                tracks = tuple(
                    FaceTrack(int(i), times, m, b, lm)
                    for i, m, b, lm in zip(z["ids"], z["mouth"], z["boxes"], z["landmarks"], strict=True)
                )
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"{path} is not a face-track file written by speakerloc: {exc}") from exc
        fw, fh = meta.pop("frame_size")
        return cls((int(fw), int(fh)), float(meta.pop("fps")), times, tracks,
                   source=meta.pop("source", ""), meta=meta)


# -- tracking -----------------------------------------------------------------------------------
def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix between boxes ``a (k, 4)`` and ``b (m, 4)`` (x, y, w, h)."""
    ax0, ay0, ax1, ay1 = a[:, 0:1], a[:, 1:2], a[:, 0:1] + a[:, 2:3], a[:, 1:2] + a[:, 3:4]
    bx0, by0, bx1, by1 = b[:, 0], b[:, 1], b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.clip(np.minimum(ax1, bx1) - np.maximum(ax0, bx0), 0, None)
    ih = np.clip(np.minimum(ay1, by1) - np.maximum(ay0, by0), 0, None)
    inter = iw * ih
    union = a[:, 2:3] * a[:, 3:4] + b[:, 2] * b[:, 3] - inter
    return inter / np.maximum(union, 1e-9)


def _lm_bbox(lm: np.ndarray) -> np.ndarray:
    lo, hi = lm.min(axis=0), lm.max(axis=0)
    return np.array([lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]], dtype=np.float64)


class TrackState:
    """Live state of one track while the video is processed."""

    def __init__(self, tid: int, box: np.ndarray, frame: int):
        self.id = tid
        self.box = box
        self.ref: np.ndarray | None = None  # detector box relative to the landmark bbox
        self.missed = 0
        self.last_detected = frame
        self.rows: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def set_reference(self, det_box: np.ndarray, lm: np.ndarray) -> None:
        lb = _lm_bbox(lm)
        lw, lh = max(lb[2], 1.0), max(lb[3], 1.0)
        dc = det_box[:2] + det_box[2:] / 2
        lc = lb[:2] + lb[2:] / 2
        self.ref = np.array([(dc[0] - lc[0]) / lw, (dc[1] - lc[1]) / lh, det_box[2] / lw, det_box[3] / lh])

    def box_from(self, lm: np.ndarray) -> np.ndarray:
        lb = _lm_bbox(lm)
        lw, lh = max(lb[2], 1.0), max(lb[3], 1.0)
        lc = lb[:2] + lb[2:] / 2
        c = lc + self.ref[:2] * (lw, lh)
        wh = self.ref[2:] * (lw, lh)
        return np.concatenate([c - wh / 2, wh])


def match_detections(live, dets, frame_index: int, *, min_iou: float = 0.3):
    """Greedy IoU matching of new detections to live tracks (best overlap first).

    Matched tracks take the detection's box, reset their miss count and remember
    ``frame_index``; the batch tracker and the live loop's streaming tracker share this.

    Returns
    -------
    matched_tracks, matched_detections : set of int
        Indices into ``live`` and ``dets``.
    detected : dict
        Track id -> the detection box it was matched to.
    """
    matched_t, matched_d, detected = set(), set(), {}
    if len(live) and len(dets):
        iou = box_iou(np.stack([tr.box for tr in live]), dets)
        for flat in np.argsort(-iou, axis=None):
            a, b = np.unravel_index(flat, iou.shape)
            if iou[a, b] < min_iou:
                break
            if a in matched_t or b in matched_d:
                continue
            matched_t.add(a)
            matched_d.add(b)
            live[a].box = dets[b].copy()
            live[a].missed = 0
            live[a].last_detected = frame_index
            detected[live[a].id] = dets[b]
    return matched_t, matched_d, detected


def track_faces(
    frames: Iterable[tuple[float, np.ndarray]],
    *,
    backend: str | FaceBackend = "dlib",
    detect_every: int = 5,
    max_faces: int = 8,
    min_track_s: float = 0.4,
    max_missed: int = 3,
    n_frames: int | None = None,
    progress: Callable[[int, int | None], None] | None = None,
    source: str = "",
) -> FaceTracks:
    """Track faces and measure mouth area over frames given as ``(t, rgb)`` pairs.

    Parameters
    ----------
    frames : iterable of (float, ndarray (H, W, 3) uint8)
        Time (s) and RGB image of each frame, in time order (e.g. :func:`~.video.iter_frames`).
    backend : str or FaceBackend
        ``"dlib"`` (see :data:`~.faces.BACKENDS`) or an instance.
    detect_every : int
        Run the detector on every ``detect_every``-th frame; landmarks run on every frame.
    max_faces : int
        At most this many faces tracked at once (the largest detections win).
    min_track_s : float
        Tracks shorter than this (s) are dropped as spurious detections.
    max_missed : int
        A track survives this many detection rounds that do not find it; when it is then
        dropped, its frames after its last detection are cleared (the landmarks there were
        following nothing).
    n_frames : int, optional
        Expected frame count, for ``progress``.
    progress : callable (done, total) -> None, optional
        Called after every frame.

    Returns
    -------
    FaceTracks
    """

    if int(detect_every) < 1:
        raise InputError(f"detect_every must be >= 1, got {detect_every}")
    if int(max_faces) < 1:
        raise InputError(f"max_faces must be >= 1, got {max_faces}")
    be = make_backend(backend) if isinstance(backend, str) else backend
    times: list[float] = []
    live: list[TrackState] = []
    done: list[TrackState] = []
    next_id = 0
    size = None

    def finish(tr: TrackState) -> None:
        # frames after the last detection that matched were tracked on landmarks alone
        for f in [f for f in tr.rows if f >= tr.last_detected + detect_every]:
            del tr.rows[f]
        done.append(tr)

    for i, (t, rgb) in enumerate(frames):
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise VideoInputError(f"frame {i} must be (H, W, 3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
        h, w = rgb.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise VideoInputError(f"frame {i} is {w}x{h}, earlier frames were {size[0]}x{size[1]}")
        # dlib silently returns garbage for non-contiguous views (e.g. a flipped array)
        gray = np.ascontiguousarray(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY))
        times.append(float(t))
        detected: dict[int, np.ndarray] = {}
        if i % detect_every == 0:
            dets = be.detect(gray)
            matched_t, matched_d, detected = match_detections(live, dets, i)
            keep = []
            for a, tr in enumerate(live):
                if a not in matched_t:
                    tr.missed += 1
                    if tr.missed > max_missed:
                        finish(tr)
                        continue
                keep.append(tr)
            live = keep
            for b, d in enumerate(dets):
                if b in matched_d or len(live) >= max_faces:
                    continue
                if live and box_iou(d[None], np.stack([tr.box for tr in live])).max() > 0.1:
                    continue  # a second box on a face already tracked
                tr = TrackState(next_id, d.copy(), i)
                next_id += 1
                live.append(tr)
                detected[tr.id] = d
        keep = []
        for tr in live:
            lm = be.landmarks(gray, tr.box)
            if tr.id in detected:
                tr.set_reference(detected[tr.id], lm)
            tr.rows[i] = (lm, tr.box.copy())
            nb = tr.box_from(lm)
            # a box that left the image or collapsed is a lost face
            cx, cy = nb[0] + nb[2] / 2, nb[1] + nb[3] / 2
            if not (0 <= cx < w and 0 <= cy < h) or nb[2] < 8 or inter_ocular(lm) < 2:
                del tr.rows[i]
                finish(tr)
                continue
            tr.box = nb
            keep.append(tr)
        live = keep
        if progress is not None:
            progress(i + 1, n_frames)
    if size is None:
        raise VideoInputError(f"{source or 'video'}: no frames to track faces in")
    for tr in live:
        done.append(tr)  # tracks alive at the end keep their last frames
    t_arr = np.asarray(times, dtype=np.float64)
    n = len(t_arr)
    fps = float((n - 1) / (t_arr[-1] - t_arr[0])) if n > 1 and t_arr[-1] > t_arr[0] else 0.0
    out = []
    for tr in sorted(done, key=lambda tr: tr.id):
        if not tr.rows:
            continue
        idx = np.fromiter(tr.rows, dtype=np.int64)
        if n > 1 and (t_arr[idx.max()] - t_arr[idx.min()]) < min_track_s:
            continue
        lms = np.full((n, 68, 2), np.nan, dtype=np.float32)
        boxes = np.full((n, 4), np.nan)
        for f, (lm, box) in tr.rows.items():
            lms[f] = lm
            boxes[f] = box
        out.append(FaceTrack(len(out), t_arr, mouth_area(lms), boxes, lms))
    meta = dict(version=EXTRACTOR_VERSION, backend=be.name, detect_every=int(detect_every),
                max_faces=int(max_faces), detect_height=getattr(be, "detect_height", DETECT_HEIGHT))
    return FaceTracks(size, fps, t_arr, tuple(out), source=source, meta=meta)


def extract_face_tracks(
    video_path,
    *,
    backend: str = "dlib",
    detect_every: int = 5,
    max_faces: int = 8,
    progress: Callable[[int, int | None], None] | None = None,
    **kwargs,
) -> FaceTracks:
    """Decode a video file and track every face's mouth area at the full frame rate.

    Parameters
    ----------
    video_path : str or Path
    backend, detect_every, max_faces, progress
        See :func:`track_faces` (other keywords are passed on to it).

    Returns
    -------
    FaceTracks
        ``tracks`` is empty when the video shows no face (not an error: check ``len(tracks)``).

    Raises
    ------
    VideoInputError
        Missing, unreadable or corrupt file; no video frame.
    """

    info = probe(video_path)
    return track_faces(
        iter_frames(video_path), backend=backend, detect_every=detect_every, max_faces=max_faces,
        n_frames=info.n_frames or None, progress=progress, source=Path(video_path).name, **kwargs,
    )


def cache_folder(cache_dir=None) -> Path:
    """The face-track cache folder: ``cache_dir``, ``$SPEAKERLOC_CACHE`` or ``~/.cache/speakerloc``."""
    d = Path(cache_dir) if cache_dir is not None else Path(
        os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "speakerloc")
    return d.expanduser() / "face_tracks"


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cached_face_tracks(
    video_path,
    *,
    cache_dir=None,
    backend: str = "dlib",
    detect_every: int = 5,
    max_faces: int = 8,
    progress: Callable[[int, int | None], None] | None = None,
) -> FaceTracks:
    """:func:`extract_face_tracks` with an on-disk cache.

    The entry is ``<cache>/face_tracks/<sha256 of the file>-v<EXTRACTOR_VERSION>-<settings>.npz``
    under ``cache_dir``, ``$SPEAKERLOC_CACHE`` or ``~/.cache/speakerloc``; written atomically, so
    an interrupted run leaves no half-written entry. An unreadable entry is recomputed.
    """
    p = Path(video_path)
    if not p.is_file():
        raise VideoInputError(f"video file {p} does not exist")
    d = cache_folder(cache_dir)
    key = f"{file_sha256(p)}-v{EXTRACTOR_VERSION}-{backend}-d{int(detect_every)}-m{int(max_faces)}"
    entry = d / f"{key}.npz"
    if entry.exists():
        try:
            ft = FaceTracks.load(entry)
            return FaceTracks(ft.frame_size, ft.fps, ft.times, ft.tracks, source=p.name, meta=ft.meta)
        except InputError as exc:  # truncated or foreign: a cache miss, rebuilt (and replaced) below
            warnings.warn(f"face-track cache entry {entry} is unreadable ({exc}); recomputing it",
                          RuntimeWarning, stacklevel=2)
    ft = extract_face_tracks(p, backend=backend, detect_every=detect_every, max_faces=max_faces,
                             progress=progress)
    d.mkdir(parents=True, exist_ok=True)
    ft.save(entry)
    return ft
