"""Label quality of a self-supervised collection, from the simulator's truth (metadata only).

The collector (:mod:`speakerloc.selfsup.collector`) never reads ground truth. After a simulated
scene has been run, :func:`attach_truth` asks the simulator who was really talking during each
kept chunk and where that person was relative to the head pose at the time; the dataset keeps
that in its separate ``truth`` group, which training never reads. :func:`label_quality` then
summarises it:

``label_mae_deg``        mean |label azimuth − true azimuth of the true speaker| (deg, wrapped)
``label_median_deg``     its median
``wrong_person_share``   share of labels pointing at someone else than the loudest talker of
                         the chunk (e.g. the fixated face belongs to the next talker after a turn
                         change); chunks in which nobody talked count as wrong too
``no_speaker_share``     share of labels whose chunk holds no talker's voice at all
``elevation_mae_deg``    the same for elevation

References
----------
Gonzalez-Billandon et al. (2020), Sec. V-B (accuracy of the self-labelled dataset).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..angles import wrap_deg
from ..dataset import Dataset

__all__ = ["attach_truth", "label_quality", "quality_of_arrays"]


def attach_truth(robot, evidence, *, sr: int, t_offset: float = 0.0) -> dict | None:
    """Truth of each labelled chunk, as the dataset's ``truth`` columns; None without a simulator.

    Parameters
    ----------
    robot : Robot
        A simulated robot exposes ``ground_truth`` (:class:`speakerloc.robot.sim.GroundTruth`);
        any other body returns None (no truth is known).
    evidence : sequence of Evidence
        Labelled chunks (``t`` on the collection clock, ``x`` at the evidence rate).
    sr : int
        The evidence rate (Hz), which gives each chunk's duration.
    t_offset : float
        The scene's start on the collection clock (subtracted from ``t``).

    Returns
    -------
    dict of arrays (n,) or None
        ``azimuth_deg``, ``elevation_deg`` (true ego direction of the true speaker for the head
        pose at the chunk's centre; NaN when nobody talked), ``speaker_id`` (-1 when nobody
        talked) and ``labelled_id`` (the fixated face's track id, which the simulator's camera
        gives as the person's index).
    """
    gt = getattr(robot, "ground_truth", None)
    if gt is None or not evidence:
        return None
    out = {"azimuth_deg": [], "elevation_deg": [], "speaker_id": [], "labelled_id": []}
    for ev in evidence:
        dur = ev.x.shape[-1] / float(sr)
        t0 = ev.t - t_offset
        level = gt.voice_level(t0, t0 + dur)
        who = int(np.argmax(level)) if level.size and float(np.max(level)) > 0 else -1
        if who >= 0:
            st = gt.at(t0 + dur / 2)
            p = st.people[who]
            az, el = float(p.azimuth_ego), float(p.elevation_ego)
        else:
            az = el = math.nan
        out["azimuth_deg"].append(az)
        out["elevation_deg"].append(el)
        out["speaker_id"].append(who)
        out["labelled_id"].append(int(ev.labelled_id))
    return {k: np.asarray(v) for k, v in out.items()}


def quality_of_arrays(label_az, label_el, truth: dict) -> dict:
    """Quality numbers (see the module docstring) of labels against truth columns."""
    la, le = np.asarray(label_az, float), np.asarray(label_el, float)
    present = np.asarray(truth.get("present", np.ones(la.size, bool)), bool)
    spk = np.asarray(truth["speaker_id"])
    lab = np.asarray(truth["labelled_id"])
    taz, tel = np.asarray(truth["azimuth_deg"], float), np.asarray(truth["elevation_deg"], float)
    n = int(present.sum())
    out = {"n_labels": int(la.size), "n_with_truth": n, "label_mae_deg": None, "label_median_deg": None,
           "label_p95_deg": None, "elevation_mae_deg": None, "wrong_person_share": None,
           "no_speaker_share": None, "label_mae_right_person_deg": None}
    if n == 0:
        return out
    m = present & np.isfinite(taz)
    if m.any():
        err = np.abs(wrap_deg(la[m] - taz[m]))
        out["label_mae_deg"] = round(float(err.mean()), 3)
        out["label_median_deg"] = round(float(np.median(err)), 3)
        out["label_p95_deg"] = round(float(np.percentile(err, 95)), 3)
        out["elevation_mae_deg"] = round(float(np.mean(np.abs(le[m] - tel[m]))), 3)
        right = m & (spk == lab)
        if right.any():
            out["label_mae_right_person_deg"] = round(float(np.mean(np.abs(wrap_deg(la[right] - taz[right])))), 3)
    out["wrong_person_share"] = round(float(np.mean(spk[present] != lab[present])), 4)
    out["no_speaker_share"] = round(float(np.mean(spk[present] < 0)), 4)
    return out


def label_quality(dataset) -> dict:
    """Label quality of a dataset folder (or open Dataset) from its truth group."""
    ds = dataset if isinstance(dataset, Dataset) else Dataset.open(Path(dataset), "r")
    a = ds.arrays(fields=("azimuth_deg", "elevation_deg", "truth"))
    return quality_of_arrays(a["azimuth_deg"], a["elevation_deg"], a["truth"])
