"""Hilbert envelope of real speech, resampled to mouth timestamps."""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.audio.envelope import envelope_at, hilbert_envelope
from speakerloc.data import data_path
from speakerloc.errors import AudioInputError
from speakerloc.vision import read_audio


def test_envelope_is_low_in_silence_and_high_in_speech():
    y, sr, t0 = read_audio(data_path("av", "grid", "bbaf2n.mpg"))
    t = np.arange(0.02, 2.9, 0.04)
    e = envelope_at(t, y, sr, t0)
    assert e.shape == (2, len(t))
    # GRID clips open and close with silence; speech sits in the middle
    assert np.nanmean(e[:, (t > 0.8) & (t < 2.2)]) > 4 * np.nanmean(e[:, t < 0.3])
    # the envelope follows |y| smoothed: compare with a 50 ms moving RMS
    k = int(0.05 * sr)
    rms = np.sqrt(np.convolve(y[0] ** 2, np.ones(k) / k, mode="same"))
    ref = rms[np.clip(np.round((t - t0) * sr).astype(int), 0, len(rms) - 1)]
    assert np.corrcoef(e[0], ref)[0, 1] > 0.9


def test_lowpass_removes_fast_modulation():
    y, sr, _ = read_audio(data_path("av", "lrs2", "00019.mp4"))
    env, rate, _ = hilbert_envelope(y, sr, cutoff_hz=8.0)
    f = np.fft.rfftfreq(env.shape[1], 1 / rate)
    spec = np.abs(np.fft.rfft(env[0] - env[0].mean())) ** 2
    assert spec[f > 15].sum() < 0.01 * spec[(f > 1) & (f < 8)].sum()


def test_outside_and_bad_audio():
    y, sr, _ = read_audio(data_path("av", "lrs2", "00001.mp4"))
    e = envelope_at(np.array([-1.0, 1.0, 100.0]), y, sr, 0.0)
    assert np.isnan(e[0, 0]) and np.isfinite(e[0, 1]) and np.isnan(e[0, 2])
    with pytest.raises(AudioInputError, match="NaN"):
        hilbert_envelope(np.where(np.arange(y.shape[1]) == 5, np.nan, y), sr)
    with pytest.raises(AudioInputError, match="at least"):
        hilbert_envelope(y[:, :50], sr)
    with pytest.raises(AudioInputError, match="integer"):
        hilbert_envelope((y * 32767).astype(np.int16), sr)
