"""Hostile and broken inputs (issue 14, part B: items 2, 6 and 8).

Every refusal is exit status 2 with one line naming the file or option and what was expected,
never a traceback; every input that still holds usable data is used, with a note.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import warnings

import numpy as np
import pytest

from speakerloc.audio.io import load_audio, save_audio
from speakerloc.cli import main
from speakerloc.data import data_path
from speakerloc.errors import (
    AudioInputError,
    HeadModelError,
    InputError,
    TruncatedInputWarning,
    VideoInputError,
)


def one_line_error(capsys, *needles) -> str:
    err = capsys.readouterr().err.strip()  # (a transient progress bar may leave a blank line)
    assert "Traceback" not in err and err.startswith("error: ") and "\n" not in err, err
    for n in needles:
        assert n in err, err
    return err


@pytest.fixture(scope="module")
def lead_in_wav(tmp_path_factory, surrey48):
    """Real speech (a voice none of the shipped localisers trained on) from +30° through the
    Surrey BRIRs, after 1.2 s of digital silence in both ears."""
    from speakerloc.audio.render import render_direction

    x = load_audio(data_path("speech", "picovoice_test_de.wav"), sr=48_000, channels=1)[0][0][: 48_000 * 3]
    y = render_direction(x, surrey48, 30.0)
    y = np.concatenate([np.zeros((2, int(1.2 * 48_000))), 0.5 * y / np.abs(y).max()], axis=1)
    return save_audio(tmp_path_factory.mktemp("lead") / "lead_in.wav", y, 48_000)


# ------------------------------------------------------------------ item 2: silent windows
def test_localise_goes_on_over_a_silent_lead_in(lead_in_wav, capsys):
    assert main(["localise", str(lead_in_wav), "--localiser", "model:cortex", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    t = np.array(out["times"])
    undefined = np.array([a is None for a in out["azimuth_deg"]])
    # windows (0.5 s, centre t) lying wholly in the 1.2 s lead-in have no estimate, with the reason
    # (the recording's own first samples are digital silence too: a window reaching them may be)
    assert undefined[t + 0.25 <= 1.2].all() and not undefined[t - 0.25 >= 1.5].any(), (t, undefined)
    assert out["n_undefined"] == int(undefined.sum()) >= 3
    assert all("silent" in out["reason"][i] for i in np.flatnonzero(undefined))
    assert all(out["reason"][i] is None for i in np.flatnonzero(~undefined))
    az = np.array([a for a in out["azimuth_deg"] if a is not None])
    assert np.median(np.abs(az - 30.0)) < 5.0, az  # the talking part is still localised
    # the table says it too
    assert main(["localise", str(lead_in_wav), "--localiser", "model:cortex"]) == 0
    assert f"{out['n_undefined']} of {t.size} window(s) without an estimate" in capsys.readouterr().out


def test_silent_chunk_numbers_count_from_the_start(lead_in_wav):
    from speakerloc.localiser import DeepLocaliser

    loc = DeepLocaliser.load("model:cortex")
    y = load_audio(lead_in_wav, sr=loc.sr)[0]
    x = np.stack([y[:, -8000:]] * 300)
    x[270] = 0.0  # in the second batch of 256
    with pytest.raises(AudioInputError, match="chunk 270 is silent"):
        loc.locate_batch(x)
    r = loc.locate_batch(x, allow_silent=True)
    assert np.flatnonzero(~r["defined"]).tolist() == [270] and np.isnan(r["azimuth_deg"][270])


# ------------------------------------------------------------------ item 6: silently wrong
@pytest.mark.parametrize("argv", [
    ["simulate", "--out", "{tmp}/s", "--snr", "nan"],
    ["simulate", "--out", "{tmp}/s", "--seconds", "inf"],
    ["collect", "--out", "{tmp}/c", "--snr", "nan"],
    ["run", "--robot", "sim", "--snr", "-inf"],
    ["train-localiser", "{tmp}", "--out", "{tmp}/m.pt", "--lr", "nan"],
])
def test_non_finite_float_options_are_refused(argv, tmp_path, capsys):
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    one_line_error(capsys, "expected a finite number")
    assert not (tmp_path / "s").exists() and not (tmp_path / "c").exists()


def test_alpha_must_be_a_level_in_0_1(capsys):
    clip = str(data_path("av", "lrs2", "00016.mp4"))
    for a in ("nan", "1.5", "0"):
        assert main(["correlate", clip, "--alpha", a]) == 2
        one_line_error(capsys, "--alpha")


def test_library_refuses_a_nan_snr():
    from speakerloc.selfsup.collect import CollectConfig
    from speakerloc.world.random_scene import make_scene

    with pytest.raises(InputError, match="snr_db must be a finite"):
        make_scene(1, duration_s=2.0, seed=0, snr_db=float("nan"))
    with pytest.raises(InputError, match="snr_db must be a finite"):
        CollectConfig(snr_db=float("inf"))


def test_simulate_writes_strict_json(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path / "s"), "--seconds", "1", "--talkers", "1", "--no-noise"]) == 0

    def refuse(c):
        raise AssertionError(f"non-JSON constant {c}")

    doc = json.loads((tmp_path / "s" / "truth.json").read_text(), parse_constant=refuse)
    assert doc["scene"]["snr_db"] is None


def _faststart_half(src, dst, keep: float):
    """``src`` remuxed with its index (moov) in front, then cut to ``keep`` of its bytes."""
    import av

    full = dst.with_name("full.mp4")
    with av.open(str(src)) as i, av.open(str(full), "w", format="mp4", options={"movflags": "faststart"}) as o:
        m = {s.index: o.add_stream_from_template(s) for s in i.streams if s.type in ("video", "audio")}
        for pkt in i.demux():
            if pkt.dts is None or pkt.stream.index not in m:
                continue
            pkt.stream = m[pkt.stream.index]
            o.mux(pkt)
    data = full.read_bytes()
    assert data.find(b"moov") < data.find(b"mdat")  # the index is in front
    dst.write_bytes(data[: int(len(data) * keep)])
    return dst


def test_an_mp4_cut_in_half_says_so(tmp_path, capsys):
    from speakerloc.vision import probe, read_audio, read_frames

    half = _faststart_half(data_path("av", "lrs2", "00016.mp4"), tmp_path / "half.mp4", 0.5)
    assert probe(half).duration == pytest.approx(11.32, abs=0.05)  # the header still says 11.3 s
    with pytest.warns(TruncatedInputWarning, match=r"only 5\.\d+ s of its 11\.32 s of video"):
        t, _ = read_frames(half)
    assert 4.0 < t[-1] < 7.0
    with pytest.warns(TruncatedInputWarning, match="of audio decoded"):
        read_audio(half)
    # nothing usable at all: a typed error
    stub = _faststart_half(data_path("av", "lrs2", "00016.mp4"), tmp_path / "stub.mp4", 0.004)
    with pytest.raises((VideoInputError, AudioInputError)):
        read_frames(stub)
    assert main(["correlate", str(stub)]) == 2
    one_line_error(capsys, "stub.mp4")


def test_collect_resume_refuses_other_settings(tmp_path, capsys):
    from speakerloc.dataset import Dataset
    from speakerloc.selfsup.collect import CollectConfig

    cfg = CollectConfig()
    out = tmp_path / "d"
    ds = Dataset.create(out, sr=cfg.sr, head="icub-free-field", mic_distance_m=0.145,
                        label_source="self-supervised", n_samples=int(cfg.chunk_s * cfg.sr),
                        config={"kind": "self-supervised collection", "collect": cfg.to_dict(), "seed": 3,
                                "policy": "scripted", "head": "icub"})
    ds.close()
    assert main(["collect", "--out", str(out), "--resume", "--snr", "5", "--seed", "4", "--policy", "random"]) == 2
    one_line_error(capsys, "--snr 5.0 (stored: 10.0)", "--seed 4 (stored: 3)", "--policy random (stored: scripted)")
    assert main(["collect", "--out", str(out), "--resume", "--sr", "48000"]) == 2
    one_line_error(capsys, "--sr 48000 (stored: 16000)")


def test_a_small_face_on_a_4k_frame_is_found():
    """A real GRID frame scaled so that its face is 15 % of a 3840x2160 frame's height."""
    import cv2

    from speakerloc.vision import read_frames
    from speakerloc.vision.faces import make_backend

    _, frames = read_frames(data_path("av", "grid", "bbaf2n.mpg"))
    be = make_backend("dlib")
    x, y, w, h = be.detect(frames[10])[0]
    s = 0.15 * 2160 / h
    big = cv2.resize(frames[10], None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR)
    canvas = np.full((2160, 3840, 3), 110, np.uint8)
    oy, ox = 600, 1500
    canvas[oy : oy + big.shape[0], ox : ox + big.shape[1]] = big[: 2160 - oy, : 3840 - ox]
    boxes = be.detect(canvas)
    assert len(boxes) == 1
    bx, by, bw, bh = boxes[0]
    tx, ty, tw, th = x * s + ox, y * s + oy, w * s, h * s
    inter = max(0, min(bx + bw, tx + tw) - max(bx, tx)) * max(0, min(by + bh, ty + th) - max(by, ty))
    assert inter / (bw * bh + tw * th - inter) > 0.6  # IoU with the true face
    assert be.detect_heights(576) == [240, 576] and be.detect_heights(240) == [240]
    # small crops (LRS2 160 px, VoxCeleb2 224 px) are scaled up to the first height, as before the 4K pass
    assert be.detect_heights(160) == [240] and be.detect_heights(224) == [240]


