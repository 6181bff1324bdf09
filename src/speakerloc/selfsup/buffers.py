"""Streaming buffers of the collector: the audio ring, the energy gate, the calibrated R_corr."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..audio.envelope import CUTOFF_HZ, ENV_RATE, hilbert_envelope
from ..sync import r_corr_env

__all__ = ["AudioRing", "EnergyGate", "Significance"]


class AudioRing:
    """The last ``keep_s`` seconds of audio (at the evidence rate) and of the head track."""

    def __init__(self, sr: int, keep_s: float):
        self.sr, self.keep = int(sr), int(math.ceil(keep_s * sr))
        self.y = np.zeros((2, 0))
        self.t0 = 0.0
        self.track: deque = deque()

    def push(self, samples: np.ndarray, t0: float, track) -> None:
        end = self.t0 + self.y.shape[1] / self.sr
        if self.y.shape[1] == 0 or abs(t0 - end) > 1.5 / self.sr:
            self.y, self.t0 = np.zeros((2, 0)), float(t0)
        self.y = np.concatenate([self.y, samples], axis=1)
        drop = self.y.shape[1] - self.keep
        if drop > 0:
            self.y = self.y[:, drop:]
            self.t0 += drop / self.sr
        for hp in track:
            if not self.track or hp.t > self.track[-1][0]:
                self.track.append((float(hp.t), float(hp.pan_deg), float(hp.tilt_deg)))
        while len(self.track) > 2 and self.track[1][0] < self.t0:
            self.track.popleft()

    def chunk(self, t0: float, n: int) -> np.ndarray | None:
        a = int(round((t0 - self.t0) * self.sr))
        if a < 0 or a + n > self.y.shape[1]:
            return None
        return self.y[:, a : a + n].copy()

    def poses(self, t0: float, t1: float) -> np.ndarray:
        """Head poses (k, 2) sampled over [t0, t1] (the track's breakpoints, plus both ends)."""
        tr = np.asarray(self.track, dtype=np.float64)
        ts = np.r_[t0, tr[(tr[:, 0] > t0) & (tr[:, 0] < t1), 0], t1]
        return np.stack([np.interp(ts, tr[:, 0], tr[:, 1]), np.interp(ts, tr[:, 0], tr[:, 2])], axis=1)


class EnergyGate:
    """Is this step louder than the background? Step energy against a running noise floor.

    The floor is a low percentile (10th) of the step energies heard so far (speech in turns
    leaves pauses, so the quietest steps are the background); a step is *loud* when it is more
    than ``threshold_db`` above it. The attention's own activity flag flickers inside words at
    low SNR in a reverberant room; this gate only has to say whether a talker is there at all.
    """

    def __init__(self, threshold_db: float, *, history: int = 300):
        self.threshold = 10 ** (float(threshold_db) / 10)
        self.e: deque = deque(maxlen=int(history))

    def update(self, y: np.ndarray) -> bool:
        e = float(np.mean(np.square(y)))
        self.e.append(e)
        if len(self.e) < 5:
            return True  # no floor yet: trust the attention's onset
        floor = float(np.percentile(np.asarray(self.e), 10))
        return e > floor * self.threshold


class Significance:
    """Calibrated R_corr (:func:`speakerloc.sync.r_corr_env`) of a face over the last window.

    The Percept carries r only; the collector needs the calibrated p-value, so it keeps its own
    mouth-area buffers from the Observation's frames and reads the envelope off its audio ring.
    """

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self.mouth: dict[int, deque] = {}

    def push(self, frames) -> None:
        for fr in frames:
            for f in fr.faces:
                q = self.mouth.setdefault(int(f.track_id), deque())
                if not q or fr.t > q[-1][0]:
                    q.append((float(fr.t), float(f.mouth_area)))
        if frames:
            t_min = frames[-1].t - self.window_s
            for tid in list(self.mouth):
                q = self.mouth[tid]
                while q and q[0][0] < t_min:
                    q.popleft()
                if not q:
                    del self.mouth[tid]

    def test(self, track_id: int, ring: AudioRing, t_end: float, *, since: float = -math.inf):
        """CorrResult of face ``track_id`` over the last window, using only samples after ``since``
        (s); None when fewer than 10 mouth samples or too little audio are available."""
        q = self.mouth.get(int(track_id))
        arr = np.asarray([m for m in q if m[0] >= since], dtype=np.float64) if q else np.zeros((0, 2))
        if arr.shape[0] < 10:
            return None
        span = min(self.window_s, t_end - max(since, t_end - self.window_s))
        n = int(round((span + 0.2) * ring.sr))
        y = ring.y[:, -n:]
        if y.shape[1] < int(0.25 * ring.sr) or not np.any(y):
            return None
        t0 = t_end - y.shape[1] / ring.sr
        env, rate, off = hilbert_envelope(y, ring.sr, cutoff_hz=CUTOFF_HZ, rate=ENV_RATE)
        return r_corr_env(arr[:, 0], arr[:, 1], env, rate, t0 + off)
