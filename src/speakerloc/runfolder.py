"""``runs/<name>/``: the folder a run writes, and the JSON it holds (layer 0, beside :mod:`speakerloc.atomic`).

:class:`RunFolder` is the folder of a live run (``speakerloc run``): ``config.json`` (written when it
opens and again at the end with the summary folded in), ``steps.jsonl`` (one line per step, each
written and flushed whole, so the log is always a sequence of complete lines) and
``summary.json``; every file but the streamed log is written atomically. The figures of the run
are :func:`speakerloc.report.live.write_run_figures`'s.

:func:`write_json` is the JSON every run folder holds (the demo's ``config.json`` and
``metrics.json`` too): NumPy numbers and arrays and paths as plain JSON, written atomically;
:func:`finite` turns the NaN and inf that strict JSON has no room for into ``null``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from .atomic import write_text
from .errors import InputError

__all__ = ["RunFolder", "json_default", "finite", "write_json"]


def json_default(o):
    """``json.dumps(default=...)`` for what a run records: NumPy scalars and arrays, paths; else ``str``."""
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def finite(v):
    """A JSON-able copy of ``v`` with inf/NaN as ``None`` (a number that is not there says so)."""
    if isinstance(v, dict):
        return {str(k): finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [finite(x) for x in v]
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def write_json(path, obj, *, strict: bool = True) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically (:mod:`speakerloc.atomic`).

    ``strict``: NaN and inf raise ValueError and nothing is written (pass the document through
    :func:`finite` first); ``strict=False`` writes them as JavaScript does (``NaN``).
    """
    return write_text(Path(path), json.dumps(obj, indent=1, default=json_default, allow_nan=not strict) + "\n")


class RunFolder:
    """``runs/<name>/`` of a live run: config, a JSON-lines log of every step, the summary.

    Parameters
    ----------
    path : path
        The run folder (created; must not hold another run unless ``overwrite``).
    config : dict
        What the run was started with (JSON-able).
    """

    def __init__(self, path, config: dict, *, overwrite: bool = False):
        self.path = Path(path)
        if (self.path / "config.json").exists() and not overwrite:
            raise InputError(f"run folder {self.path} already holds a run; choose another --name or --overwrite")
        self.path.mkdir(parents=True, exist_ok=True)
        self.config = dict(config)
        write_json(self.path / "config.json", self.config, strict=False)
        self._log = open(self.path / "steps.jsonl", "w")
        self.closed = False

    def log(self, record: dict) -> None:
        self._log.write(json.dumps(record, default=json_default) + "\n")
        self._log.flush()

    def close(self, summary: dict) -> dict:
        """Flush the log, write the summary and the config with the summary folded in.

        Returns the paths written (``config``, ``log``, ``summary``); ``{}`` when already closed.
        """
        if self.closed:
            return {}
        self.closed = True
        self._log.flush()
        os.fsync(self._log.fileno())
        self._log.close()
        write_json(self.path / "summary.json", summary, strict=False)
        self.config["summary"] = summary
        write_json(self.path / "config.json", self.config, strict=False)
        return {"config": str(self.path / "config.json"), "log": str(self.path / "steps.jsonl"),
                "summary": str(self.path / "summary.json")}