# ------------------------------------------------------------------ item 8: hangs, misleading errors
@pytest.fixture
def fifo(tmp_path):
    p = tmp_path / "pipe.wav"
    os.mkfifo(p)
    old = signal.signal(signal.SIGALRM, lambda *a: (_ for _ in ()).throw(TimeoutError("blocked on the FIFO")))
    signal.alarm(60)
    yield p
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def test_a_fifo_or_a_folder_as_input_is_refused_at_once(fifo, tmp_path, lead_in_wav, capsys):
    for argv in (["attend", str(fifo)], ["localise", str(fifo), "--localiser", "model:cortex"],
                 ["correlate", str(fifo)], ["attend", str(tmp_path)]):
        assert main(argv) == 2
        one_line_error(capsys, "expected")
    assert main(["attend", str(lead_in_wav), "--attention-head-model", "measured", "--sofa", str(fifo)]) == 2
    one_line_error(capsys, "is a FIFO (named pipe)")
    with pytest.raises(AudioInputError, match="is a directory"):
        load_audio(tmp_path)


def test_a_wav_given_as_sofa_says_it_is_not_a_sofa_file(lead_in_wav, capsys):
    from speakerloc.audio.hrir import load_sofa

    with pytest.raises(HeadModelError, match="not a SOFA file .it is a RIFF/WAVE audio file"):
        load_sofa(lead_in_wav)
    assert main(["attend", str(lead_in_wav), "--attention-head-model", "measured", "--sofa", str(lead_in_wav)]) == 2
    one_line_error(capsys, "not a SOFA file (it is a RIFF/WAVE audio file)")


@pytest.mark.parametrize("damage, message", [("nan", "NaN/inf value"), ("zero", "all-zero impulse response")])
def test_nan_or_zero_impulse_responses_have_their_own_error(tmp_path, damage, message, capsys):
    import h5py

    from speakerloc.audio.hrir import load_sofa

    p = tmp_path / "bad.sofa"
    shutil.copy(data_path("brir", "UniS_Anechoic_BRIR_16k.sofa"), p)
    with h5py.File(p, "r+") as f:
        ir = f["Data.IR"][...]
        ir[3, 1] = np.nan if damage == "nan" else 0.0
        f["Data.IR"][...] = ir
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(HeadModelError, match=message) as ei:
            load_sofa(p)
    assert "reversed" not in str(ei.value) and "measurement 3" in str(ei.value)
    assert main(["evaluate-localisation", "--sofa", str(p), "--json"]) == 2
    one_line_error(capsys, message)
