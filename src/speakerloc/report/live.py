"""The figures of a live run (``speakerloc run``): ``trajectory.png``, ``map.png`` (with ``map.npz``)
and, for a track-driven controller, ``tracks.png``."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..atomic import atomic_path
from ..audio.attention import MAP_AZIMUTH_DEG
from .attention import plot_map
from .policy import plot_trajectory
from .tracks import plot_tracks

__all__ = ["write_run_figures", "tracks_figure"]


def write_run_figures(folder, records: list[dict], maps: list, *, truth=None, title: str = "") -> dict:
    """``trajectory.png``, ``map.png`` and ``map.npz`` of a run's step records and maps.

    Parameters
    ----------
    records : list of dict
        The loop's step records (``t``, ``pan``, ``centred``, ``azimuth_world``).
    maps : list of ndarray or None
        The attention map of each step (None where there was none yet).
    truth : object, optional
        ``people()`` and ``speaking(t)`` of a simulated scene (drawn beside the head).

    Returns
    -------
    dict
        ``trajectory``, ``map``, ``map_data``: the paths written.
    """
    folder = Path(folder)
    t = np.array([r["t"] for r in records], dtype=np.float64)
    pan = np.array([r["pan"] for r in records], dtype=np.float64)
    out = {}
    people, speaking = [], np.zeros((t.size, 0), dtype=bool)
    if truth is not None:
        people = list(truth.people())
        speaking = np.asarray(truth.speaking(t), dtype=bool).reshape(t.size, -1)
    trace = {"t": t, "pan": pan, "people": people, "speaking": speaking,
             "centred": np.array([bool(r["centred"]) for r in records])}
    out["trajectory"] = str(plot_trajectory(
        trace, folder / "trajectory.png",
        title=f"{title}: head pan (dots: a face centred, as perceived)"))
    post = np.full((t.size, MAP_AZIMUTH_DEG.size), np.nan, dtype=np.float32)
    for i, m in enumerate(maps):
        if m is not None:
            post[i] = m
    az = np.array([np.nan if r["azimuth_world"] is None else r["azimuth_world"] for r in records])
    res = SimpleNamespace(t=t, posterior=post, azimuth_grid_deg=MAP_AZIMUTH_DEG, azimuth_world=az, pan_deg=pan,
                          frame_length=1, sr=1)
    true_az = None
    if people:
        true_az = [p["azimuth_world"] for p in people if abs(p["azimuth_world"]) <= 180]
    out["map"] = str(plot_map(res, folder / "map.png", true_azimuth_world=true_az,
                              title=f"{title}: attention map over time (one column per step)"))
    with atomic_path(folder / "map.npz") as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, t=t, posterior=post, azimuth_grid_deg=MAP_AZIMUTH_DEG, pan_deg=pan)
    out["map_data"] = str(folder / "map.npz")
    return out


def tracks_figure(folder, controller, truth=None) -> Path | None:
    """``tracks.png`` of a track-driven controller's history (its ``history`` and ``maps``);
    None for a controller that keeps none."""
    hist = getattr(controller, "history", None)
    if not hist:
        return None
    t = np.array([h[0] for h in hist])
    maps = getattr(controller, "maps", None)
    true_az = speaking = None
    if truth is not None:
        try:
            true_az = [p["azimuth_world"] for p in truth.people()]
            speaking = np.asarray(truth.speaking(t), dtype=bool).reshape(t.size, -1)
        except (AttributeError, TypeError, KeyError):
            true_az = speaking = None
    return plot_tracks(Path(folder) / "tracks.png", t, np.asarray(maps) if maps and len(maps) == t.size else None,
                       hist, pan_deg=[h[1] for h in hist], true_azimuth_world=true_az, speaking=speaking)
