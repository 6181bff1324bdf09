"""Real voices and real mouths for the simulated people.

A *talker* is one real talking-face clip (``../shared/data/av``, or ``$SPEAKERLOC_DATA/av``): its own
audio track and the mouth-area track of its face, extracted once by :mod:`speakerloc.vision` (dlib 68-point landmarks)
and cached on disk. The simulator plays the clip's voiced stretch in a loop during the person's
turns and shows, at the same clip time, the mouth area that was measured on the real face, so the
speech–mouth correlation seen by the robot has the statistics of real recordings.
While the person is silent the camera shows mouth areas taken from the clip's own silent frames
(real closed-mouth samples), never a synthetic signal.

A *voice* is a real speech recording (``../shared/data/speech``) without a face: a hidden
talker or a radio. Real noise recordings (``../shared/data/noise``) feed the diffuse background
(both under ``$SPEAKERLOC_DATA`` when it is set).

All audio leaves this module mono, float64, at the requested rate (48 kHz by default), normalised
to :data:`LEVEL_RMS` over its voiced stretch so that scenes mix at known levels.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..config import SR
from ..errors import AudioInputError, DataNotFoundError, InputError

#: RMS (full scale) of every voice over its voiced stretch, before distance attenuation.
LEVEL_RMS = 0.03
#: Frames whose energy is this far (dB) below the clip's loudest frame count as silence.
SILENCE_DB = 30.0
#: Margin (s) kept around the voiced stretch when a clip is trimmed.
TRIM_MARGIN_S = 0.08


@dataclass(frozen=True, eq=False)
class Talker:
    """One real voice, with the mouth track of its face when it has one.

    Attributes
    ----------
    name : str
        The source file's stem (also the person's identity in a scene).
    audio : ndarray, shape (samples,)
        The voiced stretch of the recording, mono at ``sr``, RMS :data:`LEVEL_RMS`; played in a loop.
    sr : int
        Sample rate (Hz).
    mouth_t : ndarray, shape (frames,) or None
        Times (s) of the mouth samples on the loop's clock (0 = first sample of ``audio``).
    mouth_area : ndarray, shape (frames,) or None
        Normalised inner-lip area measured on the real face (NaN where the face was missed).
    idle_area : ndarray, shape (k,) or None
        Mouth areas of the clip's silent frames (shown while the person does not speak).
    landmarks, idle_landmarks : ndarray, shape (frames, 68, 2) / (k, 68, 2), or None
        The real 68 landmarks of the same frames, in face-box units: centred on the box centre
        and divided by the box width (a similarity transform, so the mouth area computed from
        them is unchanged). NaN where the face was missed.
    fps : float
        Camera rate of the clip (frames/s).
    source : str
        Path of the recording.
    """

    name: str
    audio: np.ndarray
    sr: int
    mouth_t: np.ndarray | None = None
    mouth_area: np.ndarray | None = None
    idle_area: np.ndarray | None = None
    landmarks: np.ndarray | None = None
    idle_landmarks: np.ndarray | None = None
    fps: float = 25.0
    source: str = ""

    @property
    def has_face(self) -> bool:
        return self.mouth_area is not None

    @property
    def duration(self) -> float:
        """Length (s) of the voice loop."""
        return self.audio.size / self.sr

    def samples(self, offset: int, n: int) -> np.ndarray:
        """``n`` samples of the looped voice starting at loop sample ``offset``."""
        idx = (int(offset) + np.arange(int(n))) % self.audio.size
        return self.audio[idx]

    def _need_face(self):
        if self.mouth_area is None:
            raise InputError(f"talker {self.name!r} has no face, hence no mouth track")

    def mouth_index(self, loop_t) -> np.ndarray:
        """Index of the measured frame nearest to loop time(s) ``loop_t`` (s) (speaking)."""
        self._need_face()
        u = np.mod(np.asarray(loop_t, dtype=np.float64), self.duration)
        i = np.searchsorted(self.mouth_t, u)
        i = np.clip(i, 1, self.mouth_t.size - 1)
        left = self.mouth_t[i - 1]
        return np.where(np.abs(u - left) <= np.abs(self.mouth_t[i] - u), i - 1, i)

    def idle_index(self, t) -> np.ndarray:
        """Index into the silent frames for scene time(s) ``t`` (s): they play in a loop."""
        self._need_face()
        k = np.floor(np.asarray(t, dtype=np.float64) * self.fps + 1e-9).astype(np.int64)
        return np.mod(k, self.idle_area.size)

    def mouth_at(self, loop_t) -> np.ndarray:
        """Mouth area at loop time(s) ``loop_t`` (s) while speaking (nearest measured frame)."""
        return self.mouth_area[self.mouth_index(loop_t)]

    def idle_at(self, t) -> np.ndarray:
        """Mouth area at scene time(s) ``t`` (s) while silent: the clip's silent frames in a loop."""
        return self.idle_area[self.idle_index(t)]


