"""Head kinematics of the simulated robot: neck pan (yaw) and tilt (pitch) with limits and speed.

Conventions: degrees; +pan (yaw) turns the head LEFT, +tilt (pitch) turns it UP. A command is a
target pose; the head moves toward it at most ``speed_dps`` per axis (each axis on its own, as
the iCub's velocity-limited position control does) and stops there. Commands beyond the limits
are clamped with a :class:`HeadLimitWarning`.

The trajectory is kept as breakpoints (time, pan, tilt), piecewise linear in between, so the pose
at any past or planned time is a pure function of the commands: the audio renderer, the camera
and the ground truth all ask :meth:`HeadKinematics.pose_at` and always agree.
"""

from __future__ import annotations

import bisect
import math
import warnings

import numpy as np

from ..config import HeadConfig
from ..errors import HeadLimitWarning, InputError
from ..inputs import finite_number

__all__ = ["HeadKinematics", "HeadLimitWarning", "clamp_pose"]


def validate_limits(limits: HeadConfig) -> HeadConfig:
    """Check a :class:`HeadConfig`: min < max on each axis, 0 inside both ranges, speed > 0."""
    if not isinstance(limits, HeadConfig):
        raise InputError(f"limits must be a HeadConfig, got {type(limits).__name__}")
    if not limits.yaw_min_deg <= 0.0 <= limits.yaw_max_deg or limits.yaw_min_deg >= limits.yaw_max_deg:
        raise InputError(
            f"yaw limits [{limits.yaw_min_deg}, {limits.yaw_max_deg}] must satisfy min < max with 0 inside"
        )
    if not limits.pitch_min_deg <= 0.0 <= limits.pitch_max_deg or limits.pitch_min_deg >= limits.pitch_max_deg:
        raise InputError(
            f"pitch limits [{limits.pitch_min_deg}, {limits.pitch_max_deg}] must satisfy min < max with 0 inside"
        )
    if not (math.isfinite(limits.speed_dps) and limits.speed_dps > 0):
        raise InputError(f"head speed must be > 0 deg/s, got {limits.speed_dps}")
    return limits


def clamp_pose(pan_deg: float, tilt_deg: float, limits: HeadConfig, *, warn: bool = True) -> tuple[float, float]:
    """Clamp a pose to the neck limits; warn (:class:`HeadLimitWarning`) when it had to."""
    pan = finite_number(pan_deg, "pan_deg")
    tilt = finite_number(tilt_deg, "tilt_deg")
    cp = min(max(pan, limits.yaw_min_deg), limits.yaw_max_deg)
    ct = min(max(tilt, limits.pitch_min_deg), limits.pitch_max_deg)
    if warn and (cp != pan or ct != tilt):
        warnings.warn(
            f"head command (pan {pan:.1f}°, tilt {tilt:.1f}°) is outside the neck limits "
            f"(pan {limits.yaw_min_deg:g}…{limits.yaw_max_deg:g}°, tilt {limits.pitch_min_deg:g}…"
            f"{limits.pitch_max_deg:g}°); clamped to ({cp:.1f}°, {ct:.1f}°)",
            HeadLimitWarning,
            stacklevel=3,
        )
    return cp, ct


class HeadKinematics:
    """A velocity-limited pan/tilt neck.

    Parameters
    ----------
    limits : HeadConfig
        Neck limits (deg) and speed (deg/s).
    pan_deg, tilt_deg : float
        Initial pose (clamped).
    t0 : float
        Time (s) of the initial pose.
    """

    def __init__(self, limits: HeadConfig | None = None, *, pan_deg: float = 0.0, tilt_deg: float = 0.0,
                 t0: float = 0.0):
        self.limits = validate_limits(limits if limits is not None else HeadConfig())
        pan, tilt = clamp_pose(pan_deg, tilt_deg, self.limits)
        # breakpoints: times (s) and poses; the last one may lie in the future (the planned stop)
        self._t = [float(t0)]
        self._pan = [pan]
        self._tilt = [tilt]
        self._target = (pan, tilt)

    @property
    def target(self) -> tuple[float, float]:
        """The last commanded (clamped) pose (pan, tilt) in degrees."""
        return self._target

    def pose_at(self, t) -> np.ndarray:
        """Pose (pan, tilt) in degrees at time(s) ``t`` (s).

        Times before the first breakpoint return the first pose, after the last one the last
        pose (the head has stopped at its target).

        Returns
        -------
        ndarray, shape (2,) for a scalar ``t`` or (n, 2) for an array.
        """
        tt = np.asarray(t, dtype=np.float64)
        if tt.size == 0:
            return np.zeros(tt.shape + (2,))
        # only the breakpoints around the asked times: long runs keep thousands of them
        lo = max(0, bisect.bisect_right(self._t, float(tt.min())) - 1)
        hi = bisect.bisect_left(self._t, float(tt.max())) + 1
        ts, ps, qs = self._t[lo:hi], self._pan[lo:hi], self._tilt[lo:hi]
        pan = np.interp(tt, ts, ps)
        tilt = np.interp(tt, ts, qs)
        return np.stack([pan, tilt], axis=-1)

    def command(self, pan_deg: float, tilt_deg: float, t: float) -> tuple[float, float]:
        """Set a new target at time ``t`` (s); the head leaves its pose at ``t`` toward it.

        ``t`` must not be earlier than the previous command. Returns the clamped target.
        """
        t = finite_number(t, "t", unit="seconds")
        if t < self._t[0] or (len(self._t) > 1 and t < self._command_t):
            raise InputError(f"head command at t={t:.3f} s is earlier than the previous command")
        target = clamp_pose(pan_deg, tilt_deg, self.limits)
        p0, q0 = (float(v) for v in self.pose_at(t))
        # drop planned breakpoints after t: the new command replaces the old plan
        k = bisect.bisect_right(self._t, t)
        del self._t[k:], self._pan[k:], self._tilt[k:]
        if self._t[-1] < t:
            self._t.append(t)
            self._pan.append(p0)
            self._tilt.append(q0)
        v = self.limits.speed_dps
        tp = abs(target[0] - p0) / v
        tq = abs(target[1] - q0) / v
        # each axis at full speed until it arrives: breakpoints where each axis stops
        for dt in sorted({tp, tq}):
            if dt <= 0:
                continue
            pan = p0 + math.copysign(min(dt * v, abs(target[0] - p0)), target[0] - p0)
            tilt = q0 + math.copysign(min(dt * v, abs(target[1] - q0)), target[1] - q0)
            self._t.append(t + dt)
            self._pan.append(pan)
            self._tilt.append(tilt)
        self._pan[-1], self._tilt[-1] = (target if len(self._t) > 1 and self._t[-1] > t else (p0, q0))
        self._target = target
        self._command_t = t
        return target

    _command_t = -math.inf

    def breakpoints(self) -> np.ndarray:
        """The trajectory's breakpoints, shape (n, 3): time (s), pan, tilt (deg)."""
        return np.column_stack([self._t, self._pan, self._tilt])

    def arrival_time(self) -> float:
        """Time (s) the head reaches its current target."""
        return float(self._t[-1])
