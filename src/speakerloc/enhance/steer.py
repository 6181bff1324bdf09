"""Where to steer: the attended direction over time, from a track file or the live loop's state.

A track file is JSON in one of three shapes:

* ``{"t": [...], "azimuth_ego": [...]}`` — the direction over time (s, deg);
* a list of track states (``speakerloc.tracking.Track.to_dict()`` rows: ``id``, ``t``,
  ``azimuth_ego``, and optionally ``active`` / ``talking``), or ``{"tracks": [...]}`` holding one;
  ``track_id`` picks a track, by default the one heard talking (else active) in most rows.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputError
from .core import check_azimuth


def read_track(path, *, track_id: int | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Read the attended direction over time from a track JSON file.

    Returns
    -------
    t : ndarray, shape (n,)
        Times (s), non-decreasing.
    azimuth_ego : ndarray, shape (n,)
        Directions (deg, head frame, positive left).
    info : dict
        Which track was used and why.

    Raises
    ------
    InputError
        Missing or malformed file, unknown track id, no rows, values out of range.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"track file {path} does not exist; expected JSON with t and azimuth_ego")
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"track file {path.name} is not valid JSON: {exc}") from exc
    return parse_track(doc, track_id=track_id, name=path.name)


def parse_track(doc, *, track_id: int | None = None, name: str = "track") -> tuple[np.ndarray, np.ndarray, dict]:
    """:func:`read_track` on an already parsed JSON document."""
    if isinstance(doc, dict) and "t" in doc and "azimuth_ego" in doc:
        t, a = _floats(doc["t"], f"{name}: t"), _floats(doc["azimuth_ego"], f"{name}: azimuth_ego")
        if t.shape != a.shape:
            raise InputError(f"{name}: t has {t.size} values, azimuth_ego {a.size}; expected equal")
        info = {"source": "t/azimuth_ego series"}
    else:
        rows = doc.get("tracks") if isinstance(doc, dict) else doc
        if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
            raise InputError(
                f"{name}: expected {{'t': [...], 'azimuth_ego': [...]}} or a non-empty list of track "
                "rows with id, t, azimuth_ego"
            )
        for i, r in enumerate(rows):
            if not {"t", "azimuth_ego"} <= set(r):
                raise InputError(f"{name}: row {i} lacks t or azimuth_ego (has {sorted(r)})")
        ids = sorted({r.get("id", 0) for r in rows})
        if track_id is None:
            def score(i):
                mine = [r for r in rows if r.get("id", 0) == i]
                return (sum(bool(r.get("talking")) for r in mine), sum(bool(r.get("active", True)) for r in mine))

            track_id = max(ids, key=score)
            why = "talking in most rows"
        elif track_id not in ids:
            raise InputError(f"{name}: no track with id {track_id}; ids present: {ids}")
        else:
            why = "asked for"
        mine = sorted((r for r in rows if r.get("id", 0) == track_id), key=lambda r: float(r["t"]))
        t = _floats([r["t"] for r in mine], f"{name}: t")
        a = _floats([r["azimuth_ego"] for r in mine], f"{name}: azimuth_ego")
        info = {"source": "track rows", "track_id": track_id, "chosen": why, "ids": ids}
    if t.size == 0:
        raise InputError(f"{name}: no rows")
    if np.any(np.diff(t) < 0):
        raise InputError(f"{name}: t must be non-decreasing (s)")
    check_azimuth(a, name=f"{name}: azimuth_ego")
    return t, a, info | {"rows": int(t.size)}


def _floats(v, what: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be numbers") from exc
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what} contains NaN or inf")
    return a
