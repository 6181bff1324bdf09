"""``--pan-track``: the head's pan over time, as a CSV file or inline (``attend``, ``simulate``)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["read_pan_track", "parse_pan_track", "pan_commands", "is_inline"]


def parse_pan_track(text: str | None) -> list[tuple[float, float, float]]:
    """Parse ``"T:PAN[:TILT],..."`` (s, deg, deg) into sorted head commands.

    Example: ``"0:0,2:30,6:-30:10"`` turns to 30° at 2 s, then to (−30°, 10°) at 6 s.
    """
    if not text:
        return []
    out = []
    for item in text.split(","):
        parts = item.strip().split(":")
        if len(parts) not in (2, 3):
            raise InputError(f"--pan-track item {item!r}: expected T:PAN or T:PAN:TILT (seconds:degrees)")
        try:
            vals = [float(p) for p in parts]
        except ValueError as exc:
            raise InputError(f"--pan-track item {item!r}: expected numbers, e.g. 2.5:30") from exc
        if not all(np.isfinite(vals)) or vals[0] < 0:
            raise InputError(f"--pan-track item {item!r}: time must be >= 0 and values finite")
        out.append((vals[0], vals[1], vals[2] if len(vals) == 3 else 0.0))
    return sorted(out)


def read_pan_track(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a pan track CSV with columns ``t`` (s) and ``pan_deg`` (deg, positive left).

    Returns
    -------
    t, pan_deg : ndarray, shape (rows,)
        ``t`` strictly increasing.

    Raises
    ------
    InputError
        Missing file or columns, non-numeric or non-finite values, no rows, ``t`` not increasing.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"--pan-track {path} does not exist; expected a CSV with columns t,pan_deg or inline T:PAN[:TILT],...")
    try:
        return _read_pan_rows(path)
    except (UnicodeDecodeError, csv.Error) as exc:  # a binary file or a broken quote
        raise InputError(f"--pan-track {path.name} is not a text CSV ({exc}); expected columns t,pan_deg") from exc


def _read_pan_rows(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        cols = [c.strip() for c in (reader.fieldnames or [])]
        if "t" not in cols or "pan_deg" not in cols:
            raise InputError(f"--pan-track {path.name} has columns {cols}; expected a header with t,pan_deg")
        ts, ps = [], []
        for line, row in enumerate(reader, start=2):
            row = {k.strip(): v for k, v in row.items() if k is not None}
            try:
                t, p = float(row["t"]), float(row["pan_deg"])
            except (TypeError, ValueError) as exc:
                raise InputError(
                    f"--pan-track {path.name} line {line}: t={row.get('t')!r}, pan_deg={row.get('pan_deg')!r} "
                    "are not numbers"
                ) from exc
            if not (np.isfinite(t) and np.isfinite(p)):
                raise InputError(f"--pan-track {path.name} line {line}: values must be finite, got t={t}, pan_deg={p}")
            ts.append(t)
            ps.append(p)
    if not ts:
        raise InputError(f"--pan-track {path.name} has no rows; expected at least one t,pan_deg row")
    t, p = np.array(ts), np.array(ps)
    if np.any(np.diff(t) <= 0):
        raise InputError(f"--pan-track {path.name}: t must be strictly increasing (s)")
    return t, p


def is_inline(text) -> bool:
    """An inline ``T:PAN[:TILT],...`` track rather than the name of a CSV file."""
    text = str(text)
    return ":" in text and not Path(text).exists() and not text.lower().endswith(".csv")


def pan_commands(text) -> list[tuple[float, float, float]]:
    """``--pan-track`` as sorted ``(t, pan, tilt)`` head commands, from either form (a CSV's tilt is 0)."""
    if text is None or str(text) == "":
        return []
    if is_inline(text):
        return parse_pan_track(str(text))
    t, p = read_pan_track(text)
    return [(float(a), float(b), 0.0) for a, b in zip(t, p, strict=True)]
