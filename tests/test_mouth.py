"""Faces, 68 landmarks, mouth area and face tracks on real clips."""

from __future__ import annotations

import numpy as np
import pytest
from av_fixtures import *  # noqa: F403
from av_fixtures import first_track

from speakerloc.data import data_path
from speakerloc.errors import InputError, VideoInputError
from speakerloc.vision import (
    FaceTracks,
    cached_face_tracks,
    letterbox,
    mouth_area,
    read_frames,
    track_faces,
)
from speakerloc.vision.mouth import inner_lip_area, polygon_area


def test_shoelace_on_a_known_polygon():
    sq = np.array([[0, 0], [2, 0], [2, 3], [0, 3]], float)
    assert polygon_area(sq) == pytest.approx(6.0)
    with pytest.raises(InputError, match="68, 2"):
        mouth_area(np.zeros((10, 2)))


def test_grid_tracks_one_talking_face(grid_data):
    for name, (ft, _) in grid_data.items():
        assert len(ft.tracks) == 1, name
        tr = ft.tracks[0]
        assert tr.coverage > 0.95, name
        assert tr.landmarks.shape == (75, 68, 2) and tr.landmarks.dtype == np.float32
        # a talking mouth moves well above landmark jitter
        assert np.nanstd(tr.mouth_area) > 0.01, name
        # the landmarks sit inside the tracked box (with a margin)
        x, y, w, h = tr.median_box()
        lm = np.nanmedian(tr.landmarks, axis=0)
        assert np.all(lm[:, 0] > x - 0.2 * w) and np.all(lm[:, 0] < x + 1.2 * w)


def test_mouth_area_ignores_distance(grid_data):
    tr = first_track(next(iter(grid_data.values()))[0])
    lm = tr.landmarks[tr.present]
    a1 = mouth_area(lm)
    a2 = mouth_area(lm * 2.5 + 17.0)  # the same face 2.5x nearer, elsewhere in the image
    assert np.allclose(a1, a2, rtol=1e-5)
    assert np.allclose(inner_lip_area(lm * 2.5), 6.25 * inner_lip_area(lm), rtol=1e-5)


def test_upscaled_frames_give_the_same_mouth_signal():
    times, frames = read_frames(data_path("av", "grid", "lbax4n.mpg"))
    frames = frames[:40]
    small = track_faces(zip(times[:40], frames, strict=True))
    big = track_faces((t, letterbox(f, (720, 576))[0]) for t, f in zip(times[:40], frames, strict=True))
    a, b = first_track(small).mouth_area, first_track(big).mouth_area
    ok = np.isfinite(a) & np.isfinite(b)
    assert ok.mean() > 0.9
    assert np.corrcoef(a[ok], b[ok])[0, 1] > 0.8


def test_flipped_view_and_no_face():
    times, frames = read_frames(data_path("av", "lrs2", "00001.mp4"))
    frames, times = frames[:30], times[:30]
    # a mirrored, non-contiguous view must still be read correctly
    flipped = track_faces(zip(times, frames[:, :, ::-1], strict=True))
    assert len(flipped.tracks) == 1 and flipped.tracks[0].coverage > 0.9
    # the top-left background corner of a GRID frame, scaled up: no face in it
    _, g = read_frames(data_path("av", "grid", "bbaf2n.mpg"))
    corner = np.stack([letterbox(np.ascontiguousarray(f[:60, :60]), (240, 240))[0] for f in g[:20]])
    none = track_faces(zip(times[:20], corner, strict=True))
    assert none.tracks == () and none.n_frames == 20
    with pytest.raises(VideoInputError, match="uint8"):
        track_faces([(0.0, frames[0].astype(float))])


def test_cache_round_trip(tmp_path):
    clip = data_path("av", "grid", "swiz3n.mpg")
    ft = cached_face_tracks(clip, cache_dir=tmp_path)
    entries = list((tmp_path / "face_tracks").glob("*.npz"))
    assert len(entries) == 1 and not list((tmp_path / "face_tracks").glob(".*.tmp"))
    again = cached_face_tracks(clip, cache_dir=tmp_path)
    assert np.array_equal(again.times, ft.times)
    assert np.allclose(again.tracks[0].mouth_area, ft.tracks[0].mouth_area, equal_nan=True)
    assert again.frame_size == ft.frame_size == (360, 288)
    with pytest.raises(InputError, match="not a face-track file"):
        (tmp_path / "bad.npz").write_bytes(b"nope")
        FaceTracks.load(tmp_path / "bad.npz")
