"""Head kinematics: iCub neck limits, speed limit, clamping with a warning, bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from speakerloc.config import HeadConfig
from speakerloc.errors import InputError
from speakerloc.world.head import HeadKinematics, HeadLimitWarning, clamp_pose


def test_speed_limit_is_enforced_per_axis():
    kin = HeadKinematics()
    kin.command(40.0, -20.0, t=1.0)
    # before the command the head is still
    assert np.allclose(kin.pose_at(0.9), [0.0, 0.0])
    # 0.5 s later each axis moved at most 30 deg/s * 0.5 s
    pan, tilt = kin.pose_at(1.5)
    assert pan == pytest.approx(15.0, abs=1e-9)
    assert tilt == pytest.approx(-15.0, abs=1e-9)
    # tilt arrives first (20 deg), pan later (40 deg / 30 = 1.333 s)
    assert kin.pose_at(1.0 + 20 / 30 + 0.01)[1] == pytest.approx(-20.0)
    assert kin.pose_at(1.0 + 40 / 30 + 1e-6)[0] == pytest.approx(40.0)
    assert kin.arrival_time() == pytest.approx(1.0 + 40 / 30)
    # measured speed over the whole trajectory never exceeds the limit
    t = np.linspace(0, 4, 4001)
    v = np.abs(np.diff(kin.pose_at(t), axis=0)) / np.diff(t)[:, None]
    assert v.max() <= 30.0 + 1e-6


def test_new_command_replans_from_current_pose():
    kin = HeadKinematics(HeadConfig(speed_dps=60.0))
    kin.command(30.0, 0.0, t=0.0)
    kin.command(-30.0, 0.0, t=0.25)  # reverses at 15 deg
    assert kin.pose_at(0.25)[0] == pytest.approx(15.0)
    assert kin.pose_at(0.5)[0] == pytest.approx(0.0)
    assert kin.pose_at(2.0)[0] == pytest.approx(-30.0)


@pytest.mark.parametrize(
    "cmd, expected",
    [((60.0, 0.0), (45.0, 0.0)), ((-90.0, 0.0), (-45.0, 0.0)), ((0.0, 40.0), (0.0, 22.0)),
     ((0.0, -50.0), (0.0, -30.0))],
)
def test_commands_beyond_limits_are_clamped_with_warning(cmd, expected):
    kin = HeadKinematics()
    with pytest.warns(HeadLimitWarning, match="outside the neck limits"):
        target = kin.command(*cmd, t=0.0)
    assert target == expected
    assert np.allclose(kin.pose_at(100.0), expected)


def test_command_inside_limits_does_not_warn():
    kin = HeadKinematics()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        kin.command(45.0, 22.0, t=0.0)
        kin.command(-45.0, -30.0, t=5.0)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "left", None])
def test_non_numeric_command_is_refused(bad):
    with pytest.raises(InputError, match="pan_deg"):
        clamp_pose(bad, 0.0, HeadConfig())


def test_command_in_the_past_is_refused():
    kin = HeadKinematics()
    kin.command(10.0, 0.0, t=2.0)
    with pytest.raises(InputError, match="earlier than the previous command"):
        kin.command(0.0, 0.0, t=1.0)


@pytest.mark.parametrize(
    "cfg, msg",
    [(HeadConfig(yaw_min_deg=10.0), "yaw limits"), (HeadConfig(pitch_max_deg=-40.0), "pitch limits"),
     (HeadConfig(speed_dps=0.0), "speed")],
)
def test_bad_limits_are_refused(cfg, msg):
    with pytest.raises(InputError, match=msg):
        HeadKinematics(cfg)
