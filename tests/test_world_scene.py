"""The scene: real talkers, turn schedule, geometry, reproducibility, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.audio.headmodel import wrap_deg
from speakerloc.data import data_path
from speakerloc.errors import AudioInputError, InputError
from speakerloc.robot.sim import SimRobot
from speakerloc.world.random_scene import make_scene
from speakerloc.world.scene import Person, Room, Scene, draw_turns
from speakerloc.world.voices import LEVEL_RMS, available_clips, load_talker, load_voice, voiced_span

GRID = [p for p in available_clips() if p.parent.name == "grid"]


@pytest.fixture(scope="module")
def scene3():
    return make_scene(3, duration_s=12.0, seed=7, clips=GRID[:3], rt60_s=0.0, n_hidden=1, n_radios=1,
                      n_silent_faces=0, snr_db=20.0)


def test_talker_is_a_real_clip_with_its_measured_mouth_track():
    tal = load_talker(GRID[0])
    assert tal.sr == 48_000 and tal.has_face
    assert np.sqrt(np.mean(tal.audio**2)) == pytest.approx(LEVEL_RMS, rel=1e-6)
    # mouth samples at the clip's 25 fps over the whole voice loop
    assert np.median(np.diff(tal.mouth_t)) == pytest.approx(1 / 25, abs=1e-3)
    assert tal.mouth_t[0] >= 0 and tal.mouth_t[-1] <= tal.duration
    area = tal.mouth_area[np.isfinite(tal.mouth_area)]
    assert area.size > 0.8 * tal.mouth_area.size and np.std(area) > 0
    # the clip's silent frames show a more closed mouth than its speech
    assert np.nanmean(tal.idle_area) < np.nanmean(area)


def test_mouth_opens_with_the_voice():
    # real recordings: mouth area follows the speech envelope (positive correlation) on most clips
    rs = []
    for clip in GRID[:6]:
        tal = load_talker(clip)
        n = int(tal.sr / 25)
        env = np.array([np.sqrt(np.mean(tal.audio[max(0, int(t * tal.sr) - n): int(t * tal.sr) + n] ** 2))
                        for t in tal.mouth_t])
        ok = np.isfinite(tal.mouth_area)
        rs.append(np.corrcoef(env[ok], tal.mouth_area[ok])[0, 1])
    assert np.median(rs) > 0.2, rs


def test_turn_schedule_has_turns_pauses_and_overlaps():
    rng = np.random.default_rng(0)
    turns = draw_turns(3, 300.0, rng, p_overlap=0.3)
    starts = np.array([t[1] for t in turns])
    ends = np.array([t[2] for t in turns])
    assert np.all(np.diff(starts) > 0) and np.all(ends > starts) and ends.max() <= 300.0
    # never the same talker twice in a row, all talkers take part
    who = [t[0] for t in turns]
    assert all(a != b for a, b in zip(who[:-1], who[1:], strict=True)) and set(who) == {0, 1, 2}
    gaps = starts[1:] - ends[:-1]
    assert np.mean(gaps < 0) == pytest.approx(0.3, abs=0.1)  # overlaps
    assert np.mean(gaps > 0.25) > 0.5  # pauses
    durations = ends - starts
    assert 1.5 <= durations[:-1].min() and durations.max() <= 4.0


def test_nobody_overlaps_their_own_turns():
    # overlaps are between different talkers only, whatever the draw (scene ends included)
    for seed in range(300):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(1, 5))
        turns = draw_turns(n, float(rng.uniform(3, 40)), rng, p_overlap=0.5)
        for k in range(n):
            mine = [t for t in turns if t[0] == k]
            assert all(b[1] >= a[2] for a, b in zip(mine[:-1], mine[1:], strict=True)), seed


def test_scene_kinds_and_schedule(scene3):
    sc = scene3
    kinds = [(p.mode, p.has_face) for p in sc.people]
    assert kinds[:3] == [("turns", True)] * 3
    assert ("turns", False) in kinds and ("continuous", False) in kinds
    sp = sc.speaking(np.arange(0, 12, 0.01))
    radio = [i for i, p in enumerate(sc.people) if p.mode == "continuous"][0]
    assert sp[:, radio].all()
    takers = [i for i, p in enumerate(sc.people) if p.mode == "turns"]
    assert all(sp[:, i].any() for i in takers)
    # each person's voice continues its loop from turn to turn
    for i in takers:
        trs = sc.person_turns(i)
        for a, b in zip(trs[:-1], trs[1:], strict=True):
            assert b.offset == pytest.approx(a.offset + a.end - a.start)


def test_dry_signal_is_the_real_voice_during_turns(scene3):
    sc = scene3
    i = 0
    tr = sc.person_turns(i)[0]
    a, b = round(tr.start * sc.sr), round(tr.end * sc.sr)
    x = sc.dry(i, a - 1000, b + 1000)
    assert np.all(x[:1000] == 0) and np.all(x[-1000:] == 0)
    mid = x[1000 + 2000 : 1000 + (b - a) - 2000]
    ref = sc.people[i].talker.samples(int(round(tr.offset * sc.sr)) + 2000, mid.size)
    assert np.corrcoef(mid, ref)[0, 1] > 0.999


def test_state_ego_azimuth_is_world_minus_pan(scene3):
    sc = scene3
    for pan in (-40.0, -10.0, 0.0, 25.0, 45.0):
        st = sc.state(3.0, pan, 0.0)
        for p, ps in zip(sc.people, st.people, strict=True):
            assert ps.azimuth_ego == pytest.approx(float(wrap_deg(p.azimuth_deg - pan)), abs=1e-9)
            assert ps.elevation_ego == pytest.approx(p.elevation_deg, abs=1e-9)
            assert ps.distance_m == pytest.approx(p.distance_m)
    # tilt moves elevations by -tilt for a source straight ahead
    front = Scene(Room(), (2.4, 2.5, 1.2), (Person("f", 0.0, 5.0, 1.5, load_talker(GRID[0])),), (), 2.0)
    assert front.state(0.0, 0.0, 15.0).people[0].elevation_ego == pytest.approx(-10.0)


def test_same_seed_same_scene_bit_identical_audio():
    def run(seed):
        sc = make_scene(2, duration_s=3.0, seed=seed, clips=GRID[:4], rt60_s=0.2, room_size_m=(4.0, 3.5, 2.6),
                        snr_db=20.0)
        sim = SimRobot(sc)
        sim.move(20.0, 5.0)
        return sc, np.concatenate([sim.read(0.7).audio.samples for _ in range(3)], axis=1)

    sa, ya = run(11)
    sb, yb = run(11)
    sc_, yc = run(12)
    assert np.array_equal(ya, yb)
    assert [(p.name, p.azimuth_deg) for p in sa.people] == [(p.name, p.azimuth_deg) for p in sb.people]
    assert sa.turns == sb.turns
    assert not np.array_equal(ya, yc)
    assert sa.turns != sc_.turns


def test_a_noise_source_plays_all_the_time_without_a_face():
    sc = make_scene(1, duration_s=4.0, seed=2, clips=GRID[:1], n_noise_sources=1, snr_db=None)
    src = sc.people[-1]
    assert src.name.startswith("noise:") and not src.has_face and src.mode == "continuous"
    x = sc.dry(len(sc.people) - 1, 0, 4 * sc.sr)
    frames = x[: x.size // 4800 * 4800].reshape(-1, 4800)
    assert np.all(np.sqrt(np.mean(frames**2, axis=1))[1:-1] > 0.1 * LEVEL_RMS)  # never silent


def test_faceless_voice_and_level():
    v = load_voice(data_path("speech", "cmu_arctic_us_aew_a0001.wav"))
    assert not v.has_face and v.sr == 48_000
    assert np.sqrt(np.mean(v.audio**2)) == pytest.approx(LEVEL_RMS)
    with pytest.raises(InputError, match="no face"):
        v.mouth_at(0.0)


def test_bad_scenes_are_refused():
    tal = load_talker(GRID[0])
    v = load_voice(data_path("speech", "cmu_arctic_us_aew_a0001.wav"))
    with pytest.raises(InputError, match="outside the room"):
        Scene(Room((3.0, 3.0, 2.5)), (1.5, 1.5, 1.2), (Person("far", 0.0, 0.0, 4.0, tal),), (), 2.0)
    with pytest.raises(InputError, match="inside the room"):
        Scene(Room((3.0, 3.0, 2.5)), (5.0, 1.5, 1.2), (), (), 2.0)
    with pytest.raises(InputError, match="room size"):
        Room((3.0, -1.0, 2.5))
    with pytest.raises(InputError, match="rt60_s"):
        Room(rt60_s=5.0)
    with pytest.raises(InputError, match="no mouth track"):
        Person("p", 0.0, 0.0, 1.0, v, has_face=True)
    with pytest.raises(InputError, match="no talker"):
        Person("p", 0.0, 0.0, 1.0, None, has_face=False, mode="turns")
    with pytest.raises(InputError, match="mode"):
        Person("p", 0.0, 0.0, 1.0, tal, mode="sing")
    with pytest.raises(InputError, match="distance_m"):
        Person("p", 0.0, 0.0, 0.1, tal)
    with pytest.raises(InputError, match="n_people"):
        make_scene(-1)
    with pytest.raises(InputError, match="at least one"):
        make_scene(0)
    with pytest.raises(InputError, match="azimuths_deg has 1 values for 2"):
        make_scene(2, clips=GRID[:2], azimuths_deg=[10.0])
    with pytest.raises(InputError, match="real clips"):
        make_scene(3, clips=GRID[:2])
    with pytest.raises(AudioInputError, match="silent"):
        voiced_span(np.zeros(48_000), 48_000)
