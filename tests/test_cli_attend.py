"""``speakerloc attend`` on a real rendered stereo WAV, its outputs and its errors."""

import json

import numpy as np
import pytest
import soundfile as sf

from speakerloc.audio.io import resample
from speakerloc.audio.render import diffuse_noise, mix_at_snr, render_direction
from speakerloc.cli import main
from speakerloc.config import AttentionConfig
from speakerloc.data import data_path


@pytest.fixture(scope="module")
def wav_left40(tmp_path_factory, surrey48, speech48, noise48):
    """Real speech rendered with the Surrey BRIRs at +40° (left), 10 dB noise, stored at 16 kHz."""
    y = render_direction(speech48[2][48_000 : 48_000 + 2 * 48_000], surrey48, 40.0)
    y = mix_at_snr(y, diffuse_noise(noise48, surrey48, y.shape[1], rng=0), 10.0)
    y = resample(y / (1.1 * np.abs(y).max()), 48_000, 16_000)
    path = tmp_path_factory.mktemp("attend") / "left40.wav"
    sf.write(path, y.T, 16_000, subtype="PCM_16")
    return path


def run_json(capsys, args):
    code = main(["attend", *map(str, args), "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)


def test_attend_json_with_measured_head(capsys, wav_left40, tmp_path):
    plot = tmp_path / "map.png"
    doc = run_json(capsys, [wav_left40, "--attention-head-model", "measured",
                            "--sofa", data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"), "--plot", plot])
    frames = doc["frames"]
    # the loop's attention (16 kHz, 32 bands, 85 ms frames of 1360 samples)
    assert doc["sr"] == 16_000 and doc["sr_in"] == 16_000 and len(frames) == 2 * 16_000 // 1360
    assert doc["attention"] == {**AttentionConfig().to_dict(), "head_model": "measured"} and doc["bands"] == 32
    ego = np.array([f["azimuth_ego"] for f in frames])
    assert np.median(np.abs(ego[3:] - 40.0)) <= 5.0
    assert {f["location"] for f in frames[3:]} <= {"left", "far_left"}
    assert all(0 < f["confidence"] <= 1 for f in frames)
    assert plot.stat().st_size > 10_000 and not list(tmp_path.glob(".*.tmp"))


def test_attend_pan_and_pan_track(capsys, wav_left40, tmp_path):
    doc = run_json(capsys, [wav_left40, "--pan", "10"])
    w = np.array([f["azimuth_world"] for f in doc["frames"]])
    e = np.array([f["azimuth_ego"] for f in doc["frames"]])
    assert np.allclose(w, (e + 10 + 180) % 360 - 180, atol=1e-6)
    track = tmp_path / "pan.csv"
    track.write_text("t,pan_deg\n0,0\n2,20\n")
    doc = run_json(capsys, [wav_left40, "--pan-track", track])
    pans = np.array([f["pan_deg"] for f in doc["frames"]])
    ts = np.array([f["t"] for f in doc["frames"]])
    assert np.allclose(pans, 10 * ts)


def test_attend_table(capsys, wav_left40):
    assert main(["attend", str(wav_left40), "--attention-bands", "16"]) == 0
    out = capsys.readouterr().out
    assert "azimuth_world" in out and "16 bands" in out


def test_attend_the_former_48k_64_band_map_on_request(capsys, wav_left40):
    """What attend drew before it took the loop's attention: the file at 48 kHz, 64 bands."""
    doc = run_json(capsys, [wav_left40, "--attention-rate", "48000", "--attention-bands", "64"])
    assert doc["sr"] == 48_000 and doc["bands"] == 64 and len(doc["frames"]) == 2 * 48_000 // 4080
    ego = np.array([f["azimuth_ego"] for f in doc["frames"]])
    assert np.median(np.abs(ego[3:])) > 10.0  # free-field beams: lateral, on the left


@pytest.mark.parametrize(
    "content, message",
    [
        ("time,pan\n0,0\n", "expected a header with t,pan_deg"),
        ("t,pan_deg\n", "has no rows"),
        ("t,pan_deg\n0,abc\n", "are not numbers"),
        ("t,pan_deg\n0,nan\n", "must be finite"),
        ("t,pan_deg\n1,0\n0,5\n", "strictly increasing"),
    ],
)
def test_bad_pan_track(capsys, wav_left40, tmp_path, content, message):
    track = tmp_path / "bad.csv"
    track.write_text(content)
    assert main(["attend", str(wav_left40), "--pan-track", str(track)]) == 2
    assert message in capsys.readouterr().err


def test_bad_inputs(capsys, wav_left40, tmp_path):
    mono = tmp_path / "mono.wav"
    sf.write(mono, np.zeros(16_000), 16_000)
    cases = [
        ([mono], "needs a stereo WAV"),
        ([tmp_path / "missing.wav"], "does not exist"),
        ([wav_left40, "--attention-head-model", "measured"], "needs --sofa"),
        ([wav_left40, "--pan", "5", "--pan-track", mono], "not both"),
        ([wav_left40, "--attention-frame-ms", "1"], "--attention-frame-ms must be in [5, 1000] ms"),
        ([wav_left40, "--pan-track", tmp_path / "nope.csv"], "does not exist"),
    ]
    for args, message in cases:
        assert main(["attend", *map(str, args)]) == 2, args
        err = capsys.readouterr().err
        assert message in err and err.startswith("error:"), (args, err)


def test_an_unknown_head_model_is_a_usage_error(capsys, wav_left40):
    assert main(["attend", str(wav_left40), "--attention-head-model", "elliptic"]) == 2
    assert "'elliptic' is not one of" in capsys.readouterr().err


def test_help(capsys):
    assert main(["attend", "--help"]) == 0
    assert "--pan-track" in capsys.readouterr().out
