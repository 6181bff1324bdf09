"""Faces talking without being heard: a muted screen and a whisperer, beside a listener."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from speakerloc.cli import main
from speakerloc.errors import InputError
from speakerloc.robot.sim import SimRobot
from speakerloc.world.random_scene import make_scene
from speakerloc.world.scene import WHISPER_DB, Person
from speakerloc.world.voices import available_clips, load_talker

GRID = [p for p in available_clips() if p.parent.name == "grid"]


@pytest.fixture(scope="module")
def scene():
    # one heard talker, a listener, a muted screen and a whisperer; anechoic, no noise
    return make_scene(1, n_silent_faces=1, n_muted=1, n_whisperers=1, duration_s=12.0, seed=3, clips=GRID[:4],
                      snr_db=None, azimuths_deg=[-30.0, -10.0, 10.0, 30.0], distances_m=[1.5] * 4)


def _index(sc, mode):
    return next(i for i, p in enumerate(sc.people) if p.mode == mode)


def test_truth_marks_them_as_talkers_nobody_hears(scene):
    sc = scene
    t = np.arange(0, sc.duration_s, 0.04)
    sp, tk = sc.speaking(t), sc.talking(t)
    talker, listener, muted, whisper = (_index(sc, m) for m in ("turns", "silent", "muted", "whisper"))
    assert sp[:, talker].any() and not sp[:, [listener, muted, whisper]].any()
    assert tk[:, muted].all() and not tk[:, listener].any()
    # the whisperer whispers in bursts of its own, with pauses
    assert 0.2 < tk[:, whisper].mean() < 0.8
    assert np.array_equal(tk[:, talker], sp[:, talker])
    st = sc.state(float(t[np.argmax(tk[:, whisper])]))
    assert st.people[whisper].talking and not st.people[whisper].speaking
    gt = SimRobot(sc, render_audio=False).ground_truth
    heard = {d["person"]: d["heard"] for d in gt.turns()}
    assert heard[talker] and heard[muted] is False and heard[whisper] is False
    assert {p["person"]: p["heard"] for p in gt.people()} == {talker: True, listener: False, muted: False,
                                                               whisper: False}


def test_camera_sees_their_mouths_talk(scene):
    sc = scene
    sim = SimRobot(sc, render_audio=False)
    frames = [f for _ in range(24) for f in sim.read(0.5).frames]
    t = np.array([f.t for f in frames])
    area = {i: np.array([next(x.mouth_area for x in f.faces if x.track_id == i) for f in frames])
            for i in range(4)}
    listener, muted, whisper = (_index(sc, m) for m in ("silent", "muted", "whisper"))
    # a muted screen shows the clip's real talking track, at scene time
    tal = sc.people[muted].talker
    assert np.allclose(area[muted], tal.mouth_at(t), equal_nan=True)
    # talking mouths move far more than a listener's
    bursts = sc.talking(t)[:, whisper]
    assert np.nanstd(area[muted]) > 3 * np.nanstd(area[listener])
    assert np.nanstd(area[whisper][bursts]) > 3 * np.nanstd(area[listener])


def test_muted_makes_no_sound_and_a_whisper_is_far_below_a_voice(scene):
    sc = scene
    sim = SimRobot(sc)
    from speakerloc.world.acoustics import SceneAudio

    au = SceneAudio(sc, sim.renderer)
    n = int(sc.duration_s * sc.sr)
    still = lambda ts: np.zeros((np.size(ts), 2))  # noqa: E731
    talker, muted, whisper = (_index(sc, m) for m in ("turns", "muted", "whisper"))
    assert not np.any(au.render_source(muted, 0, n, still))
    y_t, y_w = au.render_source(talker, 0, n, still), au.render_source(whisper, 0, n, still)
    t = np.arange(n) / sc.sr
    on_t, on_w = sc.speaking(t[::480])[:, talker], sc.talking(t[::480])[:, whisper]
    p_t = np.mean(y_t[:, ::480][:, on_t] ** 2)
    p_w = np.mean(y_w[:, ::480][:, on_w] ** 2)
    # same distance, so the level at the ears is the whisper level (speech varies: within 4 dB)
    assert 10 * np.log10(p_w / p_t) == pytest.approx(WHISPER_DB, abs=4.0)


def test_bad_unheard_options_are_refused():
    with pytest.raises(InputError, match="whisper_db"):
        make_scene(1, n_whisperers=1, whisper_db=6.0, clips=GRID[:2])
    with pytest.raises(InputError, match="n_muted"):
        make_scene(1, n_muted=-1, clips=GRID[:2])
    with pytest.raises(InputError, match="face"):
        Person("p", 0.0, 0.0, 1.0, load_talker(GRID[0]), has_face=False, mode="muted")


def test_simulate_cli_muted_and_whisperers(tmp_path, capsys):
    out = tmp_path / "s"
    code = main(["simulate", "--talkers", "1", "--muted", "1", "--whisperers", "1", "--no-noise",
                 "--seconds", "2.5", "--seed", "2", "--out", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    modes = {p["person"]: p["mode"] for p in summary["people"]}
    assert sorted(modes.values()) == ["muted", "turns", "whisper"]
    with open(out / "truth.csv") as fh:
        rows = list(csv.DictReader(fh))
    for mode in ("muted", "whisper"):
        mine = [r for r in rows if modes[int(r["person"])] == mode]
        assert all(r["speaking"] == "0" for r in mine) and any(r["talking"] == "1" for r in mine)
    assert all(not d["heard"] for d in summary["turns"] if modes[d["person"]] in ("muted", "whisper"))
    assert main(["simulate", "--help"]) == 0
    helptext = capsys.readouterr().out
    assert "--muted" in helptext and "--whisperers" in helptext
