"""Decoding video frames and audio with timestamps (real clips), and bad video input."""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.data import data_path
from speakerloc.errors import AudioInputError, VideoInputError
from speakerloc.vision import iter_frames, probe, read_audio, read_av
from speakerloc.vision.video import strip_audio


def test_grid_frames_and_audio_share_a_clock():
    video, y, sr, t0 = read_av(data_path("av", "grid", "bbaf2n.mpg"))
    assert (video.width, video.height) == (360, 288)
    times = []
    for t, rgb in video:
        assert rgb.shape == (288, 360, 3) and rgb.dtype == np.uint8 and rgb.flags.c_contiguous
        times.append(t)
    d = np.diff(times)
    assert len(times) == 75 and np.all(d > 0)
    assert abs(np.median(d) - 0.04) < 1e-6
    assert y.shape[0] == 2 and sr == 44_100
    # audio and video both cover about the 3 s clip from the same origin
    assert abs(t0) < 0.05 and abs(y.shape[1] / sr - (times[-1] + 0.04)) < 0.1


def test_variable_frame_rate_is_kept_in_timestamps():
    times = np.array([t for t, _ in iter_frames(data_path("av", "retalking", "face1.mp4"))])
    d = np.diff(times)
    assert np.all(d > 0)
    assert d.max() > 1.5 * d.min()  # really variable (33 and 67 ms steps)
    assert 20 < (len(times) - 1) / (times[-1] - times[0]) < 24


def test_resampled_audio_rate():
    y, sr, _ = read_audio(data_path("av", "lrs2", "00001.mp4"), sr=48_000)
    assert sr == 48_000 and y.shape[0] == 1
    assert abs(y.shape[1] / sr - 4.8) < 0.1


def test_video_without_audio_track(tmp_path):
    silent = strip_audio(data_path("av", "lrs2", "00001.mp4"), tmp_path / "noaudio.mp4")
    assert not probe(silent).has_audio
    with pytest.raises(AudioInputError, match="no audio track"):
        read_audio(silent)
    assert not list(tmp_path.glob(".*.tmp"))


def test_corrupt_and_missing_files(tmp_path):
    src = data_path("av", "lrs2", "00004.mp4").read_bytes()
    bad = tmp_path / "truncated.mp4"
    bad.write_bytes(src[: len(src) // 3])
    with pytest.raises(VideoInputError):
        list(iter_frames(bad))
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(bytes(range(256)) * 40)
    with pytest.raises(VideoInputError, match="cannot open"):
        probe(junk)
    with pytest.raises(VideoInputError, match="does not exist"):
        read_av(tmp_path / "nothing.mp4")
