import numpy as np
import pytest

from speakerloc.audio.headmodel import (
    FreeFieldHead,
    MeasuredHead,
    SphericalHead,
    make_head_model,
    mirror_to_front,
)
from speakerloc.audio.hrir import interaural_delays
from speakerloc.errors import HeadModelError


def test_icub_free_field_gives_41_to_43_beams():
    head = FreeFieldHead()
    k = head.max_lag(48_000)
    assert 41 <= 2 * k + 1 <= 43
    assert abs(head.max_itd - 0.145 / 343) < 1e-9


@pytest.mark.parametrize("head", [FreeFieldHead(), SphericalHead()])
def test_inverse_roundtrip(head):
    az = np.linspace(-89, 89, 179)
    assert np.max(np.abs(head.azimuth(head.itd(az)) - az)) < 0.1


def test_spherical_itd_exceeds_free_field_at_the_side():
    # Woodworth: a (θ + sin θ)/c at 90° = a(π/2 + 1)/c
    s = SphericalHead(0.0875)
    assert s.max_itd == pytest.approx(0.0875 * (np.pi / 2 + 1) / 343, rel=1e-3)


def test_mirror_to_front():
    assert np.allclose(mirror_to_front([150, -150, 180, 90, -30, 210]), [30, -30, 0, 90, -30, -30])


@pytest.mark.parametrize("fixture", ["kemar48", "nh898", "surrey48"])
def test_measured_head_matches_its_own_set(request, fixture):
    hr = request.getfixturevalue(fixture)
    head = MeasuredHead.from_hrir(hr)
    front = hr.horizontal_front()
    itd = interaural_delays(front.ir, front.sr)
    est = head.azimuth(itd)
    inner = np.abs(front.azimuth_deg) <= 60
    # monotone region: the lookup inverts the set's own delays to within a degree
    assert np.max(np.abs(est[inner] - front.azimuth_deg[inner])) < 1.0
    assert 700e-6 < head.max_itd < 800e-6  # SOURCES.md: 733-756 µs


def test_measured_head_errors():
    with pytest.raises(HeadModelError, match=">= 3"):
        MeasuredHead([0, 10], [0, 1e-4])
    with pytest.raises(HeadModelError, match="sign or ear order is reversed"):
        MeasuredHead([-60, 0, 60], [5e-4, 0, -5e-4])
    with pytest.raises(HeadModelError, match="unknown head model 'cone'"):
        make_head_model("cone")
    with pytest.raises(HeadModelError, match="needs a SOFA file"):
        make_head_model("measured")
