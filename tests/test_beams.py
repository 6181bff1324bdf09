"""ITD beam bank: exact FFT beam power, beam count from the head model, sign, streaming."""

import numpy as np
import pytest

from speakerloc.audio.beams import BeamBank, beam_power, lanczos_matrix
from speakerloc.audio.gammatone import GammatoneFilterbank
from speakerloc.audio.headmodel import FreeFieldHead, MeasuredHead
from speakerloc.audio.render import render_direction
from speakerloc.errors import AudioInputError, InputError

SR = 48_000


@pytest.fixture(scope="module")
def bands_left60(kemar48, speech48):
    """Gammatone outputs of real speech rendered with KEMAR at +60° (left): (2, 16, 0.5 s)."""
    y = render_direction(speech48[2][48_000:72_000], kemar48, 60.0)
    return GammatoneFilterbank(SR, n_bands=16).process(y)[0]


def test_beam_power_equals_the_delay_and_sum_definition(bands_left60):
    left, right = bands_left60[0, :, 100:1100], bands_left60[1, :, 100 - 21 : 1100 + 21]
    p = beam_power(left, right, 21)
    ref = np.array([[np.mean((left[b] + right[b, 21 + k : 21 + k + 1000]) ** 2) for k in range(-21, 22)]
                    for b in range(left.shape[0])])
    assert np.max(np.abs(p - ref)) <= 1e-12 * ref.max()


def test_number_of_beams_follows_the_head_model(kemar48):
    assert BeamBank(SR).n_beams == 43  # iCub free-field pair: K = ceil(0.145 / 343 * 48000) = 21
    assert BeamBank(SR, head_model=FreeFieldHead()).azimuth_deg[[0, -1]].tolist() == pytest.approx([-90, 90], abs=1e-6)
    measured = BeamBank(SR, head_model=MeasuredHead.from_hrir(kemar48))
    assert measured.n_beams == 2 * int(np.ceil(MeasuredHead.from_hrir(kemar48).max_itd * SR)) + 1
    assert measured.n_beams > 43
    assert np.all(np.diff(measured.azimuth_deg) >= 0)


def test_left_source_peaks_at_a_positive_lag_and_azimuth(bands_left60, kemar48):
    head = MeasuredHead.from_hrir(kemar48)
    bb = BeamBank(SR, head_model=head)
    power = bb.batch_power(bands_left60, 4080)  # (frames, bands, 2L+1)
    sal = bb.salience(power).sum(axis=(0, 1))
    lag = bb.lags[np.argmax(sal)]
    assert lag > 0, "ITD = t_right - t_left must be positive for a source on the left"
    grid = bb.on_grid(power)
    est = bb.grid_deg_values[np.argmax(np.log(grid + 1e-30).sum(axis=(0, 1)))]
    assert abs(est - 60.0) <= 5.0


def test_streaming_equals_batch(bands_left60):
    bb = BeamBank(SR)
    batch = bb.batch_power(bands_left60, 2000)
    bb.reset()
    stream = np.stack([bb.frame_power(bands_left60[..., i : i + 2000]) for i in range(0, 24_000 - 1999, 2000)])
    assert stream.shape == batch.shape
    assert np.max(np.abs(stream - batch)) <= 1e-12 * np.abs(batch).max()


def test_lanczos_interpolation_reproduces_a_sampled_sinusoid():
    k = np.arange(41)
    pos = np.linspace(5, 35, 301)
    w = lanczos_matrix(pos, 41)
    f = 0.12  # cycles per sample, about 5.8 kHz at 48 kHz
    approx = np.cos(2 * np.pi * f * k) @ w
    assert np.max(np.abs(approx - np.cos(2 * np.pi * f * pos))) < 0.05


