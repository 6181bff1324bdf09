"""What every figure module of :mod:`speakerloc.report` needs: pyplot on the Agg backend, and an
atomic save (:mod:`speakerloc.atomic`, so a crash never leaves half a figure)."""

from __future__ import annotations

from pathlib import Path

from ..atomic import atomic_path


def pyplot(*, force: bool = False):
    """``matplotlib.pyplot`` with the non-interactive Agg backend (``force``: switch even if
    another backend was chosen)."""
    import matplotlib  # loaded on first use: the CLI and the modules that only read data start without it

    matplotlib.use("Agg", force=force)
    import matplotlib.pyplot as plt

    return plt


def save(fig, path, *, dpi: int, fmt: str | None = None) -> Path:
    """Save ``fig`` to ``path`` atomically (format ``fmt``, default from the suffix, else PNG)."""
    path = Path(path)
    fmt = fmt or path.suffix.lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight")
    return path
