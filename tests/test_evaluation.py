"""Localisation evaluation (speakerloc.evaluation) on real speech, noise and measured heads."""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.audio.io import load_audio
from speakerloc.data import data_path, speech_files
from speakerloc.errors import DataNotFoundError, HeadModelError, InputError
from speakerloc.evaluation import (
    SUMMARY_KEYS,
    active_segment_starts,
    audio_files_in,
    evaluate_localisation,
    front_back_confusion,
    parse_azimuths,
    select_directions,
)

SETS = {
    "kemar": ("hrtf", "MIT_KEMAR_normal_pinna.sofa"),
    "nh898": ("hrtf", "hrtf_c_nh898.sofa"),
    "surrey": ("brir", "UniS_Anechoic_BRIR_48k.sofa"),
}
# Three speakers (male US, female Indian English, female SiSec), a few segments each.
FILES = ["cmu_arctic_us_aew_a0001.wav", "cmu_arctic_us_axb_a0004.wav", "sisec2011_dev1_female4_src_1.wav"]
AZ = np.arange(-90, 91, 10)


def _files():
    by_name = {p.name: p for p in speech_files()}
    return [by_name[n] for n in FILES]


def _run(which, **kw):
    args = dict(
        sofa=kw.pop("sofa") if "sofa" in kw else data_path(*SETS[which]), speech_files=_files(), snr_db=10.0, segment_s=0.5,
        azimuths=AZ, methods=["gcc-phat"], head_model="measured", max_segments_per_file=3,
    )
    args.update(kw)
    return evaluate_localisation(**args)


@pytest.mark.filterwarnings("ignore:.*clockwise:UserWarning")
@pytest.mark.parametrize("which", list(SETS))
def test_measured_head_front_mae_within_5_degrees(which):
    # 19 directions (10° steps) x 3 speakers x 2 speech segments of 0.5 s, diffuse noise at 10 dB.
    res = _run(which, methods=["gcc-phat"], max_segments_per_file=2)
    d = res.to_dict()
    assert list(d) == ["methods", "config"]
    for name, s in d["methods"].items():
        assert tuple(s) == SUMMARY_KEYS
        assert s["n"] == AZ.size * 6
        assert s["front_back"] == 0.0  # front-only methods, truth in front
        assert s["mae_deg"] <= 5.0, (which, name, s)
        assert s["within_10"] >= 90.0, (which, name, s)
    # per-segment records: every true azimuth present, errors consistent with the estimates
    g = res.methods["gcc-phat"]
    assert set(np.unique(g.true_azimuth_deg)) == set(AZ.astype(float))
    assert np.allclose(g.error_deg, np.abs(g.estimate_deg - g.true_azimuth_deg))
    assert d["config"]["head_model"] == "measured" and d["config"]["sr"] == 48_000


@pytest.mark.parametrize("which", ["kemar48", "nh898", "surrey48"])
def test_bayes_map_front_mae_within_5_degrees(which, request):
    # The paper's map is ~50x slower than GCC-PHAT: 10 directions (20° steps) x 3 speakers x 1 segment.
    az = np.arange(-90, 91, 20)
    res = _run(which, sofa=request.getfixturevalue(which), methods=["bayes"], azimuths=az,
               max_segments_per_file=1)
    s = res.to_dict()["methods"]["bayes"]
    assert s["n"] == az.size * 3 and s["front_back"] == 0.0
    assert s["mae_deg"] <= 5.0, (which, s)
    assert s["within_10"] >= 90.0, (which, s)


@pytest.mark.parametrize("which", ["kemar48", "surrey48"])
def test_pyroomacoustics_baselines_on_measured_heads(which, request):
    res = _run(which, sofa=request.getfixturevalue(which), methods=["srp-phat", "music"], azimuths=np.arange(-90, 91, 15),
               max_segments_per_file=2)
    for name, s in res.to_dict()["methods"].items():
        assert s["n"] == 13 * 6
        assert s["mae_deg"] <= 8.0, (which, name, s)
        assert s["within_10"] >= 85.0, (which, name, s)


