"""The on-disk dataset: round trip, label quality, crash safety under SIGKILL, bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from speakerloc.audio.render import render_direction
from speakerloc.dataset import Dataset, read_metadata
from speakerloc.errors import AudioInputError, CorruptFileError, InputError, ModelMismatchError

SR = 48_000
N = 4_800  # 0.1 s chunks keep these tests fast


@pytest.fixture(scope="module")
def chunks(surrey48, speech48):
    """Real speech rendered at real measured directions: (16, 2, N) and their azimuths."""
    s = speech48[2]
    az = np.linspace(-90, 90, 16)
    x = np.stack([render_direction(s[i * N + 20_000 : (i + 1) * N + 20_000], surrey48, a)
                  for i, a in enumerate(az)])
    return x.astype(np.float32), az


def _new(path, **kw):
    args = dict(sr=SR, head="UniS_Anechoic_BRIR_48k.sofa", mic_distance_m=0.15,
                label_source="self-supervised", config={"policy": "test"}, fsync=False)
    args.update(kw)
    return Dataset.create(path, **args)


def test_round_trip_metadata_columns_and_quality(tmp_path, chunks):
    x, az = chunks
    rng = np.random.default_rng(0)
    label_err = rng.normal(0, 5.0, az.size)
    wrong = rng.random(az.size) < 0.3
    with _new(tmp_path / "d") as ds:
        for i in range(az.size):
            ds.append(x[i], az[i] + label_err[i], 0.0, pan_deg=10.0 * i, tilt_deg=-5.0, t=0.1 * i,
                      truth={"azimuth_deg": az[i], "elevation_deg": 0.0, "speaker_id": 1,
                             "labelled_id": 2 if wrong[i] else 1})
        assert len(ds) == az.size
    r = Dataset.open(tmp_path / "d")
    m = r.metadata
    assert (m.sr, m.n_samples, m.head, m.label_source) == (SR, N, "UniS_Anechoic_BRIR_48k.sofa", "self-supervised")
    assert m.config == {"policy": "test"} and m.format_version == 1 and m.chunk_s == pytest.approx(0.1)
    a = r.arrays()
    np.testing.assert_array_equal(a["x"], x)
    np.testing.assert_allclose(a["pan_deg"], 10.0 * np.arange(az.size))
    assert list(a["label_source"]) == ["self-supervised"] * az.size
    q = r.quality()
    assert q["n_with_truth"] == az.size
    assert q["label_mae_deg"] == pytest.approx(np.mean(np.abs(label_err)), abs=1e-9)
    assert q["wrong_person_share"] == pytest.approx(wrong.mean())
    # one file per session after close: the per-append shards were merged
    assert len(list((tmp_path / "d").glob("samples-*.h5"))) == 1
    samples = list(r)
    assert samples[3].truth["labelled_id"] in (1, 2) and samples[3].pan_deg == 30.0


def test_resume_continues_after_the_last_sample(tmp_path, chunks):
    x, az = chunks
    with _new(tmp_path / "d") as ds:
        ds.extend(x[:5], az[:5], np.zeros(5), pan_deg=0, tilt_deg=0, t=np.arange(5))
    with Dataset.open(tmp_path / "d", "a") as ds:
        assert len(ds) == 5
        assert ds.append(x[5], az[5], 0, pan_deg=0, tilt_deg=0, t=5) == 5
    a = Dataset.open(tmp_path / "d").arrays(fields=("azimuth_deg", "t"))
    np.testing.assert_allclose(a["azimuth_deg"], az[:6])
    np.testing.assert_allclose(a["t"], np.arange(6))
    assert Dataset.open(tmp_path / "d").quality()["label_mae_deg"] is None  # no truth given


WRITER = textwrap.dedent("""
    import sys, numpy as np
    from speakerloc.dataset import Dataset
    path, mode, n, close = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4] == "1"
    def chunk(i):  # content is a function of the index, so a reader can check every sample
        return (np.random.default_rng(i).standard_normal((2, 24000)) * 0.1).astype(np.float32)
    if mode == "create":
        ds = Dataset.create(path, sr=48000, head="h", mic_distance_m=0.15,
                            label_source="ground-truth", fsync=False)
    else:
        ds = Dataset.open(path, "a", fsync=False)
    for i in range(len(ds), len(ds) + n):
        ds.append(chunk(i), float(i % 360 - 179), 0.0, pan_deg=0.0, tilt_deg=0.0, t=float(i))
        print(i + 1, flush=True)
    if close:
        print("closing", flush=True)
        ds.close()
        print("closed", flush=True)
    else:
        import time; time.sleep(60)
