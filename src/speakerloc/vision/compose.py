"""Two- and three-speaker scenes composed from real single-speaker clips, with the truth known by construction.

Two or three clips play side by side in one frame (each letterboxed to the same height, then
concatenated horizontally: :func:`side_by_side` for two, :func:`compose_row` for two or three).
Every face keeps moving its lips all the time, each in sync with its own recording; the
soundtrack takes turns: during side ``k``'s turn it is side ``k``'s own audio at the same
instant, the other sides' audio is muted. So in every turn one face matches the audio and the
others are real talking faces that do not, which is exactly the "who is talking" question.
(The same clips heard through the robot's ears, binaurally in a room, are
:func:`speakerloc.world.avtest.render_composite`.)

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
    """A composed scene of two or three speakers side by side.

    Attributes
    ----------
    times : ndarray, shape (n,)
        Frame times (s).
    audio : ndarray, shape (1, samples)
        Mono soundtrack (first sample at t = 0).
    sr : int
    turns : tuple of (t0, t1, side)
        Who talks when: side 0 (leftmost), 1, (2), ``[t0, t1)`` in s.
    split_x : int
        First pixel column of side 1.
    frame_size : (int, int)
        ``(width, height)`` px.
    names : tuple of str
        Clip names of the sides, left to right.
    splits : tuple of int
        First pixel column of sides 1, 2, ... (``splits[0] == split_x``).
    """

    times: np.ndarray
    audio: np.ndarray
    sr: int
    turns: tuple[tuple[float, float, int], ...]
    split_x: int
    frame_size: tuple[int, int]
    names: tuple[str, ...]
    _sides: tuple[_Side, ...]
    _index: np.ndarray  # (sides, n) source frame index of each side per scene frame
    splits: tuple[int, ...] = ()

    @property
    def duration(self) -> float:
        return self.audio.shape[1] / self.sr

    @property
    def n_sides(self) -> int:
        return len(self._sides)

    def talker_at(self, t) -> np.ndarray:
        """Side talking at each time (0, 1, ...), ``-1`` outside the scene."""
        t = np.asarray(t, dtype=np.float64)
        out = np.full(t.shape, -1, dtype=np.int64)
        for a, b, s in self.turns:
            out[(t >= a) & (t < b)] = s
        return out

    def frame(self, k: int) -> np.ndarray:
        """Scene frame ``k``: (H, W, 3) uint8 RGB, C-contiguous."""
        parts = [s.frames[self._index[j, k]] for j, s in enumerate(self._sides)]
        return np.ascontiguousarray(np.concatenate(parts, axis=1))

    def iter_frames(self) -> Iterator[tuple[float, np.ndarray]]:
        """``(t, rgb)`` for every frame, built on the fly (a scene may not fit in memory)."""
        for k, t in enumerate(self.times):
            yield float(t), self.frame(k)

    def side_of(self, box) -> int:
        """Which side a face box ``(x, y, w, h)`` is on (by its centre)."""
        x, _, w, _ = box
        return int(np.searchsorted(np.asarray(self.splits or (self.split_x,)), x + w / 2, side="right"))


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
    return compose_row([clip_a, clip_b], turn_s=turn_s, n_turns=n_turns, height=height, fps=fps, sr=sr,
                       first=first, phase=phase)


def compose_row(
    clips: Sequence,
    *,
    turn_s: float | Sequence[float] = 5.0,
    n_turns: int = 4,
    height: int = 288,
    fps: float = 25.0,
    sr: int = 16_000,
    first: int = 0,
    phase: Sequence[float] | None = None,
    seed: int | None = None,
) -> Scene:
    """Compose two or three real clips side by side, the soundtrack taking turns between them.

    Parameters
    ----------
    clips : sequence of (path or list of paths)
        The people, left to right (2 or 3). A list plays its clips one after another.
    turn_s, n_turns, height, fps, sr
        As in :func:`side_by_side`.
    first : int
        Side that talks first.
    phase : sequence of float, optional
        Where (s) in each side's looped clip the scene starts. Default: side ``k`` at ``k / n``
        of its loop, so that short clips do not open and close their mouths in lockstep.
    seed : int, optional
        Without it the turns go round the sides in order from ``first``; with it the next
        talker is drawn among the others (never the same side twice in a row).

    Returns
    -------
    Scene

    Raises
    ------
    InputError
        Not 2 or 3 sides, bad turns, ``first`` or ``phase``.
    """
    clips = list(clips)
    n_sides = len(clips)
    if n_sides not in (2, 3):
        raise InputError(f"a composed scene has 2 or 3 sides, got {n_sides}")
    turns = [float(turn_s)] * int(n_turns) if np.isscalar(turn_s) else [float(x) for x in turn_s]
    if not turns or min(turns) <= 0:
        raise InputError(f"turns must be positive durations, got {turns}")
    if first not in range(n_sides):
        raise InputError(f"first must be a side 0..{n_sides - 1}, got {first}")
    sides = tuple(_load_side(c, height=height, sr=sr) for c in clips)
    total = float(sum(turns))
    n = int(np.floor(total * fps + 1e-9))
    times = np.arange(n) / fps
    index = np.empty((n_sides, n), dtype=np.int64)
    if phase is None:
        phase = [k / n_sides * s.duration for k, s in enumerate(sides)]
    phase = tuple(float(p) for p in phase)
    if len(phase) != n_sides:
        raise InputError(f"phase has {len(phase)} values for {n_sides} sides")
    for k, s in enumerate(sides):
        tau = np.mod(times + phase[k], s.duration)
        j = np.clip(np.searchsorted(s.times, tau), 1, len(s.times) - 1)
        j -= (tau - s.times[j - 1]) < (s.times[j] - tau)
        index[k] = j
    n_a = int(round(total * sr))
    ta = np.arange(n_a)
    tracks = [s.audio[np.mod(ta + int(round(phase[k] * sr)), len(s.audio))] for k, s in enumerate(sides)]
    rng = np.random.default_rng(seed) if seed is not None else None
    who = np.zeros(n_a, dtype=np.int64)
    edges, t, side = [], 0.0, int(first)
    for i, d in enumerate(turns):
        if i > 0:
            if rng is None:
                side = (side + 1) % n_sides
            else:
                others = [k for k in range(n_sides) if k != side]
                side = others[int(rng.integers(len(others)))]
        edges.append((t, t + d, side))
        who[int(round(t * sr)) : int(round((t + d) * sr))] = side
        t += d
    # 10 ms cross-fades at the turn edges: each side's 0/1 gain smoothed; side 0 takes the rest,
    # so the gains always sum to one
    ramp = max(1, int(0.01 * sr))
    kern = np.ones(ramp) / ramp
    gains = [np.convolve((who == k).astype(np.float64), kern, mode="same") for k in range(1, n_sides)]
    mix = tracks[0] * (1.0 - np.sum(gains, axis=0))
    for k in range(1, n_sides):
        mix += tracks[k] * gains[k - 1]
    widths = [s.frames.shape[2] for s in sides]
    splits = tuple(int(v) for v in np.cumsum(widths)[:-1])
    size = (int(sum(widths)), height)
    return Scene(times, mix[None, :], int(sr), tuple(edges), splits[0], size,
                 tuple(s.name for s in sides), sides, index, splits)
