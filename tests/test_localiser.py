"""The deep localiser on real data: real speech at measured Surrey BRIR directions, diffuse noise.

A tiny network trained for a few seconds on four voices must localise two voices it never heard
far better than chance (chance MAE over -90..90° is about 60°).
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from speakerloc.audio.io import load_audio, resample, save_audio
from speakerloc.data import data_path, speech_files
from speakerloc.dataset import Dataset, render_dataset
from speakerloc.errors import AudioInputError, InputError, ModelMismatchError, SofaConventionWarning
from speakerloc.localiser import FeatureConfig, FeatureExtractor

TRAIN_VOICES = ["cmu_arctic_us_aew_a0001.wav", "sisec2011_dev1_female4_src_1.wav",
                "sisec2011_dev1_male4_src_1.wav", "vctk_p286_011.wav"]
TEST_VOICES = ["cmu_arctic_us_axb_a0004.wav", "picovoice_test_de.wav"]


def _voices(names, seconds):
    by = {p.name: p for p in speech_files()}
    return [load_audio(by[n], sr=48_000, channels=1)[0][0][: int(seconds * 48_000)] for n in names]


@pytest.fixture(scope="module")
def datasets(tmp_path_factory, surrey48, noise48):
    root = tmp_path_factory.mktemp("loc")
    common = dict(hrirs=surrey48, noise=noise48, mic_distance_m=0.15, snr_db=10.0, chunk_s=0.5)
    train = render_dataset(root / "train", speech=_voices(TRAIN_VOICES, 3.5), hop_s=0.5, rng=1, **common)
    test = render_dataset(root / "test", speech=_voices(TEST_VOICES, 2.5), hop_s=0.5, rng=2,
                          speaker_ids=[10, 11], **common)
    return root, train, test


@pytest.fixture(scope="module")
def trained(datasets):
    from speakerloc.localiser import LocaliserTrainConfig, train

    root, train_ds, _ = datasets
    cfg = LocaliserTrainConfig(dataset=str(train_ds.path), out=str(root / "tiny.pt"), epochs=6, batch_size=64,
                      lr=3e-3, augment_copies=1, n_bands=16, n_lags=41, conv_channels=(16, 16),
                      cue_hidden=16, hidden=48, progress=False, seed=0)
    return train(cfg)


def test_tiny_model_localises_unheard_voices(datasets, trained):
    from speakerloc.localiser import DeepLocaliser

    _, train_ds, test_ds = datasets
    loc = DeepLocaliser.load(trained.model_path)
    scores = loc.evaluate(test_ds)
    assert scores["n"] >= 200
    # chance is ~60°, the classic GCC-PHAT baseline on this set is ~2°
    assert scores["mae_deg"] < 5.0, scores
    assert scores["within_5deg"] > 0.8, scores
    # truth equals the labels in a ground-truth dataset: same score either way
    assert loc.evaluate(test_ds, use="truth")["mae_deg"] == pytest.approx(scores["mae_deg"])
    assert trained.n_params < 300_000
    assert trained.model_path.stat().st_size < 3e6


def test_model_file_records_how_it_was_made(datasets, trained):
    from speakerloc.localiser import DeepLocaliser

    _, train_ds, _ = datasets
    loc = DeepLocaliser.load(trained.model_path)
    info = loc.info
    assert (loc.sr, loc.head, loc.mic_distance_m) == (48_000, "UniS_Anechoic_BRIR_48k.sofa", 0.15)
    assert info["dataset"]["hash"] == train_ds.content_hash()
    assert info["train"]["epochs"] == 6 and info["train"]["seed"] == 0
    assert info["features"]["n_bands"] == 16 and info["net"]["conv_channels"] == [16, 16]
    curve = json.loads(trained.curve_json.read_text())["curve"]
    assert [c["epoch"] for c in curve] == list(range(1, 7))
    assert {"train_loss", "val_loss", "val_mae_deg"} <= set(curve[0])
    # it learnt: validation error fell
    assert curve[-1]["val_mae_deg"] < 0.5 * curve[0]["val_mae_deg"]
    assert trained.curve_png.stat().st_size > 5_000
    assert json.loads(trained.model_path.with_suffix(".json").read_text())["dataset"]["hash"] == info["dataset"]["hash"]


def test_locate_resamples_and_localise_tracks_a_moving_source(datasets, trained):
    from speakerloc.localiser import DeepLocaliser

    _, _, test_ds = datasets
    loc = DeepLocaliser.load(trained.model_path)
    a = test_ds.arrays()
    right = int(np.flatnonzero(a["azimuth_deg"] == -60)[0])
    left = int(np.flatnonzero(a["azimuth_deg"] == 45)[0])
    e48 = loc.locate(a["x"][right], 48_000)
    e16 = loc.locate(resample(a["x"][right], 48_000, 16_000), 16_000)
    assert abs(e48.azimuth_ego_deg + 60) < 10 and abs(e16.azimuth_ego_deg - e48.azimuth_ego_deg) < 5
    assert 0 <= e48.confidence <= 1
    y = np.concatenate([a["x"][right], a["x"][right + 1], a["x"][left], a["x"][left + 1]], axis=1)
    tr = loc.localise(y, 48_000, hop_s=0.5, win_s=0.5)
    np.testing.assert_allclose(tr.times, [0.25, 0.75, 1.25, 1.75])
    err = np.abs(tr.azimuth_deg - np.array([-60, -60, 45, 45]))
    assert np.median(err) < 10, tr.azimuth_deg


def test_model_refuses_datasets_of_another_rate_or_head(tmp_path, datasets, trained, noise48):
    from speakerloc.audio.hrir import load_sofa
    from speakerloc.localiser import DeepLocaliser

    loc = DeepLocaliser.load(trained.model_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SofaConventionWarning)  # the Surrey set's sign correction is expected
        hr16 = load_sofa(data_path("brir", "UniS_Anechoic_BRIR_16k.sofa"))
    v16 = [resample(_voices(TEST_VOICES[:1], 1.0)[0], 48_000, 16_000)]
    n16 = [resample(n, 48_000, 16_000) for n in noise48]
    ds16 = render_dataset(tmp_path / "d16", hrirs=hr16, speech=v16, noise=n16, mic_distance_m=0.15,
                          directions=[0, 18], chunk_s=0.5)
    with pytest.raises(ModelMismatchError, match="16000 Hz but the model was trained at 48000 Hz"):
        loc.evaluate(ds16)
    other = Dataset.create(tmp_path / "other", sr=48_000, head="icub-free-field", mic_distance_m=0.145,
                           label_source="self-supervised", fsync=False)
    other.close()
    with pytest.raises(ModelMismatchError, match="head 'icub-free-field'.*'UniS_Anechoic_BRIR_48k.sofa'"):
        loc.evaluate(other)
    with pytest.raises(ModelMismatchError, match="head"):
        loc.locate(np.zeros((2, 100)) + 0.1, 48_000, head="icub")


def test_bad_audio_and_bad_model_files(tmp_path, datasets, trained):
    from speakerloc.localiser import DeepLocaliser

    loc = DeepLocaliser.load(trained.model_path)
    _, _, test_ds = datasets
    x = test_ds.arrays(stop=1)["x"][0].astype(np.float64)
    bad = x.copy()
    bad[1, 5] = np.inf
    with pytest.raises(AudioInputError, match="NaN or inf"):
        loc.locate(bad, 48_000)
    with pytest.raises(AudioInputError, match="1 channel"):
        loc.locate(x[:1], 48_000)
    with pytest.raises(AudioInputError, match="transpose"):
        loc.locate(x.T, 48_000)
    with pytest.raises(AudioInputError, match="unsupported sample rate"):
        loc.locate(x, 1_000)
    with pytest.raises(AudioInputError, match="silent"):
        loc.locate(np.zeros_like(x), 48_000)
    with pytest.raises(InputError, match="win_s and hop_s must be > 0"):
        loc.localise(x, 48_000, hop_s=0)
    with pytest.raises(InputError, match="does not exist"):
        DeepLocaliser.load(tmp_path / "none.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    with pytest.raises(InputError, match="not a speakerloc localiser model"):
        DeepLocaliser.load(junk)
    with pytest.raises(InputError, match="above Nyquist"):
        FeatureConfig(sr=16_000, fmax_hz=9_000)
    with pytest.raises(AudioInputError, match="need audio at 48000 Hz"):
        FeatureExtractor()(x, 16_000)


def test_doa_registry_adapter(datasets, trained):
    """``model:PATH`` works through the classic-method registry (the evaluation's --methods)."""
    from speakerloc.audio import doa
    from speakerloc.audio.headmodel import MeasuredHead

    _, _, test_ds = datasets
    a = test_ds.arrays()
    m = doa.make_localiser(f"model:{trained.model_path}", sr=48_000)
    errs = []
    for i in range(0, len(a["x"]), 15):
        e = m.locate(a["x"][i], 48_000, pan_deg=10.0)
        errs.append(abs(e.azimuth_ego_deg - a["azimuth_deg"][i]))
    assert np.median(errs) < 10
    assert e.spectrum.shape == doa.SPECTRUM_GRID_DEG.shape and e.front_only is False
    assert e.azimuth_world_deg == pytest.approx(float(e.azimuth_ego_deg) + 10.0)
    kemar = MeasuredHead([-90, 0, 90], [-6e-4, 0, 6e-4], source="MIT_KEMAR_normal_pinna.sofa")
    with pytest.warns(UserWarning, match="generalisation to another head"):
        doa.make_localiser(f"model:{trained.model_path}", head_model=kemar, sr=48_000)
    with pytest.raises(InputError, match="does not exist"):
        doa.make_localiser("model:/nonexistent.pt")


def test_cli_train_and_localise(tmp_path, datasets, trained, capsys):
    from speakerloc.cli import main

    _, train_ds, test_ds = datasets
    a = test_ds.arrays(stop=40)
    wav = tmp_path / "rec.wav"
    save_audio(wav, resample(np.concatenate(list(a["x"][:4]), axis=1), 48_000, 16_000), 16_000)
    assert main(["localise", str(wav), "--localiser", str(trained.model_path), "--json", "--hop", "0.5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["times"]) == 4
    assert np.median(np.abs(np.array(out["azimuth_deg"]) - a["azimuth_deg"][0])) < 10
    model = tmp_path / "m.pt"
    rc = main(["train-localiser", str(train_ds.path), "--out", str(model), "--epochs", "1",
               "--max-samples", "120", "--augment-copies", "0", "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["epochs_run"] == 1 and model.exists()
    assert main(["localise", str(tmp_path / "missing.wav"), "--localiser", str(model)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["train-localiser", str(tmp_path), "--out", str(tmp_path / "x.pt")]) == 2
    assert "not a speakerloc dataset" in capsys.readouterr().err


def test_training_never_reads_the_truth_group(tmp_path, datasets):
    """Two datasets equal but for their simulator truth give bit-identical models (same seed)."""
    import torch

    from speakerloc.localiser import DeepLocaliser, LocaliserTrainConfig, train

    _, train_ds, _ = datasets
    a = train_ds.arrays(stop=160)
    rng = np.random.default_rng(0)
    models = []
    for k, truth_az in enumerate([a["azimuth_deg"], rng.uniform(-180, 180, 160)]):
        with Dataset.create(tmp_path / f"d{k}", sr=48_000, head=train_ds.metadata.head, mic_distance_m=0.15,
                            label_source="self-supervised", commit_every=1000, fsync=False) as ds:
            ds.extend(a["x"], a["azimuth_deg"], a["elevation_deg"], pan_deg=0, tilt_deg=0, t=a["t"],
                      truth={"azimuth_deg": truth_az, "speaker_id": np.full(160, 1),
                             "labelled_id": np.full(160, k)})
        cfg = LocaliserTrainConfig(dataset=str(tmp_path / f"d{k}"), out=str(tmp_path / f"m{k}.pt"), epochs=1,
                          augment_copies=1, n_bands=8, n_lags=21, conv_channels=(8,), cue_hidden=8,
                          hidden=16, progress=False, seed=3)
        train(cfg)
        models.append(DeepLocaliser.load(cfg.out))
    assert Dataset.open(tmp_path / "d1").quality()["label_mae_deg"] > 30  # the truths do differ
    assert models[0].info["dataset"]["hash"] == models[1].info["dataset"]["hash"]
    for (k, v0), v1 in zip(models[0].net.state_dict().items(), models[1].net.state_dict().values(), strict=True):
        assert torch.equal(v0, v1), k


def test_cli_render_dataset(tmp_path, capsys):
    from speakerloc.cli import main

    out = tmp_path / "d"
    assert main(["render-dataset", str(out), "--only", "cmu_arctic_us_aew_a0002.wav", "--seconds", "1.2",
                 "--snr", "20"]) == 0
    ds = Dataset.open(out)
    a = ds.arrays(fields=("azimuth_deg", "truth"))
    assert ds.metadata.label_source == "ground-truth" and ds.metadata.sr == 48_000
    assert len(np.unique(a["azimuth_deg"])) == 37 and len(ds) >= 37
    assert ds.quality()["label_mae_deg"] == 0.0
    capsys.readouterr()
    assert main(["render-dataset", str(out), "--only", "nobody.wav"]) == 2
    assert "unknown speech file" in capsys.readouterr().err
    assert main(["render-dataset", str(out), "--only", "cmu_arctic_us_aew_a0002.wav"]) == 2
    assert "already exists" in capsys.readouterr().err


TINY = dict(epochs=6, batch_size=64, lr=3e-3, augment_copies=1, n_bands=16, n_lags=41, conv_channels=(16, 16),
            cue_hidden=16, hidden=48, progress=False, seed=0)


def test_ensemble_averages_its_members_posteriors(datasets, trained):
    import torch

    from speakerloc.localiser import DeepLocaliser, LocaliserTrainConfig, train

    root, train_ds, test_ds = datasets
    r = train(LocaliserTrainConfig(dataset=str(train_ds.path), out=str(root / "ens.pt"), members=2, **TINY))
    loc = DeepLocaliser.load(r.model_path)
    assert loc.info["net"]["members"] == 2 and len(loc.net.members) == 2
    w = [m.az_head.weight for m in loc.net.members]
    assert not torch.equal(w[0], w[1])  # own initialisation each
    x = test_ds.arrays(stop=64)["x"]
    got = loc.locate_batch(x, posterior=True)["posterior"]
    f = loc.features(x)
    with torch.no_grad():
        each = [torch.softmax(m(torch.from_numpy(f.gcc), torch.from_numpy(f.cues))[0], 1).numpy()
                for m in loc.net.members]
    np.testing.assert_allclose(got, np.mean(each, 0), atol=1e-5)
    assert loc.evaluate(test_ds)["mae_deg"] < 5.0
    assert r.n_params == 2 * trained.n_params


def test_label_cleaning_drops_the_wrong_labels(tmp_path, datasets, trained):
    """A fifth of the labels moved 40-80° (wrong-person labels): the cleaning pass finds them."""
    from speakerloc.localiser import DeepLocaliser, LocaliserTrainConfig, train

    _, train_ds, test_ds = datasets
    a = train_ds.arrays()
    n = a["x"].shape[0]
    rng = np.random.default_rng(5)
    wrong = rng.random(n) < 0.2
    shift = rng.uniform(40, 80, n) * rng.choice([-1, 1], n)
    az = np.where(wrong, np.clip(a["azimuth_deg"] + shift, -90, 90), a["azimuth_deg"])
    wrong &= np.abs(az - a["azimuth_deg"]) > 30  # clipping at ±90° can make a shift small
    with Dataset.create(tmp_path / "noisy", sr=48_000, head=train_ds.metadata.head, mic_distance_m=0.15,
                        label_source="self-supervised", commit_every=10_000, fsync=False) as ds:
        ds.extend(a["x"], az, a["elevation_deg"], pan_deg=0, tilt_deg=0, t=a["t"])
    common = dict(dataset=str(tmp_path / "noisy"), **TINY)
    assert DeepLocaliser.load(trained.model_path).info["cleaning"] is None  # no cleaning unless asked
    with pytest.raises(InputError, match="clean_deg must be > 0"):
        train(LocaliserTrainConfig(out=str(tmp_path / "bad.pt"), clean_deg=0.0, **common))
    with pytest.raises(InputError, match="members must be an integer >= 1"):
        train(LocaliserTrainConfig(out=str(tmp_path / "bad.pt"), members=0, **common))
    clean = train(LocaliserTrainConfig(out=str(tmp_path / "clean.pt"), clean_deg=15.0, **common))
    info = DeepLocaliser.load(clean.model_path).info["cleaning"]
    dropped = np.zeros(n, bool)
    dropped[info["dropped_indices"]] = True
    assert info["n_dropped"] == dropped.sum()
    recall = (dropped & wrong).sum() / wrong.sum()
    precision = (dropped & wrong).sum() / max(dropped.sum(), 1)
    assert recall > 0.8 and precision > 0.8, (recall, precision)
    # the refit on the kept labels still localises the unheard voices (the soft-target loss is
    # already fairly robust to a fifth of wrong labels on this easy set, so no gain is asserted)
    assert DeepLocaliser.load(clean.model_path).evaluate(test_ds)["mae_deg"] < 5.0


def test_build_does_not_retrain_an_up_to_date_model(tmp_path, datasets):
    """The shipped models' build resumes: the same command on the same data is not run twice,
    a changed command is."""
    from speakerloc.selfsup import defaults

    _, train_ds, _ = datasets
    a = train_ds.arrays(stop=120)
    with Dataset.create(tmp_path / "d", sr=48_000, head=train_ds.metadata.head, mic_distance_m=0.15,
                        label_source="self-supervised", commit_every=1000, fsync=False) as ds:
        ds.extend(a["x"], a["azimuth_deg"], a["elevation_deg"], pan_deg=0, tilt_deg=0, t=a["t"])
    model, log = tmp_path / "m.pt", []
    defaults._train(tmp_path / "d", model, ["--epochs", "1", "--augment-copies", "0"], log)
    first = model.stat().st_mtime_ns
    defaults._train(tmp_path / "d", model, ["--epochs", "1", "--augment-copies", "0"], log)
    assert model.stat().st_mtime_ns == first and len(log) == 2 and log[0] == log[1]
    # a changed command line is run again (dry run: the decision is the point, not a second training)
    said = []
    defaults._train(tmp_path / "d", model, ["--epochs", "2", "--augment-copies", "0"], log, dry_run=True,
                    echo=said.append)
    assert len(log) == 3 and "--epochs 2" in log[2] and "up to date" not in said[0]
    assert model.stat().st_mtime_ns == first  # a dry run writes nothing


def test_direction_weights_give_every_azimuth_bin_the_same_mass():
    from speakerloc.localiser.train import direction_weights

    # 900 labels ahead, 90 at 60°, 10 at -80°: the crowd ahead must not outweigh the sides
    az = np.r_[np.random.default_rng(0).uniform(-4, 4, 900), np.full(90, 61.0), np.full(10, -81.0)]
    w = direction_weights(az, bin_deg=10.0, max_weight=1e3)
    assert w.mean() == pytest.approx(1.0)
    mass = [w[(az > lo) & (az < lo + 10)].sum() for lo in (-10, 0, 60, -90)]
    # two bins share the labels ahead (-4..4 straddles 0), so each side bin weighs as one of them
    assert mass[0] + mass[1] == pytest.approx(2 * mass[2], rel=1e-9)
    assert mass[2] == pytest.approx(mass[3], rel=1e-9)
    # the cap: weights are 1/count scaled to mean 1 (4 bins, 1000 labels: 250/count), so the -80°
    # bin's 25 is cut to 3 and the 60° bin's 250/90 stays; the two keep that ratio after the rescaling
    capped = direction_weights(az, bin_deg=10.0, max_weight=3.0)
    assert capped.mean() == pytest.approx(1.0)
    assert capped[-1] / capped[900] == pytest.approx(3.0 / (250 / 90), rel=1e-9)


def test_muted_spectral_shape_cues_leave_the_estimate_unchanged(datasets):
    """mute_cues=("shape",): the network's posterior does not move when the per-ear spectral shape
    of its input is replaced by another (it still localises); without the muting it does move."""
    import torch

    from speakerloc.localiser import DeepLocaliser, LocaliserTrainConfig, train

    root, train_ds, test_ds = datasets
    x = test_ds.arrays(stop=64)["x"]
    moved = {}
    for on in (True, False):
        r = train(LocaliserTrainConfig(dataset=str(train_ds.path), out=str(root / f"shape-{on}.pt"),
                                       mute_cues=() if on else ("shape",), balance_azimuth=True, **TINY))
        loc = DeepLocaliser.load(r.model_path)
        f = loc.features(x)
        other = f.cues.copy()
        other[:, 1:3] = np.random.default_rng(1).normal(0, 1, other[:, 1:3].shape)  # another voice's shape
        loc.net.eval()
        with torch.no_grad():
            p0 = torch.softmax(loc.net(torch.from_numpy(f.gcc), torch.from_numpy(f.cues))[0], 1).numpy()
            p1 = torch.softmax(loc.net(torch.from_numpy(f.gcc), torch.from_numpy(other))[0], 1).numpy()
        moved[on] = float(np.abs(p0 - p1).sum(1).mean())
        assert loc.evaluate(test_ds)["mae_deg"] < 6.0, on
        assert loc.info["train"]["balance_azimuth"] is True
    assert moved[False] < 1e-4 < moved[True], moved
    with pytest.raises(InputError, match="mute_cues"):
        train(LocaliserTrainConfig(dataset=str(train_ds.path), out=str(root / "bad.pt"), mute_cues=("pinna",),
                                   **TINY))
