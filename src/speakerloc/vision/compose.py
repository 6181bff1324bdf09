"""Two-speaker scenes composed from real single-speaker clips, with the truth known by construction.

Two clips play side by side in one frame (each letterboxed to the same height, then
concatenated horizontally). Both faces keep moving their lips all the time, each in sync with
its own recording; the soundtrack takes turns: during side ``k``'s turn it is side ``k``'s own
audio at the same instant, the other side's audio is muted. So in every turn one face matches
the audio and the other is a real talking face that does not, which is exactly the
"who is talking" question.

Clips shorter than the scene are looped (video and audio together, so each side stays in sync
with itself); a list of clips of the same person is played one after another. Turn edges get
10 ms cross-fades so that they make no click.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .faces import letterbox
from .video import read_audio, read_frames


@dataclass(frozen=True, eq=False)
class _Side:
    name: str
    frames: np.ndarray  # (k, H, w, 3) letterboxed source frames
    times: np.ndarray  # (k,) source frame times, looped stream clock
    audio: np.ndarray  # (m,) mono at the scene rate
    duration: float  # loop length (s)


@dataclass(frozen=True, eq=False)
class Scene:
    """A composed two-speaker scene.

    Attributes
    ----------
    times : ndarray, shape (n,)
        Frame times (s).
    audio : ndarray, shape (1, samples)
        Mono soundtrack (first sample at t = 0).
    sr : int
    turns : tuple of (t0, t1, side)
        Who talks when: side 0 (left half) or 1 (right half), ``[t0, t1)`` in s.
    split_x : int
        First pixel column of side 1.
    frame_size : (int, int)
        ``(width, height)`` px.
    names : (str, str)
        Clip names of the two sides.
    """

    times: np.ndarray
    audio: np.ndarray
    sr: int
    turns: tuple[tuple[float, float, int], ...]
    split_x: int
    frame_size: tuple[int, int]
    names: tuple[str, str]
    _sides: tuple[_Side, _Side]
    _index: np.ndarray  # (2, n) source frame index of each side per scene frame

    @property
    def duration(self) -> float:
        return self.audio.shape[1] / self.sr

    def talker_at(self, t) -> np.ndarray:
        """Side talking at each time (0 or 1), ``-1`` outside the scene."""
        t = np.asarray(t, dtype=np.float64)
        out = np.full(t.shape, -1, dtype=np.int64)
        for a, b, s in self.turns:
            out[(t >= a) & (t < b)] = s
        return out

    def frame(self, k: int) -> np.ndarray:
        """Scene frame ``k``: (H, W, 3) uint8 RGB, C-contiguous."""
        a = self._sides[0].frames[self._index[0, k]]
        b = self._sides[1].frames[self._index[1, k]]
        return np.ascontiguousarray(np.concatenate([a, b], axis=1))

    def iter_frames(self) -> Iterator[tuple[float, np.ndarray]]:
        """``(t, rgb)`` for every frame, built on the fly (a scene may not fit in memory)."""
        for k, t in enumerate(self.times):
            yield float(t), self.frame(k)

    def side_of(self, box) -> int:
        """Which side a face box ``(x, y, w, h)`` is on (by its centre)."""
        x, _, w, _ = box
        return int(x + w / 2 >= self.split_x)


def _load_side(clips, *, height: int, sr: int) -> _Side:
    if isinstance(clips, (str, Path)):
        clips = [clips]
    clips = [Path(c) for c in clips]
    if not clips:
        raise InputError("each side needs at least one clip")
    frames, times, audio = [], [], []
    offset = 0.0
    width = None
    for c in clips:
        t, f = read_frames(c)
        y, _, t0 = read_audio(c, sr=sr)
        y = y.mean(axis=0)
        h, w = f.shape[1:3]
        out_w = width or int(round(w * height / h))
        width = out_w
        lb = np.stack([letterbox(fr, (out_w, height))[0] for fr in f])
        # the clip's length: its frames' span plus one frame, and no longer than its audio
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.04
        dur = min(t[-1] - t[0] + dt, t0 + len(y) / sr - t[0])
        # audio aligned to the video's first frame
        start = int(round((t[0] - t0) * sr))
        if start >= 0:
            y = y[start:]
        else:
            y = np.concatenate([np.zeros(-start), y])
        n_a = int(round(dur * sr))
        y = np.pad(y[:n_a], (0, max(0, n_a - len(y))))
        frames.append(lb)
        times.append(t - t[0] + offset)
        audio.append(y)
        offset += dur
    return _Side(",".join(c.stem for c in clips), np.concatenate(frames), np.concatenate(times),
                 np.concatenate(audio), offset)


def side_by_side(
    clip_a,
    clip_b,
    *,
    turn_s: float | Sequence[float] = 5.0,
    n_turns: int = 4,
    height: int = 288,
    fps: float = 25.0,
    sr: int = 16_000,
    first: int = 0,
    phase: tuple[float, float] | None = None,
) -> Scene:
    """Compose a two-speaker scene whose soundtrack takes turns between two real clips.

    Parameters
    ----------
    clip_a, clip_b : path or list of paths
        The left and right person. A list plays its clips one after another (use clips of the
        same person); the sequence loops for as long as the scene lasts.
    turn_s : float or sequence of float
        Length of each turn (s); a single number repeats ``n_turns`` times.
    n_turns : int
        Number of turns when ``turn_s`` is a number.
    height : int
        Both sides are letterboxed to this height (px), keeping their aspect.
    fps : float
        Scene frame rate; each side shows its source frame nearest in time.
    sr : int
        Soundtrack rate (Hz).
    first : int
        Side that talks first (0 = left); turns alternate.
    phase : (float, float), optional
        Where (s) in each side's looped clip the scene starts. Default ``(0, half of side 1's
        loop)``: two short clips looped from the same instant would open and close their mouths
        in lockstep (every GRID clip is silence-speech-silence over 3 s), a synchrony two real
        people do not have and which would let the silent face correlate with the other's voice.

    Returns
    -------
    Scene
        ``scene.iter_frames()``, ``scene.audio``/``scene.sr`` (mono, t0 = 0), ``scene.turns``
        and ``scene.talker_at(t)`` for the truth.
    """
    turns = [float(turn_s)] * int(n_turns) if np.isscalar(turn_s) else [float(x) for x in turn_s]
    if not turns or min(turns) <= 0:
        raise InputError(f"turns must be positive durations, got {turns}")
    if first not in (0, 1):
        raise InputError(f"first must be 0 or 1, got {first}")
    sides = (_load_side(clip_a, height=height, sr=sr), _load_side(clip_b, height=height, sr=sr))
    total = float(sum(turns))
    n = int(np.floor(total * fps + 1e-9))
    times = np.arange(n) / fps
    index = np.empty((2, n), dtype=np.int64)
    if phase is None:
        phase = (0.0, 0.5 * sides[1].duration)
    phase = tuple(float(p) for p in phase)
    for k, s in enumerate(sides):
        tau = np.mod(times + phase[k], s.duration)
        j = np.clip(np.searchsorted(s.times, tau), 1, len(s.times) - 1)
        j -= (tau - s.times[j - 1]) < (s.times[j] - tau)
        index[k] = j
    n_a = int(round(total * sr))
    ta = np.arange(n_a)
    tracks = [s.audio[np.mod(ta + int(round(phase[k] * sr)), len(s.audio))] for k, s in enumerate(sides)]
    gain = np.zeros(n_a)
    edges, who, t = [], [], 0.0
    for i, d in enumerate(turns):
        side = (first + i) % 2
        edges.append((t, t + d, side))
        a, b = int(round(t * sr)), int(round((t + d) * sr))
        gain[a:b] = side
        who.append(side)
        t += d
    # 10 ms cross-fades at the turn edges
    ramp = max(1, int(0.01 * sr))
    kern = np.ones(ramp) / ramp
    gain = np.convolve(gain, kern, mode="same")
    mix = tracks[0] * (1 - gain) + tracks[1] * gain
    w0 = sides[0].frames.shape[2]
    size = (w0 + sides[1].frames.shape[2], height)
    return Scene(times, mix[None, :], int(sr), tuple(edges), int(w0), size,
                 (sides[0].name, sides[1].name), sides, index)

