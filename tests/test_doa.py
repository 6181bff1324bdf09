"""Localisation baselines (speakerloc.audio.doa) on real speech: signs, accuracy, registry, errors."""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.audio import doa
from speakerloc.audio.doa import (
    SPECTRUM_GRID_DEG,
    Estimate,
    GccPhat,
    Localiser,
    make_localiser,
    methods,
    register_method,
)
from speakerloc.audio.headmodel import FreeFieldHead, MeasuredHead
from speakerloc.audio.render import diffuse_noise, mix_at_snr, render_direction
from speakerloc.errors import AudioInputError, InputError

SR = 48_000
CLASSIC = ("gcc-phat", "srp-phat", "music")


def _delayed_pair(x: np.ndarray, itd_s: float) -> np.ndarray:
    """Two free-field microphones: the right channel is the left one delayed by ``itd_s``."""
    n = x.size
    f = np.fft.rfftfreq(n, 1.0 / SR)
    spec = np.fft.rfft(x)
    right = np.fft.irfft(spec * np.exp(-2j * np.pi * f * itd_s), n=n)
    return np.stack([x, right])


def test_registry_has_the_four_methods():
    assert {"gcc-phat", "srp-phat", "music", "bayes"} <= set(methods)
    for name in CLASSIC:
        loc = make_localiser(name)
        assert isinstance(loc, Localiser) and loc.name == name


