"""Figures of the localisation evaluation (:mod:`speakerloc.evaluation`): error by azimuth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ._figure import pyplot, save


def error_by_azimuth(scores) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 90th-percentile absolute error per true azimuth of one method.

    Parameters
    ----------
    scores : speakerloc.evaluation.MethodScores

    Returns
    -------
    azimuth_deg, mean_err_deg, p90_err_deg : ndarray, shape (n_azimuths,)
    """
    az = np.asarray(scores.true_azimuth_deg, dtype=np.float64)
    err = np.asarray(scores.error_deg, dtype=np.float64)
    if az.size == 0:
        raise InputError(f"method {scores.name!r} has no segment to plot")
    grid = np.unique(az)
    mean = np.array([err[az == a].mean() for a in grid])
    p90 = np.array([np.percentile(err[az == a], 90) for a in grid])
    return grid, mean, p90


def plot_error_by_azimuth(result, path, *, title: str | None = None) -> Path:
    """Save a figure of the absolute error by true azimuth, one line per method.

    Lines are the mean error; the shaded band reaches the 90th percentile. The file is written
    atomically; its format follows the suffix (``.png``, ``.pdf``, ``.svg``).

    Parameters
    ----------
    result : speakerloc.evaluation.EvaluationResult
    path : str or Path

    Returns
    -------
    Path
    """
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in {"png", "pdf", "svg"}:
        raise InputError(f"figure {path} must end in .png, .pdf or .svg, got {path.suffix!r}")
    if not result.methods:
        raise InputError("the evaluation result holds no method to plot")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.0), dpi=120)
    try:
        for name, scores in result.methods.items():
            az, mean, p90 = error_by_azimuth(scores)
            # a model's path says nothing the file name does not: keep the legend readable
            shown = f"model:{Path(name[6:]).stem}" if name.startswith("model:") and "/" in name else name
            (line,) = ax.plot(az, mean, marker="o", ms=3,
                              label=f"{shown} (MAE {scores.summary()['mae_deg']:.2f}°)")
            ax.fill_between(az, mean, p90, color=line.get_color(), alpha=0.12, lw=0)
        c = result.config
        snr = "clean" if c.get("snr_db") is None else f"SNR {c['snr_db']:g} dB"
        ax.set_title(title or f"{c.get('sofa', '')}: head model {c.get('head_model', '')}, "
                     f"{c.get('segment_s', 0):g} s segments, {snr}", fontsize=9)
        ax.set_xlabel("true azimuth (deg, + left)")
        ax.set_ylabel("absolute error (deg)")
        all_az = np.concatenate([np.asarray(m.true_azimuth_deg) for m in result.methods.values()])
        ax.set_xlim(min(-95.0, all_az.min() - 5), max(95.0, all_az.max() + 5))
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        return save(fig, path, dpi=120, fmt=fmt)
    finally:
        plt.close(fig)
