"""Streaming helpers of the loop's audio: chunks of any length in, the same result as the whole stream.

- :class:`StreamDecimator`: integer-factor decimation with its filter state kept across chunks;
- :class:`ChunkedAttention`: the :class:`~speakerloc.audio.attention.BayesianAzimuthMap` fed with
  chunks of any length and the head track that came with them (what the perception and the
  tracks controller run).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from ..config import AttentionConfig
from .attention import BayesianAzimuthMap

__all__ = ["StreamDecimator", "ChunkedAttention"]


class StreamDecimator:
    """Streaming integer-factor decimation (windowed-sinc anti-alias FIR, filter state kept).

    Chunks of any length in, the same samples out as decimating the whole stream at once.
    """

    def __init__(self, factor: int, *, taps_per_phase: int = 16):
        self.factor = int(factor)
        n = taps_per_phase * self.factor + 1
        self.h = signal.firwin(n, 0.9 / self.factor) if self.factor > 1 else np.ones(1)
        self.reset()

    def reset(self):
        self._zi = None
        self._phase = 0

    def __call__(self, y: np.ndarray) -> np.ndarray:
        if self.factor == 1:
            return y
        if self._zi is None:
            self._zi = np.zeros((y.shape[0], self.h.size - 1))
        f, self._zi = signal.lfilter(self.h, 1.0, y, axis=-1, zi=self._zi)
        out = f[:, self._phase :: self.factor]
        self._phase = (self._phase - y.shape[1]) % self.factor
        return out


class ChunkedAttention:
    """The streaming :class:`~speakerloc.audio.attention.BayesianAzimuthMap` fed with chunks of any
    length: audio is decimated to the attention's rate, cut into the map's frames (the remainder waits
    for the next chunk), and each frame gets the head pan at its centre time from the chunk's
    head track. ``update(samples, t0, head_track) -> {"map", "azimuth_world", "active"}``.

    Parameters
    ----------
    sr : int
        Rate (Hz) of the chunks; decimated to ``config.rate_for(sr)``.
    head_model : HeadModel or None
    config : AttentionConfig
    hold_s : float
        Speech counts as active for this long (s) after the map's last active frame (the
        frame-level activity flickers inside words).
    """

    def __init__(self, sr: int, head_model, config: AttentionConfig, *, hold_s: float = 0.5):
        self.sr, self.attention_sr = int(sr), config.rate_for(sr)
        self.dec = StreamDecimator(self.sr // self.attention_sr)
        self.map = BayesianAzimuthMap.from_config(config, sr=self.attention_sr, head_model=head_model)
        self.hold_s = float(hold_s)
        self.reset()

    def reset(self):
        self.map.reset()
        self.dec.reset()
        self._buf = np.zeros((2, 0))
        self._buf_t0 = None  # time (s) of the first buffered (decimated) sample
        self._last = None
        self._heard = False
        self._last_active_t = -math.inf

    def update(self, samples: np.ndarray, t0: float, head_track) -> dict:
        y = self.dec(samples)
        if self._buf_t0 is None:
            self._buf_t0 = float(t0)
        self._buf = np.concatenate([self._buf, y], axis=1) if self._buf.size else y
        n = self.map.frame_length
        tt = np.array([h.t for h in head_track], dtype=np.float64)
        pp = np.array([h.pan_deg for h in head_track], dtype=np.float64)
        while self._buf.shape[1] >= n:
            frame, self._buf = self._buf[:, :n], self._buf[:, n:]
            tc = self._buf_t0 + 0.5 * n / self.attention_sr
            self._buf_t0 += n / self.attention_sr
            pan = float(np.interp(tc, tt, pp)) if tt.size else 0.0
            mf = self.map.update(frame, pan, t=tc)
            if mf.active:
                self._last_active_t = tc
            self._heard |= mf.active
            self._last = mf
        if self._last is None:
            return {"map": None, "azimuth_world": None, "active": False}
        # the frame-level activity flickers inside words: hold it for a while
        t_end = float(t0) + samples.shape[1] / self.sr
        active = bool(t_end - self._last_active_t <= self.hold_s)
        return {"map": self._last.posterior, "azimuth_world": self._last.azimuth_world if self._heard else None,
                "active": active}
