"""Vision: video+audio decoding with timestamps, faces, 68 landmarks, mouth area, face tracks, face grid.

Public API (stable; the world simulator and the CLI use it):

- :func:`read_av`, :func:`read_audio`, :func:`iter_frames`, :func:`read_frames`, :func:`probe`,
  :class:`VideoInfo`, :class:`VideoStream` (decoding, times in s from the container start)
- :func:`extract_face_tracks`, :func:`cached_face_tracks`, :func:`track_faces`,
  :class:`FaceTracks`, :class:`FaceTrack`, :data:`EXTRACTOR_VERSION`
- :func:`mouth_area`, :func:`inner_lip_area`, :func:`inter_ocular`
- :func:`letterbox`, :data:`BACKENDS`, :func:`make_backend`
- :mod:`speakerloc.vision.compose`: two-speaker scenes from real clips
- :func:`face_grid` (the paper's face grid M)
"""

from .faces import BACKENDS, FaceBackend, letterbox, make_backend
from .grid import face_grid
from .mouth import inner_lip_area, inter_ocular, mouth_area
from .tracks import (
    EXTRACTOR_VERSION,
    FaceTrack,
    FaceTracks,
    cached_face_tracks,
    extract_face_tracks,
    track_faces,
)
from .video import VideoInfo, VideoStream, iter_frames, probe, read_audio, read_av, read_frames

__all__ = [
    "BACKENDS", "EXTRACTOR_VERSION", "FaceBackend", "FaceTrack", "FaceTracks", "VideoInfo",
    "VideoStream", "cached_face_tracks", "extract_face_tracks", "face_grid", "inner_lip_area",
    "inter_ocular", "iter_frames", "letterbox", "make_backend", "mouth_area", "probe",
    "read_audio", "read_av", "read_frames", "track_faces",
]
