import numpy as np
import pytest

from speakerloc.audio.hrir import interaural_delays, load_sofa
from speakerloc.audio.render import diffuse_noise, mix_at_snr, render_direction
from speakerloc.data import data_path
from speakerloc.errors import AudioInputError, HeadModelError, SofaConventionWarning


def test_surrey_clockwise_labels_are_corrected_with_a_warning():
    with pytest.warns(SofaConventionWarning, match="clockwise"):  # a category callers can filter by
        hr = load_sofa(data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"))
    assert hr.sign_corrected
    left = hr.nearest(90, 0)
    assert hr.azimuth_deg[left] == pytest.approx(90)
    # after correction, +90° (left) really reaches the left ear first
    assert interaural_delays(hr.ir[[left]], hr.sr)[0] > 600e-6


@pytest.mark.parametrize("fixture", ["kemar48", "nh898"])
def test_hrtf_sets_are_already_counter_clockwise(request, fixture):
    hr = request.getfixturevalue(fixture)
    assert not hr.sign_corrected
    i = hr.nearest(-90, 0)
    assert interaural_delays(hr.ir[[i]], hr.sr)[0] < -600e-6


def test_load_sofa_errors(tmp_path):
    with pytest.raises(HeadModelError, match="does not exist"):
        load_sofa(tmp_path / "x.sofa")
    bad = tmp_path / "bad.sofa"
    bad.write_bytes(b"not hdf5")
    with pytest.raises(HeadModelError, match="cannot read SOFA"):
        load_sofa(bad)


def test_render_left_source_leads_left_ear(surrey48, speech48):
    y = render_direction(speech48[0][:48_000], surrey48, 60.0)
    itd = interaural_delays(y[None, :, :], 48_000)[0]
    assert 400e-6 < itd < 650e-6
    assert np.mean(y[0] ** 2) > np.mean(y[1] ** 2)  # the near ear is louder


def test_diffuse_noise_is_decorrelated_and_snr_is_exact(surrey48, noise48, speech48):
    n = diffuse_noise(noise48, surrey48, 48_000, rng=1)
    assert abs(np.corrcoef(n)[0, 1]) < 0.5
    s = render_direction(speech48[0][:48_000], surrey48, 0.0)
    mix = mix_at_snr(s, n, 10.0)
    noise_part = mix - s
    assert 10 * np.log10(np.mean(s**2) / np.mean(noise_part**2)) == pytest.approx(10.0, abs=1e-6)
    with pytest.raises(AudioInputError, match="same shape"):
        mix_at_snr(s, n[:, :10], 10)
    with pytest.raises(AudioInputError, match="no noise recordings"):
        diffuse_noise([], surrey48, 10)


def test_diffuse_noise_has_the_heads_diffuse_field_coherence(kemar48, noise48):
    from scipy import signal as sg

    from speakerloc.audio.render import diffuse_field_spectra

    n = diffuse_noise(noise48, kemar48, 8 * 48_000, rng=3)
    f, cxy = sg.coherence(n[0], n[1], fs=48_000, nperseg=1024)
    pl, pr, c = diffuse_field_spectra(kemar48, f)
    model = np.abs(c) ** 2 / (pl * pr)
    band = (f > 100) & (f < 6000)
    # a diffuse field: partly coherent at low frequencies, incoherent above ~1 kHz
    # (independent noise at the two ears would be near 0 everywhere, a point source near 1)
    assert np.mean(cxy[(f > 100) & (f < 300)]) > 0.3
    assert np.mean(cxy[(f > 2000) & (f < 6000)]) < 0.05
    assert np.mean(np.abs(cxy[band] - model[band])) < 0.1
