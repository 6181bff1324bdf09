"""The explain-away read-out in a reverberant room: real speech, image-source room impulse responses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from speakerloc.audio.headmodel import FreeFieldHead
from speakerloc.audio.multisource import (
    DEFAULT_THRESHOLD,
    count_by_gap,
    explain_away,
    localise_sources,
)
from speakerloc.audio.render import NOISE_TAPS, diffuse_filters, free_field_spectra, mix_at_snr
from speakerloc.config import MIC_DISTANCE_M, SPEED_OF_SOUND
from speakerloc.errors import InputError
from speakerloc.evaluation import active_segment_starts

SR = 48_000
#: two-talker scenes (deg, positive left), at least 30° apart
PAIRS = [(-50.0, 20.0), (35.0, -25.0), (60.0, -10.0), (-65.0, 40.0), (10.0, 55.0), (-30.0, 30.0)]
#: three-talker scenes on the same directions, at least 30° apart
TRIPLES = [(-65.0, -30.0, 10.0), (-50.0, 10.0, 55.0), (-25.0, 20.0, 60.0), (-65.0, -10.0, 40.0), (-30.0, 20.0, 55.0),
           (-50.0, -10.0, 30.0), (-65.0, 10.0, 60.0), (-25.0, 30.0, 60.0), (-50.0, 20.0, 55.0), (-65.0, -25.0, 35.0),
           (-10.0, 30.0, 60.0), (-30.0, 10.0, 55.0)]


#: a grid of directions for random scenes
GRID = [float(a) for a in range(-80, 81, 10)]


def _tuning_room(azimuths):
    """The iCub's free-field pair in a 4.5 x 5.5 x 2.7 m shoebox at RT60 0.3 s (the read-out's tuning
    room, not the benchmark's), talkers 1.2 m away: {azimuth: (2, taps) impulse response}."""
    pra = pytest.importorskip("pyroomacoustics")
    size, centre = np.array([4.5, 5.5, 2.7]), np.array([1.9, 2.9, 1.3])
    e_abs, order = pra.inverse_sabine(0.3, size)
    room = pra.ShoeBox(size, fs=SR, materials=pra.Material(e_abs), max_order=min(order, 17))
    d = MIC_DISTANCE_M / 2
    room.add_microphone_array(np.array([centre + [0, d, 0], centre + [0, -d, 0]]).T)  # left = +y
    azs = sorted(set(azimuths))
    for az in azs:
        a = np.deg2rad(az)
        room.add_source(centre + 1.2 * np.array([np.cos(a), np.sin(a), -0.08]))
    room.compute_rir()
    out = {}
    for s, az in enumerate(azs):
        n = max(len(room.rir[m][s]) for m in range(2))
        ir = np.zeros((2, n))
        for m in range(2):
            ir[m, : len(room.rir[m][s])] = room.rir[m][s]
        out[az] = ir
    return out


@pytest.fixture(scope="module")
def room_irs():
    """The tuning room's impulse responses at the directions of :data:`PAIRS`."""
    return _tuning_room([a for p in PAIRS for a in p])


@pytest.fixture(scope="module")
def room_irs_grid():
    """The tuning room's impulse responses at the directions of :data:`GRID`."""
    return _tuning_room(GRID)


def _mixture(irs, speech, noise, azimuths, seed, *, diffuse=False):
    rng = np.random.default_rng(seed)
    n, hist = SR // 2, int(0.3 * SR)  # a 0.5 s segment and the room's history before it
    y = np.zeros((2, n))
    for k, az in enumerate(azimuths):
        x = speech[(seed + k) % len(speech)]
        st = active_segment_starts(x, SR, 0.5, min_active=0.7)
        s = int(rng.choice(st[st >= hist]))
        part = signal.fftconvolve(x[None, s - hist : s + n], irs[az], axes=-1)[:, hist : hist + n]
        y += part / np.sqrt(np.mean(part**2))
    r = noise[seed % len(noise)]
    if diffuse:
        # 10 dB of real noise as a diffuse field on the pair (coherence sinc(kd): coherent, i.e. at
        # ITD 0, at low frequencies), as benchmarks/multi.py renders it
        f = diffuse_filters(*free_field_spectra(np.fft.rfftfreq(2 * NOISE_TAPS, 1.0 / SR),
                                                mic_distance_m=MIC_DISTANCE_M, c=SPEED_OF_SOUND))
        m = n + NOISE_TAPS - 1
        o = rng.integers(0, r.size - 2 * m)
        x1, x2 = r[o : o + m], r[o + m : o + 2 * m]
        nz = np.stack([signal.fftconvolve(x1, f[0], mode="valid"),
                       signal.fftconvolve(x1, f[1], mode="valid") + signal.fftconvolve(x2, f[2], mode="valid")])
        return 0.1 * mix_at_snr(y, nz, 10.0)
    # 10 dB of real noise, independent at the two ears (the diffuse floor)
    o = rng.integers(0, r.size - 2 * n)
    nz = np.stack([r[o : o + n], r[o + n : o + 2 * n]])
    nz *= np.sqrt(np.mean(y**2) / np.mean(nz**2)) * 10 ** (-10 / 20)
    return 0.1 * (y + nz)


