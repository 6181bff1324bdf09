"""Gammatone filterbank: ERB formulas, filter shapes measured on the impulse response, streaming."""

import numpy as np
import pytest

from speakerloc.audio.gammatone import (
    GammatoneFilterbank,
    erb,
    erb_rate_to_hz,
    erb_space,
    gammatone,
    hz_to_erb_rate,
)
from speakerloc.errors import AudioInputError, InputError

SR = 48_000


def test_erb_formulas():
    f = np.array([100.0, 380.0, 1000.0, 7800.0])
    assert np.allclose(erb(f), 24.7 * (4.37e-3 * f + 1))
    assert np.allclose(hz_to_erb_rate(f), 21.4 * np.log10(4.37e-3 * f + 1))
    assert np.allclose(erb_rate_to_hz(hz_to_erb_rate(f)), f, rtol=1e-12)


def test_erb_space_is_uniform_on_the_erb_rate_scale():
    cf = erb_space(380, 7800, 64)
    assert cf.shape == (64,)
    assert cf[0] == pytest.approx(380) and cf[-1] == pytest.approx(7800)
    d = np.diff(hz_to_erb_rate(cf))
    assert np.ptp(d) < 1e-9 * d.mean()


def test_filters_have_gammatone_shape_and_erb_bandwidth():
    fb = GammatoneFilterbank(SR, n_bands=16)
    x = np.zeros((1, SR))
    x[0, 0] = 1.0
    h = fb.process(x)[0][0]  # (bands, samples)
    t = np.arange(SR) / SR
    H = np.abs(np.fft.rfft(h, axis=-1)) ** 2
    f = np.fft.rfftfreq(SR, 1 / SR)
    for b, (fc, bw) in enumerate(zip(fb.centre_hz, fb.bandwidth_hz, strict=True)):
        g = t**3 * np.exp(-2 * np.pi * bw * t) * np.cos(2 * np.pi * fc * t)
        corr = g @ h[b] / np.linalg.norm(g) / np.linalg.norm(h[b])
        assert corr > 0.99, (fc, corr)
        measured_erb = H[b].sum() * (f[1] - f[0]) / H[b].max()
        assert measured_erb == pytest.approx(erb(fc), rel=0.02)
        assert abs(f[np.argmax(H[b])] - fc) <= 0.01 * fc + 1
        assert np.sqrt(H[b].max()) == pytest.approx(1.0, rel=0.02)  # unit gain at fc


def test_streaming_equals_batch_on_real_speech(speech48, rng):
    y = np.stack([speech48[0][:24_000], speech48[1][:24_000]])
    fb = GammatoneFilterbank(SR)
    whole, _ = fb.process(y)
    cuts = np.sort(rng.choice(np.arange(1, y.shape[1]), size=7, replace=False))
    parts, state = [], None
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, y.shape[1]], strict=True):
        out, state = fb.process(y[:, a:b], state)
        parts.append(out)
    streamed = np.concatenate(parts, axis=-1)
    assert np.max(np.abs(streamed - whole)) <= 1e-12 * np.max(np.abs(whole))
    fb.reset()
    streamed2 = np.concatenate([fb.stream(y[:, i : i + 4080]) for i in range(0, y.shape[1], 4080)], axis=-1)
    assert np.max(np.abs(streamed2 - whole)) <= 1e-12 * np.max(np.abs(whole))
    assert np.allclose(gammatone(y, SR), whole)


@pytest.mark.parametrize("n_bands", [64, 7])
def test_compiled_recursion_equals_sosfilt_on_real_speech(speech48, n_bands):
    """The compiled cascade (direct form II, bands in SIMD lanes, 4 samples per pass) gives
    scipy's sosfilt of the bank's own sections to 1e-9 of each band's peak, in one call and in
    frames of odd lengths, through the attention's band groups and a strided output."""
    from scipy.signal import sosfilt

    y = np.stack([speech48[0][:12_000], speech48[2][:12_000]])
    fb = GammatoneFilterbank(SR, n_bands=n_bands)
    ref = np.stack([np.stack([sosfilt(fb.sos[b], y[c]) for b in range(n_bands)]) for c in range(2)])
    peak = np.max(np.abs(ref), axis=-1, keepdims=True)
    whole, _ = fb.process(y)
    assert np.max(np.abs(whole - ref) / peak) <= 1e-9
    state, parts = fb.initial_state(2), []
    for a, b in zip([0, 4083, 4086, 8001], [4083, 4086, 8001, 12_000], strict=True):
        lo_hi = [(0, 3), (3, n_bands)]
        out = np.empty((2, n_bands, b - a))
        for lo, hi in lo_hi:
            fb._filter(np.ascontiguousarray(y[:, a:b]), state, lo, hi, out=out[:, lo:hi])
        parts.append(out)
    assert np.max(np.abs(np.concatenate(parts, axis=-1) - ref) / peak) <= 1e-9
    strided = np.empty((2, n_bands, 2 * 1000))[:, :, ::2]
    fb._filter(np.ascontiguousarray(y[:, :1000]), fb.initial_state(2), 0, n_bands, out=strided)
    assert np.max(np.abs(strided - ref[..., :1000]) / peak) <= 1e-9


def test_bad_inputs():
    fb = GammatoneFilterbank(SR, n_bands=4)
    with pytest.raises(AudioInputError, match="NaN"):
        fb.process(np.full((2, 100), np.nan))
    with pytest.raises(AudioInputError, match="integer dtype"):
        fb.process(np.zeros((2, 100), dtype=np.int16))
    with pytest.raises(AudioInputError, match="too low for fmax"):
        GammatoneFilterbank(8000)
    with pytest.raises(AudioInputError, match="unsupported sample rate"):
        GammatoneFilterbank(1000, fmax=400)
    with pytest.raises(InputError, match="positive integer"):
        GammatoneFilterbank(SR, n_bands=0)
    with pytest.raises(InputError, match="fmin < fmax"):
        erb_space(5000, 400, 8)
    with pytest.raises(InputError, match="filter state has shape"):
        fb.process(np.zeros((2, 100)), np.zeros((4, 4, 1, 2)))
    fb.stream(np.zeros((2, 100)))
    with pytest.raises(AudioInputError, match="call reset"):
        fb.stream(np.zeros((1, 100)))
