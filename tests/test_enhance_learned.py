"""The learned mask of the attended voice (``speakerloc.enhance.learned``): the shipped model's gain
on a held-out real mixture, a tiny training run that learns, streaming = batch, and the model
file's safety (no code runs from it; foreign or mismatched files are refused with typed errors)."""

from __future__ import annotations

import json
import os
import shutil
import warnings

import numpy as np
import pytest

from speakerloc.data import data_path
from speakerloc.enhance import EnhanceConfig, Enhancer, enhance
from speakerloc.enhance.learned import (
    MaskNetConfig,
    default_model_dir,
    load_model,
    make_net,
    save_model,
)
from speakerloc.enhance.metrics import align, si_sdr
from speakerloc.enhance.mixture import two_talker_mixture
from speakerloc.errors import ModelFileError, UnsafeModelFileError

# Held out from the training (MIT KEMAR, 6×5×3 m room, SiSec src_1/src_2 and picovoice voices):
# the ARI NH898 set and the iCub pair in a 7×5.5×3.2 m room, a CMU ARCTIC target and a SiSec src_3 interferer.
ROOM = (7.0, 5.5, 3.2)
TARGET, INTERFERER = "cmu_arctic_us_aew_a0003.wav", "sisec2011_dev1_male4_src_3.wav"
AZ_T, AZ_I = 30.0, -25.0


