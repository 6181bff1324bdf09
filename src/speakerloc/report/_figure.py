"""What every figure module of :mod:`speakerloc.report` needs: pyplot on the Agg backend, and an
atomic save (written as ``.part`` then renamed, so a crash never leaves half a figure)."""

from __future__ import annotations

import os
from pathlib import Path


def pyplot(*, force: bool = False):
    """``matplotlib.pyplot`` with the non-interactive Agg backend (``force``: switch even if
    another backend was chosen)."""
    import matplotlib

    matplotlib.use("Agg", force=force)
    import matplotlib.pyplot as plt

    return plt


def save(fig, path, *, dpi: int, fmt: str | None = None) -> Path:
    """Save ``fig`` to ``path`` atomically (format ``fmt``, default from the suffix, else PNG)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    fmt = fmt or path.suffix.lstrip(".").lower() or "png"
    try:
        fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
