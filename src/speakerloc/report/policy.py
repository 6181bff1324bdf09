"""Figures of the head policy (matplotlib, Agg backend, PNG written atomically).

- :func:`plot_learning_curve`: training return and perceived success against environment steps
- :func:`plot_trajectory`: the head's pan over one episode beside the talkers' world directions
  (thick where each one talks), and when the current talker was centred
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._figure import pyplot, save


def _smooth(y: np.ndarray, n: int) -> np.ndarray:
    if y.size == 0:
        return y
    n = max(1, min(n, y.size))
    c = np.cumsum(np.r_[0.0, y])
    out = np.empty_like(y, dtype=np.float64)
    for i in range(y.size):
        a = max(0, i - n + 1)
        out[i] = (c[i + 1] - c[a]) / (i + 1 - a)
    return out


def plot_learning_curve(curve: dict, path, *, window: int = 100, title: str = "") -> Path:
    """Return per training episode (raw and a running mean) and perceived success rate.

    Parameters
    ----------
    curve : dict
        ``{"steps", "return", "success"}`` arrays (:func:`speakerloc.rl.train.learning_curve`).
    """
    plt = pyplot()
    steps = np.asarray(curve["steps"], dtype=np.float64)
    ret = np.asarray(curve["return"], dtype=np.float64)
    suc = np.asarray(curve["success"], dtype=np.float64)
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    if steps.size:
        ax[0].plot(steps, ret, ".", ms=1.5, color="0.7", label="episode")
        ax[0].plot(steps, _smooth(ret, window), color="C0", label=f"mean of {window}")
        ax[1].plot(steps, _smooth(suc, window), color="C2")
    ax[0].set_ylabel("return")
    ax[0].legend(loc="lower right", fontsize=8)
    ax[1].set_ylabel("perceived success")
    ax[1].set_ylim(-0.02, 1.02)
    ax[1].set_xlabel("environment steps (fast world)")
    ax[0].set_title(title or "head policy: training in the fast world")
    fig.tight_layout()
    try:
        return save(fig, path, dpi=110, fmt="png")
    finally:
        plt.close(fig)


def plot_trajectory(trace: dict, path, *, title: str = "") -> Path:
    """The head's pan over one episode beside the talkers' world directions.

    Parameters
    ----------
    trace : dict
        From :func:`speakerloc.rl.evaluate.run_episode` with ``trace=True``: ``t`` (steps,),
        ``pan`` (steps,), ``people`` (list of dicts with ``azimuth_world``, ``has_face``),
        ``speaking`` (steps, people) bool, ``centred`` (steps,) bool (the current talker
        centred, from the ground truth).
    """
    plt = pyplot()
    t = np.asarray(trace["t"])
    fig, ax = plt.subplots(figsize=(8, 3.8))
    sp = np.asarray(trace["speaking"], dtype=bool)
    for i, p in enumerate(trace["people"]):
        az = p["azimuth_world"]
        if abs(az) > 100:
            continue
        col = f"C{i + 1}"
        ax.plot(t, np.full_like(t, az), color=col, lw=0.8, ls=":" if not p["has_face"] else "-", alpha=0.6)
        y = np.where(sp[:, i], az, np.nan)
        ax.plot(t, y, color=col, lw=5, alpha=0.7, solid_capstyle="butt",
                label=f"{p.get('name', i)}{'' if p['has_face'] else ' (no face)'}")
    ax.plot(t, trace["pan"], color="k", lw=1.5, label="head pan")
    c = np.asarray(trace["centred"], dtype=bool)
    ax.plot(t[c], np.asarray(trace["pan"])[c], "k.", ms=4, label="talker centred")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("world azimuth (deg, + left)")
    ax.set_title(title or f"{trace.get('controller', '')} episode {trace.get('episode', '')}")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    try:
        return save(fig, path, dpi=110, fmt="png")
    finally:
        plt.close(fig)
