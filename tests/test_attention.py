"""Bayesian allocentric azimuth map on real speech and measured HRIRs/BRIRs (10 dB diffuse noise)."""

import numpy as np
import pytest

from speakerloc.audio.attention import (
    MAP_AZIMUTH_DEG,
    BayesianAzimuthMap,
    attend,
    estimate_azimuth,
    front_loglik,
)
from speakerloc.audio.headmodel import FreeFieldHead, MeasuredHead, wrap_deg
from speakerloc.audio.render import diffuse_noise, mix_at_snr, render_direction
from speakerloc.errors import AudioInputError, InputError
from speakerloc.report.attention import render_head_track

SR = 48_000
SEG = SR // 2  # 0.5 s


def active_start(x, rng, n=SEG):
    """A random start of an n-sample stretch of x holding at least half the loudest stretch's energy."""
    cs = np.concatenate([[0.0], np.cumsum(x**2)])
    e = cs[n:] - cs[:-n]
    cands = np.flatnonzero(e[::480] > 0.5 * e.max()) * 480
    return int(cands[rng.integers(cands.size)])


def front_trials(hr, speech, noise, rng, n_trials):
    front = hr.horizontal_front()
    for _ in range(n_trials):
        az = float(front.azimuth_deg[rng.integers(len(front))])
        x = speech[rng.integers(len(speech))]
        s0 = active_start(x, rng)
        y = render_direction(x[s0 : s0 + SEG], hr, az)
        yield az, mix_at_snr(y, diffuse_noise(noise, hr, SEG, rng=rng), 10.0)


@pytest.mark.parametrize("fixture", ["kemar48", "nh898", "surrey48"])
def test_front_hemifield_mae_with_measured_head(request, fixture, speech48, noise48):
    hr = request.getfixturevalue(fixture)
    head = MeasuredHead.from_hrir(hr)
    rng = np.random.default_rng(1)
    err_meas, err_ff = [], []
    for az, y in front_trials(hr, speech48, noise48, rng, 20):
        err_meas.append(abs(estimate_azimuth(y, SR, head_model=head) - az))
        err_ff.append(abs(estimate_azimuth(y, SR, head_model=FreeFieldHead()) - az))
    mae, mae_ff = float(np.mean(err_meas)), float(np.mean(err_ff))
    print(f"{fixture}: MAE measured head {mae:.2f} deg (max {max(err_meas):.1f}), free-field {mae_ff:.2f} deg")
    assert mae <= 5.0
    assert mae < mae_ff  # the head model matters: the free field ignores the head's diffraction