def test_mismatched_head_models_are_worse_than_the_measured_one(surrey48):
    az = np.arange(-90, 91, 15)
    mae = {}
    for head in ("measured", "spherical", "free-field"):
        r = _run("surrey", sofa=surrey48, head_model=head, azimuths=az, max_segments_per_file=2)
        mae[head] = r.to_dict()["methods"]["gcc-phat"]["mae_deg"]
    # The iCub-sized models (max ITD 423-543 µs) cannot reach the HATS's 733 µs at the sides.
    assert mae["spherical"] > mae["measured"] + 3.0, mae
    assert mae["free-field"] > mae["spherical"], mae


def test_clean_speech_is_better_than_noisy_and_seed_is_reproducible(kemar48):
    kw = dict(sofa=kemar48, azimuths=[-60, -20, 20, 60], max_segments_per_file=3)
    clean = _run("kemar", snr_db=None, **kw).to_dict()["methods"]["gcc-phat"]
    noisy_a = _run("kemar", snr_db=0.0, **kw).methods["gcc-phat"]
    noisy_b = _run("kemar", snr_db=0.0, **kw).methods["gcc-phat"]
    assert np.array_equal(noisy_a.estimate_deg, noisy_b.estimate_deg)
    assert clean["mae_deg"] < noisy_a.summary()["mae_deg"]
    assert clean["mae_deg"] < 3.0


def test_energy_gate_skips_pauses():
    x = load_audio(_files()[0], sr=48_000, channels=1)[0][0]
    sr = 48_000
    padded = np.concatenate([np.zeros(2 * sr), x, np.zeros(2 * sr)])
    starts = active_segment_starts(padded, sr, 0.5)
    assert starts.size >= 3
    # no kept segment lies in the 2 s of silence at either end
    assert starts.min() >= 2 * sr - sr // 2 and starts.max() + sr // 2 <= padded.size - 2 * sr + sr // 2
    assert active_segment_starts(np.zeros(4 * sr), sr, 0.5).size == 0


def test_front_back_confusion_definition():
    assert front_back_confusion([150.0], [30.0])[0]  # mirror image behind
    assert not front_back_confusion([-80.0], [80.0])[0]  # a left/right error, not front/back
    assert not front_back_confusion([25.0], [30.0])[0]
    assert front_back_confusion([20.0], [170.0])[0]  # truth behind, estimate folded to the front
    assert front_back_confusion([60.0], [120.0])[0]  # only 60° apart, but the mirror image
    assert not front_back_confusion([90.0, -89.013], [90.0, -90.0]).any()  # axis: no mirror
    # truth in front, any front estimate: never a confusion
    est, tru = np.meshgrid(np.arange(-90.0, 91.0, 5.0), np.arange(-90.0, 91.0, 5.0))
    assert not front_back_confusion(est, tru).any()


def test_parse_azimuths():
    assert parse_azimuths("-90:90:5").tolist() == list(np.arange(-90.0, 91.0, 5.0))
    assert parse_azimuths(" 0, 30,-30 ").tolist() == [0.0, 30.0, -30.0]
    for bad in ("-90:90", "a:b:c", "0:90:0", "90:0:5", "", "1,,2", "nan"):
        with pytest.raises(InputError, match="azimuth"):
            parse_azimuths(bad)


def test_select_directions(nh898):
    idx = select_directions(nh898)
    az = nh898.azimuth_deg[idx]
    assert az.min() == -90 and az.max() == 90 and np.all(np.diff(az) > 0)
    assert 2.5 in az.tolist()  # NH898 has 2.5° steps in front
    with pytest.raises(InputError, match=r"not measured in hrtf_c_nh898.sofa .*measured azimuths there"):
        select_directions(nh898, [47.5])


