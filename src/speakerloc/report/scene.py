"""The figure of a scene: each person's direction in the room (thick while speaking) and the head's pan.

Drawn by ``speakerloc simulate`` (``scene.png`` beside the scene's truth) and by the demo's scene stage.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._figure import pyplot, save

__all__ = ["plot_scene"]


def plot_scene(path: Path, truth_rows: list[dict], people: list[dict], head_rows: list[dict],
               turns: list[dict], title: str = "") -> Path:
    """Figure: each person's world azimuth (thick while speaking) and the head pan, over time.

    Parameters
    ----------
    truth_rows : list of dict
        Not drawn (the per-frame truth of ``speakerloc simulate``; ``people`` and ``turns`` hold
        what the figure shows).
    people : list of dict
        ``person``, ``name``, ``mode``, ``has_face``, ``azimuth_world`` (deg, + left).
    head_rows : list of dict
        ``t`` (s), ``pan_deg``.
    turns : list of dict
        ``person``, ``start``, ``end`` (s), optional ``heard`` (False: a mouth talking unheard).
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(11.5, 4.5))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for p in people:
        c = colours[p["person"] % len(colours)]
        az = p["azimuth_world"]
        ax.axhline(az, color=c, lw=0.8, ls=":" if not p["has_face"] else "-", alpha=0.6)
        for d in turns:
            if d["person"] == p["person"]:
                heard = d.get("heard", True)
                ax.plot([d["start"], d["end"]], [az, az], color=c, lw=6 if heard else 2,
                        ls="-" if heard else "--", solid_capstyle="butt")
        kind = "face" if p["has_face"] else "no face"
        ax.text(0.0, az + 2, f"{p['name']} ({p['mode']}, {kind})", color=c, fontsize=8)
    t = [r["t"] for r in head_rows]
    pan = [r["pan_deg"] for r in head_rows]
    ax.plot(t, pan, color="k", lw=1.5, label="head pan")
    ax.fill_between(t, np.array(pan) - 35.5, np.array(pan) + 35.5, color="k", alpha=0.07,
                    label="camera field of view")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("azimuth in the room (deg, + left)")
    ax.set_title(title or "talkers' directions and speaking turns")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    try:
        return save(fig, path, dpi=110, fmt="png")
    finally:
        plt.close(fig)
