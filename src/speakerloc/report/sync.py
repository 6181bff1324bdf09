"""Figures for the who-is-talking analysis (matplotlib, Agg backend, PNG written atomically).

- :func:`plot_mouth_envelope`: mouth area over the speech envelope, one panel per face (paper Fig. 4)
- :func:`plot_r_windows`: r per window per face over time (paper Fig. 5)
- :func:`plot_annotated_frame`: one frame with the face boxes and the 68 landmarks, mouth highlighted
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._figure import pyplot, save


def _z(x):
    x = np.asarray(x, dtype=np.float64)
    s = np.nanstd(x)
    return (x - np.nanmean(x)) / (s if s > 0 else 1.0)


def plot_mouth_envelope(path, tracks, env_times, env, *, lags=None, title: str = "") -> Path:
    """Mouth area (z-scored) over the envelope (z-scored), one panel per face.

    Parameters
    ----------
    tracks : sequence of FaceTrack
    env_times : ndarray, shape (m,)
        Envelope sample times (s).
    env : ndarray, shape (channels, m)
    lags : sequence of float, optional
        Per-face lag (s): the envelope is drawn shifted by it (audio late = shifted left).
    """
    plt = pyplot()
    k = max(1, len(tracks))
    fig, axes = plt.subplots(k, 1, figsize=(9, 2.2 * k), sharex=True, squeeze=False)
    e = np.atleast_2d(env).mean(axis=0)
    for i, ax in enumerate(axes[:, 0]):
        if i >= len(tracks):
            ax.text(0.5, 0.5, "no face found", ha="center", va="center", transform=ax.transAxes)
            continue
        tr = tracks[i]
        lag = float(lags[i]) if lags is not None else 0.0
        ax.plot(env_times - lag, _z(e), color="0.6", lw=1, label=f"envelope (shift {lag * 1000:+.0f} ms)")
        ax.plot(tr.t, _z(tr.mouth_area), color="C3", lw=1.3, label="mouth area")
        ax.set_ylabel(f"face {tr.track_id}\n(z)")
        ax.legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    out = save(fig, path, dpi=110, fmt="png")
    plt.close(fig)
    return out


def plot_r_windows(path, windows_per_face: dict, *, names: dict | None = None, talker_windows=None,
                   alpha: float = 0.05, title: str = "") -> Path:
    """r per window for each face over time (paper Fig. 5); filled markers where ``p_calibrated < alpha``.

    Parameters
    ----------
    windows_per_face : dict face id -> list of WindowCorr
    names : dict face id -> str, optional
        Legend names (default ``face <id>``).
    talker_windows : list of (t_centre, face id or -1), optional
        The true talker of each window (-1: nobody or several), drawn as squares below the curves.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 3.4 if talker_windows is not None else 3))
    lo = -0.6
    for j, (fid, ws) in enumerate(windows_per_face.items()):
        tc = np.array([(w.t0 + w.t1) / 2 for w in ws])
        r = np.array([w.result.r if w.result.defined else np.nan for w in ws])
        sig = np.array([w.result.significant(alpha) for w in ws], dtype=bool)
        c = f"C{j % 10}"
        ax.plot(tc, r, "-", color=c, lw=1.2 if names else 1, label=(names or {}).get(fid, f"face {fid}"))
        ax.plot(tc[sig], r[sig], "o", color=c, ms=5)
        ax.plot(tc[~sig], r[~sig], "o", mfc="none", color=c, ms=5)
        tt = np.array([t for t, w in (talker_windows or ()) if w == fid])
        if tt.size:
            ax.plot(tt, np.full(tt.size, lo + 0.05 + 0.06 * j), "s", color=c, ms=6)
    ax.axhline(0, color="0.7", lw=0.8)
    if talker_windows is not None:
        ax.text(0.005, 0.02, "squares: the true talker of the window", transform=ax.transAxes, fontsize=7)
        ax.set_ylim(lo, 1.0)
    ax.set_xlabel("window centre (s)")
    ax.set_ylabel("Pearson r (mouth, envelope)" if talker_windows is not None else "Pearson r")
    ax.set_title(title or f"r per window (filled: calibrated p < {alpha})",
                 **({"fontsize": 9} if talker_windows is not None else {}))
    if windows_per_face:
        ax.legend(fontsize=8, loc="upper right" if talker_windows is not None else "best")
    try:
        return save(fig, path, dpi=110, fmt="png")
    finally:
        plt.close(fig)


def plot_annotated_frame(path, image: np.ndarray, tracks, frame_index: int, *, title: str = "") -> Path:
    """One RGB frame with each face's box, id and 68 landmarks (inner lips in red)."""
    plt = pyplot()
    # matplotlib loads on first use: the CLI starts without it
    from matplotlib.patches import Rectangle

    h, w = image.shape[:2]
    fig, ax = plt.subplots(figsize=(min(10, 2 + w / 80), min(8, 1 + h / 80)))
    ax.imshow(image)
    for tr in tracks:
        box = tr.boxes[frame_index]
        if not np.all(np.isfinite(box)):
            continue
        x, y, bw, bh = box
        ax.add_patch(Rectangle((x, y), bw, bh, fill=False, color="yellow", lw=1.5))
        ax.text(x, y - 3, f"face {tr.track_id}  mouth {tr.mouth_area[frame_index]:.3f}",
                color="yellow", fontsize=8)
        lm = tr.landmarks[frame_index]
        ax.plot(lm[:60, 0], lm[:60, 1], ".", color="cyan", ms=2)
        ax.fill(lm[60:68, 0], lm[60:68, 1], color="red", alpha=0.5)
    ax.set_axis_off()
    ax.set_title(title, fontsize=9)
    out = save(fig, path, dpi=110, fmt="png")
    plt.close(fig)
    return out
