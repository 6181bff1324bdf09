"""Real voices and real mouths for the simulated people.

A *talker* is one real talking-face clip (``../shared/data/av``, or ``$SPEAKERLOC_DATA/av``): its own
audio track and the mouth-area track of its face, extracted once by :mod:`speakerloc.vision` (dlib 68-point landmarks)
and cached on disk. The simulator plays the clip's voiced stretch in a loop during the person's
turns and shows, at the same clip time, the mouth area that was measured on the real face, so the
speech–mouth correlation seen by the robot has the statistics of real recordings.
While the person is silent the camera shows a *listener*: the clip's own quiet stretches (the
longest runs of frames whose audio is far below the voice), kept in time order and played forward
and back (ping-pong) at a slowly drifting speed with still holds, moving from one stretch to
another through a short crossfade at the nearest mouth shape (:func:`listener_track`). So a
silent face's mouth is mostly still and moves slowly, as a real listener's does, with no loop of a
few frames (whose period the robot would see as a spike train) and no jump between distant frames.

A *voice* is a real speech recording (``../shared/data/speech``) without a face: a hidden
talker or a radio. Real noise recordings (``../shared/data/noise``) feed the diffuse background
(both under ``$SPEAKERLOC_DATA`` when it is set).

All audio leaves this module mono, float64, at the requested rate (48 kHz by default), normalised
to :data:`LEVEL_RMS` over its voiced stretch so that scenes mix at known levels.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..audio.io import load_audio
from ..config import SR
from ..data import av_clips
from ..errors import AudioInputError, DataNotFoundError, InputError
from ..vision.mouth import mouth_area as lm_area
from ..vision.tracks import cached_face_tracks
from ..vision.video import read_audio

#: RMS (full scale) of every voice over its voiced stretch, before distance attenuation.
LEVEL_RMS = 0.03
#: Frames whose energy is this far (dB) below the clip's loudest frame count as silence.
SILENCE_DB = 30.0
#: Margin (s) kept around the voiced stretch when a clip is trimmed.
TRIM_MARGIN_S = 0.08
#: Quiet-stretch thresholds (dB below the clip's loudest frame) tried in turn, strictest first,
#: until the quiet runs add up to :data:`LISTEN_NEED_S`; clips of continuous speech fall through to
#: their quietest quarter.
QUIET_DB = (30.0, 25.0, 20.0, 15.0)
#: Quiet runs shorter than this (frames) are not used for the listener.
LISTEN_MIN_RUN = 6
#: Total length (s) of quiet runs wanted for the listener.
LISTEN_NEED_S = 0.8
#: A listener's mouth is near closed: quiet frames whose mouth area is above this percentile of the
#: clip's own areas are not used (the mouth opening in anticipation of the first word, a gasp).
LISTEN_AREA_PCT = 40.0
#: A quiet run is cut to its longest part whose mouth areas span at most this much (a listener's
#: mouth is still; a run may hold the mouth closing after the last word).
LISTEN_RANGE = 0.02
#: Frames dropped at a quiet run's edge next to speech: the mouth opens before the voice starts
#: and closes after it stops (anticipation and release, about 80 ms).
LISTEN_ERODE = 2
#: Length (s) of the listener track before it plays backwards (it then ping-pongs for ever).
LISTEN_CYCLE_S = 60.0
#: A listener is mostly still: still spells of this long (s), then slow moves of this long (s),
#: about 70 % of the time still.
LISTEN_STILL_S = (1.5, 4.0)
LISTEN_MOVE_S = (0.5, 2.0)
#: Crossfade (frames) from one quiet run to another.
LISTEN_SEAM = 8
#: A listener moves on to another quiet run only where the two mouths differ by at most this much
#: (mouth area units: about two frames of a speaker's typical change), so it never swings slowly
#: between a closed mouth and an open one.
LISTEN_SEAM_AREA = 0.01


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
        Mouth areas of the clip's quiet frames (the runs the listener track is made of).
    landmarks, idle_landmarks : ndarray, shape (frames, 68, 2) / (k, 68, 2), or None
        The real 68 landmarks of the same frames, in face-box units: centred on the box centre
        and divided by the box width (a similarity transform, so the mouth area computed from
        them is unchanged). NaN where the face was missed.
    listen_area : ndarray, shape (m,) or None
        The listener track shown while the person is silent, one value per frame at ``fps``
        (:func:`listener_track`); it plays forward, then backward, and so on.
    listen_landmarks : ndarray, shape (m, 68, 2) or None
        Its landmarks (face-box units); ``mouth_area`` of them equals ``listen_area``.
    fps : float
        Camera rate of the clip (frames/s).
    source : str
        Path of the recording.
    loop_t0 : float
        File time (s) of the loop's first sample: mouth sample i was the video frame at
        ``mouth_t[i] + loop_t0`` of the face track :func:`speaker_track` picks.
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
    listen_area: np.ndarray | None = None
    listen_landmarks: np.ndarray | None = None
    loop_t0: float = 0.0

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
        """Index into the listener track for scene time(s) ``t`` (s).

        The track plays forward, then backward (ping-pong), so the mouth never jumps from the
        track's last frame back to its first."""
        self._need_face()
        k = np.floor(np.asarray(t, dtype=np.float64) * self.fps + 1e-9).astype(np.int64)
        m = self.listen_area.size
        if m == 1:
            return np.zeros_like(k)
        k = np.mod(k, 2 * m - 2)
        return np.where(k < m, k, 2 * m - 2 - k)

    def mouth_at(self, loop_t) -> np.ndarray:
        """Mouth area at loop time(s) ``loop_t`` (s) while speaking (nearest measured frame)."""
        return self.mouth_area[self.mouth_index(loop_t)]

    def idle_at(self, t) -> np.ndarray:
        """Mouth area at scene time(s) ``t`` (s) while silent: the listener track."""
        return self.listen_area[self.idle_index(t)]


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


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[a, b)`` index ranges where ``mask`` is true."""
    m = np.r_[False, np.asarray(mask, bool), False]
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _stillest(area: np.ndarray, a: int, b: int) -> tuple[int, int]:
    """The longest part ``[a', b')`` of ``[a, b)`` whose mouth areas span at most :data:`LISTEN_RANGE`
    (the first such part on ties): a quiet stretch can hold a mouth closing after the last word."""
    best = (a, a + 1)
    for i in range(a, b):
        lo = hi = area[i]
        for j in range(i + 1, b):
            lo, hi = min(lo, area[j]), max(hi, area[j])
            if hi - lo > LISTEN_RANGE:
                break
            if j + 1 - i > best[1] - best[0]:
                best = (i, j + 1)
    return best


def quiet_runs(level_db: np.ndarray, area: np.ndarray, fps: float) -> list[tuple[int, int]]:
    """The clip's listener material: frame ranges ``[a, b)`` whose audio is far below the voice
    and whose mouth is near closed.

    Parameters
    ----------
    level_db : ndarray, shape (frames,)
        Audio level around each video frame (dB relative to the clip's loudest frame, <= 0).
    area : ndarray, shape (frames,)
        Mouth area per frame (NaN where the face was missed; never used).
    fps : float
        Frame rate (frames/s).

    Returns
    -------
    list of (int, int)
        Runs of at least :data:`LISTEN_MIN_RUN` frames (a shorter one only when the clip has no
        longer quiet stretch), longest first. Mouth areas below the clip's :data:`LISTEN_AREA_PCT`
        percentile (then 60 %, then any, only when no run is long enough); audio levels below each
        of :data:`QUIET_DB` in turn, then the clip's quietest quarter, until the runs add up to
        :data:`LISTEN_NEED_S` (else the level with the most). Runs lose
        :data:`LISTEN_ERODE` frames on each side that borders speech, then are cut to their longest
        part whose areas span at most :data:`LISTEN_RANGE`.
    """
    level_db = np.asarray(level_db, dtype=np.float64)
    area = np.asarray(area, dtype=np.float64)
    finite = np.isfinite(area)
    n = level_db.size
    if not finite.any():
        raise InputError("no frame with a measured mouth: no listener material")
    need = LISTEN_NEED_S * fps
    thresholds = [-t for t in QUIET_DB] + [float(np.percentile(level_db[finite], 25))]
    best: list[tuple[int, int]] = []
    shortest: list[tuple[int, int]] = []
    for pct in (LISTEN_AREA_PCT, 60.0, 100.0):
        # a more open mouth only when the clip has no long enough quiet run of near-closed ones
        closed = finite & (area <= np.percentile(area[finite], pct))
        best_total = 0
        for thr in thresholds:
            runs = []
            for a, b in _runs((level_db <= thr) & closed):
                a2 = a + (LISTEN_ERODE if a > 0 else 0)  # a clip's first/last frame borders no speech
                b2 = b - (LISTEN_ERODE if b < n else 0)
                if b2 - a2 >= 1:
                    runs.append(_stillest(area, a2, b2))
            long = [r for r in runs if r[1] - r[0] >= LISTEN_MIN_RUN]
            total = sum(b - a for a, b in long)
            if total > best_total:
                best, best_total = long, total
            if pct == LISTEN_AREA_PCT:  # fallback: the longest quiet closed run, uneroded
                for r in (_stillest(area, a, b) for a, b in _runs((level_db <= thr) & closed)):
                    if not shortest or r[1] - r[0] > shortest[0][1] - shortest[0][0]:
                        shortest = [r]
            if total >= need:
                break
        if best:
            return sorted(best, key=lambda r: (r[0] - r[1], r[0]))
    if not best:  # only short quiet runs: the longest one of near-closed mouths
        best = shortest
    if not best:  # no quiet frame at all: the single quietest frame, held
        k = int(np.flatnonzero(finite)[np.argmin(level_db[finite])])
        best = [(k, k + 1)]
    return sorted(best, key=lambda r: (r[0] - r[1], r[0]))


def listener_track(area: np.ndarray, landmarks: np.ndarray | None, runs: list[tuple[int, int]], *,
                   fps: float, seed: int, seconds: float = LISTEN_CYCLE_S):
    """A silent listener's mouth, built from the clip's own quiet stretches in time order.

    The listener is mostly still: still spells of :data:`LISTEN_STILL_S` alternate with slow moves
    of :data:`LISTEN_MOVE_S` (a smile, a swallow), in which a read head moves through one quiet run
    at a speed that drifts between 0.15 and 0.6 source frame per frame, turns back at the run's
    ends (ping-pong), and sometimes moves on to another run
    through a :data:`LISTEN_SEAM`-frame crossfade, entering it at an end whose mouth area is within
    :data:`LISTEN_SEAM_AREA` of the current one. Between source frames the landmarks are interpolated linearly.

    Parameters
    ----------
    area : ndarray, shape (frames,)
        The clip's mouth-area track.
    landmarks : ndarray, shape (frames, 68, 2) or None
        Its landmarks (any units); interpolated with the same weights.
    runs : list of (int, int)
        Quiet runs from :func:`quiet_runs`.
    fps : float
        Frame rate of the track (the clip's, frames/s).
    seed : int
        Seeds the read head's drift, holds and jumps (a clip always gives the same listener).
    seconds : float
        Length of the returned track (s).

    Returns
    -------
    listen_area : ndarray, shape (m,)
    listen_landmarks : ndarray, shape (m, 68, 2) or None
        ``mouth_area`` of these landmarks equals ``listen_area`` where the landmarks are given.
    """

    if not runs:
        raise InputError("a listener track needs at least one quiet run of the clip")
    rng = np.random.default_rng(seed)
    m = max(2, int(round(seconds * fps)))
    i0 = np.empty(m, np.int64)
    i1 = np.empty(m, np.int64)
    w = np.empty(m)
    r = 0  # the longest run first
    a, b = runs[r]
    pos = float(rng.uniform(a, b - 1)) if b - a > 1 else float(a)
    d = 1.0 if rng.random() < 0.5 else -1.0
    speed = float(rng.uniform(0.15, 0.6))
    hold = int(rng.uniform(0.0, 1.0) * rng.uniform(*LISTEN_STILL_S) * fps)
    moving = 0
    k = 0

    def emit(p):
        nonlocal k
        f = int(np.floor(p))
        i0[k], i1[k], w[k] = f, min(f + 1, runs[r][1] - 1), p - f
        k += 1

    while k < m:
        a, b = runs[r]
        if hold > 0:
            hold -= 1
            emit(pos)
            if hold == 0:
                moving = max(1, int(rng.uniform(*LISTEN_MOVE_S) * fps))
            continue
        moving -= 1
        if moving <= 0:  # a slow move is over: still again
            hold = max(1, int(rng.uniform(*LISTEN_STILL_S) * fps))
        speed = float(np.clip(speed + rng.normal(0.0, 0.05), 0.15, 0.6))
        new = pos + d * speed
        lo, hi = float(a), float(b - 1)
        if new < lo or new > hi:
            cur = int(round(pos))
            # runs entered at an end whose mouth is within LISTEN_SEAM_AREA of this one
            near = [(q, e) for q in range(len(runs)) if q != r for e in (runs[q][0], runs[q][1] - 1)
                    if abs(area[e] - area[cur]) <= LISTEN_SEAM_AREA]
            if near and rng.random() < 0.5:
                # move on to another run through a crossfade from here to its end
                q, e = near[int(rng.integers(len(near)))]
                qa = runs[q][0]
                for s in range(1, LISTEN_SEAM + 1):
                    if k >= m:
                        break
                    i0[k], i1[k], w[k] = cur, e, s / (LISTEN_SEAM + 1)
                    k += 1
                r, pos = q, float(e)
                d = 1.0 if e == qa else -1.0
                continue
            d = -d
            new = min(max(2 * lo - new, lo), hi) if new < lo else max(min(2 * hi - new, hi), lo)
        pos = new
        emit(pos)
    ww = w[:, None, None]
    if landmarks is not None:
        lm = ((1.0 - ww) * landmarks[i0].astype(np.float64) + ww * landmarks[i1]).astype(np.float32)
        out = np.where(w > 0, lm_area(lm), area[i0])
        return out, lm
    return (1.0 - w) * area[i0] + w * area[i1], None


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

    path = Path(path)
    y, sr = load_audio(path, sr=sr, channels=1)
    y = y[0]
    a, b = voiced_span(y, sr)
    return Talker(name=path.stem, audio=_normalise(y[a:b], path.name), sr=sr, source=str(path))


@lru_cache(maxsize=64)
def load_clip_voice(path, *, sr: int = SR, max_pause_s: float = 0.25) -> Talker:
    """The audio of a talking-face clip as a faceless voice (no face tracking), pauses shortened.

    The clip's channels are averaged, its voiced stretch kept (as :func:`load_voice`), and
    every pause inside it (20 ms frames more than :data:`SILENCE_DB` below the peak) cut to at
    most ``max_pause_s``, so that a looped clip speaks about as continuously as the recordings.

    Parameters
    ----------
    path : str or Path
        A clip from :func:`speakerloc.data.av_clips` (GRID .mpg, LRS2 / retalking / VoxCeleb2 .mp4).
    sr : int
        Output rate (Hz).
    max_pause_s : float
        Longest pause kept (s).

    Raises
    ------
    DataNotFoundError
        The clip does not exist.
    AudioInputError
        The clip has no decodable or no audible audio.
    """

    path = Path(path)
    if not path.exists():
        raise DataNotFoundError(f"talking-face clip {path} does not exist")
    y, sr, _ = read_audio(path, sr=sr)
    y = y.mean(axis=0)
    a, b = voiced_span(y, sr)
    y = y[a:b]
    db, n = _frame_energy_db(y, sr)
    quiet = db < db.max() - SILENCE_DB
    keep = np.ones(y.size, dtype=bool)
    max_frames = max(1, int(round(max_pause_s * sr / n)))
    i = 0
    while i < quiet.size:
        if quiet[i]:
            j = i
            while j < quiet.size and quiet[j]:
                j += 1
            if j - i > max_frames:
                keep[(i + max_frames) * n : j * n] = False
            i = j
        else:
            i += 1
    return Talker(name=path.stem, audio=_normalise(y[keep], path.name), sr=sr, source=str(path))


def speaker_track(tracks):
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

    path = Path(path)
    if not path.exists():
        raise DataNotFoundError(f"talking-face clip {path} does not exist")
    y, sr, t0 = read_audio(path, sr=sr)
    y = y.mean(axis=0)
    tracks = cached_face_tracks(path, cache_dir=cache_dir)
    track, n_ok = speaker_track(tracks)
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
    # quiet frames: the loudest 20 ms of audio within 40 ms of the frame is far below the voice's peak
    db, n = _frame_energy_db(y, sr, frame_s=0.02)
    fi = np.clip(np.round((t - t0) * sr / n).astype(np.int64), 0, db.size - 1)
    near = np.stack([db[np.clip(fi + j, 0, db.size - 1)] for j in range(-2, 3)])
    level = near.max(axis=0) - db.max()
    fps = float(getattr(tracks, "fps", 25.0) or 25.0)
    runs = quiet_runs(level, area, fps)
    idle_i = np.concatenate([np.arange(a_, b_) for a_, b_ in sorted(runs)])
    # landmarks in face-box units (centre, / width): a similarity, mouth area unchanged
    boxes = np.asarray(getattr(track, "boxes", np.full((t.size, 4), np.nan)), dtype=np.float64)
    lms = getattr(track, "landmarks", None)
    lm_norm = None
    if lms is not None and np.shape(lms) == (t.size, 68, 2):
        centre = boxes[:, None, :2] + boxes[:, None, 2:] / 2
        lm_norm = ((np.asarray(lms, dtype=np.float64) - centre) / boxes[:, None, 2:3]).astype(np.float32)
    listen_area, listen_lm = listener_track(area, lm_norm, runs, fps=fps, seed=zlib.crc32(path.stem.encode()))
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
        listen_area=listen_area,
        listen_landmarks=listen_lm,
        loop_t0=float(loop_t0),
    )


@lru_cache(maxsize=8)
def load_noise(path, *, sr: int = SR) -> np.ndarray:
    """A real noise recording, mono at ``sr``, RMS 1 (for the diffuse background)."""

    y, sr = load_audio(Path(path), sr=sr, channels=1)
    y = y[0]
    rms = float(np.sqrt(np.mean(y**2)))
    if not rms > 0:
        raise AudioInputError(f"noise recording {path} is silent")
    return y / rms


def available_clips() -> list[Path]:
    """The real talking-face clips, GRID first (short, frontal, fastest to track), then the rest."""

    clips = av_clips()
    return sorted(clips, key=lambda p: (p.parent.name != "grid", p.parent.name, p.name))