def test_back_source_mirrored_when_still_and_resolved_by_turning(kemar48, nh898, speech48, noise48):
    """Source behind (±150°, ±140°): a still head puts it in the front hemifield; after +20° and -20°
    turns (the audio of each frame rendered at ego = world - pan) the map's maximum is behind.

    KEMAR is front/back symmetric: the still head must hit the mirror image within 10° and the
    turned head the truth within 10°. NH898 (a human subject) is not: its ITD at ±150° is not the
    ITD at ±30° (measured: its still-head image of -150° lands at -46° to -70°, of -140° at up to
    -90°), and the front-only measured head model mirrors the front ITDs to the back, so its back
    estimates are biased: there the test asks for the right hemifield (front when still, behind
    and within 20° after turning).
    """
    rng = np.random.default_rng(2)
    pans = np.repeat([0.0, 20.0, -20.0], 6)
    n = BayesianAzimuthMap(SR).frame_length
    still_ok, resolved, errs, cases = [], [], {"kemar": [], "nh898": []}, []
    for trial in range(20):
        name, hr = ("kemar", kemar48) if trial % 2 == 0 else ("nh898", nh898)
        head = MeasuredHead.from_hrir(hr)
        world = [150.0, -150.0, 140.0, -140.0][(trial // 2) % 4]
        x = speech48[trial % len(speech48)]
        s0 = active_start(x, rng, n=pans.size * n)
        y = render_head_track(x[s0:], hr, world, pans, n)
        y = mix_at_snr(y, diffuse_noise(noise48, hr, y.shape[1], rng=rng), 10.0)
        res = attend(y, SR, pan_deg=pans, head_model=head)
        mirror = 180.0 - world if world > 0 else -180.0 - world
        still, final = res.azimuth_world[5], res.azimuth_world[-1]
        err = abs(float(wrap_deg(final - world)))
        errs[name].append(err)
        cases.append((name, world, round(float(still), 1), round(float(final), 1)))
        if name == "kemar":
            still_ok.append(abs(wrap_deg(still - mirror)) <= 10.0)
            resolved.append(err <= 10.0)
        else:
            still_ok.append(abs(still) <= 90.0)
            resolved.append(abs(final) > 90.0 and err <= 20.0)
    print(f"still head in front: {np.mean(still_ok):.0%}; resolved after turning: {np.mean(resolved):.0%}; "
          f"final error KEMAR median {np.median(errs['kemar']):.1f} deg, NH898 median {np.median(errs['nh898']):.1f} deg")
    print("(set, world, still-head estimate, turned estimate):", cases)
    assert np.mean(still_ok) >= 0.9
    assert np.mean(resolved) >= 0.95


def test_streaming_equals_batch(surrey48, speech48, noise48):
    rng = np.random.default_rng(3)
    head = MeasuredHead.from_hrir(surrey48)
    att = BayesianAzimuthMap(SR, head_model=head, window_frames=5)
    n = att.frame_length
    pans = np.linspace(-10, 10, 2 * SR // n)
    x = speech48[3]
    y = render_head_track(x[active_start(x, rng, n=2 * SR) :], surrey48, -35.0, pans, n)  # fixed in the room
    y = mix_at_snr(y, diffuse_noise(noise48, surrey48, y.shape[1], rng=rng), 10.0)
    batch = att.run(y, pans)
    att.reset()
    frames = [att.update(y[:, j * n : (j + 1) * n], pans[j]) for j in range(pans.size)]
    post = np.stack([f.posterior for f in frames])
    assert np.max(np.abs(post - batch.posterior)) <= 1e-12
    assert np.allclose([f.azimuth_world for f in frames], batch.azimuth_world, atol=1e-9)
    assert [f.active for f in frames] == batch.active.tolist()
    assert batch.posterior.shape == (pans.size, 360) and np.allclose(batch.posterior.sum(1), 1)
    # A source fixed at -35° (right) in the room while the head turns: the map holds it there.
    assert np.median(np.abs(batch.azimuth_world[3:] - (-35.0))) <= 5.0
    assert np.allclose(batch.azimuth_world, wrap_deg(batch.azimuth_ego + pans))


def test_speech_activity_and_onset(kemar48, speech48, noise48):
    rng = np.random.default_rng(4)
    x = speech48[2]
    s0 = active_start(x, rng, n=SR)
    speech = render_direction(x[s0 : s0 + SR], kemar48, 20.0)
    noise = diffuse_noise(noise48, kemar48, 2 * SR, rng=rng)
    gain = np.sqrt(np.mean(speech**2) / (np.mean(noise**2) * 10 ** (10 / 10)))
    y = noise * gain
    y[:, SR:] += speech  # 1 s of noise alone, then 1 s of speech at 10 dB
    res = attend(y, SR, head_model=MeasuredHead.from_hrir(kemar48))
    noise_only = res.t < 1.0 - 0.05
    speech_part = res.t > 1.0 + 0.05
    print(f"active: noise-only {res.active[noise_only].mean():.0%}, speech {res.active[speech_part].mean():.0%}")
    assert res.active[noise_only].mean() <= 0.15
    assert res.active[speech_part].mean() >= 0.35  # measured 45 %: speech has pauses
    first_onset = res.t[res.onset & (res.t > 0.9)]
    assert first_onset.size and first_onset[0] <= 1.3


def test_silence_gives_a_flat_map_not_nan():
    res = attend(np.zeros((2, SR)), SR)
    assert np.all(np.isfinite(res.posterior))
    assert np.allclose(res.posterior, 1 / 360)
    assert not res.active.any()


def test_front_loglik_grid():
    grid, ll = front_loglik(np.random.default_rng(0).standard_normal((2, 4096)) * 0.1, SR)
    assert grid[0] == -90 and grid[-1] == 90 and ll.shape == grid.shape
    assert MAP_AZIMUTH_DEG.size == 360


def test_bad_inputs():
    y = np.zeros((2, SR))
    with pytest.raises(AudioInputError, match="NaN"):
        attend(np.full((2, SR), np.nan), SR)
    with pytest.raises(AudioInputError, match="1 channel"):
        attend(np.zeros((1, SR)), SR)
    with pytest.raises(AudioInputError, match="transpose"):
        attend(np.zeros((SR, 2)), SR)
    with pytest.raises(AudioInputError, match="integer dtype"):
        attend(np.zeros((2, SR), dtype=np.int16), SR)
    with pytest.raises(AudioInputError, match="unsupported sample rate"):
        attend(y, 4000)
    with pytest.raises(AudioInputError, match="too low for fmax"):
        attend(y, 8000)
    with pytest.raises(InputError, match="too short"):
        attend(y, SR, frame_ms=2)
    with pytest.raises(AudioInputError, match="shorter than one frame"):
        attend(np.zeros((2, 1000)), SR)
    with pytest.raises(InputError, match="one value per frame"):
        attend(y, SR, pan_deg=np.zeros(3))
    with pytest.raises(InputError, match="NaN or inf"):
        attend(y, SR, pan_deg=np.full(y.shape[1] // 4080, np.nan))
    with pytest.raises(InputError, match="window_frames"):
        attend(y, SR, window_frames=0)
    with pytest.raises(InputError, match="sharpness"):
        attend(y, SR, sharpness=-1)
    att = BayesianAzimuthMap(SR)
    with pytest.raises(AudioInputError, match="expected exactly 4080"):
        att.update(np.zeros((2, 4000)))
    with pytest.raises(InputError, match="pan_deg must be finite"):
        att.update(np.zeros((2, 4080)), float("inf"))
    with pytest.raises(AudioInputError, match="at least"):
        estimate_azimuth(np.zeros((2, 10)), SR)


@pytest.mark.parametrize(
    ("n_bands", "head", "window_frames", "sharpness", "sr"),
    [(64, "free", 12, 1.0, SR), (128, "kemar", 5, 1.5, SR), (7, "free", 1, 1.0, SR), (32, "free", 12, 1.0, 16_000)],
)
def test_compiled_attention_equals_the_numpy_reference(kemar48, speech48, noise48, n_bands, head,
                                                       window_frames, sharpness, sr):
    """The compiled path (gammatone recursion, direct cross-correlation, fused map step with its
    own exp/log and the sliding window in blocks) gives the plain numpy/scipy definition
    (``tests/attention_reference.py``) to 1e-9, on real speech with a turning head, frame after
    frame past several windows."""
    from attention_reference import reference_attend

    rng = np.random.default_rng(7)
    hm = FreeFieldHead() if head == "free" else MeasuredHead.from_hrir(kemar48)
    att = BayesianAzimuthMap(sr, head_model=hm, n_bands=n_bands, window_frames=window_frames,
                             sharpness=sharpness)
    n48 = att.frame_length * (SR // sr)  # the frame at 48 kHz (the loop decimates 48 -> 16 kHz)
    n_frames = 20
    x = speech48[1]
    pans = np.linspace(-25.0, 40.0, n_frames)
    y = render_head_track(x[active_start(x, rng, n=n_frames * n48) :], kemar48, 30.0, pans, n48)
    y = mix_at_snr(y, diffuse_noise(noise48, kemar48, y.shape[1], rng=rng), 10.0)
    if sr != SR:
        from scipy.signal import resample_poly

        y = resample_poly(y, 1, SR // sr, axis=1)
    ref = reference_attend(y, att, pans)
    res = att.run(y, pans)
    assert np.max(np.abs(res.posterior - ref["posterior"])) <= 1e-9 * ref["posterior"].max()
    assert np.max(np.abs(res.loglik_front - ref["loglik_front"])) <= 1e-9 * np.abs(ref["loglik_front"]).max()
    assert np.max(np.abs(res.energy_db - ref["energy_db"])) <= 1e-9
    assert np.max(np.abs(wrap_deg(res.azimuth_world - ref["azimuth_world"]))) <= 1e-6
    assert res.active.tolist() == ref["active"].tolist()
