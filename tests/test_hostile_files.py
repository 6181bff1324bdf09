"""Broken files and storage failures (issue 14, items 2, 3, 5, 6 (dataset), 7).

Every case ends in one line on stderr and exit 2 (or, for a cache, a warning and a rebuild);
nothing committed is lost. Storage failures are reproduced without root with a file-size limit
(``RLIMIT_FSIZE``) in a child process that ignores SIGXFSZ, so that writes fail with EFBIG.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from speakerloc import atomic
from speakerloc.cli import main
from speakerloc.dataset import Dataset
from speakerloc.errors import CorruptFileError, InputError, StorageError

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT / "src")}


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def in_child(code: str, *, fsize: int | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter, with a file-size limit of ``fsize`` bytes."""
    pre = ""
    if fsize is not None:
        pre = (f"import resource, signal\nsignal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
               f"resource.setrlimit(resource.RLIMIT_FSIZE, ({fsize}, {fsize}))\n")
    return subprocess.run([sys.executable, "-c", pre + textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=timeout, env=ENV)


# ------------------------------------------------------------------------------- atomic writes
def test_an_exception_mid_write_keeps_the_old_file(tmp_path):
    import torch

    p = tmp_path / "model.pt"
    atomic.write_json(p, {"v": 1})
    with pytest.raises(RuntimeError), atomic.atomic_path(p) as tmp:
        torch.save({"w": torch.zeros(1000)}, tmp)
        raise RuntimeError("killed mid-save")
    assert json.loads(p.read_text()) == {"v": 1}
    assert sorted(x.name for x in tmp_path.iterdir()) == ["model.pt"]  # no temporary left
    with pytest.raises(KeyboardInterrupt), atomic.atomic_path(p) as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert json.loads(p.read_text()) == {"v": 1} and len(list(tmp_path.iterdir())) == 1


def test_a_kill_mid_save_keeps_the_old_file(tmp_path):
    """SIGKILL a child while it writes through atomic_path: the target is the old file, whole."""
    p = tmp_path / "data.bin"
    atomic.write_bytes(p, b"old" * 1000)
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import time
        from speakerloc.atomic import atomic_path
        with atomic_path({str(p)!r}) as tmp, open(tmp, "wb") as fh:
            for _ in range(10000):
                fh.write(b"new" * 1000); fh.flush(); time.sleep(0.001)
    """)], env=ENV)
    t0 = time.time()
    while not list(tmp_path.glob(atomic.TMP_GLOB)) and time.time() - t0 < 60:
        time.sleep(0.02)
    time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert list(tmp_path.glob(atomic.TMP_GLOB)), "the child was killed before it started writing"
    assert p.read_bytes() == b"old" * 1000


def test_write_failure_is_a_storage_error_with_the_old_file_kept():
    r = in_child("""
        import pathlib, tempfile
        from speakerloc.atomic import write_bytes
        from speakerloc.errors import StorageError
        d = pathlib.Path(tempfile.mkdtemp()); p = d / "x.bin"
        write_bytes(p, b"old")
        try:
            write_bytes(p, bytes(100_000))
        except StorageError as e:
            print("ERR", e)
        print(p.read_bytes() == b"old", sorted(q.name for q in d.iterdir()))
    """, fsize=50_000)
    assert "ERR could not write" in r.stdout and "disk full / file-size limit reached" in r.stdout, r
    assert "True ['x.bin']" in r.stdout, r.stdout


# ------------------------------------------------------------------------------- datasets
def _fake_dataset(path: Path, shards: int = 3, per: int = 4, n: int = 800) -> Path:
    rng = np.random.default_rng(0)
    ds = Dataset.create(path, sr=16000, head="icub-free-field", mic_distance_m=0.14,
                        label_source="self-supervised", commit_every=1 << 30, fsync=False)
    for k in range(shards):
        ds.extend(rng.standard_normal((per, 2, n)).astype(np.float32) * 0.1,
                  rng.uniform(-60, 60, per), np.zeros(per), pan_deg=np.zeros(per), tilt_deg=np.zeros(per),
                  t=np.arange(per) + k * per)
        ds.commit()
    ds._lock_fd is not None and os.close(ds._lock_fd)  # keep the small shards (no merge)
    ds._lock_fd, ds.writable = None, False
    return path


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """A real small dataset made by ``speakerloc collect`` (one 10 s simulated scene)."""
    d = tmp_path_factory.mktemp("col") / "ds"
    # lagged: the cca gate needs a few seconds of evidence per face and labels nothing in one 10 s
    # scene; these tests are about the files, not the teacher
    assert main(["collect", "--out", str(d), "--samples", "3", "--scene-seconds", "10",
                 "--max-scenes", "1", "--sync", "lagged", "--quiet"]) == 0
    assert len(Dataset.open(d)) >= 1
    return d


def test_disk_full_during_collect_is_one_sentence():
    """``collect`` under a 200 kB file-size limit: one line, exit 2, no h5py traceback, no segfault."""
    import tempfile

    d = Path(tempfile.mkdtemp()) / "ds"
    r = in_child(f"""
        import sys
        from speakerloc.cli import main
        # the lagged gate labels within one 10 s scene; the cca gate needs a few seconds of evidence
        # per face and labels nothing this short, and this test is about the disk, not the teacher
        sys.exit(main(["collect", "--out", {str(d)!r}, "--samples", "4", "--scene-seconds", "10",
                       "--max-scenes", "1", "--sync", "lagged", "--quiet"]))
    """, fsize=200_000)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert len(err) == 1 and "disk full / file-size limit reached" in err[0] and str(d) in err[0], err
    assert "committed shard(s)" in err[0]
    shutil.rmtree(d.parent)


def test_disk_full_while_merging_on_close_after_a_resume(tmp_path):
    """Small shards fit, their merge on close does not: one line, committed shards all readable."""
    ds_path = _fake_dataset(tmp_path / "ds", shards=3, per=4)
    size = max(p.stat().st_size for p in ds_path.glob("samples-*.h5"))
    r = in_child(f"""
        import sys, numpy as np
        from speakerloc.dataset import Dataset
        from speakerloc.errors import StorageError
        ds = Dataset.open({str(ds_path)!r}, "a", commit_every=1 << 30, fsync=False)  # a resume
        ds.extend(np.zeros((4, 2, 800), np.float32), np.zeros(4), np.zeros(4), pan_deg=np.zeros(4),
                  tilt_deg=np.zeros(4), t=np.arange(4) + 100.0)
        try:
            ds.close()
        except StorageError as e:
            print("ERR", e); sys.exit(2)
    """, fsize=size + 20_000)
    assert r.returncode == 2 and "ERR could not write" in r.stdout, (r.stdout, r.stderr[-2000:])
    assert "disk full / file-size limit reached" in r.stdout and "4 committed shard(s)" in r.stdout
    assert r.stderr == "", r.stderr
    ds = Dataset.open(ds_path)
    assert len(ds) == 16 and ds.arrays(("t",))["t"].tolist()[-4:] == [100.0, 101.0, 102.0, 103.0]


def _truncate(p: Path) -> None:
    b = p.read_bytes()
    p.write_bytes(b[: len(b) // 2])


def test_truncated_shard_in_train_localiser_and_collect_resume(collected, tmp_path, capsys):
    d = tmp_path / "ds"
    shutil.copytree(collected, d)
    shard = sorted(d.glob("samples-*.h5"))[0]
    _truncate(shard)
    assert main(["train-localiser", str(d), "--out", str(tmp_path / "m.pt"), "--epochs", "1", "-q"]) == 2
    line = one_line(capsys)
    assert str(shard) in line and "truncated" in line
    assert main(["collect", "--out", str(d), "--resume", "--samples", "6", "--scene-seconds", "10",
                 "--max-scenes", "1", "--quiet"]) == 2
    assert str(shard) in one_line(capsys)


def test_a_deleted_shard_is_named_not_skipped(tmp_path, capsys):
    d = _fake_dataset(tmp_path / "ds", shards=3, per=4)
    assert len(Dataset.open(d)) == 12
    last = sorted(d.glob("samples-*.h5"))[-1]
    last.unlink()
    with pytest.raises(CorruptFileError, match=last.name):
        Dataset.open(d)
    assert main(["train-localiser", str(d), "--out", str(tmp_path / "m.pt"), "--epochs", "1", "-q"]) == 2
    line = one_line(capsys)
    assert last.name in line and "8 of the 12" in line


def test_collect_overwrite_keeps_the_users_other_files(collected, tmp_path):
    d = tmp_path / "ds"
    shutil.copytree(collected, d)
    (d / "notes.txt").write_text("my notes")
    (d / "figure.png").write_bytes(b"\x89PNG")
    assert main(["collect", "--out", str(d), "--overwrite", "--samples", "2", "--scene-seconds", "10",
                 "--max-scenes", "1", "--sync", "lagged", "--quiet"]) == 0
    assert (d / "notes.txt").read_text() == "my notes" and (d / "figure.png").exists()
    assert len(Dataset.open(d)) >= 1


# ------------------------------------------------------------------------------- policy checkpoints
def test_truncated_training_checkpoint_is_refused_with_what_to_do(tmp_path, capsys):
    from speakerloc.rl.policyfile import build_algo
    from speakerloc.rl.train import TrainConfig, make_fast_env, save_checkpoint

    cfg = TrainConfig(total_steps=2048, n_envs=2, bc_steps=0)  # what the command line below makes
    out = tmp_path / "run"
    atomic.write_json(out / "config.json", {"train": cfg.to_dict()})
    ck = save_checkpoint(build_algo(cfg, make_fast_env(cfg), seed=0), out, 1024, cfg)
    _truncate(ck)
    argv = ["train-policy", "--steps", "2048", "--n-envs", "2", "--bc-steps", "0", "--out", str(out)]
    assert main(argv) == 2
    line = one_line(capsys)
    assert str(ck) in line and "--fresh" in line and "delete it" in line


# ------------------------------------------------------------------------------- caches, options
def test_truncated_face_track_cache_is_a_miss_with_a_warning(tmp_path, monkeypatch):
    from speakerloc.data import av_clips
    from speakerloc.vision import tracks as T

    video = av_clips()[0]
    calls = []

    def extract(p, **kw):  # the detector itself is tested elsewhere; here: when it is called
        calls.append(p)
        return T.FaceTracks((160, 120), 25.0, np.arange(5) / 25.0, (), source=Path(p).name, meta={})

    monkeypatch.setattr(T, "extract_face_tracks", extract)
    T.cached_face_tracks(video, cache_dir=tmp_path)
    entry = next((tmp_path / "face_tracks").glob("*.npz"))
    T.cached_face_tracks(video, cache_dir=tmp_path)
    assert len(calls) == 1  # a hit
    _truncate(entry)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        ft = T.cached_face_tracks(video, cache_dir=tmp_path)
    assert any("unreadable" in str(x.message) and str(entry) in str(x.message) for x in w)
    assert len(calls) == 2 and ft.n_frames == 5
    assert T.FaceTracks.load(entry).n_frames == 5  # rebuilt in place: the next run is a hit again


@pytest.mark.parametrize("lr", ["nan", "-1", "1e8", "inf"])
def test_train_localiser_refuses_bad_learning_rates_up_front(lr, tmp_path, capsys):
    # the dataset does not even exist: the option is refused before anything is read
    d = tmp_path / "no-such-dataset"
    assert main(["train-localiser", str(d), "--out", str(tmp_path / "m.pt"), "--lr", lr, "-q"]) == 2
    line = one_line(capsys)
    # non-finite values are caught by the CLI's check of every float option, the others by
    # the training configuration's own range check: either way before anything is read
    assert ("lr must be a finite number in (0, 1]" in line
            or (lr in ("nan", "inf") and f"--lr {lr}: expected a finite number" in line)), line
    assert not (tmp_path / "m.pt").exists()
    assert main(["train-localiser", str(d), "--out", str(tmp_path / "m.pt"), "--lr", "1e-3", "-q"]) == 2
    assert "no-such-dataset" in one_line(capsys)  # a good lr gets as far as the dataset


def test_unwritable_outputs_are_refused_before_the_work(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    wav = tmp_path / "x.wav"
    import soundfile as sf

    sf.write(wav, np.zeros((4800, 2), np.float32), 48000)
    import speakerloc.cli.attend as A

    calls = []
    monkeypatch.setattr(A, "analyse", lambda *a, **k: calls.append(1) or (_ for _ in ()).throw(AssertionError))
    assert main(["attend", str(wav), "--plot", str(blocker / "map.png"), "--json"]) == 2
    assert "--plot" in one_line(capsys) and not calls  # refused before the analysis ran
    assert main(["train-localiser", str(tmp_path), "--out", str(blocker / "m.pt")]) == 2
    assert "--out" in one_line(capsys)


@pytest.mark.parametrize("content", [b"\x00\xff\xfe binary \x89PNG", b"[1, 2, 3]", b'{"seed": "x", "bogus": 1}',
                                     b"{not json"])
def test_demo_refuses_a_bad_config_in_one_line(content, tmp_path, capsys):
    c = tmp_path / "config.json"
    c.write_bytes(content)
    assert main(["demo", "--config", str(c), "--runs", str(tmp_path / "runs")]) == 2
    assert str(c) in one_line(capsys)


@pytest.mark.parametrize("extra", [["--seed", "3"], ["--quick"], ["--train"]])
def test_demo_config_with_a_preset_or_seed_is_refused_not_ignored(extra, tmp_path, capsys):
    """--config reproduces a run: a --seed/--quick/--train beside it used to be dropped silently."""
    c = tmp_path / "config.json"
    c.write_text('{"demo": {"seed": 0}}')
    assert main(["demo", "--config", str(c), *extra, "--runs", str(tmp_path / "runs")]) == 2
    line = one_line(capsys)
    assert extra[0] in line and "reproduces" in line
    assert not (tmp_path / "runs").exists()


# ------------------------------------------------------------------------------- the CLI guarantee
def test_cli_turns_typed_errors_and_oserrors_into_one_line(monkeypatch, tmp_path, capsys):
    import speakerloc.audio.io as io_mod

    def denied(*a, **k):
        raise PermissionError(13, "Permission denied", str(tmp_path / "x.wav"))

    (tmp_path / "x.wav").write_bytes(b"RIFF")  # exists: the reader itself is refused access
    monkeypatch.setattr(io_mod, "audio_info", denied)
    assert main(["localise", str(tmp_path / "x.wav"), "--localiser", "model:icub"]) == 2
    assert one_line(capsys) == f"error: {tmp_path / 'x.wav'}: Permission denied"

    def multi(*a, **k):
        raise InputError("first line\nsecond line")

    monkeypatch.setattr(io_mod, "audio_info", multi)
    assert main(["localise", str(tmp_path / "x.wav"), "--localiser", "model:icub"]) == 2
    assert one_line(capsys) == "error: first line; second line"
    with pytest.raises(StorageError):
        raise atomic.storage_error(OSError(28, "No space left on device"), tmp_path / "y")


def test_a_run_folder_with_only_pickled_sb3_checkpoints_is_refused(tmp_path, capsys):
    from speakerloc.rl.train import TrainConfig

    cfg = TrainConfig(total_steps=2048, n_envs=2, bc_steps=0)
    out = tmp_path / "run"
    atomic.write_json(out / "config.json", {"train": cfg.to_dict()})
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "model_1024_steps.zip").write_bytes(b"PK\x05\x06" + bytes(18))
    assert main(["train-policy", "--steps", "2048", "--n-envs", "2", "--bc-steps", "0", "--out", str(out)]) == 2
    line = one_line(capsys)
    assert "Stable-Baselines3 checkpoints" in line and "--fresh" in line
