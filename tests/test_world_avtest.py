"""The robot-ears evaluation set: real clips side by side, heard binaurally through the iCub's ears."""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.audio.doa import gcc_phat
from speakerloc.audio.headmodel import FreeFieldHead
from speakerloc.errors import InputError
from speakerloc.vision.tracks import cached_face_tracks
from speakerloc.vision.video import read_audio
from speakerloc.world.avtest import render_composite
from speakerloc.world.voices import available_clips, voiced_span

CLIPS = available_clips()
FAM = {f: [p for p in CLIPS if p.parent.name == f] for f in ("grid", "lrs2", "retalking", "voxceleb2")}
THREE = [FAM["grid"][0], FAM["lrs2"][3], FAM["voxceleb2"][0]]  # one of each family, 3 faces
HEAD = FreeFieldHead()


def _itd(y, sr):
    # PHAT-beta 0.7 and 1024-sample frames: robust on 0.2 s of reverberant, noisy speech
    lags, cc = gcc_phat(y, sr, max_lag_s=HEAD.max_itd, beta=0.7, frame=1024)
    return float(lags[np.argmax(cc)])


@pytest.fixture(scope="module")
def hard():
    # RT60 0.6 s, 0 dB, three faces, the exercise-bike noise (stationary: a blind SNR estimate works)
    return render_composite(THREE, seed=1, rt60_s=0.6, snr_db=0.0, noise=1, duration_s=16.0, sr=16_000)


def test_ears_hear_each_talker_from_its_direction(hard):
    c = hard
    who = c.talker_at(c.audio_t)
    assert set(np.unique(who)) == {-1, 0, 1, 2}
    for k in range(3):
        # the talker's image alone, reverberant (RT60 0.6 s): its ITD is its direction's
        itd = _itd(c.speech[:, who == k], c.sr)
        assert itd == pytest.approx(float(HEAD.itd(c.azimuth_ego[k])), abs=25e-6), (k, itd)
    # and at 10 dB in the 0.3 s room, from the ears' mixture (noise included), at 48 kHz
    easy = render_composite(THREE[:2], seed=4, rt60_s=0.3, snr_db=10.0, duration_s=6.0)
    who = easy.talker_at(easy.audio_t)
    for k in range(2):
        itd = _itd(easy.audio[:, who == k], easy.sr)
        assert itd == pytest.approx(float(HEAD.itd(easy.azimuth_ego[k])), abs=25e-6), (k, itd)


def _blind_snr(c) -> tuple[float, float]:
    """SNR (dB) from the ears' mixture alone: noise power where nobody talks (from 0.3 s after a
    turn ends: a 0.6 s tail is 30 dB down by then), speech power = mixture in turns minus it.
    Also the real noise's own level change (dB) between those stretches and the turns, which
    is the error such an estimate must make."""
    inside = c.talker_at(c.audio_t) >= 0
    quiet = np.ones(c.audio.shape[1], bool)
    for a, b, _ in c.turns:
        quiet[int(a * c.sr) : int((b + 0.3) * c.sr)] = False
    assert quiet.mean() > 0.04
    pn = np.mean(c.audio[:, quiet] ** 2)
    drift = 10 * np.log10(np.mean(c.noise[:, quiet] ** 2) / np.mean(c.noise[:, inside] ** 2))
    return float(10 * np.log10((np.mean(c.audio[:, inside] ** 2) - pn) / pn)), float(abs(drift))


def test_snr_is_the_requested_one(hard):
    c = hard
    assert np.array_equal(c.audio, c.speech + c.noise)
    inside = c.talker_at(c.audio_t) >= 0
    got = 10 * np.log10(np.mean(c.speech[:, inside] ** 2) / np.mean(c.noise[:, inside] ** 2))
    assert got == pytest.approx(0.0, abs=1e-3) and c.snr_db == pytest.approx(0.0, abs=1e-6)
    # each ear too (the faces are 1.5 m away, the ears 0.145 m apart: no level difference to speak of)
    for ear in (0, 1):
        e = 10 * np.log10(np.mean(c.speech[ear, inside] ** 2) / np.mean(c.noise[ear, inside] ** 2))
        assert e == pytest.approx(0.0, abs=1.0)
    # blind, from the mixture: within 1 dB beyond the real noise's own level change
    ten = render_composite(THREE, seed=1, rt60_s=0.6, snr_db=10.0, noise=1, duration_s=16.0, sr=16_000)
    for comp, want in ((ten, 10.0), (c, 0.0)):
        est, drift = _blind_snr(comp)
        assert abs(est - want) <= 1.0 + drift * (1 + 10 ** (-want / 10)), (est, want, drift)


