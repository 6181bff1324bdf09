"""Session-scoped fixtures for the talking-face tests (helper B): face tracks computed once.

Imported by test_video/test_mouth/test_envelope/test_sync/test_cli_correlate
(``from av_fixtures import *``). Tracks go to a session tmp cache, not the user's.
"""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.audio.envelope import hilbert_envelope
from speakerloc.data import data_path
from speakerloc.vision import cached_face_tracks, read_audio


@pytest.fixture(scope="session")
def av_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("speakerloc_cache")


@pytest.fixture(scope="session")
def grid_clips():
    return sorted(data_path("av", "grid").glob("*.mpg"))


@pytest.fixture(scope="session")
def grid_data(grid_clips, av_cache):
    """name -> (FaceTracks, (env, env_rate, env_t0)) for every GRID clip (own audio)."""
    out = {}
    for p in grid_clips:
        ft = cached_face_tracks(p, cache_dir=av_cache)
        y, sr, t0 = read_audio(p)
        env, rate, off = hilbert_envelope(y, sr)
        out[p.stem] = (ft, (env, rate, t0 + off))
    return out


@pytest.fixture(scope="session")
def lrs2_19(av_cache):
    """LRS2 clip 00019 (9.5 s): tracks, audio (channels, n), sr, t0."""
    p = data_path("av", "lrs2", "00019.mp4")
    y, sr, t0 = read_audio(p)
    return cached_face_tracks(p, cache_dir=av_cache), y, sr, t0


def first_track(ft):
    assert len(ft.tracks) >= 1, f"no face found in {ft.source}"
    return max(ft.tracks, key=lambda tr: tr.coverage)


__all__ = ["av_cache", "grid_clips", "grid_data", "lrs2_19", "first_track", "np"]