def _mixture(head, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return two_talker_mixture(
            data_path("speech", TARGET), data_path("speech", INTERFERER), target_azimuth=AZ_T,
            interferer_azimuth=AZ_I, head=head, rt60_s=0.3, room_size_m=ROOM, distance_m=1.2,
            snr_db=10.0, seed=3, **kw)


@pytest.fixture(scope="module")
def nh898_path():
    return str(data_path("hrtf", "hrtf_c_nh898.sofa"))


@pytest.fixture(scope="module")
def mix_nh898(nh898_path):
    return _mixture(nh898_path)


def _gain(mx, y):
    """SI-SDR (dB) of ``y`` against the early target image at the left ear (the target's side),
    minus the better unprocessed ear's."""
    better = max(si_sdr(mx.target_early[e], mx.mix[e]) for e in (0, 1))
    return si_sdr(mx.target_early[0], align(mx.target_early[0], y, mx.sr)) - better


def test_shipped_learned_mask_beats_the_direction_mask_on_a_held_out_head(mix_nh898, nh898_path):
    mx = mix_nh898
    learned = _gain(mx, enhance(mx.mix, mx.sr, azimuth_ego=AZ_T, head=nh898_path, method="learned"))
    mask = _gain(mx, enhance(mx.mix, mx.sr, azimuth_ego=AZ_T, head=nh898_path, method="mask"))
    # measured on this mixture: learned +5.4 dB (the 8-epoch weights +5.3), direction mask +3.7 dB
    assert learned >= 4.5
    assert learned >= mask + 1.0
    # it is steered, not a speech enhancer: at the interferer's direction the target is lost
    # (measured -20.3 dB)
    wrong = _gain(mx, enhance(mx.mix, mx.sr, azimuth_ego=AZ_I, head=nh898_path, method="learned"))
    assert wrong <= -6.0


def test_learned_streaming_in_any_blocks_equals_batch(mix_nh898, nh898_path):
    mx = mix_nh898
    x = mx.mix[:, : mx.sr * 2]
    cfg = EnhanceConfig(method="learned")
    batch = enhance(x, mx.sr, azimuth_ego=AZ_T, head=nh898_path, config=cfg)
    enh = Enhancer(mx.sr, head=nh898_path, config=cfg)
    rng = np.random.default_rng(0)
    parts, s = [], 0
    while s < x.shape[1]:
        k = int(rng.integers(1, 3000))
        parts.append(enh.process(x[:, s : s + k], azimuth_ego=AZ_T))
        s += k
    parts.append(enh.flush())
    stream = np.concatenate(parts)[enh.latency_samples : enh.latency_samples + x.shape[1]]
    assert np.max(np.abs(stream - batch)) <= 1e-6 * np.max(np.abs(batch))
    assert enh.latency_samples / mx.sr <= 0.03


@pytest.fixture(scope="module")
def tiny_sets():
    """6 training and 2 validation mixtures of 2 s on the training side (KEMAR, tuning room)."""
    from speakerloc.enhance.train import training_set

    return training_set(6, seed=11, duration_s=2.0), training_set(2, seed=12, duration_s=2.0)


def test_a_tiny_training_run_learns_a_steered_mask(tmp_path, mix_nh898, nh898_path, tiny_sets):
    from speakerloc.enhance.train import evaluate, train

    data, val = tiny_sets
    net, cfg, curve = train(data, cfg=MaskNetConfig(channels=8, dilations=(1, 2)), epochs=6, batch=3,
                            crop_frames=200, lr=1e-2, seed=0)
    # on mixtures it has not seen (other seeds: geometry, voices' stretches, room, noise)
    assert evaluate(net, val) >= 2.0  # measured +3.4 dB SDR over the unmasked ear
    save_model(net, cfg, tmp_path / "m")
    y = enhance(mix_nh898.mix, mix_nh898.sr, azimuth_ego=AZ_T, head=nh898_path,
                config=EnhanceConfig(method="learned", model=str(tmp_path / "m")))
    assert _gain(mix_nh898, y) >= 2.0  # measured +3.4 dB on the held-out head, room and voices
    assert json.loads((tmp_path / "m" / "config.json").read_text())["net"]["channels"] == 8


class _Boom:
    """A pickle that would run code when loaded: it makes the folder ``marker``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def test_model_files_are_loaded_without_running_code(tmp_path):
    import torch

    cfg = MaskNetConfig(channels=4, dilations=(1,))
    good = tmp_path / "good"
    save_model(make_net(cfg), cfg, good)
    net, got = load_model(good)
    assert got == cfg and sum(p.numel() for p in net.parameters()) > 0
    # a file holding an object with code: torch's restricted unpickler refuses it
    evil = tmp_path / "evil"
    shutil.copytree(good, evil)
    torch.save({"x": _Boom(tmp_path / "ran")}, evil / "mask.pt")
    with pytest.raises(ModelFileError, match="not a readable"):
        load_model(evil)
    assert not (tmp_path / "ran").exists()  # refused before any of it ran
    # weights of another shape than the config says
    other = tmp_path / "other"
    shutil.copytree(good, other)
    torch.save(make_net(MaskNetConfig(channels=6, dilations=(1,))).state_dict(), other / "mask.pt")
    with pytest.raises(ModelFileError, match="shape"):
        load_model(other)
    # features the code does not compute
    feats = tmp_path / "feats"
    shutil.copytree(good, feats)
    doc = json.loads((feats / "config.json").read_text())
    doc["features"] = doc["features"][::-1]
    (feats / "config.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match="features"):
        load_model(feats)
    # a Stable-Baselines3 zip, a non-zip, a missing file
    import zipfile

    with zipfile.ZipFile(tmp_path / "sb3.pt", "w") as z:
        z.writestr("data", "{}")
        z.writestr("policy.pth", b"")
    shutil.copy(good / "config.json", tmp_path / "config.json")
    with pytest.raises(UnsafeModelFileError):
        load_model(tmp_path / "sb3.pt")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "mask.pt").write_bytes(b"not a zip")
    shutil.copy(good / "config.json", tmp_path / "junk" / "config.json")
    with pytest.raises(ModelFileError, match="not a"):
        load_model(tmp_path / "junk")
    with pytest.raises(ModelFileError, match="make-models enhance"):
        load_model(tmp_path / "nowhere")


def test_the_shipped_model_is_small_and_recorded():
    doc = json.loads((default_model_dir() / "config.json").read_text())
    assert (default_model_dir() / "mask.pt").stat().st_size < 400_000
    assert doc["recipe"]["head"] == "MIT_KEMAR_normal_pinna.sofa" and doc["recipe"]["room_m"] == [6.0, 5.0, 3.0]
    # trained on none of the benchmark's test voices
    assert not any(v.startswith("cmu_arctic") or "src_3" in v or "src_4" in v or "p286" in v
                   for v in doc["recipe"]["voices"] + doc["recipe"].get("clip_voices", []))
    # nor heard by a test head (ARI NH898, the iCub pair)
    assert doc["recipe"].get("second_head", "") not in {"hrtf_c_nh898.sofa", "icub"}


def test_the_shipped_config_of_the_first_version_loads_with_its_twelve_features():
    from speakerloc.enhance.learned import FEATURES

    doc = json.loads((default_model_dir() / "config.json").read_text())
    net, cfg = load_model()
    if "gru_hidden" not in doc["net"]:  # a config written before the GRU, spectra and rtf-sum
        assert cfg.gru_hidden == 0 and cfg.masked == "ear"
    assert cfg.features == tuple(doc["features"])
    assert net.convs[0].in_channels == len(cfg.features)
    if cfg.features == FEATURES:
        assert cfg.feature_index == list(range(len(FEATURES)))


def test_a_gru_rtf_sum_spectral_net_round_trips_and_streams_as_its_batch_forward(tmp_path, mix_nh898, nh898_path):
    import torch

    from speakerloc.enhance.learned import ALL_FEATURES, MaskStream

    cfg = MaskNetConfig(channels=6, dilations=(1, 2), gru_hidden=5, features=ALL_FEATURES, masked="rtf-sum")
    torch.manual_seed(0)
    net = make_net(cfg)
    save_model(net, cfg, tmp_path / "m")
    net2, got = load_model(tmp_path / "m")
    assert got == cfg
    doc = json.loads((tmp_path / "m" / "config.json").read_text())
    assert doc["features"] == list(ALL_FEATURES) and doc["net"]["masked"] == "rtf-sum"
    # frame by frame (the GRU's and the convolutions' state carried) = the whole sequence at once
    feats = np.random.default_rng(1).normal(size=(40, len(ALL_FEATURES), 33)).astype(np.float32)
    st = MaskStream(net2, got)
    stream = np.stack([st.step(f) for f in feats])
    with torch.no_grad():
        batch = net(torch.from_numpy(feats.transpose(1, 0, 2)[None].copy()))[0].numpy()
    assert stream.shape == batch.shape == (40, 33)
    assert np.max(np.abs(stream - batch)) <= 1e-5
    assert np.std(batch) > 0  # not a constant mask
    # and in the enhancer: any blocks give the batch output
    mx = mix_nh898
    x = mx.mix[:, : mx.sr]
    ec = EnhanceConfig(method="learned", model=str(tmp_path / "m"))
    ref = enhance(x, mx.sr, azimuth_ego=AZ_T, head=nh898_path, config=ec)
    enh = Enhancer(mx.sr, head=nh898_path, config=ec)
    parts = [enh.process(x[:, s : s + 777], azimuth_ego=AZ_T) for s in range(0, x.shape[1], 777)]
    parts.append(enh.flush())
    out = np.concatenate(parts)[enh.latency_samples : enh.latency_samples + x.shape[1]]
    assert np.max(np.abs(out - ref)) <= 1e-6 * np.max(np.abs(ref))


def test_mask_net_config_refuses_unknown_features_and_targets():
    from speakerloc.enhance.learned import ALL_FEATURES
    from speakerloc.errors import InputError

    with pytest.raises(InputError, match="features"):
        MaskNetConfig(features=("ild", "ipd_cos"))  # out of order
    with pytest.raises(InputError, match="features"):
        MaskNetConfig(features=("pitch",))
    with pytest.raises(InputError, match="masked"):
        MaskNetConfig(masked="both")
    with pytest.raises(InputError, match="gru_hidden"):
        MaskNetConfig(gru_hidden=-1)
    assert MaskNetConfig(features=ALL_FEATURES[-2:]).feature_index == [len(ALL_FEATURES) - 2, len(ALL_FEATURES) - 1]
    # the CLI's choices are the library's
    from speakerloc.cli._options import MaskTarget
    from speakerloc.enhance.learned import MASKED

    assert tuple(m.value for m in MaskTarget) == MASKED


def test_a_tiny_rtf_sum_model_enhances_a_held_out_mixture(tmp_path, mix_nh898, nh898_path, tiny_sets):
    from speakerloc.enhance.train import evaluate, train

    data, val = tiny_sets
    cfg = MaskNetConfig(channels=8, dilations=(1, 2), masked="rtf-sum")
    net, cfg, _ = train(data, cfg=cfg, epochs=6, batch=3, crop_frames=200, lr=1e-2, seed=0)
    # its output (the mask times both ears aligned by the RTF) against the unmasked reference ear
    assert evaluate(net, val) >= 2.5  # measured +3.9 dB SDR (the ear-masked tiny net: +3.4)
    save_model(net, cfg, tmp_path / "m")
    ec = EnhanceConfig(method="learned", model=str(tmp_path / "m"))
    y = enhance(mix_nh898.mix, mix_nh898.sr, azimuth_ego=AZ_T, head=nh898_path, config=ec)
    # on the held-out head, room and voices: measured +3.0 dB (the ear-masked tiny net: +3.4)
    assert _gain(mix_nh898, y) >= 2.0
    # and steered: aimed at the interferer, the aligned sum and its mask lose the target
    wrong = enhance(mix_nh898.mix, mix_nh898.sr, azimuth_ego=AZ_I, head=nh898_path, config=ec)
    assert _gain(mix_nh898, wrong) <= -6.0  # measured -15.6 dB