def test_bad_inputs_raise_typed_errors_with_clear_messages(tmp_path, kemar48):
    kemar = kemar48
    with pytest.raises(HeadModelError, match="does not exist"):
        evaluate_localisation(sofa=tmp_path / "missing.sofa", speech_files=_files()[:1])
    with pytest.raises(InputError, match="unknown localisation method 'doa-x'"):
        evaluate_localisation(sofa=kemar, speech_files=_files()[:1], methods=["doa-x"])
    with pytest.raises(HeadModelError, match="unknown head model 'cube'"):
        evaluate_localisation(sofa=kemar, speech_files=_files()[:1], head_model="cube")
    with pytest.raises(InputError, match="longer than the audio"):
        evaluate_localisation(sofa=kemar, speech_files=_files()[:1], segment_s=30.0, methods=["gcc-phat"])
    with pytest.raises(InputError, match="segment length must be"):
        evaluate_localisation(sofa=kemar, speech_files=_files()[:1], segment_s=0.0)
    with pytest.raises(InputError, match="snr_db must be a finite"):
        evaluate_localisation(sofa=kemar, speech_files=_files()[:1], snr_db=float("inf"))
    with pytest.raises(InputError, match="without snr_db"):
        evaluate_localisation(sofa=kemar, speech_files=_files()[:1], noise_files=_files()[:1])
    with pytest.raises(InputError, match="max_segments_per_file must be a positive integer"):
        evaluate_localisation(sofa=kemar, speech_files=_files()[:1], max_segments_per_file=0)
    with pytest.raises(InputError, match="listed twice"):
        evaluate_localisation(sofa=kemar, speech_files=_files()[:1], methods=["music", "music"])
    with pytest.raises(InputError, match="not measured"):
        evaluate_localisation(sofa=kemar, speech_files=_files()[:1], azimuths=[12.0])
    with pytest.raises(HeadModelError, match="cannot read SOFA"):
        bad = tmp_path / "bad.sofa"
        bad.write_bytes(b"not a sofa file")
        evaluate_localisation(sofa=bad, speech_files=_files()[:1])
    silent = tmp_path / "silent.wav"
    import soundfile as sf

    sf.write(silent, np.zeros(48_000 * 2), 48_000)
    with pytest.raises(InputError, match="energy gate"):
        evaluate_localisation(sofa=kemar, speech_files=[silent], methods=["gcc-phat"])
    # folders of speech
    with pytest.raises(DataNotFoundError, match="speech folder .* does not exist"):
        audio_files_in(tmp_path / "nope", what="speech")
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no audio here")
    with pytest.raises(InputError, match="no speech files in"):
        audio_files_in(empty, what="speech")


@pytest.mark.filterwarnings("ignore:.*clockwise:UserWarning")
def test_short_files_are_skipped_with_a_warning():
    by = {p.name: p for p in speech_files()}
    files = [by["cmu_arctic_us_axb_a0005.wav"], by["sisec2011_dev1_female4_src_2.wav"]]  # 1.6 s, 10 s
    with pytest.warns(UserWarning, match="skipping 1 speech file"):
        r = evaluate_localisation(
            sofa=data_path(*SETS["surrey"]), speech_files=files, segment_s=2.0, methods=["gcc-phat"],
            azimuths=[0, 45], snr_db=10.0, max_segments_per_file=1,
        )
    assert set(r.methods["gcc-phat"].files) == {"sisec2011_dev1_female4_src_2.wav"}


def test_sources_behind_are_front_back_confusions_for_a_two_ear_method(kemar48):
    r = _run("kemar", sofa=kemar48, azimuths=[120, 150, -135], max_segments_per_file=1)
    s = r.to_dict()["methods"]["gcc-phat"]
    assert s["front_back"] == 100.0  # every estimate is the front mirror image ...
    assert s["mae_deg"] <= 5.0, s  # ... and close to it (the front-hemifield error)
