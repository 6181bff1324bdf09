"""The multi-source deep localiser: trained on mixtures of single-talker chunks, it finds two talkers.

Real speech at measured Surrey BRIR directions (front hemifield), 10 dB real diffuse noise, 16 kHz.
A tiny network trained for a few seconds on mixtures of four voices' chunks must find both talkers
of two-talker mixtures of two voices it never heard: a single-peak read-out's recall is at most
0.5 there.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from speakerloc.audio.io import load_audio
from speakerloc.data import speech_files
from speakerloc.dataset import Dataset, render_dataset
from speakerloc.errors import InputError, ModelFileError

TRAIN_VOICES = ["cmu_arctic_us_aew_a0001.wav", "sisec2011_dev1_female4_src_1.wav",
                "sisec2011_dev1_male4_src_1.wav", "vctk_p286_011.wav"]
TEST_VOICES = ["cmu_arctic_us_axb_a0004.wav", "picovoice_test_de.wav"]
SR = 16_000


def _voices(names, seconds):
    by = {p.name: p for p in speech_files()}
    return [load_audio(by[n], sr=SR, channels=1)[0][0][: int(seconds * SR)] for n in names]


@pytest.fixture(scope="module")
def data(tmp_path_factory, surrey48, noise48):
    root = tmp_path_factory.mktemp("multi")
    hr = surrey48.resampled(SR)
    front = [i for i, a in enumerate(hr.azimuth_deg) if abs(a) <= 80 and abs(hr.elevation_deg[i]) < 1e-6]
    noise = [n[::3] for n in noise48]  # 48 → 16 kHz: a diffuse field's texture, not its exact spectrum
    common = dict(hrirs=hr, noise=noise, mic_distance_m=0.15, snr_db=10.0, chunk_s=0.5, directions=front)
    tr = render_dataset(root / "train", speech=_voices(TRAIN_VOICES, 3.0), hop_s=0.5, rng=1, **common)
    te = render_dataset(root / "test", speech=_voices(TEST_VOICES, 2.5), hop_s=0.5, rng=2,
                        speaker_ids=[10, 11], **common)
    return root, tr, te


@pytest.fixture(scope="module")
def trained(data):
    from speakerloc.localiser.multisource import MultiTrainConfig, train_multi

    root, tr, _ = data
    cfg = MultiTrainConfig(datasets=(str(tr.path),), out=str(root / "multi.pt"), n_mixtures=2000, epochs=8,
                           batch_size=64, lr=3e-3, n_bands=16, n_lags=41, conv_channels=(16, 16), cue_hidden=16,
                           hidden=64, progress=False, seed=0)
    return train_multi(cfg)


def _score(loc, test_ds, k, n, seed):
    from speakerloc.localiser.multisource import build_mixtures, match_count

    a = test_ds.arrays(fields=("x", "azimuth_deg"))
    w = [0.0] * (k - 1) + [1.0]
    mix, lab = build_mixtures(a["x"], a["azimuth_deg"], n, np.random.default_rng(seed), weights=w,
                              min_separation_deg=30.0)
    tp = ne = nt = 0
    probs = loc.posterior_batch(mix)
    from speakerloc.localiser.multisource import posterior_peaks

    for p, row in zip(probs, lab, strict=True):
        truth = [t for t in row if np.isfinite(t)]
        est = [q.azimuth_deg for q in posterior_peaks(p, loc.net.cfg.azimuth_grid, threshold=loc.threshold)]
        tp += match_count(est, truth, 10.0)
        ne += len(est)
        nt += len(truth)
    return tp / max(ne, 1), tp / nt


def test_tiny_multisource_model_finds_two_unheard_talkers(data, trained):
    from speakerloc.localiser.multisource import MultiSourceLocaliser

    _, _, te = data
    loc = MultiSourceLocaliser.load(trained.model_path)
    assert 0.0 < loc.threshold < 1.0
    p2, r2 = _score(loc, te, 2, 120, seed=3)
    # a single-peak read-out recalls at most half of two talkers
    assert r2 >= 0.62, (p2, r2)
    assert p2 >= 0.7, (p2, r2)
    p1, r1 = _score(loc, te, 1, 60, seed=4)
    assert r1 >= 0.85 and p1 >= 0.6, (p1, r1)


def test_threshold_is_calibrated_to_the_false_alarm_rate(data, trained):
    # the model file records the validation mixtures' numbers at its threshold: at a 10 % false
    # alarm rate per mixture, precision over all mixtures cannot be far below 0.9
    info = json.loads(trained.model_path.with_suffix(".json").read_text())
    v = info["result"]["validation"]["all"]
    assert v["precision"] >= 0.85, v
    assert info["detection"]["threshold"] == pytest.approx(trained.threshold)
    assert info["datasets"][0]["n_samples"] == len(Dataset.open(data[1].path))


def test_locate_and_localise_resample_and_windows(data, trained):
    from speakerloc.audio.io import resample
    from speakerloc.localiser.multisource import MultiSourceLocaliser

    _, _, te = data
    loc = MultiSourceLocaliser.load(trained.model_path)
    a = te.arrays(fields=("x", "azimuth_deg"))
    i = int(np.argmin(np.abs(a["azimuth_deg"] - 40.0)))
    y48 = resample(a["x"][i], SR, 48_000)
    peaks = loc.locate(y48, 48_000)
    assert peaks and abs(peaks[0].azimuth_deg - a["azimuth_deg"][i]) <= 10.0
    track = loc.localise(np.concatenate([a["x"][i], a["x"][i]], axis=1), SR, win_s=0.5, hop_s=0.25)
    assert [round(t, 3) for t, _ in track] == [0.25, 0.5, 0.75]


def test_bad_inputs_and_files(tmp_path, data, trained):
    from speakerloc.localiser.multisource import (
        MultiSourceLocaliser,
        MultiTrainConfig,
        posterior_peaks,
        train_multi,
    )

    with pytest.raises(InputError, match="talker_weights"):
        train_multi(MultiTrainConfig(datasets=(str(data[1].path),), talker_weights=(1.0, 0.0)))
    with pytest.raises(InputError, match="no dataset"):
        train_multi(MultiTrainConfig())
    with pytest.raises(InputError, match="threshold"):
        posterior_peaks(np.zeros(360), np.arange(360) - 180.0, threshold=float("nan"))
    bad = tmp_path / "x.pt"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ModelFileError):
        MultiSourceLocaliser.load(bad)
    # a single-source localiser file is not a multi-source one
    from speakerloc.localiser.shipped import default_model_path

    with pytest.raises(ModelFileError, match="format"):
        MultiSourceLocaliser.load(default_model_path("icub"))


def test_cli_train_and_localise_sources(tmp_path, data, trained, capsys):
    from speakerloc.audio.io import save_audio
    from speakerloc.cli import main
    from speakerloc.localiser.multisource import match_count

    _, tr, te = data
    a = te.arrays(fields=("x", "azimuth_deg"))
    # four 0.5 s windows, two talkers each (50-80° apart), one after the other
    pairs = [(-50.0, 30.0), (-20.0, 60.0), (-70.0, 0.0), (10.0, 70.0)]
    unit = a["x"] / np.sqrt(np.mean(a["x"] ** 2, axis=(1, 2), keepdims=True))
    # the first chunk at one direction and the last at the other: two voices, not one signal twice
    # (two copies of one signal are coherent sources, whose GCC peaks between them)
    at = lambda az: np.flatnonzero(np.abs(a["azimuth_deg"] - az) < 0.5)  # noqa: E731
    idx = [(int(at(p)[0]), int(at(q)[-1])) for p, q in pairs]
    wav = tmp_path / "two.wav"
    save_audio(wav, np.concatenate([0.1 * (unit[i] + unit[j]) for i, j in idx], axis=1), SR)
    assert main(["localise-sources", str(wav), "--localiser", str(trained.model_path), "--json", "--hop", "0.5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["windows"]) == 4
    # the command reports what the API finds in the same recording (24-bit WAV round trip)
    from speakerloc.audio.io import load_audio
    from speakerloc.localiser.multisource import MultiSourceLocaliser

    y, sr = load_audio(wav, sr=None, channels=2)
    api = MultiSourceLocaliser.load(trained.model_path).localise(y, sr, hop_s=0.5)
    for w, (t, peaks) in zip(out["windows"], api, strict=True):
        assert w["t"] == pytest.approx(t)
        assert [s["azimuth_deg"] for s in w["sources"]] == pytest.approx([p.azimuth_deg for p in peaks], abs=0.01)
    hits = sum(match_count([s["azimuth_deg"] for s in w["sources"]], [a["azimuth_deg"][i], a["azimuth_deg"][j]], 10.0)
               for w, (i, j) in zip(out["windows"], idx, strict=True))
    assert hits >= 3, out["windows"]  # of 8 talkers (the tiny model's recall of two is about 0.7)
    model = tmp_path / "m.pt"
    assert main(["train-multi-localiser", str(tr.path), "--out", str(model), "--epochs", "1", "--mixtures", "200",
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert model.exists() and 0.0 <= res["threshold"] <= 1.0
    assert main(["localise-sources", str(tmp_path / "missing.wav"), "--localiser", str(model)]) == 2
    assert main(["train-multi-localiser", str(tmp_path), "--out", str(tmp_path / "x.pt")]) == 2
    assert "not a speakerloc dataset" in capsys.readouterr().err


def test_mixtures_swap_ears_with_the_label_and_keep_talkers_apart():
    from speakerloc.localiser.multisource import build_mixtures

    rng = np.random.default_rng(0)
    a = rng.standard_normal(800)
    # chunk 0 at +30° (louder left), chunk 1 at -50° (louder right)
    x = np.stack([np.stack([a, 0.5 * a]), np.stack([0.5 * a[::-1], a[::-1]])])
    mix, lab = build_mixtures(x, np.array([30.0, -50.0]), 400, rng, weights=(1.0,), swap_ears=True)
    left_louder = np.mean(mix[:, 0] ** 2, axis=1) > np.mean(mix[:, 1] ** 2, axis=1)
    # a label on the left (positive) always comes with the louder left ear, swapped or not
    assert np.array_equal(left_louder, lab[:, 0] > 0)
    assert set(np.round(lab[:, 0])) == {30.0, -30.0, 50.0, -50.0}
    mix, lab = build_mixtures(x, np.array([30.0, -50.0]), 50, rng, weights=(0.0, 1.0), min_separation_deg=60.0)
    assert np.all(np.abs(lab[:, 0] - lab[:, 1]) >= 60.0)


def test_shipped_multi_icub_model_is_self_supervised_and_hears_two_free_field_talkers():
    """``model:multi-icub`` (trained on self-labelled chunks of the simulated iCub, GRID voices)
    on two talkers of the held-out shared speech at free-field delays of the iCub's pair."""
    from speakerloc.localiser.multisource import (
        MultiSourceLocaliser,
        default_multi_model_path,
        match_count,
    )
    from speakerloc.selfsup import collect as C

    assert default_multi_model_path().is_file(), "the shipped model:multi-icub is missing"
    loc = MultiSourceLocaliser.load("model:multi-icub")
    info = loc.info
    assert loc.head == "icub-free-field" and loc.sr == SR and 0.0 < loc.threshold < 1.0
    assert {d["label_source"] for d in info["datasets"]} == {"self-supervised"}
    assert info["init_from"]["label_source"] == "self-supervised"
    rng = np.random.default_rng(0)
    voices = [load_audio(f, sr=SR, channels=1)[0][0] for f in C.test_speech_files()[:6]]
    f = np.fft.rfftfreq(SR // 2, 1 / SR)
    tp = ne = 0
    for _ in range(20):
        az = rng.choice(np.arange(-80, 81, 5), size=2, replace=False)
        while abs(az[0] - az[1]) < 30:
            az = rng.choice(np.arange(-80, 81, 5), size=2, replace=False)
        y = np.zeros((2, SR // 2))
        for a, v in zip(az, rng.choice(len(voices), size=2, replace=False), strict=True):
            s = rng.integers(0, voices[v].size - SR)
            spec = np.fft.rfft(voices[v][s : s + SR // 2])
            itd = 0.145 * np.sin(np.deg2rad(a)) / 343.0  # the left ear leads a source on the left
            p = np.stack([np.fft.irfft(spec * np.exp(2j * np.pi * f * itd / 2), n=SR // 2),
                          np.fft.irfft(spec * np.exp(-2j * np.pi * f * itd / 2), n=SR // 2)])
            y += p / np.sqrt(np.mean(p**2))
        y += 0.3 * rng.standard_normal(y.shape)
        est = [q.azimuth_deg for q in loc.locate(y, SR)]
        tp += match_count(est, [float(a) for a in az], 10.0)
        ne += len(est)
    # one peak per mixture would recall at most half of the 40 talkers
    assert tp / 40 > 0.5 and tp / ne >= 0.75, (tp, ne)
