"""The voices of the learned mask's training mixtures: the talking-face clips' audio joins the
tuning recordings, none of them is a voice of the enhancement benchmark's tests, and a clip's
pauses are shortened so that it speaks about as continuously as the recordings."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from speakerloc.data import data_path
from speakerloc.enhance.train import TRAIN_CLIPS, TRAIN_VOICES, training_voices
from speakerloc.errors import DataNotFoundError
from speakerloc.world.voices import LEVEL_RMS, SILENCE_DB, load_clip_voice

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "enhance.py"


def _benchmark_test_voices() -> set[str]:
    spec = importlib.util.spec_from_file_location("_bench_enhance", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return {Path(v).stem for v in [*mod.TEST_TARGETS, *mod.TEST_INTERFERERS]}


def test_training_voices_are_none_of_the_benchmarks_test_voices():
    voices = training_voices()
    assert len(voices) == len(TRAIN_VOICES) + len(TRAIN_CLIPS) == 33
    held_out = _benchmark_test_voices()
    assert len(held_out) == 11  # six ARCTIC targets, five SiSec / VCTK interferers
    names = {v.name for v in voices}
    assert len(names) == 33 and not names & held_out
    # the clips' audio comes from the av/ folder, the benchmark's voices from speech/ only
    speech = data_path("speech").resolve()
    clip_sources = [Path(v.source).resolve() for v in voices[len(TRAIN_VOICES):]]
    assert all(speech not in p.parents for p in clip_sources)
    # every voice is at the recordings' level and at least a second long at 16 kHz
    assert all(abs(np.sqrt(np.mean(v.audio**2)) - LEVEL_RMS) < 1e-9 and v.audio.size >= 16_000 for v in voices)


def test_a_clips_pauses_are_cut_to_the_longest_kept():
    path = data_path("av", "lrs2", "00016.mp4")
    v = load_clip_voice(path, sr=16_000, max_pause_s=0.25)
    long = load_clip_voice(path, sr=16_000, max_pause_s=10.0)
    n = 320  # 20 ms frames, as the pause finder's

    def longest_pause(y):
        m = y.size // n
        db = 10 * np.log10(np.maximum(np.mean(y[: m * n].reshape(m, n) ** 2, axis=1), 1e-20))
        quiet = np.concatenate([[False], db < db.max() - SILENCE_DB, [False]])
        edges = np.flatnonzero(np.diff(quiet.astype(int)))
        return float(np.max(edges[1::2] - edges[::2], initial=0) * n / 16_000)

    # frames straddling a cut may merge two quiet stubs: one frame of slack on each side
    assert longest_pause(v.audio) <= 0.25 + 0.04
    assert longest_pause(long.audio) > 0.29  # measured: this news clip pauses longer than that
    assert v.audio.size < long.audio.size
    with pytest.raises(DataNotFoundError):
        load_clip_voice(path.with_name("nowhere.mp4"))