def test_turns_are_as_requested_and_the_ears_follow_them():
    turns = [(0.5, 3.0, 0), (3.4, 6.0, 1), (6.2, 9.0, 0), (9.5, 11.5, 1)]
    c = render_composite(FAM["retalking"][:2], turns=turns, rt60_s=0.3, snr_db=10.0, noise=0,
                         duration_s=12.0, sr=16_000)
    assert c.turns == tuple(turns)
    # the direction heard in 0.2 s frames says who talks; it switches at the requested boundaries
    itds = np.array([HEAD.itd(a) for a in c.azimuth_ego])
    hop = int(0.2 * c.sr)
    mids, heard = [], []
    for s in range(0, c.audio.shape[1] - hop, hop):
        seg = c.speech[:, s : s + hop]
        if np.mean(seg**2) < 1e-2 * np.mean(c.speech**2):
            continue  # a pause between words (20 dB below the mean): nobody to hear
        heard.append(int(np.argmin(np.abs(itds - _itd(c.audio[:, s : s + hop], c.sr)))))
        mids.append((s + hop / 2) / c.sr)
    truth = c.talker_at(np.array(mids))
    near_edge = np.min(np.abs(np.array(mids)[:, None] - np.array([t for a, b, _ in turns for t in (a, b)])),
                       axis=1) < 0.25
    ok = truth >= 0
    assert np.mean(np.array(heard)[ok & ~near_edge] == truth[ok & ~near_edge]) > 0.9


def test_mouth_tracks_are_the_clips_own_and_keep_playing(hard):
    c = hard
    assert c.mouth_area.shape == (3, c.frame_t.size) and c.landmarks.shape == (3, c.frame_t.size, 68, 2)
    assert np.allclose(np.diff(c.frame_t), 0.04)
    k = 1  # an LRS2 face: the cached face track at the clip time its phase gives
    clip = THREE[k]
    y, sr, t0 = read_audio(clip, sr=16_000)
    a, b = voiced_span(y.mean(axis=0), sr)
    loop = (b - a) / sr
    clip_t = t0 + a / sr + np.mod(c.phase_s[k] + c.frame_t, loop)
    tr = max(cached_face_tracks(clip).tracks, key=lambda x: np.isfinite(x.mouth_area).sum())
    j = np.argmin(np.abs(np.asarray(tr.t)[None, :] - clip_t[:, None]), axis=1)
    assert np.isclose(c.mouth_area[k], tr.mouth_area[j], equal_nan=True).mean() > 0.95
    # every face's video keeps playing whether it is heard or not: silent faces' mouths move too
    who = c.talker_at(c.frame_t)
    for f in range(3):
        assert np.nanstd(c.mouth_area[f][(who != f) & (who >= 0)]) > 0.005


def test_a_measured_head_gives_its_own_itds():
    from speakerloc.data import data_path

    sofa = str(data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"))
    c = render_composite(FAM["grid"][1:3], seed=2, rt60_s=0.0, snr_db=10.0, head=sofa, duration_s=4.0)
    assert c.head == sofa and c.head_model is not None
    who = c.talker_at(c.audio_t)
    for k in range(2):
        lags, cc = gcc_phat(c.speech[:, who == k], c.sr, max_lag_s=1e-3, beta=0.7, frame=1024)
        want = float(c.head_model.itd(c.azimuth_ego[k]))
        assert float(lags[np.argmax(cc)]) == pytest.approx(want, abs=25e-6), k
    assert render_composite(FAM["grid"][1:3], duration_s=3.0).head_model.max_itd == pytest.approx(HEAD.max_itd)


def test_bad_composites_are_refused():
    with pytest.raises(InputError, match="2 or 3 clips"):
        render_composite(CLIPS[:1])
    with pytest.raises(InputError, match="twice"):
        render_composite([CLIPS[0], CLIPS[0]])
    with pytest.raises(InputError, match="in view"):
        render_composite(CLIPS[:2], azimuths_deg=[50.0, 0.0])
    with pytest.raises(InputError, match="overlap"):
        render_composite(CLIPS[:2], turns=[(0.5, 3.0, 0), (2.0, 4.0, 1)], duration_s=5.0)
    with pytest.raises(InputError, match="face 2"):
        render_composite(CLIPS[:2], turns=[(0.5, 3.0, 2)], duration_s=5.0)


def test_evaluation_set_holds_out_a_family_and_crosses_conditions():
    from speakerloc.world.avtest import evaluation_set

    out = list(evaluation_set(("lrs2", "voxceleb2"), n_faces=3, rt60s=(0.0, 0.3), snrs=(10.0, 0.0),
                              per_condition=1, duration_s=3.0, seed=5))
    assert [(m["rt60_s"], m["snr_db"]) for m, _ in out] == [(0.0, 10.0), (0.0, 0.0), (0.3, 10.0), (0.3, 0.0)]
    assert all(set(m["families"]) <= {"lrs2", "voxceleb2"} and len(set(m["clips"])) == 3 for m, _ in out)
    # every condition sees the same faces and turns
    assert len({(tuple(m["clips"]), c.turns) for m, c in out}) == 1
    assert [round(c.snr_db, 6) for _, c in out] == [10.0, 0.0, 10.0, 0.0]
    with pytest.raises(InputError, match="unknown clip families"):
        next(evaluation_set(("tv",)))
