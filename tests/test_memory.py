"""Bounded memory on long inputs (issue 14, item 4).

Each command runs in a child process whose peak RSS is read with
``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss`` (in a fresh wrapper process, so that one
measurement never sees another's peak). A long file is compared with a short one: when the input
is read whole (as before: 2 h of 48 kHz stereo as float64 is 5.5 GB) the peak grows by the file's
size; streamed, it must not grow. The full 2-hour figures are in the resolving note.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from speakerloc.atomic import TMP_GLOB

SRC = str(Path(__file__).resolve().parents[1] / "src")

_WRAP = (
    "import resource, subprocess, sys\n"
    "r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)\n"
    "sys.stderr.write(r.stderr.decode()[-2000:])\n"
    "print(r.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n"
)


def peak_rss_mb(*args: str) -> float:
    """Peak RSS (MB) of ``python -m speakerloc ARGS`` in a child process; asserts exit 0."""
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-c", _WRAP, sys.executable, "-m", "speakerloc", *args],
                       capture_output=True, text=True, env=env, timeout=600)
    code, kb = r.stdout.split()
    assert int(code) == 0, r.stderr
    return int(kb) / 1024.0


def _long_wav(path: Path, seconds: float, sr: int = 48_000) -> Path:
    """A low-level noise WAV written block by block (never whole in memory)."""
    rng = np.random.default_rng(0)
    blk = (rng.standard_normal((sr * 5, 2)) * 1e-3).astype(np.float32)
    with sf.SoundFile(str(path), "w", sr, 2, subtype="PCM_16") as fh:
        for _ in range(int(seconds // 5)):
            fh.write(blk)
    return path


@pytest.fixture(scope="module")
def wavs(tmp_path_factory):
    d = tmp_path_factory.mktemp("long")
    return _long_wav(d / "short.wav", 20), _long_wav(d / "long.wav", 150)


def test_attend_memory_does_not_grow_with_length(wavs):
    short, long = wavs
    a = peak_rss_mb("attend", str(short), "--attention-bands", "2", "--json")
    b = peak_rss_mb("attend", str(long), "--attention-bands", "2", "--json")
    # 150 s read whole as float64 is +115 MB (and twice that resampled); streamed: a few MB of results.
    assert b - a < 25, (a, b)
    assert b < 500, b


def test_streamed_map_is_decimated_and_equal_to_the_whole_run(speech48):
    """run_stream over uneven blocks gives run()'s numbers; a capped map is the mean of frames."""
    from speakerloc.audio.attention import BayesianAzimuthMap

    s = speech48[0][: 48_000 * 3]
    y = np.stack([s, np.roll(s, 12)])
    att = BayesianAzimuthMap(48_000, n_bands=8)
    whole = att.run(y, 10.0)
    blocks = [y[:, :7001], y[:, 7001:50_000], y[:, 50_000:]]
    cap = att.run_stream(blocks, 10.0, n_samples=y.shape[1], max_map_rows=10)
    np.testing.assert_allclose(cap.azimuth_world, whole.azimuth_world)
    np.testing.assert_allclose(cap.confidence, whole.confidence)
    dec = -(-len(whole) // 10)
    assert cap.posterior.shape == (-(-len(whole) // dec), 360) and cap.loglik_front.shape[1] == 0
    np.testing.assert_allclose(cap.posterior[0], whole.posterior[:dec].mean(0))
    np.testing.assert_allclose(cap.posterior.sum(1), 1.0)
    assert cap.posterior_t[0] == pytest.approx(whole.t[:dec].mean())


def test_localise_memory_does_not_grow_with_length(wavs):
    short, long = wavs
    a = peak_rss_mb("localise", str(short), "--localiser", "model:cortex", "--json")
    b = peak_rss_mb("localise", str(long), "--localiser", "model:cortex", "--json")
    assert b - a < 40, (a, b)
    assert b < 500, b


def test_simulate_memory_does_not_grow_with_length(tmp_path):
    a = peak_rss_mb("simulate", "--out", str(tmp_path / "a"), "--seconds", "5", "--talkers", "1")
    b = peak_rss_mb("simulate", "--out", str(tmp_path / "b"), "--seconds", "60", "--talkers", "1")
    # Kept whole (as before), 60 s of audio, its copies and the CSV rows were +200 MB.
    assert b - a < 40, (a, b)
    info = sf.info(str(tmp_path / "b" / "binaural.wav"))
    assert info.frames == 60 * 48_000 and info.channels == 2
    truth = json.loads((tmp_path / "b" / "truth.json").read_text())
    assert truth["scene"]["seconds"] == 60
    assert not list((tmp_path / "b").glob("*.part")) and not list((tmp_path / "b").glob(TMP_GLOB))


def test_size_options_have_upper_limits(wavs, capsys):
    from speakerloc.cli import main

    short, _ = wavs
    for opt, val, msg in (("--attention-bands", "100000", "in [1, 256]"),
                          ("--attention-frame-ms", "60000", "in [5, 1000] ms"),
                          ("--attention-window", "100000", "in [1, 200]")):
        assert main(["attend", str(short), opt, val]) == 2
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err and err.count("\n") == 1, err
    assert main(["localise", str(short), "--localiser", "model:cortex", "--window", "1000"]) == 2
    assert "longer than the 10 s allowed" in capsys.readouterr().err
