"""Multi-target tracking metrics on the circle: OSPA and identity switches.

References
----------
D. Schuhmacher, B.-T. Vo, B.-N. Vo, "A consistent metric for performance evaluation of
multi-object filters", IEEE Trans. Signal Processing 56(8), 2008 (OSPA).
K. Bernardin, R. Stiefelhagen, "Evaluating multiple object tracking performance: the CLEAR MOT
metrics", EURASIP J. Image and Video Processing, 2008 (identity switches).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import InputError

__all__ = ["ospa", "identity_switches", "angular_distance"]


def angular_distance(a, b) -> np.ndarray:
    """|a - b| on the circle (deg, in [0, 180]), broadcast."""
    d = (np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64) + 180.0) % 360.0 - 180.0
    return np.abs(d)


def _check_c_p(c: float, p: float) -> None:
    if not (np.isfinite(c) and c > 0):
        raise InputError(f"cutoff c must be a positive number of degrees, got {c!r}")
    if not (np.isfinite(p) and p >= 1):
        raise InputError(f"order p must be >= 1, got {p!r}")


def ospa(estimates, truths, *, c: float = 30.0, p: float = 1.0) -> float:
    """OSPA distance (deg) between two sets of azimuths.

    Parameters
    ----------
    estimates, truths : sequence of float
        Azimuths (deg) of the estimated and true sources of one frame.
    c : float
        Cut-off (deg): the cost of a missed or false source, and the most a pair may cost.
    p : float
        Order.

    Returns
    -------
    float
        In [0, c]; 0 when both sets are empty.
    """
    _check_c_p(c, p)
    x = np.asarray(list(estimates), dtype=np.float64).ravel()
    y = np.asarray(list(truths), dtype=np.float64).ravel()
    m, n = x.size, y.size
    if m == 0 and n == 0:
        return 0.0
    if m == 0 or n == 0:
        return float(c)
    if m > n:
        x, y, m, n = y, x, n, m
    d = np.minimum(angular_distance(x[:, None], y[None, :]), c) ** p
    r, k = linear_sum_assignment(d)
    return float(((d[r, k].sum() + c**p * (n - m)) / n) ** (1.0 / p))


def identity_switches(frames, *, gate_deg: float = 15.0) -> int:
    """Identity switches of a tracker's output against the truth (CLEAR-MOT style).

    Each frame, tracks and true talkers are matched one-to-one (minimum total angular distance,
    pairs further apart than ``gate_deg`` are not matches); a switch is counted when a true
    talker is matched to another track id than at its previous match.

    Parameters
    ----------
    frames : iterable of (tracks, truths)
        ``tracks``: sequence of (track_id, azimuth_deg); ``truths``: sequence of
        (talker_id, azimuth_deg) of the talkers present (talking) in that frame.
    gate_deg : float

    Returns
    -------
    int
    """
    if not (np.isfinite(gate_deg) and gate_deg > 0):
        raise InputError(f"gate_deg must be a positive number of degrees, got {gate_deg!r}")
    last: dict = {}
    switches = 0
    for tracks, truths in frames:
        tracks, truths = list(tracks), list(truths)
        if not tracks or not truths:
            continue
        ta = np.array([a for _, a in tracks], dtype=np.float64)
        ga = np.array([a for _, a in truths], dtype=np.float64)
        d = angular_distance(ga[:, None], ta[None, :])
        cost = np.where(d <= gate_deg, d, 1e6)
        r, k = linear_sum_assignment(cost)
        for gi, ti in zip(r, k, strict=True):
            if cost[gi, ti] >= 1e6:
                continue
            gid, tid = truths[gi][0], tracks[ti][0]
            if gid in last and last[gid] != tid:
                switches += 1
            last[gid] = tid
    return switches