def test_bad_inputs(bands_left60):
    bb = BeamBank(SR)
    with pytest.raises(AudioInputError, match="shorter than the beam history"):
        bb.frame_power(bands_left60[..., :20])
    with pytest.raises(AudioInputError, match=r"\(2 ears, bands, samples\)"):
        bb.frame_power(bands_left60[0])
    with pytest.raises(AudioInputError, match="whole number"):
        bb.process(bands_left60[..., :1001], 500)
    with pytest.raises(InputError, match="right_ext must have shape"):
        beam_power(np.zeros((2, 100)), np.zeros((2, 100)), 5)
    with pytest.raises(InputError, match="HeadModel"):
        BeamBank(SR, head_model="free-field")
    with pytest.raises(InputError, match="grid_deg must divide 180"):
        BeamBank(SR, grid_deg=7)


@pytest.mark.parametrize("head", ["free", "kemar"])
def test_streamed_frames_equal_the_definition_and_the_dense_lanczos_product(bands_left60, kemar48, head):
    """The compiled kernels (direct cross-correlation in lag blocks, the sparse Lanczos taps) give
    the delay-and-sum definition to 1e-9 of the frame's largest power, frame after frame of a
    stream, for a head whose lag count is not a multiple of the lag block."""
    bb = BeamBank(SR, head_model=FreeFieldHead() if head == "free" else MeasuredHead.from_hrir(kemar48))
    n, L = 4000, bb.history_length // 2
    power = bb.batch_power(bands_left60, n)  # (frames, bands, 2L+1)
    padded = np.concatenate([np.zeros((2, bands_left60.shape[1], 2 * L)), bands_left60], axis=-1)
    for f in range(power.shape[0]):
        # The frame analysed is delayed by L samples (see the module's docstring).
        left = padded[0, :, L + f * n : L + (f + 1) * n]
        ref = np.stack([np.mean((left + padded[1, :, L + f * n + k : L + (f + 1) * n + k]) ** 2, axis=-1)
                        for k in range(-L, L + 1)], axis=-1)
        assert np.max(np.abs(power[f] - ref)) <= 1e-9 * ref.max()
    dense = np.maximum(power @ bb._interp, 0.0)
    assert np.max(np.abs(bb.on_grid(power) - dense)) <= 1e-9 * dense.max()


@pytest.mark.parametrize("head", ["free", "kemar"])
def test_time_major_frames_equal_the_band_major_ones_at_the_lags_the_grid_reads(bands_left60, kemar48, head):
    """The attention's time-major kernel (bands as SIMD lanes, 6 x 6 lag-time tiles, history kept
    in its buffer) gives the band-major stream's beam power to 1e-12 at every lag the Lanczos grid
    reads, 0 at the others, and the same in-band energy, frame after frame; on_grid agrees."""
    from speakerloc.audio.gammatone import LANES

    bb = BeamBank(SR, head_model=FreeFieldHead() if head == "free" else MeasuredHead.from_hrir(kemar48))
    n, nbands = 4000, bands_left60.shape[1]
    ref = bb.batch_power(bands_left60, n)
    k_lo, k_hi = bb._lag_range
    used = np.flatnonzero(np.any(bb._interp != 0, axis=1))
    assert k_lo <= used[0] and used[-1] < k_hi
    ref_energy = []
    bb2 = BeamBank(SR, head_model=bb.head_model)
    for f in range(ref.shape[0]):
        bb2.process(bands_left60[..., f * n : (f + 1) * n], n)
        ref_energy.append(bb2.last_energy[0])
    h = bb.history_length
    for f in range(ref.shape[0]):
        ext = bb._rows_buffer(0, n)
        assert ext.shape == (2, h + n, LANES)
        ext[:, h:, :nbands] = bands_left60[..., f * n : (f + 1) * n].transpose(0, 2, 1)
        p, e = bb._rows_frame(ext, nbands)
        scale = np.abs(ref[f]).max()
        assert np.max(np.abs(p[:, k_lo:k_hi] - ref[f][:, k_lo:k_hi])) <= 1e-12 * scale
        assert not p[:, :k_lo].any() and not p[:, k_hi:].any()
        assert e == pytest.approx(ref_energy[f], rel=1e-12)
        assert np.max(np.abs(bb.on_grid(p) - bb.on_grid(ref[f]))) <= 1e-12 * scale
