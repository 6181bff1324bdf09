"""Shared fixtures: the real data folder and a few real recordings, loaded once per session."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from speakerloc.audio.hrir import load_sofa
from speakerloc.audio.io import load_audio
from speakerloc.data import data_dir, data_path, noise_files, speech_files


@pytest.fixture(scope="session")
def shared_data():
    return data_dir()


def _load_quiet(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_sofa(path)


@pytest.fixture(scope="session")
def surrey48():
    """Surrey Cortex HATS, pseudo-anechoic BRIR, 48 kHz (azimuth sign corrected on load)."""
    return _load_quiet(data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"))


@pytest.fixture(scope="session")
def kemar48():
    """MIT KEMAR HRIRs resampled from 44.1 to 48 kHz."""
    return _load_quiet(data_path("hrtf", "MIT_KEMAR_normal_pinna.sofa")).resampled(48_000)


@pytest.fixture(scope="session")
def nh898():
    """ARI subject NH898 HRIRs, 48 kHz."""
    return _load_quiet(data_path("hrtf", "hrtf_c_nh898.sofa"))


@pytest.fixture(scope="session")
def speech48():
    """A few real speech recordings, mono, resampled to 48 kHz: list of 1-D arrays."""
    names = ["cmu_arctic_us_aew_a0001.wav", "cmu_arctic_us_axb_a0004.wav",
             "sisec2011_dev1_female4_src_1.wav", "vctk_p286_011.wav"]
    by_name = {p.name: p for p in speech_files()}
    return [load_audio(by_name[n], sr=48_000, channels=1)[0][0] for n in names]


@pytest.fixture(scope="session")
def noise48():
    """The real noise recordings, mono, resampled to 48 kHz (first 20 s of each)."""
    return [load_audio(p, sr=48_000, channels=1)[0][0][: 20 * 48_000] for p in noise_files()]


@pytest.fixture
def rng():
    return np.random.default_rng(0)
