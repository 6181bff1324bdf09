"""Property-based fuzzing of the input readers (issue 14): a mutated, truncated or odd file either
reads as valid data or raises a typed :class:`speakerloc.errors.SpeakerlocError`, never another
exception. Seeds are real files (a WAV and a FLAC of real speech, a real talking-face mp4, a
measured SOFA set, a dataset shard written by the project, a demo config). Budget: derandomised,
a fixed number of examples per reader (about 30 s in all on one core).
"""

from __future__ import annotations

import io
import json
import shutil
import warnings

import numpy as np
import pytest
import soundfile as sf

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from speakerloc.data import data_path  # noqa: E402
from speakerloc.errors import SpeakerlocError  # noqa: E402

FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _mutations(seed: bytes, *, header: int):
    """Byte-level edits of ``seed``: truncation, overwritten bytes (mostly in the first
    ``header`` bytes, where the structure is), inserted or deleted runs, a zeroed block."""
    n = len(seed)
    trunc = st.integers(0, n).map(lambda k: ("trunc", k, b""))
    pos = st.one_of(st.integers(0, min(header, n) - 1), st.integers(0, n - 1))
    over = st.tuples(st.just("over"), pos, st.binary(min_size=1, max_size=16))
    ins = st.tuples(st.just("ins"), pos, st.binary(min_size=1, max_size=64))
    dele = st.tuples(st.just("del"), pos, st.integers(1, 256).map(lambda k: bytes(k)))
    zero = st.tuples(st.just("zero"), pos, st.integers(1, 4096).map(lambda k: bytes(k)))
    return st.lists(st.one_of(trunc, over, ins, dele, zero), min_size=1, max_size=4)


def _apply(seed: bytes, edits) -> bytes:
    b = bytearray(seed)
    for kind, at, data in edits:
        at = min(at, len(b))
        if kind == "trunc":
            del b[at:]
        elif kind in ("over", "zero"):
            b[at : at + len(data)] = data
        elif kind == "ins":
            b[at:at] = data
        else:
            del b[at : at + len(data)]
    return bytes(b)


