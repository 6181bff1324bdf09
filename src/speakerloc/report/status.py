"""The status line of a live run (``speakerloc run``): one line per step record, on a terminal or in a log."""

from __future__ import annotations

import sys

from rich.console import Console
from rich.live import Live

__all__ = ["status_text", "StatusLine"]


def status_text(rec: dict, *, rate_hz: float | None = None, rtf: float | None = None) -> str:
    """The one-line status of a step record: t, head, L, faces, centred face's R_corr, action."""
    rc = rec.get("centred_r_corr")
    parts = [
        f"t {rec['t']:7.2f} s", f"head pan {rec['pan']:+6.1f}° tilt {rec['tilt']:+5.1f}°",
        f"L {rec['label'] or '-':>9s}", f"faces {len(rec['faces'])}",
        f"centred R_corr {'-' if rc is None else f'{rc:+.2f}':>5s}", f"action {rec['action_name']:>7s}",
    ]
    if rate_hz is not None:
        parts.append(f"{rate_hz:4.1f} steps/s")
    if rtf is not None:
        parts.append(f"RTF {rtf:4.2f}")
    return " | ".join(parts)


class StatusLine:
    """``mode="live"``: a rich Live line on a terminal; ``"lines"``: a plain line every ``every_s``
    of robot time; ``"none"``: nothing."""

    def __init__(self, mode: str, every_s: float = 1.0, stream=None):
        self.mode, self.every_s = mode, float(every_s)
        self.stream = stream if stream is not None else sys.stderr
        self._live = None
        self._next = 0.0
        if mode == "live":
            self._live = Live("", console=Console(file=self.stream), refresh_per_second=8, transient=False)
            self._live.start()

    def update(self, rec: dict, **kw) -> None:
        if self.mode == "none":
            return
        text = status_text(rec, **kw)
        if self._live is not None:
            self._live.update(text)
        elif rec["t"] >= self._next:
            self._next = rec["t"] + self.every_s
            print(text, file=self.stream, flush=True)

    def stop(self) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None
