"""Silent people behave like listeners: their mouth comes from the clip's own quiet stretches, in
time order, mostly still, without jumps and without the spike train of a short loop."""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.world.scene import Person, Room, Scene, Turn
from speakerloc.world.voices import available_clips, load_talker, quiet_runs

CLIPS = available_clips()


def _acf(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / max(float(np.dot(x, x)), 1e-30))


def _silent_track(tal, seconds=60.0, fps=25.0):
    """A silent face's mouth area as the camera sees it, over ``seconds`` at ``fps``."""
    sc = Scene(Room(), (2.4, 2.5, 1.2), (Person("listener", 10.0, 0.0, 1.5, tal, True, "silent"),), (), seconds)
    return sc.mouth_area(0, np.arange(0, seconds, 1 / fps))


def test_every_clip_family_is_covered():
    assert {p.parent.name for p in CLIPS} >= {"grid", "lrs2", "retalking", "voxceleb2"}


@pytest.mark.parametrize("clip", CLIPS, ids=lambda p: f"{p.parent.name}-{p.stem}")
def test_silent_face_has_no_jumps_and_no_loop_period(clip):
    tal = load_talker(clip)
    a = _silent_track(tal)
    assert np.all(np.isfinite(a))
    d = np.abs(np.diff(a))
    spk = np.abs(np.diff(tal.mouth_area[np.isfinite(tal.mouth_area)]))
    # no jump: the listener's largest frame-to-frame change is within the change a real speaker
    # of the same clip makes in three frames out of four
    assert d.max() <= np.percentile(spk, 75), (d.max(), np.percentile(spk, 75))
    # mostly still: its spread is well below the speaking mouth's
    assert a.std() < 0.6 * np.nanstd(tal.mouth_area), (a.std(), np.nanstd(tal.mouth_area))
    # and it moves: a frozen face is not a listener either
    assert a.std() > 0
    # no periodic spikes: the changes are not a spike train at any period from 0.08 s to 4 s
    # (a loop of the same quiet frames, as the world played before, scores about 1 at its period)
    acf = max(_acf(d, lag) for lag in range(2, 101))
    assert acf < 0.75, acf
    if tal.idle_area.size >= 3:
        looped = np.resize(tal.idle_area, a.size)
        assert _acf(np.abs(np.diff(looped)), tal.idle_area.size) > 0.9


@pytest.mark.parametrize("clip", [CLIPS[k] for k in (0, 12, 17, 21)], ids=lambda p: p.stem)
def test_a_talker_settles_into_listening_without_a_jump(clip):
    # turns of the conversation: at each turn's end the face leaves its last spoken frame for the
    # listener over EDGE_S, and prepares the first spoken frame before the next turn
    tal = load_talker(clip)
    turns = tuple(Turn(0, a, a + 2.0, 2.0 * k) for k, a in enumerate(np.arange(0.5, 18.0, 3.3)))
    sc = Scene(Room(), (2.4, 2.5, 1.2), (Person("p", 10.0, 0.0, 1.5, tal),), turns, 20.0)
    t = np.arange(0, 20.0, 0.04)
    a = sc.mouth_area(0, t)
    sp = sc.speaking(t)[:, 0]
    d = np.abs(np.diff(a))
    edges = sp[1:] != sp[:-1]
    assert edges.sum() >= 10
    spk = np.abs(np.diff(tal.mouth_area[np.isfinite(tal.mouth_area)]))
    # the step across a turn's edge is one a speaking mouth makes (it is one, the blend starts
    # from the edge's spoken frame), and the settling steps after it are small
    assert np.nanmax(d[edges]) <= spk.max()
    assert np.nanmax(d[~sp[1:] & ~sp[:-1]]) <= np.percentile(spk, 90)


def test_listener_material_is_quiet_and_near_closed():
    # GRID clips open and close with about 0.5 s of silence: the listener comes from there
    tal = load_talker([p for p in CLIPS if p.parent.name == "grid"][0])
    assert np.nanmedian(tal.idle_area) < np.nanpercentile(tal.mouth_area, 50)
    # synthetic levels: two quiet stretches and a short one; near-closed mouths preferred
    fps = 25.0
    level = np.zeros(100)
    level[5:30] = -40.0
    level[60:64] = -40.0
    level[70:90] = -35.0
    area = np.full(100, 0.1)
    area[:50] = 0.01
    area[70:80] = 0.01  # then the mouth opens in the quiet (a breath before speaking): not a listener
    runs = quiet_runs(level, area, fps)
    # the 4-frame stretch is too short; edges next to speech or an open mouth lose two frames
    assert runs == [(7, 28), (72, 78)]
