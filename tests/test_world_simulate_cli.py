"""``speakerloc simulate``: the files a person listens to and looks at, and its errors."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from speakerloc.audio.io import load_audio
from speakerloc.cli import main
from speakerloc.cli.simulate import parse_pan_track
from speakerloc.errors import InputError


def test_simulate_writes_audio_faces_truth_and_figure(tmp_path, capsys):
    out = tmp_path / "scene"
    code = main(["simulate", "--talkers", "2", "--seconds", "3", "--out", str(out), "--seed", "4",
                 "--pan-track", "0:0,1:20", "--snr", "20", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    for name in summary["files"]:
        assert (out / name).exists(), name
    assert not list(out.glob(".*.tmp"))
    y, sr = load_audio(out / "binaural.wav", sr=None)
    assert sr == 48_000 and y.shape == (2, 3 * 48_000) and np.std(y) > 0
    with open(out / "head.csv") as fh:
        head = list(csv.DictReader(fh))
    assert len(head) == 75  # 25 fps for 3 s
    pans = np.array([float(r["pan_deg"]) for r in head])
    assert pans[:25].max() == 0.0 and pans[-1] == pytest.approx(20.0)  # 30 deg/s from 1 s
    with open(out / "faces.csv") as fh:
        faces = list(csv.DictReader(fh))
    assert faces and {int(r["track_id"]) for r in faces} <= {0, 1}
    with open(out / "truth.csv") as fh:
        truth = list(csv.DictReader(fh))
    assert len(truth) == 75 * 2
    for r in truth:  # ego = world - pan for every person and frame
        assert float(r["azimuth_ego"]) == pytest.approx(float(r["azimuth_world"]) - float(r["pan_deg"]), abs=0.01)
    assert summary["turns"] and summary["scene"]["seed"] == 4
    speaking = {(round(float(r["t"]), 2), int(r["person"])) for r in truth if r["speaking"] == "1"}
    d = summary["turns"][0]
    mid = round(round((d["start"] + d["end"]) / 2 * 25) / 25, 2)
    assert (mid, d["person"]) in speaking


@pytest.mark.parametrize("bad, msg", [("0:0,abc", "T:PAN"), ("1:x", "numbers"), ("-1:10", ">= 0")])
def test_bad_pan_track_is_refused(bad, msg):
    with pytest.raises(InputError, match=msg):
        parse_pan_track(bad)


def test_cli_errors_are_one_line(tmp_path, capsys):
    code = main(["simulate", "--out", str(tmp_path / "x"), "--pan-track", "nope"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --pan-track") and err.count("\n") == 1
    code = main(["simulate", "--out", str(tmp_path / "x"), "--head", "/no/such.sofa", "--seconds", "1"])
    assert code == 2 and "does not exist" in capsys.readouterr().err