def _f1(found, truths):
    hits = sum(min((abs(e - t) for e in est), default=99.0) <= 10.0 for est, tr in zip(found, truths, strict=True) for t in tr)
    n_est, n_true = sum(len(e) for e in found), sum(len(t) for t in truths)
    p, r = hits / max(n_est, 1), hits / n_true
    return 2 * p * r / max(p + r, 1e-12)


def test_explaining_away_finds_both_reverberant_talkers_where_the_one_map_misses_them(room_irs, speech48, noise48):
    head = FreeFieldHead(MIC_DISTANCE_M)
    found = {"explain": [], "map": []}
    for i, az in enumerate(PAIRS):
        y = _mixture(room_irs, speech48, noise48, az, seed=i)
        # the score before EXPLAIN_SCORE (a source's share of the band-frames): explaining away itself
        found["explain"].append([p.azimuth_ego for p in localise_sources(y, SR, head_model=head, explain_score="share")[0]])
        found["map"].append([p.azimuth_ego for p in localise_sources(
            y, SR, head_model=head, readout="map", onset_db=None, threshold=DEFAULT_THRESHOLD)[0]])
    f1 = {k: _f1(v, PAIRS) for k, v in found.items()}
    both = {k: sum(all(min((abs(e - t) for e in est), default=99.0) <= 10.0 for t in tr)
                   for est, tr in zip(v, PAIRS, strict=True)) for k, v in found.items()}
    # measured: F1 0.85 by explaining away, 0.67 by the one map's prominence, which finds one talker
    # in 2 of the 6 segments (the second lost in the first one's reflections and aliases)
    assert f1["explain"] >= 0.8, (f1, found)
    assert f1["explain"] >= f1["map"] + 0.1, (f1, found)
    assert both["explain"] >= both["map"] + 2, (both, found)


def test_counting_only_band_frames_continued_in_time_rejects_one_talkers_reflections(room_irs, speech48, noise48):
    # one talker at each of the 12 directions, two segments each, in the reverberant tuning room; and
    # the six two-talker segments. The "continued" score's threshold was calibrated on an anechoic
    # head (NH898), like the "share" score's: it still holds in the room.
    head = FreeFieldHead(MIC_DISTANCE_M)
    false_segments, f1 = {}, {}
    for score in ("continued", "share"):
        n_false = 0
        for i, az in enumerate(sorted(room_irs)):
            for seed in (i, i + 20):
                y = _mixture(room_irs, speech48, noise48, (az,), seed=seed)
                peaks = localise_sources(y, SR, head_model=head, explain_score=score)[0]
                n_false += any(abs(p.azimuth_ego - az) > 10.0 for p in peaks)
        false_segments[score] = n_false
        found = [[p.azimuth_ego for p in localise_sources(_mixture(room_irs, speech48, noise48, az, seed=i), SR,
                                                          head_model=head, explain_score=score)[0]]
                 for i, az in enumerate(PAIRS)]
        f1[score] = _f1(found, PAIRS)
    # measured: 1 of 24 one-talker segments with a false source by the continued score (threshold
    # 0.070), 6 of 24 by the share (0.285); two-talker F1 0.85 and 0.85
    assert false_segments["continued"] <= 3, false_segments
    assert false_segments["continued"] <= false_segments["share"] - 3, false_segments
    assert f1["continued"] >= 0.78, f1


