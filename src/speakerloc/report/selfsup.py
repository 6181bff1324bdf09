"""The figure of a self-supervised dataset's label quality against the simulator's truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..angles import wrap_deg
from ._figure import pyplot, save

__all__ = ["plot_label_errors"]


def plot_label_errors(path, label_az, truth: dict, *, title: str = "") -> Path:
    """Self-supervised labels against the simulator's truth: scatter and error histogram."""
    plt = pyplot()
    la = np.asarray(label_az, dtype=np.float64)
    taz = np.asarray(truth["azimuth_deg"], dtype=np.float64)
    present = np.asarray(truth.get("present", np.ones(la.size, bool)), bool) & np.isfinite(taz)
    wrong = np.asarray(truth["speaker_id"]) != np.asarray(truth["labelled_id"])
    err = np.abs(wrap_deg(la - taz))
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ok = present & ~wrong
    bad = present & wrong
    ax[0].plot(taz[ok], la[ok], "o", ms=3, alpha=0.6, label="right person")
    ax[0].plot(taz[bad], la[bad], "x", ms=5, color="C3", label="wrong person")
    lim = max(45.0, float(np.nanmax(np.abs(np.r_[la, taz[present]]))) + 5) if la.size else 90.0
    ax[0].plot([-lim, lim], [-lim, lim], color="0.6", lw=0.8)
    ax[0].set_xlabel("true talker azimuth at recording (deg, ego)")
    ax[0].set_ylabel("self-supervised label (deg)")
    ax[0].legend(fontsize=8)
    e = err[present]
    ax[1].hist(np.minimum(e, 30.0), bins=np.linspace(0, 30, 31), color="C0")
    ax[1].set_xlabel("label error (deg; the last bin holds ≥ 30°)")
    ax[1].set_ylabel("labels")
    fig.suptitle(title or "label quality", fontsize=10)
    fig.tight_layout()
    try:
        return save(fig, path, dpi=110, fmt="png")
    finally:
        plt.close(fig)
