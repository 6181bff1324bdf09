"""The evaluation's scores: per-segment errors of each method, their summary, and the scoring loop."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..angles import mirror_to_front, wrap_deg
from ..atomic import write_text
from ..audio.doa import Localiser
from ..errors import InputError
from .segments import Segment

__all__ = ["SUMMARY_KEYS", "MethodScores", "EvaluationResult", "front_back_confusion", "score_localisers"]


#: The keys of one method's summary, in order (the ``--json`` contract).
SUMMARY_KEYS = ("mae_deg", "within_5", "within_10", "front_back", "ms_per_segment", "n")


@dataclass(frozen=True, eq=False)
class MethodScores:
    """Per-segment results of one method, and their summary.

    Attributes
    ----------
    name : str
    true_azimuth_deg, estimate_deg : ndarray, shape (n,)
        Truth and estimate (deg, ego, positive left).
    error_deg : ndarray, shape (n,)
        Absolute front-hemifield error (deg).
    front_back : ndarray of bool, shape (n,)
        Front/back confusion per segment.
    ms : ndarray, shape (n,)
        Time of each ``locate`` call (ms).
    files : tuple of str; start_s : ndarray, shape (n,)
        Where each segment came from.
    """

    name: str
    true_azimuth_deg: np.ndarray
    estimate_deg: np.ndarray
    error_deg: np.ndarray
    front_back: np.ndarray
    ms: np.ndarray
    files: tuple[str, ...] = ()
    start_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n(self) -> int:
        return int(self.error_deg.size)

    def summary(self) -> dict:
        """The six summary numbers (keys :data:`SUMMARY_KEYS`)."""
        if self.n == 0:
            raise InputError(f"method {self.name!r} scored no segment; nothing to summarise")
        e = self.error_deg
        return {
            "mae_deg": round(float(np.mean(e)), 3),
            "within_5": round(100.0 * float(np.mean(e <= 5.0)), 2),
            "within_10": round(100.0 * float(np.mean(e <= 10.0)), 2),
            "front_back": round(100.0 * float(np.mean(self.front_back)), 2),
            "ms_per_segment": round(float(np.mean(self.ms)), 3),
            "n": self.n,
        }

    def records(self) -> list[dict]:
        """Per-segment rows: truth, estimate, error, confusion, time, file, start."""
        return [
            {
                "true_azimuth_deg": float(t), "estimate_deg": round(float(est), 3),
                "error_deg": round(float(err), 3), "front_back": bool(fb), "ms": round(float(m), 3),
                "file": f, "start_s": round(float(s), 3),
            }
            for t, est, err, fb, m, f, s in zip(
                self.true_azimuth_deg, self.estimate_deg, self.error_deg, self.front_back, self.ms,
                self.files, self.start_s, strict=True,
            )
        ]


@dataclass(frozen=True, eq=False)
class EvaluationResult:
    """Scores of every method on the same segments, and the evaluation's configuration."""

    methods: dict[str, MethodScores]
    config: dict

    def to_dict(self, *, per_segment: bool = False) -> dict:
        """``{"methods": {NAME: summary}, "config": {...}}``; with ``per_segment``, also
        ``"segments": {NAME: [rows]}``."""
        out = {"methods": {k: m.summary() for k, m in self.methods.items()}, "config": self.config}
        if per_segment:
            out["segments"] = {k: m.records() for k, m in self.methods.items()}
        return out

    def save_json(self, path, *, per_segment: bool = True) -> Path:
        """Write :meth:`to_dict` as JSON, atomically (:mod:`speakerloc.atomic`)."""
        path = Path(path)
        write_text(path, json.dumps(self.to_dict(per_segment=per_segment), indent=2) + "\n")
        return path


def front_back_confusion(estimate_deg, truth_deg) -> np.ndarray:
    """True where an estimate is nearer the truth's front/back mirror image (``180° - θ``) than
    the truth. Angles in degrees; any shapes that broadcast."""
    est, tru = np.asarray(estimate_deg, float), np.asarray(truth_deg, float)
    d = np.abs(wrap_deg(est - tru))
    d_mirror = np.abs(wrap_deg(est - (180.0 - tru)))
    # On the interaural axis (±90°) the mirror is the truth itself: the margin absorbs rounding.
    return d_mirror < d - 1e-6


def score_localisers(
    segments: Iterable[Segment],
    localisers: dict[str, Localiser],
    *,
    total: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, MethodScores]:
    """Run every localiser on every segment.

    Parameters
    ----------
    segments : iterable of Segment
    localisers : dict name -> Localiser
    total : int, optional
        Number of segments, for ``progress``.
    progress : callable(done, total), optional
        Called after each segment.

    Returns
    -------
    dict name -> MethodScores
    """
    if not localisers:
        raise InputError("no localisation method to evaluate; expected at least one")
    rows: dict[str, list] = {k: [] for k in localisers}
    meta: list[tuple[float, str, float]] = []
    done = 0
    for seg in segments:
        for name, loc in localisers.items():
            t0 = time.perf_counter()
            est = loc.locate(seg.y, seg.sr)
            rows[name].append((est.azimuth_ego_deg, 1e3 * (time.perf_counter() - t0)))
        meta.append((seg.azimuth_deg, seg.file, seg.start_s))
        done += 1
        if progress is not None:
            progress(done, total if total is not None else done)
    truth = np.array([m[0] for m in meta], dtype=np.float64)
    files = tuple(m[1] for m in meta)
    starts = np.array([m[2] for m in meta], dtype=np.float64)
    out = {}
    for name, r in rows.items():
        est = np.array([v[0] for v in r], dtype=np.float64)
        ms = np.array([v[1] for v in r], dtype=np.float64)
        err = np.abs(mirror_to_front(est) - mirror_to_front(truth))
        out[name] = MethodScores(
            name, truth, est, err, front_back_confusion(est, truth), ms, files, starts
        )
    return out