def test_explain_away_takes_a_sources_band_frames_with_it_and_rejects_bad_input():
    grid = np.linspace(-90.0, 90.0, 181)
    bump = lambda c, w: np.exp(-0.5 * ((grid - c) / w) ** 2)  # noqa: E731
    # 20 band-frames of a talker at 30° with an alias lobe at -40° (as high as its own), 8 of a
    # talker at -70°
    units = [np.maximum(bump(30.0, 4.0), 0.95 * bump(-40.0, 4.0)) for _ in range(20)] + [bump(-70.0, 4.0)] * 8
    peaks = explain_away(np.array(units), grid, threshold=0.2)
    assert [round(p.azimuth_ego) for p in peaks] == [30, -70]
    assert peaks[0].score == 1.0 and peaks[1].score == pytest.approx(8 / 20)
    with pytest.raises(InputError, match="salience"):
        explain_away(np.ones((3, 10)), grid)
    with pytest.raises(InputError, match="explained"):
        explain_away(np.array(units), grid, explained=0.0)
    # scored by band-frames continued in time: the talker at -70° holds its band for 4 frames in a
    # row in 2 bands (6 of its 8 band-frames have a neighbour in time), the alias-free first has 20
    idx = np.array([(t, 0) for t in range(20)] + [(100 + t, 1) for t in range(4)] + [(200 + t, 2) for t in range(2)]
                   + [(300, 3), (310, 4)])
    peaks = explain_away(np.array(units), grid, threshold=0.2, units=idx, score="continued")
    assert [round(p.azimuth_ego) for p in peaks] == [30, -70]
    assert peaks[0].score == 1.0 and peaks[1].score == pytest.approx(6 / 20)
    assert len(explain_away(np.array(units), grid, threshold=0.35, units=idx, score="continued")) == 1
    with pytest.raises(InputError, match="units"):
        explain_away(np.array(units), grid, score="continued")
    with pytest.raises(InputError, match="units"):
        explain_away(np.array(units), grid, units=idx[:5], score="continued")
    with pytest.raises(InputError, match="score"):
        explain_away(np.array(units), grid, score="runs")
    with pytest.raises(InputError, match="readout"):
        localise_sources(np.zeros((2, 4800)), SR, readout="peaks")
    with pytest.raises(InputError, match="explain_score"):
        localise_sources(np.zeros((2, 4800)), SR, explain_score="runs")


def test_streaming_explain_readout_rejects_bad_options():
    from speakerloc.audio.multisource import MultiSourceMap

    with pytest.raises(InputError, match="readout"):
        MultiSourceMap(16_000, readout="peaks")
    with pytest.raises(InputError, match="onset_db"):
        MultiSourceMap(16_000, readout="explain", onset_db=float("nan"))
    with pytest.raises(InputError, match="explained"):
        MultiSourceMap(16_000, readout="explain", explained=1.5)
    for bad in (-1.0, float("inf"), True, "850"):
        with pytest.raises(InputError, match="pick_fmin_hz"):
            MultiSourceMap(16_000, readout="explain", pick_fmin_hz=bad)


