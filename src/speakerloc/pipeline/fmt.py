"""How the demo's report writes its numbers (shared by the stages and the headline table)."""

from __future__ import annotations

__all__ = ["pct", "deg", "lookup"]


def pct(v) -> str:
    """A share as a whole percentage; ``—`` for a number that is not there."""
    return "—" if v is None else f"{100 * float(v):.0f} %"


def deg(v) -> str:
    """An angle to a tenth of a degree; ``—`` for a number that is not there."""
    return "—" if v is None else f"{float(v):.1f}°"


def lookup(d, *keys):
    """``d[k0][k1]...``, or None where a key (or a dict on the way) is missing."""
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d
