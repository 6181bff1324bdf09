"""Fuzzy location: Ruspini partition, crisp labels, one-hot, behind-the-head handling, real estimates."""

import numpy as np
import pytest

from speakerloc.audio.attention import estimate_azimuth
from speakerloc.audio.headmodel import MeasuredHead
from speakerloc.audio.render import diffuse_noise, mix_at_snr, render_direction
from speakerloc.errors import InputError
from speakerloc.fuzzy import LOCATIONS, boundaries, location, location_index, memberships, one_hot


def expected_label(az):
    # Crisp regions of the default partition: boundaries halfway between 0, ±30, ±60.
    if az >= 45:
        return "far_left"
    if az >= 15:
        return "left"
    if az > -15:
        return "center"
    if az > -45:
        return "right"
    return "far_right"


def test_ruspini_partition():
    az = np.linspace(-90, 90, 1801)
    m = memberships(az)
    assert m.shape == (az.size, 5)
    assert np.allclose(m.sum(axis=-1), 1.0)
    assert m.min() >= 0 and m.max() <= 1
    for a, name in zip([60, 30, 0, -30, -60], LOCATIONS, strict=True):
        assert memberships(a)[LOCATIONS.index(name)] == pytest.approx(1.0)
    assert np.allclose(boundaries(), [-45, -15, 15, 45])


def test_labels_on_every_direction_away_from_boundaries():
    az = np.arange(-90, 90.01, 0.5)
    far = np.min(np.abs(az[:, None] - boundaries()[None, :]), axis=1) > 5
    got = location(az[far])
    assert all(g == expected_label(a) for g, a in zip(got, az[far], strict=True))
    oh = one_hot(az)
    assert np.all(oh.sum(-1) == 1) and np.all(np.argmax(oh, -1) == location_index(az))
    assert location(70.0) == "far_left" and location(-70.0) == "far_right"  # positive = LEFT


def test_behind_the_head():
    assert location(150.0) == "far_left" and location(-150.0) == "far_right"  # saturate (default)
    assert location(150.0, behind="fold") == "left"  # front mirror 30°
    assert location(-170.0, behind="fold") == "center"
    assert np.allclose(memberships(200.0), memberships(-90.0))  # wraps to -160, saturates


def test_custom_breakpoints():
    bp = (-80, -40, 0, 40, 80)
    assert location(25.0, breakpoints=bp) == "left"
    assert location(15.0, breakpoints=bp) == "center"
    assert np.allclose(memberships(np.linspace(-90, 90, 99), breakpoints=bp).sum(-1), 1)


def test_fuzzy_labels_of_real_estimates_are_correct(surrey48, speech48, noise48, rng):
    """Speech rendered with the measured Surrey BRIRs at 10 dB diffuse noise, 0.5 s each:
    the label of the estimate equals the label of the truth for every direction > 5° from a boundary."""
    head = MeasuredHead.from_hrir(surrey48)
    front = surrey48.horizontal_front()
    n = 24_000
    wrong = []
    tested = 0
    for i, az in enumerate(front.azimuth_deg):
        if np.min(np.abs(az - boundaries())) <= 5:
            continue
        x = speech48[i % len(speech48)]
        s0 = int(rng.integers(0, x.size // 2))
        y = render_direction(x[s0 : s0 + n], surrey48, az)
        y = mix_at_snr(y, diffuse_noise(noise48, surrey48, n, rng=rng), 10.0)
        est = estimate_azimuth(y, 48_000, head_model=head)
        tested += 1
        if location(est) != location(az):
            wrong.append((float(az), est))
    assert tested >= 15
    assert not wrong, f"wrong fuzzy labels (true, estimate): {wrong}"


def test_bad_inputs():
    with pytest.raises(InputError, match="strictly increasing"):
        memberships(0.0, breakpoints=(0, -30, 30, 60, 90))
    with pytest.raises(InputError, match="5 finite"):
        memberships(0.0, breakpoints=(-30, 0, 30))
    with pytest.raises(InputError, match=r"within \[-90, 90\]"):
        memberships(0.0, breakpoints=(-120, -30, 0, 30, 60))
    with pytest.raises(InputError, match="NaN"):
        location(float("nan"))
    with pytest.raises(InputError, match="behind must be"):
        location(10.0, behind="mirror")