def _frame_energy_db(y: np.ndarray, sr: int, frame_s: float = 0.02) -> tuple[np.ndarray, int]:
    n = max(1, int(round(frame_s * sr)))
    m = y.size // n
    if m == 0:
        raise AudioInputError(f"recording too short ({y.size} samples) to find its voiced stretch")
    e = np.mean(y[: m * n].reshape(m, n) ** 2, axis=1)
    return 10 * np.log10(np.maximum(e, 1e-20)), n


def voiced_span(y: np.ndarray, sr: int, *, silence_db: float = SILENCE_DB,
                margin_s: float = TRIM_MARGIN_S) -> tuple[int, int]:
    """First and one-past-last sample of the voiced stretch (frames within ``silence_db`` of the peak).

    Raises
    ------
    AudioInputError
        The recording is silent.
    """
    db, n = _frame_energy_db(y, sr)
    if db.max() <= -190:
        raise AudioInputError("recording is silent; expected speech")
    on = np.flatnonzero(db > db.max() - silence_db)
    a = max(0, on[0] * n - int(margin_s * sr))
    b = min(y.size, (on[-1] + 1) * n + int(margin_s * sr))
    return a, b


def _normalise(y: np.ndarray, name: str) -> np.ndarray:
    rms = float(np.sqrt(np.mean(y**2)))
    if not rms > 0:
        raise AudioInputError(f"{name} is silent; expected speech")
    return y * (LEVEL_RMS / rms)


@lru_cache(maxsize=64)
def load_voice(path, *, sr: int = SR) -> Talker:
    """A real speech recording as a faceless voice (hidden talker, radio).

    Parameters
    ----------
    path : str or Path
        Mono or stereo audio file (WAV/FLAC), e.g. one of :func:`speakerloc.data.speech_files`.
    sr : int
        Output rate (Hz).
    """
    from ..audio.io import load_audio

    path = Path(path)
    y, sr = load_audio(path, sr=sr, channels=1)
    y = y[0]
    a, b = voiced_span(y, sr)
    return Talker(name=path.stem, audio=_normalise(y[a:b], path.name), sr=sr, source=str(path))


def _best_track(tracks):
    """The face track with the most measured mouth samples (the clip's speaker)."""
    best, best_n = None, 0
    for tr in tracks.tracks:
        n = int(np.sum(np.isfinite(np.asarray(tr.mouth_area, dtype=np.float64))))
        if n > best_n:
            best, best_n = tr, n
    return best, best_n