def test_streaming_pick_of_every_band_or_of_none_is_the_all_band_readout():
    # choosing on the bands from 0 Hz (all of them), or from above the filterbank (none: the loop
    # falls back to all), must give the all-band read-out's sources exactly; from 850 Hz it differs
    from speakerloc.audio.multisource import MultiSourceMap

    rng = np.random.default_rng(3)
    src = rng.standard_normal((2, 16_000 // 2))
    y = np.stack([src[0], 0.6 * np.roll(src[0], 4) + 0.8 * src[1]])  # a lateral source in some noise
    pans = np.linspace(0.0, 20.0, y.shape[1] // 320)

    def run(fmin):
        ms = MultiSourceMap(16_000, readout="explain", threshold=0.0, window_s=0.3, pick_fmin_hz=fmin)
        return [[(p.azimuth_world, p.score) for p in f.peaks] for f in ms.run(y, pans, every=5)]

    base = run(None)
    assert sum(len(f) for f in base) >= len(base)
    assert run(0.0) == base
    assert run(1e6) == base
    assert run(850.0) != base


def _pr(found, truths):
    """Precision and recall within 10° (each truth matched at most once, nearest first)."""
    hits = 0
    for est, tr in zip(found, truths, strict=True):
        pairs = sorted((abs(e - t), i, j) for i, e in enumerate(est) for j, t in enumerate(tr))
        ui, uj = set(), set()
        for d, i, j in pairs:
            if d <= 10.0 and i not in ui and j not in uj:
                ui.add(i)
                uj.add(j)
        hits += len(ui)
    return hits / max(sum(len(e) for e in found), 1), hits / sum(len(t) for t in truths)


def test_the_gap_count_finds_the_third_reverberant_talker_the_threshold_misses(room_irs, speech48, noise48):
    # three talkers in the reverberant tuning room: the weakest one's band-frames are mostly taken by
    # the other two, its score falls under the calibrated threshold; the count at the largest gap of
    # the scores keeps it. One talker (the 12 directions, two segments each): no more false sources.
    head = FreeFieldHead(MIC_DISTANCE_M)
    found = {"threshold": [], "gap": []}
    mixes = [_mixture(room_irs, speech48, noise48, az, seed=i) for i, az in enumerate(TRIPLES)]
    for count in found:
        found[count] = [[p.azimuth_ego for p in localise_sources(y, SR, head_model=head, count=count)[0]] for y in mixes]
    pr = {k: _pr(v, TRIPLES) for k, v in found.items()}
    n_false = dict.fromkeys(found, 0)
    for count in found:
        for i, az in enumerate(sorted(room_irs)):
            for seed in (i, i + 20):
                peaks = localise_sources(_mixture(room_irs, speech48, noise48, (az,), seed=seed), SR, head_model=head,
                                         count=count)[0]
                n_false[count] += any(abs(p.azimuth_ego - az) > 10.0 for p in peaks)
    # measured: recall 0.61 -> 0.78 (22 -> 28 of 36 talkers), precision 0.88 -> 0.85; 1 of 24
    # one-talker segments with a false source by either count
    assert pr["gap"][1] >= 0.7, (pr, found)
    assert pr["gap"][1] >= pr["threshold"][1] + 0.1, (pr, found)
    assert pr["gap"][0] >= 0.8, (pr, found)
    assert n_false["gap"] <= 3, n_false


def test_count_by_gap_cuts_at_the_largest_score_ratio_and_rejects_bad_input():
    assert count_by_gap([1.0, 0.3, 0.25, 0.01], eps=0.005) == 3  # 0.255 / 0.015 is the largest ratio
    assert count_by_gap([0.02, 1.0, 0.03], eps=0.005) == 1
    assert count_by_gap([1.0], eps=0.005) == 1
    assert count_by_gap([], eps=0.005) == 0
    # a larger eps asks more of a weak last source
    assert count_by_gap([1.0, 0.3, 0.05], eps=0.001) == 3
    assert count_by_gap([1.0, 0.3, 0.05], eps=0.2) == 1
    with pytest.raises(InputError, match="scores"):
        count_by_gap([1.0, -0.1])
    with pytest.raises(InputError, match="eps"):
        count_by_gap([1.0], eps=0.0)
    with pytest.raises(InputError, match="count"):
        localise_sources(np.zeros((2, 4800)), SR, count="ratio")
    with pytest.raises(InputError, match="count"):
        explain_away(np.ones((3, 5)), np.linspace(-90.0, 90.0, 5), count="ratio")
    with pytest.raises(InputError, match="pick"):
        explain_away(np.ones((3, 5)), np.linspace(-90.0, 90.0, 5), pick=np.ones(2, bool))
    with pytest.raises(InputError, match="pick_fmin_hz"):
        localise_sources(np.zeros((2, 4800)), SR, pick_fmin_hz=-1.0)


def _random_scenes(rng, k, n):
    out = []
    while len(out) < n:
        az = tuple(float(a) for a in rng.choice(GRID, size=k, replace=False))
        if all(abs(a - b) >= 30.0 for i, a in enumerate(az) for b in az[:i]):
            out.append(az)
    return out


def test_choosing_directions_above_850_hz_keeps_sources_off_the_midline(room_irs_grid, speech48, noise48):
    # 60 two- and 60 three-talker scenes in the tuning room, diffuse noise: the lowest bands' wide
    # beams (and the noise's coherent low end, at ITD 0) pull a direction chosen on all bands between
    # talkers or inwards; choosing on the bands from PICK_FMIN_HZ up (each at its own calibrated
    # threshold: 0.070, and 0.078 on all bands) puts fewer first sources off every talker and finds
    # more of the third talkers
    head = FreeFieldHead(MIC_DISTANCE_M)
    rng = np.random.default_rng(5)
    kw = {"pick": {}, "all": {"pick_fmin_hz": None, "threshold": 0.078}}
    pr, off = {}, dict.fromkeys(kw, 0)
    for k in (2, 3):
        scenes = _random_scenes(rng, k, 60)
        mixes = [_mixture(room_irs_grid, speech48, noise48, az, seed=i, diffuse=True) for i, az in enumerate(scenes)]
        for name, opts in kw.items():
            found = [[p.azimuth_ego for p in localise_sources(y, SR, head_model=head, **opts)[0]] for y in mixes]
            pr[name, k] = _pr(found, scenes)
            off[name] += sum(min(abs(f[0] - t) for t in az) > 10.0 for f, az in zip(found, scenes, strict=True) if f)
    f1 = {key: 2 * p * r / max(p + r, 1e-12) for key, (p, r) in pr.items()}
    # measured: first source more than 10° off every talker in 9 of 120 scenes against 20; three
    # talkers P / R 0.82 / 0.68 against 0.81 / 0.63; two talkers F1 0.84 against 0.80
    assert off["pick"] <= 12 and off["pick"] <= off["all"] - 6, off
    assert pr["pick", 3][1] >= 0.65, pr
    assert pr["pick", 3][1] >= pr["all", 3][1] + 0.03, pr
    assert pr["pick", 3][0] >= pr["all", 3][0] - 0.01, pr
    assert f1["pick", 2] >= f1["all", 2], f1
