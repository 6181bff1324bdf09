import numpy as np
import pytest

from speakerloc.audio.io import load_audio, resample, save_audio, validate_audio, validate_sr
from speakerloc.data import speech_files
from speakerloc.errors import AudioInputError


def test_validate_accepts_binaural_float():
    y = validate_audio(np.zeros((2, 100), np.float32), 48_000)
    assert y.dtype == np.float64 and y.shape == (2, 100) and y.flags.c_contiguous


@pytest.mark.parametrize(
    "y, match",
    [
        (np.full((2, 10), np.nan), "NaN or inf"),
        (np.array([[0.0, np.inf], [0.0, 0.0]]), "NaN or inf"),
        (np.zeros((2, 0)), "empty"),
        (np.zeros((1, 10)), "1 channel\\(s\\), expected 2"),
        (np.zeros((10, 2)), "transpose"),
        (np.zeros((2, 10), np.int16), "integer dtype int16"),
        (np.zeros(10), "2-D"),
        (np.zeros((2, 10), complex), "real float"),
    ],
)
def test_validate_rejects_bad_audio(y, match):
    with pytest.raises(AudioInputError, match=match):
        validate_audio(y, 48_000)


@pytest.mark.parametrize("sr, match", [(1000, "unsupported sample rate 1000"), (44100.5, "whole number"),
                                       ("48k", "number of Hz"), (500_000, "unsupported")])
def test_validate_sr_rejects(sr, match):
    with pytest.raises(AudioInputError, match=match):
        validate_sr(sr)


def test_resample_keeps_a_tone_and_removes_what_cannot_be_represented():
    sr = 48_000
    t = np.arange(sr) / sr
    tone = np.sin(2 * np.pi * 1000 * t)
    alias = np.sin(2 * np.pi * 10_000 * t)  # above 8 kHz Nyquist of 16 kHz
    y = resample(np.stack([tone, alias]), sr, 16_000)
    assert y.shape == (2, 16_000)
    ref = np.sin(2 * np.pi * 1000 * np.arange(16_000) / 16_000)
    mid = slice(500, -500)
    assert np.max(np.abs(y[0, mid] - ref[mid])) < 1e-3
    # an anti-aliasing filter removes the 10 kHz tone instead of folding it to 6 kHz
    assert np.sqrt(np.mean(y[1, mid] ** 2)) < 1e-3


def test_load_real_speech_resampled(tmp_path):
    path = speech_files()[0]
    y, sr = load_audio(path, sr=48_000)
    y16, sr16 = load_audio(path, sr=None)
    assert sr == 48_000 and sr16 == 16_000
    assert abs(y.shape[1] / 48_000 - y16.shape[1] / 16_000) < 1e-3
    out = save_audio(tmp_path / "x.wav", np.vstack([y, y]), sr)
    z, _ = load_audio(out, sr=None, channels=2)
    assert np.max(np.abs(z[0] - y[0])) < 1e-5  # 24-bit PCM
    assert not list(tmp_path.glob(".*.tmp"))


def test_load_errors(tmp_path):
    with pytest.raises(AudioInputError, match="does not exist"):
        load_audio(tmp_path / "nope.wav")
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"RIFF0000WAVEjunk")
    with pytest.raises(AudioInputError, match="cannot read audio file"):
        load_audio(bad)
    with pytest.raises(AudioInputError, match="1 channel\\(s\\), expected 2"):
        load_audio(speech_files()[0], channels=2)