""")


def _check_contents(path, at_least):
    ds = Dataset.open(path)
    assert len(ds) >= at_least
    a = ds.arrays()
    for i in range(len(ds)):
        ref = (np.random.default_rng(i).standard_normal((2, 24000)) * 0.1).astype(np.float32)
        np.testing.assert_array_equal(a["x"][i], ref)
    np.testing.assert_allclose(a["t"], np.arange(len(ds)))
    return len(ds)


def _run_and_kill(script, path, mode, n, close, kill_after_line, delay):
    p = subprocess.Popen([sys.executable, str(script), str(path), mode, str(n), "1" if close else "0"],
                         stdout=subprocess.PIPE, text=True)
    last = 0
    try:
        for line in p.stdout:
            line = line.strip()
            if line.isdigit():
                last = int(line)
            if line == kill_after_line or (line.isdigit() and int(line) == kill_after_line):
                break
        time.sleep(delay)
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == -signal.SIGKILL
    return last


def test_sigkilled_writer_leaves_every_committed_sample_readable(tmp_path):
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    path = tmp_path / "d"
    # 1. killed in the middle of the appends (each append writes a shard: most of its time)
    committed = _run_and_kill(script, path, "create", 400, False, 25, 0.013)
    n1 = _check_contents(path, committed)
    # 2. resumed, then killed again mid-way
    committed = _run_and_kill(script, path, "append", 400, False, n1 + 20, 0.007)
    n2 = _check_contents(path, committed)
    assert n2 > n1
    # 3. resumed, then killed while close() merges the small shards into one file
    committed = _run_and_kill(script, path, "append", 30, True, "closing", 0.02)
    n3 = _check_contents(path, committed)
    assert n3 == n2 + 30
    # 4. a clean resume removes leftovers and ends with a single merged file
    with Dataset.open(path, "a") as ds:
        assert len(ds) == n3
    assert not list(path.glob(".*.tmp"))
    _check_contents(path, n3)


def test_second_writer_is_refused(tmp_path, chunks):
    ds = _new(tmp_path / "d")
    with pytest.raises(InputError, match="already open for writing"):
        Dataset.open(tmp_path / "d", "a")
    ds.close()
    Dataset.open(tmp_path / "d", "a").close()


def test_bad_input_errors(tmp_path, chunks):
    x, az = chunks
    ds = _new(tmp_path / "d")
    ds.append(x[0], 0.0, 0.0, pan_deg=0, tilt_deg=0, t=0)
    with pytest.raises(ModelMismatchError, match="16000 Hz.*48000 Hz"):
        ds.append(x[1], 0.0, 0.0, pan_deg=0, tilt_deg=0, t=0, sr=16_000)
    with pytest.raises(InputError, match="has 2400 samples, but every chunk of this dataset has 4800"):
        ds.append(x[1][:, :2400], 0.0, 0.0, pan_deg=0, tilt_deg=0, t=0)
    with pytest.raises(AudioInputError, match="1 channel"):
        ds.append(x[1][:1], 0.0, 0.0, pan_deg=0, tilt_deg=0, t=0)
    with pytest.raises(AudioInputError, match="transpose"):
        ds.append(x[1].T, 0.0, 0.0, pan_deg=0, tilt_deg=0, t=0)
    with pytest.raises(AudioInputError, match=r"one binaural chunk of shape \(2, n_samples\), got shape \(4800,\)"):
        ds.append(x[1][0], 0.0, 0.0, pan_deg=0, tilt_deg=0, t=0)
    with pytest.raises(AudioInputError, match=r"batch of chunks"):
        ds.extend(x[1], [0.0], [0.0], pan_deg=0, tilt_deg=0, t=0)
    bad = x[1].copy()
    bad[0, 10] = np.nan
    with pytest.raises(AudioInputError, match="NaN"):
        ds.append(bad, 0.0, 0.0, pan_deg=0, tilt_deg=0, t=0)
    with pytest.raises(InputError, match="elevation_deg must be in"):
        ds.append(x[1], 0.0, 120.0, pan_deg=0, tilt_deg=0, t=0)
    with pytest.raises(InputError, match="azimuth_deg contains NaN"):
        ds.append(x[1], np.nan, 0.0, pan_deg=0, tilt_deg=0, t=0)
    with pytest.raises(InputError, match="unknown truth key"):
        ds.append(x[1], 0.0, 0.0, pan_deg=0, tilt_deg=0, t=0, truth={"az": 1})
    assert len(ds) == 1  # nothing half-added
    ds.close()
    with pytest.raises(InputError, match="read-only"):
        Dataset.open(tmp_path / "d").append(x[1], 0.0, 0.0, pan_deg=0, tilt_deg=0, t=0)
    with pytest.raises(InputError, match="already exists"):
        _new(tmp_path / "d")
    with pytest.raises(InputError, match="label_source must be one of"):
        _new(tmp_path / "e", label_source="policy")
    with pytest.raises(InputError, match="not a speakerloc dataset"):
        Dataset.open(tmp_path)
    with pytest.raises(InputError, match="mode must be"):
        Dataset.open(tmp_path / "d", "w")
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "keep.txt").write_text("x")
    with pytest.raises(InputError, match="not a speakerloc dataset; refusing"):
        _new(tmp_path / "f", overwrite=True)
    assert read_metadata(tmp_path / "d").n_samples == N
    gone = next((tmp_path / "d").glob("samples-*.h5"))
    os.remove(gone)
    # a deleted shard is named (issue 14), not silently a shorter dataset
    with pytest.raises(CorruptFileError, match=gone.name):
        Dataset.open(tmp_path / "d")