@pytest.mark.parametrize("name", CLASSIC)
def test_free_field_pair_positive_left(name, speech48):
    # Left mic leads for a source on the left: every method (pyroomacoustics' counter-clockwise
    # azimuth included) must report a positive azimuth, within 2° of the truth.
    head = FreeFieldHead()
    loc = make_localiser(name, head_model=head)
    x = speech48[0][SR // 2 : SR // 2 + SR // 2]
    for az in (-60.0, -30.0, 0.0, 30.0, 60.0):
        est = loc.locate(_delayed_pair(x, float(head.itd(az))), SR)
        assert est.azimuth_ego_deg == pytest.approx(az, abs=2.0), (name, az, est.azimuth_ego_deg)


@pytest.mark.parametrize("name", CLASSIC)
def test_measured_kemar_lateral_sources_and_estimate_fields(name, kemar48, speech48, noise48):
    head = MeasuredHead.from_hrir(kemar48)
    loc = make_localiser(name, head_model=head)
    x = speech48[2][SR : SR + SR // 2]
    errs = []
    for az in (-75.0, -40.0, -15.0, 15.0, 40.0, 75.0):
        y = render_direction(x, kemar48, az)
        y = mix_at_snr(y, diffuse_noise(noise48, kemar48, y.shape[1], rng=1), 10.0)
        est = loc.locate(y, SR, pan_deg=10.0)
        assert isinstance(est, Estimate) and est.front_only
        assert -90.0 <= est.azimuth_ego_deg <= 90.0
        assert 0.0 <= est.confidence <= 1.0
        assert est.azimuth_world_deg == pytest.approx(est.azimuth_ego_deg + 10.0)
        assert est.spectrum.shape == SPECTRUM_GRID_DEG.shape and est.spectrum.max() == pytest.approx(1.0)
        # the spectrum peaks where the estimate is
        assert abs(SPECTRUM_GRID_DEG[np.argmax(est.spectrum)] - est.azimuth_ego_deg) <= 3.0
        errs.append(abs(est.azimuth_ego_deg - az))
    assert np.mean(errs) < 5.0, errs


def test_gcc_phat_beta_option_and_band_check(surrey48, speech48):
    head = MeasuredHead.from_hrir(surrey48)
    y = render_direction(speech48[1][SR // 2 : SR], surrey48, -30.0)
    for beta in (1.0, 0.7):
        est = GccPhat(head, beta=beta).locate(y, SR)
        assert est.azimuth_ego_deg == pytest.approx(-30.0, abs=3.0)
    with pytest.raises(InputError, match="beta must be in"):
        GccPhat(head, beta=1.5)
    with pytest.raises(InputError, match="fmin < fmax"):
        GccPhat(head, fmin=5000, fmax=1000)
    with pytest.raises(InputError, match="keeps 0 frequency bins|keeps [0-3] frequency bins"):
        GccPhat(head, fmin=7700, fmax=7710).locate(y, SR)


def test_bad_audio_is_refused_with_a_clear_message(speech48):
    loc = make_localiser("gcc-phat")
    x = speech48[0][:SR // 2]
    with pytest.raises(AudioInputError, match="1 channel"):
        loc.locate(x[None, :], SR)
    with pytest.raises(AudioInputError, match=r"transpose"):
        loc.locate(np.stack([x, x]).T, SR)
    with pytest.raises(AudioInputError, match="silent"):
        loc.locate(np.zeros((2, SR // 2)), SR)
    bad = np.stack([x, x])
    bad[0, 10] = np.nan
    with pytest.raises(AudioInputError, match="NaN"):
        loc.locate(bad, SR)
    with pytest.raises(AudioInputError, match="unsupported sample rate"):
        loc.locate(np.stack([x, x]), 1000)
    with pytest.raises(AudioInputError, match="at least"):
        make_localiser("srp-phat").locate(np.stack([x, x])[:, :600], SR)
    with pytest.raises(InputError, match="pan_deg must be a finite"):
        loc.locate(np.stack([x, x]), SR, pan_deg=float("nan"))


def test_unknown_method_bad_options_and_bad_head_model():
    with pytest.raises(InputError, match=r"unknown localisation method 'nope'; expected one of"):
        make_localiser("nope")
    with pytest.raises(InputError, match="bad options for localisation method 'gcc-phat'"):
        make_localiser("gcc-phat", nfft=512)
    with pytest.raises(InputError, match="head_model must be a HeadModel"):
        make_localiser("srp-phat", head_model="measured")
    with pytest.raises(InputError, match="nfft must be a power of two"):
        make_localiser("music", nfft=500)

def test_lazy_prefix_hook_names_the_missing_registration(monkeypatch):
    # "model:" is resolved by importing speakerloc.localiser (torch); the mechanism is checked on
    # a prefix whose module does not exist, without importing torch here.
    monkeypatch.setitem(doa._lazy_prefix_modules, "nomod:", "speakerloc._no_such_module")
    with pytest.raises(InputError, match="no localiser is registered for 'nomod:' yet"):
        make_localiser("nomod:/tmp/x.pt")
    assert "model:" in doa.available_methods()


def test_register_method_name_and_prefix(speech48, surrey48):
    class Fixed(Localiser):
        name = "fixed-test"

        def _locate(self, y, sr, pan_deg):
            return Estimate(12.5, 1.0, pan_deg=pan_deg)

    seen = {}

    def factory(rest, *, head_model, sr, **options):
        seen["rest"] = rest
        return Fixed(head_model=head_model, sr=sr)

    register_method("fixed-test", Fixed)
    register_method("testprefix:", factory)
    try:
        y = render_direction(speech48[0][: SR // 4], surrey48, 0.0)
        assert make_localiser("fixed-test").locate(y, SR).azimuth_ego_deg == 12.5
        assert make_localiser("testprefix:some/path.pt").locate(y, SR).azimuth_ego_deg == 12.5
        assert seen["rest"] == "some/path.pt"
        assert "testprefix:" in doa.available_methods()
        with pytest.raises(InputError, match="names no target"):
            make_localiser("testprefix:")
        with pytest.raises(InputError, match="must be callable"):
            register_method("x", 3)
    finally:
        methods.pop("fixed-test", None)
        doa._prefix_factories.pop("testprefix:", None)


def test_bayes_wraps_the_attention_map(surrey48, speech48, noise48):
    head = MeasuredHead.from_hrir(surrey48)
    loc = make_localiser("bayes", head_model=head)
    x = speech48[3][SR : SR + SR // 2]
    errs = []
    for az in (-60.0, -20.0, 20.0, 60.0):
        y = render_direction(x, surrey48, az)
        y = mix_at_snr(y, diffuse_noise(noise48, surrey48, y.shape[1], rng=2), 10.0)
        est = loc.locate(y, SR, pan_deg=-20.0)
        assert -90.0 <= est.azimuth_ego_deg <= 90.0 and est.confidence is None
        assert est.azimuth_world_deg == pytest.approx(est.azimuth_ego_deg - 20.0)
        errs.append(abs(est.azimuth_ego_deg - az))
    assert np.mean(errs) < 5.0, errs
    with pytest.raises(InputError, match="bad options for the 'bayes' localiser"):
        make_localiser("bayes", head_model=head, n_beams=3).locate(y, SR)
