"""Binaural rendering: physical checks on rendered audio of real speech.

Interaural delays are measured with GCC-PHAT on the rendered ears and compared with the head's own
model (free-field pair vs FreeFieldHead, measured sets vs MeasuredHead); localisation, head turns,
chunking, crossfades and the noise level are measured on the output, never assumed.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from speakerloc.audio.attention import estimate_azimuth
from speakerloc.audio.doa import GccPhat, gcc_phat
from speakerloc.data import data_path
from speakerloc.errors import HeadModelError, InputError
from speakerloc.world.acoustics import HOP, SceneAudio, make_renderer
from speakerloc.world.head import HeadKinematics
from speakerloc.world.scene import Person, Room, Scene
from speakerloc.world.voices import load_noise, load_voice

SR = 48_000
NH898 = str(data_path("hrtf", "hrtf_c_nh898.sofa"))
SURREY = str(data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"))
VOICE = "sisec2011_dev1_male4_src_1.wav"  # 10 s of continuous real speech


def one_source(az, *, el=0.0, dist=1.5, rt60=0.0, snr=None, room=(6.0, 5.0, 3.0), duration=3.0,
               voice=VOICE, mode="continuous"):
    v = load_voice(data_path("speech", voice))
    people = (Person("v", az, el, dist, v, False, mode),)
    noise, offs = (), ()
    if snr is not None:
        from speakerloc.data import noise_files

        noise = tuple(load_noise(p) for p in noise_files())
        rng = np.random.default_rng(5)
        offs = tuple((int(r), int(rng.integers(0, noise[r].size))) for r in rng.integers(0, len(noise), 8))
    head = (0.4 * room[0], 0.5 * room[1], 1.2)
    return Scene(Room(room, rt60), head, people, (), duration, 0, SR, snr, noise, offs)


def still(pan=0.0, tilt=0.0):
    return lambda t: np.tile([pan, tilt], (np.size(t), 1))


def measured_itd(y):
    lags, cc = gcc_phat(y, SR, max_lag_s=1.2e-3, upsample=16)
    return float(lags[np.argmax(cc)])


@pytest.mark.parametrize("head", ["icub", NH898, SURREY])
@pytest.mark.parametrize("az", [60.0, -35.0])
def test_itd_of_rendered_source_matches_head_model(head, az):
    sc = one_source(az)
    r = make_renderer(sc, head)
    y = SceneAudio(sc, r).render(int(0.5 * SR), int(2.5 * SR), still())
    itd = measured_itd(y)
    # the nearer ear leads: positive ITD (t_right - t_left) on the left
    assert np.sign(itd) == np.sign(az)
    env = np.abs(signal.hilbert(y, axis=-1)).mean(axis=-1)
    if az > 0:
        assert env[0] > env[1] or head == "icub"  # a real head shadows the far ear
    expected = float(r.head_model().itd(az))
    assert abs(itd - expected) < 25e-6, (itd, expected)


def test_free_field_itd_equals_geometry():
    # two omni mics 0.145 m apart: itd = d sin(az) / c, within a fraction of a sample
    sc = one_source(30.0, dist=2.0)
    y = SceneAudio(sc, make_renderer(sc, "icub")).render(SR // 2, 2 * SR, still())
    assert measured_itd(y) == pytest.approx(0.145 * np.sin(np.deg2rad(30.0)) / 343.0, abs=6e-6)


@pytest.mark.parametrize("rt60, room", [(0.0, (6.0, 5.0, 3.0)), (0.3, (5.0, 4.0, 2.8))])
@pytest.mark.parametrize("az", [-60.0, -25.0, 0.0, 40.0, 70.0])
def test_gcc_phat_localises_static_talker_within_5_deg(rt60, room, az):
    sc = one_source(az, rt60=rt60, snr=20.0, room=room, dist=1.3)
    r = make_renderer(sc, "icub")
    y = SceneAudio(sc, r).render(0, 2 * SR, still())
    est = GccPhat(r.head_model()).locate(y, SR)
    assert abs(est.azimuth_ego_deg - az) < 5.0


def test_attention_localises_static_talker_within_5_deg():
    errs = []
    for az in (-50.0, -20.0, 10.0, 45.0):
        sc = one_source(az, rt60=0.3, snr=20.0, room=(5.0, 4.0, 2.8), dist=1.3)
        r = make_renderer(sc, "icub")
        y = SceneAudio(sc, r).render(0, 2 * SR, still())
        errs.append(abs(estimate_azimuth(y, SR, head_model=r.head_model()) - az))
    assert max(errs) < 5.0, errs


@pytest.mark.parametrize("head", ["icub", NH898])
def test_turning_the_head_moves_ego_azimuth_by_minus_pan(head):
    sc = one_source(20.0, dist=1.5)
    r = make_renderer(sc, head)
    au = SceneAudio(sc, r)
    loc = GccPhat(r.head_model())
    for pan in (-30.0, 0.0, 30.0):
        y = au.render(SR // 2, 2 * SR, still(pan))
        est = loc.locate(y, SR, pan_deg=pan)
        assert est.azimuth_ego_deg == pytest.approx(20.0 - pan, abs=4.0)
        assert est.azimuth_world_deg == pytest.approx(20.0, abs=4.0)


def test_chunked_output_equals_one_long_render_for_a_still_head():
    sc = one_source(-30.0, rt60=0.3, snr=15.0, room=(4.0, 3.5, 2.6), dist=1.0)
    r = make_renderer(sc, "icub")
    n = int(2.0 * SR)
    long = SceneAudio(sc, r).render(0, n, still(10.0))
    au = SceneAudio(sc, r)
    rng = np.random.default_rng(1)
    cuts = np.unique(np.r_[0, np.sort(rng.integers(1, n, 9)), n])
    chunked = np.concatenate([au.render(a, b, still(10.0)) for a, b in zip(cuts[:-1], cuts[1:], strict=True)], axis=1)
    assert chunked.shape == long.shape
    assert np.max(np.abs(chunked - long)) < 1e-9 * np.max(np.abs(long))


def test_moving_head_is_chunk_independent():
    sc = one_source(40.0, duration=3.0)
    r = make_renderer(sc, NH898)
    kin = HeadKinematics()
    kin.command(40.0, 10.0, t=0.3)
    a = SceneAudio(sc, r).render(0, 2 * SR, kin.pose_at)
    au = SceneAudio(sc, r)
    b = np.concatenate([au.render(k * 12_345, min((k + 1) * 12_345, 2 * SR), kin.pose_at)
                        for k in range(-(-2 * SR // 12_345))], axis=1)
    assert np.max(np.abs(a - b)) < 1e-9


def _boundary_hf_ratio(y, keys):
    """Median high-frequency peak at hops where the response changes / at hops where it does not."""
    sos = signal.butter(8, 10_000, "highpass", fs=SR, output="sos")
    e = np.abs(signal.sosfiltfilt(sos, y, axis=-1)).max(axis=0)
    at = [e[j * HOP - 3 : j * HOP + 3].max() for j in range(1, len(keys)) if keys[j] != keys[j - 1]]
    other = [e[j * HOP - 3 : j * HOP + 3].max() for j in range(1, len(keys)) if keys[j] == keys[j - 1]]
    return float(np.median(at) / np.median(other)), len(at)


@pytest.mark.parametrize("head", ["icub", NH898])
def test_head_motion_does_not_click(head):
    # a 16 kHz recording has no energy above 8 kHz: a click shows up as a >10 kHz spike exactly
    # where the response switches. Compare with switching the response without crossfade.
    sc = one_source(40.0, duration=3.0)
    r = make_renderer(sc, head)
    kin = HeadKinematics()
    kin.command(40.0, 0.0, t=0.2)  # 30 deg/s for 1.33 s
    n = int(2.0 * SR)
    y = SceneAudio(sc, r).render(0, n, kin.pose_at)
    keys = r.keys(0, kin.pose_at(np.arange(n // HOP) * HOP / SR))
    hard = np.zeros_like(y)
    for j, k in enumerate(keys):
        h = r.ir(0, k)
        x = sc.dry(0, j * HOP - h.shape[-1] + 1, (j + 1) * HOP)
        hard[:, j * HOP : (j + 1) * HOP] = signal.fftconvolve(x[None], h, mode="valid", axes=-1)
    ratio, n_changes = _boundary_hf_ratio(y, keys)
    ratio_hard, _ = _boundary_hf_ratio(hard, keys)
    assert n_changes >= 5
    assert ratio_hard > 50.0  # the detector sees clicks when there are some
    assert ratio < 10.0


def test_noise_is_mixed_at_the_scene_snr():
    sc = one_source(25.0, rt60=0.2, snr=10.0, room=(5.0, 4.0, 2.8), duration=10.0)
    au = SceneAudio(sc, make_renderer(sc, "icub"))
    n0, n1 = SR // 2, int(9.5 * SR)
    speech = au.render(n0, n1, still(), noise=False)
    noisy = au.render(n0, n1, still())
    noise = noisy - speech
    snr = 10 * np.log10(np.mean(speech**2) / np.mean(noise**2))
    assert snr == pytest.approx(10.0, abs=1.5)
    # the field is diffuse: the ears' coherence follows sinc(kd) of the 0.145 m pair
    f, msc = signal.coherence(noise[0], noise[1], fs=SR, nperseg=4096)
    for f0 in (300.0, 800.0, 1500.0, 3000.0, 6000.0):
        k = np.argmin(np.abs(f - f0))
        expected = np.sinc(2 * f0 * 0.145 / 343.0) ** 2
        assert msc[k] == pytest.approx(expected, abs=0.12), (f0, msc[k], expected)
    # and a talker is still found in it (a few point-source "diffuse" directions would win)
    est = GccPhat(make_renderer(sc, "icub").head_model()).locate(noisy, SR)
    assert est.azimuth_ego_deg == pytest.approx(25.0, abs=5.0)


def test_diffuse_noise_of_a_measured_head_has_its_coherence():
    sc = one_source(25.0, snr=10.0, duration=6.0)
    r = make_renderer(sc, NH898)
    au = SceneAudio(sc, r)
    noise = au.render(0, 5 * SR, still()) - au.render(0, 5 * SR, still(), noise=False)
    f, msc = signal.coherence(noise[0], noise[1], fs=SR, nperseg=4096)
    freqs = np.fft.rfftfreq(4096, 1 / SR)
    pl, pr, c = r.diffuse_spectra(freqs)
    model = np.abs(c) ** 2 / (pl * pr)
    band = (f > 200) & (f < 7000)
    assert np.median(np.abs(msc[band] - model[band])) < 0.08
    # the head shadows: above 3 kHz the ears' diffuse noise is nearly independent
    assert msc[(f > 3000) & (f < 7000)].mean() < 0.2


def test_room_adds_reflections_to_the_measured_head():
    dry = one_source(30.0, rt60=0.0)
    wet = one_source(30.0, rt60=0.3, room=(5.0, 4.0, 2.8))
    h0 = make_renderer(dry, NH898).ir_at(0)
    h1 = make_renderer(wet, NH898).ir_at(0)
    assert type(make_renderer(wet, NH898)).__name__ == "HybridRenderer"

    def late_ratio(h):
        onset = np.argmax(np.abs(h).max(axis=0) > 0.1 * np.abs(h).max())
        cut = onset + int(0.005 * SR)
        return np.sum(h[:, cut:] ** 2) / np.sum(h[:, :cut] ** 2)

    assert late_ratio(h0) < 0.01
    assert late_ratio(h1) > 0.2
    # the direct path keeps the measured head's interaural delay
    onset = np.argmax(np.abs(h1).max(axis=0) > 0.1 * np.abs(h1).max())
    direct = h1[:, : onset + 200]
    from speakerloc.audio.hrir import interaural_delays

    itd = interaural_delays(direct[None], SR)[0]
    assert itd == pytest.approx(float(make_renderer(wet, NH898).head_model().itd(30.0)), abs=25e-6)


def test_bad_heads_and_rooms_are_refused():
    sc = one_source(0.0)
    with pytest.raises(HeadModelError, match="unknown head"):
        make_renderer(sc, "kemar")
    with pytest.raises(HeadModelError, match="needs a SOFA set"):
        make_renderer(sc, "sofa")
    with pytest.raises(HeadModelError, match="does not exist"):
        make_renderer(sc, "/nonexistent/head.sofa")
    with pytest.raises(InputError, match="yaw_step_deg"):
        make_renderer(sc, "icub", yaw_step_deg=0.0)
    impossible = one_source(0.0, rt60=1.9, room=(2.0, 2.0, 2.0), dist=0.5)
    with pytest.raises(InputError, match="RT60"):
        make_renderer(impossible, "icub").ir_at(0)
    with pytest.raises(InputError, match="reversed"):
        SceneAudio(sc, make_renderer(sc, "icub")).render(10, 5, still())
