"""Three real clips side by side, the soundtrack taking turns (vision.compose.compose_row)."""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.data import data_path
from speakerloc.errors import InputError
from speakerloc.vision.compose import compose_row
from speakerloc.vision.video import read_audio, read_frames

AV = data_path("av")
THREE = [AV / "grid" / "bbaf2n.mpg", AV / "lrs2" / "00019.mp4", AV / "voxceleb2" / "Pose_Source_00473.mp4"]


@pytest.fixture(scope="module")
def row():
    return compose_row(THREE, turn_s=[2.0, 1.5, 2.5, 2.0], seed=3, height=144)


def test_three_sides_frames_and_boxes(row):
    sc = row
    assert sc.n_sides == 3 and len(sc.names) == 3 and len(sc.splits) == 2
    w, h = sc.frame_size
    f = sc.frame(10)
    assert f.shape == (h, w, 3) and f.dtype == np.uint8 and h == 144
    # a box centred in each third of the frame is on that side
    edges = (0, *sc.splits, w)
    for k in range(3):
        cx = (edges[k] + edges[k + 1]) / 2
        assert sc.side_of((cx - 5, 10, 10, 10)) == k
    # seeded turns: never the same side twice in a row, the requested lengths, back to back
    who = [s for _, _, s in sc.turns]
    assert all(a != b for a, b in zip(who[:-1], who[1:], strict=True))
    assert [round(b - a, 6) for a, b, _ in sc.turns] == [2.0, 1.5, 2.5, 2.0]
    assert sc.talker_at(np.array([1.0, 8.5])).tolist() == [who[0], -1]


def test_each_turn_is_the_talkers_own_voice_at_its_clip_time(row):
    sc = row
    for a, b, k in sc.turns:
        side = sc._sides[k]
        y, sr, t0 = read_audio(THREE[k], sr=sc.sr)
        y = y.mean(axis=0)
        n0, n1 = int(round((a + 0.05) * sc.sr)), int(round((b - 0.05) * sc.sr))
        # the scene starts side k at k/3 of its loop; the loop starts at the first video frame
        t_frames, _ = read_frames(THREE[k])
        start = int(round((t_frames[0] - t0) * sc.sr))
        phase = int(round(k / 3 * side.duration * sc.sr))
        idx = np.mod(np.arange(n0, n1) + phase, int(round(side.duration * sc.sr))) + start
        own = y[np.clip(idx, 0, y.size - 1)]
        assert np.corrcoef(sc.audio[0, n0:n1], own)[0, 1] > 0.99, k


def test_bad_rows_are_refused():
    with pytest.raises(InputError, match="2 or 3 sides"):
        compose_row(THREE[:1])
    with pytest.raises(InputError, match="first"):
        compose_row(THREE, first=3)
