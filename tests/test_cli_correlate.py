"""``speakerloc correlate`` on real clips: JSON layout, figures, bad input."""

from __future__ import annotations

import json

import numpy as np
import soundfile as sf

from speakerloc.cli import main
from speakerloc.data import data_path
from speakerloc.vision import read_audio
from speakerloc.vision.video import strip_audio

KEYS = {"id", "box", "mean_r", "sd_r", "frac_significant", "lag_s", "windows"}


def _run(capsys, *args):
    rc = main(["correlate", *map(str, args)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_json_layout_and_report(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("SPEAKERLOC_CACHE", str(tmp_path / "cache"))
    clip = data_path("av", "lrs2", "00019.mp4")
    rc, out, _ = _run(capsys, clip, "--window", "5", "--hop", "2.5", "--json", "--report", tmp_path / "rep")
    assert rc == 0
    d = json.loads(out)
    assert set(d) == {"mouth_rate_hz", "sync", "faces", "active"} and d["sync"] == "cca"  # the default
    assert abs(d["mouth_rate_hz"] - 25.0) < 0.1
    (face,) = d["faces"]
    assert set(face) == KEYS and len(face["box"]) == 4
    assert face["mean_r"] > 0.3  # own audio
    assert all(set(w) == {"t0", "t1", "r", "p", "p_calibrated", "channel"} for w in face["windows"])
    assert len(d["active"]) == len(face["windows"]) == 2
    assert all(a["face"] in (0, None) for a in d["active"])
    for name in ("mouth_envelope.png", "r_windows.png", "faces.png"):
        assert (tmp_path / "rep" / name).stat().st_size > 5000
    # a window longer than the clip is the whole clip, said in the table output
    rc, out, _ = _run(capsys, data_path("av", "grid", "pwij3p.mpg"), "--window", "10")
    assert rc == 0 and "whole clip is one window" in " ".join(out.split())


def test_bad_inputs_give_one_clear_line(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("SPEAKERLOC_CACHE", str(tmp_path / "cache"))
    clip = data_path("av", "lrs2", "00001.mp4")
    silent = strip_audio(clip, tmp_path / "silent.mp4")
    rc, _, err = _run(capsys, silent)
    assert rc == 2 and "no audio track" in err
    # the same video with a separate WAV: fine; a WAV half as long: refused
    y, sr, _ = read_audio(clip)
    sf.write(tmp_path / "full.wav", y.T, sr)
    sf.write(tmp_path / "half.wav", y[:, : y.shape[1] // 2].T, sr)
    rc, out, _ = _run(capsys, silent, "--audio", tmp_path / "full.wav", "--json")
    assert rc == 0 and json.loads(out)["faces"][0]["mean_r"] > 0.1
    rc, _, err = _run(capsys, silent, "--audio", tmp_path / "half.wav")
    assert rc == 2 and "audio covers" in err
    bad = tmp_path / "cut.mp4"
    bad.write_bytes(clip.read_bytes()[:5000])
    rc, _, err = _run(capsys, bad)
    assert rc == 2 and "error:" in err
    rc, _, err = _run(capsys, tmp_path / "none.mp4")
    assert rc == 2 and "does not exist" in err


def test_no_face_is_reported_not_crashed(capsys, tmp_path, monkeypatch):
    from speakerloc.vision import read_frames
    from speakerloc.vision.video import write_video

    monkeypatch.setenv("SPEAKERLOC_CACHE", str(tmp_path / "cache"))
    clip = data_path("av", "grid", "bbaf2n.mpg")
    _, frames = read_frames(clip)
    y, sr, _ = read_audio(clip)
    corner = np.ascontiguousarray(np.repeat(np.repeat(frames[:, :72, :90], 4, axis=1), 4, axis=2))
    write_video(tmp_path / "noface.mp4", corner, fps=25, audio=y, sr=sr)
    rc, out, _ = _run(capsys, tmp_path / "noface.mp4", "--json")
    assert rc == 0
    d = json.loads(out)
    assert d["faces"] == [] and all(a["face"] is None for a in d["active"])


def test_sync_cca_names_the_face_with_its_own_voice_only(capsys, tmp_path, monkeypatch):
    """``--sync cca``: the loop's decision names lrs2/00019's face in most 2 s windows with its own
    audio (measured 5 of 8) and in none with another clip's voice (lrs2/00016)."""
    monkeypatch.setenv("SPEAKERLOC_CACHE", str(tmp_path / "cache"))
    clip = data_path("av", "lrs2", "00019.mp4")
    rc, out, _ = _run(capsys, clip, "--window", "2", "--hop", "1", "--sync", "cca", "--json")
    assert rc == 0
    d = json.loads(out)
    assert d["sync"] == "cca" and len(d["active"]) >= 7
    own = [a["face"] for a in d["active"]]
    assert own.count(0) >= 0.5 * len(own) and set(own) <= {0, None}, own
    y, sr, _ = read_audio(data_path("av", "lrs2", "00016.mp4"))
    sf.write(tmp_path / "other.wav", y.T[: int(10 * sr)], sr)
    rc, out, _ = _run(capsys, clip, "--window", "2", "--hop", "1", "--sync", "cca", "--json",
                      "--audio", tmp_path / "other.wav")
    assert rc == 0
    other = [a["face"] for a in json.loads(out)["active"]]
    assert other.count(0) <= 1, other