@lru_cache(maxsize=64)
def load_talker(path, *, sr: int = SR, cache_dir=None) -> Talker:
    """A real talking-face clip as a talker: its own audio and its measured mouth-area track.

    The mouth track comes from :func:`speakerloc.vision.cached_face_tracks` (extracted once with
    dlib's 68-point landmarks, then read from the on-disk cache). The clip's voiced stretch (audio
    within :data:`SILENCE_DB` of its peak, plus a margin) becomes the loop; mouth samples keep
    their timing relative to the audio (both are on the file's clock).

    Parameters
    ----------
    path : str or Path
        A clip from :func:`speakerloc.data.av_clips` (GRID .mpg, LRS2 / retalking .mp4).
    sr : int
        Audio output rate (Hz).
    cache_dir : str or Path, optional
        Face-track cache folder (default ``$SPEAKERLOC_CACHE`` or ``~/.cache/speakerloc``).

    Raises
    ------
    DataNotFoundError
        The clip does not exist.
    InputError
        No face with a measurable mouth in the clip.
    """
    from ..vision.video import read_audio

    try:
        from ..vision.tracks import cached_face_tracks
    except ImportError as exc:  # the vision issue's face tracker is not installed in this tree
        raise InputError(
            "speakerloc.vision.cached_face_tracks is not available: mouth tracks of real clips "
            "need the face-landmark module"
        ) from exc

    path = Path(path)
    if not path.exists():
        raise DataNotFoundError(f"talking-face clip {path} does not exist")
    y, sr, t0 = read_audio(path, sr=sr)
    y = y.mean(axis=0)
    tracks = cached_face_tracks(path, cache_dir=cache_dir)
    track, n_ok = _best_track(tracks)
    if track is None or n_ok < 10:
        raise InputError(f"{path.name}: no face with a measurable mouth (found {n_ok} mouth samples)")
    t = np.asarray(track.t, dtype=np.float64)
    area = np.asarray(track.mouth_area, dtype=np.float64)
    a, b = voiced_span(y, sr)
    # sample i of the audio is at file time t0 + i/sr; the loop starts at sample a
    loop_t0 = t0 + a / sr
    loop_dur = (b - a) / sr
    u = t - loop_t0
    inside = (u >= 0) & (u < loop_dur)
    if inside.sum() < 10:
        raise InputError(f"{path.name}: the face track does not cover the clip's voiced stretch")
    # silent frames: the audio around the frame time is far below the voice's peak
    db, n = _frame_energy_db(y, sr, frame_s=0.04)
    fi = np.clip(((t - t0) * sr / n).astype(np.int64), 0, db.size - 1)
    silent = (db[fi] < db.max() - SILENCE_DB) & np.isfinite(area)
    if silent.sum() >= 5:
        idle_i = np.flatnonzero(silent)
    else:
        # no silent frame in the clip (continuous TV speech): its most closed real mouths, in time order
        ok = np.flatnonzero(np.isfinite(area))
        idle_i = np.sort(ok[np.argsort(area[ok])[: max(5, ok.size // 4)]])
    # landmarks in face-box units (centre, / width): a similarity, mouth area unchanged
    boxes = np.asarray(getattr(track, "boxes", np.full((t.size, 4), np.nan)), dtype=np.float64)
    lms = getattr(track, "landmarks", None)
    lm_norm = None
    if lms is not None and np.shape(lms) == (t.size, 68, 2):
        centre = boxes[:, None, :2] + boxes[:, None, 2:] / 2
        lm_norm = ((np.asarray(lms, dtype=np.float64) - centre) / boxes[:, None, 2:3]).astype(np.float32)
    fps = float(getattr(tracks, "fps", 25.0) or 25.0)
    return Talker(
        name=path.stem,
        audio=_normalise(y[a:b], path.name),
        sr=sr,
        mouth_t=u[inside],
        mouth_area=area[inside],
        idle_area=area[idle_i],
        landmarks=None if lm_norm is None else lm_norm[inside],
        idle_landmarks=None if lm_norm is None else lm_norm[idle_i],
        fps=fps,
        source=str(path),
    )


@lru_cache(maxsize=8)
def load_noise(path, *, sr: int = SR) -> np.ndarray:
    """A real noise recording, mono at ``sr``, RMS 1 (for the diffuse background)."""
    from ..audio.io import load_audio

    y, sr = load_audio(Path(path), sr=sr, channels=1)
    y = y[0]
    rms = float(np.sqrt(np.mean(y**2)))
    if not rms > 0:
        raise AudioInputError(f"noise recording {path} is silent")
    return y / rms


def available_clips() -> list[Path]:
    """The real talking-face clips, GRID first (short, frontal, fastest to track), then the rest."""
    from ..data import av_clips

    clips = av_clips()
    return sorted(clips, key=lambda p: (p.parent.name != "grid", p.parent.name, p.name))
