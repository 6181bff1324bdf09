"""What the demo's stages share: a stage's result, the run's context and its progress bars."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
)

__all__ = ["StageResult", "Bars", "RunContext"]


@dataclass
class StageResult:
    """What a stage returns: its metrics and its part of the report."""

    stage: str
    metrics: dict = field(default_factory=dict)
    figures: list[tuple[str, Path]] = field(default_factory=list)  # (caption, png in the run folder)
    text: str = ""
    tables: list[tuple[str, list[str], list[list]]] = field(default_factory=list)
    seconds: float = 0.0
    status: str = "ok"  # "ok" | "failed" | "skipped"
    error: str = ""


class Bars:
    """Progress bars for the stages (a rich Progress on stderr; silent when disabled)."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self._prog = None

    def __enter__(self):
        if self.enabled:
            self._prog = Progress(SpinnerColumn(), TextColumn("{task.description:<34}"), BarColumn(),
                                  MofNCompleteColumn(), TimeElapsedColumn(),
                                  console=Console(stderr=True))
            self._prog.start()
        return self

    def __exit__(self, *exc):
        if self._prog is not None:
            self._prog.stop()
            self._prog = None

    def task(self, description: str, total: float | None = None) -> Callable:
        """A new bar; returns ``update(done, total=None)``."""
        if self._prog is None:
            return lambda done, total=None: None
        tid = self._prog.add_task(description, total=total)

        def update(done, total=None):
            kw = {"completed": done}
            if total is not None:
                kw["total"] = total
            self._prog.update(tid, **kw)

        return update

    def log(self, text: str) -> None:
        if self._prog is not None:
            self._prog.console.print(text, highlight=False)


@dataclass
class RunContext:
    """Objects shared between the stages of one run (each stage can rebuild its own)."""

    bars: Bars = field(default_factory=lambda: Bars(False))
    objects: dict = field(default_factory=dict)
    results: dict = field(default_factory=dict)  # stage name -> StageResult
