"""Figure of the talker tracks over the mixture map (the demo's "tracks" stage and ``speakerloc run``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._figure import pyplot, save

__all__ = ["plot_tracks"]


def plot_tracks(path, t, world_map, history, *, pan_deg=None, true_azimuth_world=None, speaking=None,
                title: str = "") -> Path:
    """Tracks (one colour per id) over the mixture map in the room's frame.

    Parameters
    ----------
    path : str or Path
        PNG to write (atomically).
    t : array_like, shape (frames,)
        Times (s) of the map's rows.
    world_map : array_like, shape (frames, 360), or None
        Mixture map over world azimuths -180..179 (the background; none when None).
    history : sequence of (t, pan, [Track])
        Tracker output over time.
    pan_deg : array_like, shape (frames,), optional
        Head pan, drawn in white.
    true_azimuth_world : array_like, shape (people,), optional
        True talker directions (dashed), for simulated scenes.
    speaking : array_like of bool, shape (frames, people), optional
        Who talks when: the dashed truth is drawn thick while they do.
    """
    plt = pyplot()
    t = np.asarray(t, dtype=np.float64)
    m = np.zeros((0, 0)) if world_map is None else np.asarray(world_map, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(9, 3.8))
    try:
        if t.size and m.ndim == 2 and m.shape[0] == t.size:
            ax.imshow(m.T, origin="lower", aspect="auto", cmap="viridis",
                      extent=(float(t[0]), float(t[-1]), -180.5, 179.5), interpolation="nearest")
        if true_azimuth_world is not None:
            for j, az in enumerate(np.asarray(true_azimuth_world, dtype=np.float64)):
                ax.axhline(az, color="w", ls="--", lw=0.7, alpha=0.6)
                if speaking is not None:
                    sp = np.asarray(speaking)[:, j]
                    ax.plot(t[sp], np.full(int(sp.sum()), az), "_", color="w", ms=6, alpha=0.9)
        if pan_deg is not None:
            ax.plot(t, np.asarray(pan_deg), color="w", lw=1.2, label="head pan")
        by_id: dict[int, list] = {}
        for tt, _, tracks in history:
            for k in tracks:
                by_id.setdefault(k.id, []).append((tt, k.azimuth_world, k.active))
        for i, (tid, pts) in enumerate(sorted(by_id.items())):
            a = np.array(pts, dtype=np.float64)
            c = f"C{(i + 1) % 10}"
            # break the line at the ±180° seam
            az = a[:, 1].copy()
            jumps = np.flatnonzero(np.abs(np.diff(az)) > 180) + 1
            az = np.insert(az, jumps, np.nan)
            tt = np.insert(a[:, 0], jumps, np.nan)
            ax.plot(tt, az, "-", color=c, lw=1.0, alpha=0.8)
            act = a[:, 2] > 0
            ax.plot(a[act, 0], a[act, 1], ".", color=c, ms=3)
            ax.text(a[0, 0], a[0, 1] + 4, f"#{tid}", color=c, fontsize=7)
        ax.set_ylim(-180, 180)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("world azimuth (deg, + left)")
        ax.set_title(title or "talker tracks over the mixture map (dots: heard; dashed: true directions)", fontsize=9)
        return save(fig, Path(path), dpi=110)
    finally:
        plt.close(fig)