def _typed_or_ok(fn, *args):
    """Run a reader; only a SpeakerlocError may come out of it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return fn(*args)
        except SpeakerlocError:
            return None


# --------------------------------------------------------------------------------- audio
def _audio_seed(fmt: str, channels: int) -> bytes:
    from speakerloc.audio.io import load_audio

    y = load_audio(data_path("speech", "vctk_p286_011.wav"), sr=16_000, channels=1)[0][0][:4000]
    buf = io.BytesIO()
    sf.write(buf, np.tile(y[:, None], (1, channels)), 16_000, format=fmt,
             subtype="FLOAT" if fmt == "WAV" else "PCM_16")
    return buf.getvalue()


@pytest.mark.parametrize("fmt, channels", [("WAV", 2), ("FLAC", 1), ("WAV", 3)])
def test_audio_reader_never_raises_untyped(tmp_path, fmt, channels):
    from speakerloc.audio.io import audio_info, iter_audio_blocks, load_audio

    seed = _audio_seed(fmt, channels)
    p = tmp_path / f"x.{fmt.lower()}"

    @FUZZ
    @given(_mutations(seed, header=64))
    def check(edits):
        p.write_bytes(_apply(seed, edits))
        r = _typed_or_ok(load_audio, p)
        if r is not None:
            y, sr = r
            assert y.ndim == 2 and y.shape[1] > 0 and np.all(np.isfinite(y)) and 8_000 <= sr <= 192_000
        info = _typed_or_ok(audio_info, p)
        if info is not None:
            _typed_or_ok(lambda: [b for b in iter_audio_blocks(p, sr=48_000, block_s=0.05, info=info)])

    check()


def test_audio_with_nan_samples_is_refused(tmp_path):
    from speakerloc.audio.io import iter_audio_blocks, load_audio
    from speakerloc.errors import AudioInputError

    y = np.zeros((1000, 2), np.float32)
    y[500, 1] = np.nan
    p = tmp_path / "nan.wav"
    sf.write(p, y, 16_000, subtype="FLOAT")
    with pytest.raises(AudioInputError, match="NaN"):
        load_audio(p)
    with pytest.raises(AudioInputError, match="NaN"):
        list(iter_audio_blocks(p, sr=48_000))


# --------------------------------------------------------------------------------- video
def test_video_reader_never_raises_untyped(tmp_path):
    from speakerloc.vision import probe, read_audio, read_frames

    seed = data_path("av", "lrs2", "00001.mp4").read_bytes()
    p = tmp_path / "x.mp4"

    @settings(FUZZ, max_examples=25)
    @given(_mutations(seed, header=512))
    def check(edits):
        p.write_bytes(_apply(seed, edits))
        if _typed_or_ok(probe, p) is None:
            return
        r = _typed_or_ok(read_frames, p)
        if r is not None:
            t, f = r
            assert f.ndim == 4 and f.shape[0] == t.size > 0 and np.all(np.diff(t) > 0)
        _typed_or_ok(read_audio, p)

    check()


# --------------------------------------------------------------------------------- SOFA
def test_sofa_reader_never_raises_untyped(tmp_path):
    from speakerloc.audio.hrir import load_sofa

    seed = data_path("brir", "UniS_Anechoic_BRIR_16k.sofa").read_bytes()
    p = tmp_path / "x.sofa"

    @settings(FUZZ, max_examples=30)
    @given(_mutations(seed, header=4096))
    def check(edits):
        p.write_bytes(_apply(seed, edits))
        hr = _typed_or_ok(load_sofa, p)
        if hr is not None:
            assert hr.ir.ndim == 3 and hr.ir.shape[1] == 2 and np.all(np.isfinite(hr.ir))

    check()


# --------------------------------------------------------------------------------- dataset shards
@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    from speakerloc.dataset import Dataset

    root = tmp_path_factory.mktemp("ds") / "d"
    rng = np.random.default_rng(0)
    ds = Dataset.create(root, sr=16_000, head="icub-free-field", mic_distance_m=0.145,
                        label_source="self-supervised", n_samples=800, config={"kind": "fuzz seed"})
    ds.extend(rng.standard_normal((6, 2, 800)) * 0.1, np.linspace(-60, 60, 6), np.zeros(6),
              pan_deg=np.zeros(6), tilt_deg=np.zeros(6), t=np.arange(6.0))
    ds.commit()
    ds.close()
    return root


def test_dataset_shard_reader_never_raises_untyped(tmp_path, small_dataset):
    from speakerloc.dataset import Dataset

    shard = sorted(small_dataset.glob("samples-*.h5"))[0]
    seed = shard.read_bytes()

    @settings(FUZZ, max_examples=30)
    @given(_mutations(seed, header=4096))
    def check(edits):
        d = tmp_path / "d"
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(small_dataset, d)
        (d / shard.name).write_bytes(_apply(seed, edits))

        def read():
            ds = Dataset.open(d, "r")
            try:
                a = ds.arrays()
                assert a["x"].shape[1:] == (2, 800)
                return a
            finally:
                ds.close()

        _typed_or_ok(read)

    check()


# --------------------------------------------------------------------------------- config JSON
_json = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers() | st.text(max_size=8),
                     lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
                     max_leaves=12)


def test_demo_config_loader_never_raises_untyped():
    from speakerloc.pipeline import DemoConfig

    good = DemoConfig.quick().to_dict()
    keys = sorted(good)

    @settings(FUZZ, max_examples=60)
    @given(st.dictionaries(st.sampled_from(keys), _json, max_size=4), st.booleans())
    def check(changes, replace):
        d = dict(changes) if replace else {**good, **changes}
        cfg = _typed_or_ok(DemoConfig.from_dict, d)
        if cfg is not None:
            json.dumps(cfg.to_dict(), allow_nan=False)

    check()


def test_pan_track_reader_never_raises_untyped(tmp_path):
    from speakerloc.cli.attend import read_pan_track

    seed = b"t,pan_deg\n0,0\n0.5,10\n1.0,-20.5\n"
    p = tmp_path / "pan.csv"

    @settings(FUZZ, max_examples=60)
    @given(_mutations(seed, header=16))
    def check(edits):
        p.write_bytes(_apply(seed, edits))
        r = _typed_or_ok(read_pan_track, p)
        if r is not None:
            assert np.all(np.isfinite(r[0])) and np.all(np.diff(r[0]) > 0)

    check()
