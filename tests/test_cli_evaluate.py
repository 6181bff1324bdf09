"""``speakerloc evaluate-localisation``: JSON contract, files written, one-line typed errors."""

from __future__ import annotations

import json

import pytest

from speakerloc.cli import main
from speakerloc.data import data_path, speech_files

SURREY = str(data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"))
KEMAR = str(data_path("hrtf", "MIT_KEMAR_normal_pinna.sofa"))


@pytest.fixture(scope="module")
def speech_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("speech")
    by = {p.name: p for p in speech_files()}
    for n in ("cmu_arctic_us_aew_a0002.wav", "picovoice_test_es.wav"):
        (d / n).symlink_to(by[n])
    return d


def run(*args):
    return main(["evaluate-localisation", *args])


def test_json_output_has_exactly_the_documented_keys(speech_dir, capsys):
    rc = run("--sofa", KEMAR, "--speech", str(speech_dir), "--azimuths", "-60:60:30",
             "--methods", "gcc-phat,music", "--max-segments", "2", "--json")
    out = capsys.readouterr().out
    assert rc == 0
    d = json.loads(out)
    assert list(d) == ["methods", "config"]
    assert list(d["methods"]) == ["gcc-phat", "music"]
    for s in d["methods"].values():
        assert list(s) == ["mae_deg", "within_5", "within_10", "front_back", "ms_per_segment", "n"]
        assert s["n"] == 5 * 4  # 5 azimuths x 2 files x 2 segments
    assert d["methods"]["gcc-phat"]["mae_deg"] < 5.0  # measured KEMAR, 10 dB diffuse noise by default
    c = d["config"]
    assert c["snr_db"] == 10.0 and c["azimuths_deg"] == [-60.0, -30.0, 0.0, 30.0, 60.0]
    assert c["speech_files"] == sorted(p.name for p in speech_dir.iterdir())


def test_table_out_and_plot_and_the_surrey_warning_reaches_the_user(speech_dir, tmp_path, capsys):
    out, fig = tmp_path / "res.json", tmp_path / "errors.png"
    rc = run("--sofa", SURREY, "--speech", str(speech_dir), "--azimuths=-90:90:45",
             "--methods", "gcc-phat", "--head-model", "spherical", "--no-noise", "--max-segments", "1",
             "--out", str(out), "--plot", str(fig))
    cap = capsys.readouterr()
    assert rc == 0
    assert "gcc-phat" in cap.out and "MAE" in cap.out and "spherical" in cap.out
    assert "clockwise" in cap.err  # load_sofa's sign correction is shown, not swallowed
    d = json.loads(out.read_text())
    assert d["config"]["head_model"] == "spherical" and d["config"]["snr_db"] is None
    rows = d["segments"]["gcc-phat"]
    assert len(rows) == 5 * 2 and {r["true_azimuth_deg"] for r in rows} == {-90, -45, 0, 45, 90}
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize(
    "args, message",
    [
        (["--sofa", "/nonexistent/x.sofa"], "does not exist"),
        (["--sofa", KEMAR, "--azimuths", "-90..90"], "bad azimuth list '-90..90'"),
        (["--sofa", KEMAR, "--azimuths", "0:90:0"], "STEP must be > 0"),
        (["--sofa", KEMAR, "--methods", "gcc-phat,beamformer"], "unknown localisation method 'beamformer'"),
        (["--sofa", KEMAR, "--segment", "60", "--methods", "gcc-phat"], "longer than the audio"),
        (["--sofa", KEMAR, "--max-segments", "0"], "--max-segments must be >= 1"),
        (["--sofa", KEMAR, "--methods", " , "], "names no method"),
        (["--sofa", KEMAR, "--azimuths", "33"], "not measured in MIT_KEMAR_normal_pinna.sofa"),
        (["--sofa", KEMAR, "--out", "/nonexistent/dir/r.json"], "folder /nonexistent/dir does not exist"),
    ],
)
def test_bad_input_is_one_clear_error_line(args, message, speech_dir, capsys):
    rc = run(*args, "--speech", str(speech_dir))
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("error: ") and message in err, err


def test_empty_or_missing_folders(tmp_path, speech_dir, capsys):
    assert run("--sofa", KEMAR, "--speech", str(tmp_path)) == 2
    assert "no speech files in" in capsys.readouterr().err
    assert run("--sofa", KEMAR, "--speech", str(tmp_path / "nope")) == 2
    assert "speech folder" in capsys.readouterr().err
    assert run("--sofa", KEMAR, "--speech", str(speech_dir), "--noise", str(tmp_path)) == 2
    assert "no noise files in" in capsys.readouterr().err
    assert run("--sofa", KEMAR, "--speech", str(speech_dir), "--noise", str(speech_dir), "--no-noise") == 2
    assert "exclude each other" in capsys.readouterr().err


def test_help_lists_the_options(capsys):
    assert run("--help") == 0
    out = capsys.readouterr().out
    for opt in ("--sofa", "--speech", "--noise", "--snr", "--segment", "--azimuths", "--methods",
                "--head-model", "--max-segments", "--out", "--plot", "--json"):
        assert opt in out
