"""Several sources in the map: peaks of the mixture map on real speech through measured heads."""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.audio.attention import MAP_AZIMUTH_DEG
from speakerloc.audio.headmodel import MeasuredHead
from speakerloc.audio.multisource import calibrate_threshold, find_sources, localise_sources
from speakerloc.audio.render import diffuse_noise, mix_at_snr, render_direction
from speakerloc.errors import InputError
from speakerloc.evaluation import active_segment_starts


def _mixture(hr, speech, noise, azimuths, *, seed=0, seconds=0.5, snr_db=10.0):
    rng = np.random.default_rng(seed)
    n = int(seconds * hr.sr)
    y = np.zeros((2, n))
    for k, az in enumerate(azimuths):
        x = speech[k % len(speech)]
        starts = active_segment_starts(x, hr.sr, seconds)
        s = int(starts[rng.integers(starts.size)])
        part = render_direction(x[s : s + n], hr, az)
        y += part / np.sqrt(np.mean(part**2))
    return 0.1 * mix_at_snr(y, diffuse_noise(noise, hr, n, rng=rng), snr_db)


@pytest.mark.parametrize("azimuths", [(35.0, -25.0), (-60.0, 10.0)])
def test_two_real_talkers_through_kemar_give_two_peaks_within_10_deg(kemar48, speech48, noise48, azimuths):
    head = MeasuredHead.from_hrir(kemar48)
    y = _mixture(kemar48, speech48, noise48, azimuths)
    peaks, m = localise_sources(y, 48_000, head_model=head, n_bands=32)
    est = [p.azimuth_ego for p in peaks]
    assert len(est) == 2, est
    for az in azimuths:
        assert min(abs(e - az) for e in est) <= 10.0, (az, est)
    assert m.shape == (360,)


def test_front_back_pair_keeps_the_front_one_on_a_still_head_and_the_back_one_when_clearly_stronger():
    m = np.full(360, 0.1)
    # a source at world 30 with its mirror at 150 (pan 0), equally high: the front one is kept
    m[30 + 180] = m[150 + 180] = 1.0
    p = find_sources(m, 0.0)
    assert [round(x.azimuth_world) for x in p] == [30]
    # the head turned and the back image is now clearly the stronger: it is kept, not its mirror
    m[30 + 180] = 0.6
    p = find_sources(m, 0.0)
    assert [round(x.azimuth_world) for x in p] == [150] and abs(p[0].azimuth_ego) > 90


def test_calibrate_threshold_meets_the_false_alarm_rate_and_rejects_bad_input():
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 0.6, 1000)
    thr = calibrate_threshold(s, false_alarm_rate=0.1)
    assert np.mean(s >= thr) <= 0.1 + 1e-9 and np.mean(s >= thr - 0.01) > 0.08
    with pytest.raises(InputError, match="false_alarm_rate"):
        calibrate_threshold(s, false_alarm_rate=1.5)
    with pytest.raises(InputError, match="shape"):
        find_sources(np.ones(10))
    assert MAP_AZIMUTH_DEG.size == 360


def test_band_gate_zero_is_the_streaming_maps_mean_and_the_gate_lowers_the_floor(kemar48, speech48, noise48):
    from speakerloc.audio.multisource import MultiSourceMap

    head = MeasuredHead.from_hrir(kemar48)
    y = _mixture(kemar48, speech48, noise48, (20.0, -40.0, 60.0), seed=3)
    _, m0 = localise_sources(y, 48_000, head_model=head, band_gate=0.0, onset_db=None)
    ms = MultiSourceMap(48_000, head_model=head, window_s=0.5)
    assert np.allclose(m0, ms.run(y, 0.0)[-1].map, atol=1e-9)
    # the band-frames of the speech gaps carry the noise floor: the gated map's floor sits lower
    # under its maximum
    floors = []
    for gate in (0.0, 0.5):
        _, m = localise_sources(y, 48_000, head_model=head, band_gate=gate)
        front = m[np.abs(MAP_AZIMUTH_DEG) <= 90]
        floors.append(np.median(front) / front.max())
    assert floors[1] < floors[0] - 0.02, floors
    with pytest.raises(InputError, match="band_gate"):
        localise_sources(y, 48_000, head_model=head, band_gate=1.0)


def test_prominence_score_ranks_a_free_standing_low_peak_above_a_shoulder():
    az = MAP_AZIMUTH_DEG
    bump = lambda c, w, h: h * np.exp(-0.5 * ((az - c) / w) ** 2)  # noqa: E731
    # a talker at 0°, a shoulder of it at 18° (high, barely separated), a weak talker at 60°
    m = 0.1 + bump(0.0, 6.0, 1.0) + bump(18.0, 5.0, 0.55) + bump(60.0, 5.0, 0.3)
    by_height = {round(p.azimuth_world): p.score for p in find_sources(m, threshold=0.0, score="height")}
    by_prom = {round(p.azimuth_world): p.score for p in find_sources(m, threshold=0.0, score="prominence")}
    assert by_height[18] > by_height[60]
    assert by_prom[60] > by_prom[18] + 0.1
    assert by_prom[0] == pytest.approx(1.0)
    # a threshold between them keeps the two talkers and drops the shoulder
    kept = [round(p.azimuth_world) for p in find_sources(m, threshold=0.5 * (by_prom[60] + by_prom[18]),
                                                       score="prominence")]
    assert kept == [0, 60]
    with pytest.raises(InputError, match="score"):
        find_sources(m, score="area")
