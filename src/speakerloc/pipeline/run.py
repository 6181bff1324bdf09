"""The demo's run: its stages in order (:data:`STAGES`) and :func:`run_demo`, which writes ``runs/<name>/``."""

from __future__ import annotations

import contextlib
import time
import traceback
import warnings
from collections.abc import Callable
from dataclasses import asdict
from importlib import metadata
from pathlib import Path

from ..errors import HeadLimitWarning, InputError, SofaConventionWarning, SpeakerlocError
from ..runfolder import finite, write_json
from .attention import stage_attention
from .collect import stage_collect
from .config import DemoConfig
from .context import Bars, RunContext, StageResult
from .localiser import stage_localiser
from .policy import stage_policy
from .report import headlines, stage_report
from .scene import stage_scene
from .sync import stage_sync
from .tracks import stage_tracks

__all__ = ["STAGES", "demo_warnings", "run_demo"]


@contextlib.contextmanager
def demo_warnings():
    """The warnings of a demo run, by category: a head command clamped at the neck limits
    (:class:`HeadLimitWarning`) is expected of every controller and not shown; a SOFA set's
    azimuth-sign correction (:class:`SofaConventionWarning`) is shown once for the whole run;
    every other warning shows as Python shows it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeadLimitWarning)
        warnings.simplefilter("once", SofaConventionWarning)
        yield


#: The stages in order, with the stages each needs.
STAGES: dict[str, tuple[Callable, tuple[str, ...]]] = {
    "scene": (stage_scene, ()),
    "attention": (stage_attention, ("scene",)),
    "sync": (stage_sync, ("scene",)),
    "policy": (stage_policy, ()),
    "collect": (stage_collect, ("policy",)),
    "localiser": (stage_localiser, ("collect",)),
    "tracks": (stage_tracks, ("scene",)),
}


def _relative(fig: Path, out: Path) -> str:
    try:
        return str(Path(fig).resolve().relative_to(out.resolve()))
    except ValueError:
        return str(fig)


def _metrics_doc(cfg: DemoConfig, ctx: RunContext, out: Path, *, final: bool, t0: float) -> dict:
    stages = {}
    for name, r in ctx.results.items():
        stages[name] = {"status": r.status, "seconds": round(r.seconds, 1), "metrics": finite(r.metrics),
                        "figures": [_relative(f, out) for _, f in r.figures]}
        if r.error:
            stages[name]["error"] = r.error
    return {"name": cfg.name, "preset": cfg.preset, "seed": cfg.seed, "complete": final,
            "wall_s": round(time.perf_counter() - t0, 1), "stages": stages}


def run_demo(cfg: DemoConfig, *, root="runs", progress: bool = True, stages=None,
             log: Callable[[str], None] | None = None) -> dict:
    """Run the demo into ``root/cfg.name`` and return the metrics document (also ``metrics.json``).

    A failing stage is recorded (status, error) and the stages that need it are skipped; the
    others still run, and the report says what failed.

    Parameters
    ----------
    cfg : DemoConfig
    root : path
        Folder of the runs (relative to the working directory by default).
    progress : bool
        Rich progress bars on stderr.
    stages : sequence of str, optional
        Run only these stages (and always the report).
    log : callable(str), optional
        One line per finished stage.
    """
    if not isinstance(cfg, DemoConfig):
        raise InputError(f"cfg must be a DemoConfig, got {type(cfg).__name__}")
    wanted = list(STAGES) if stages is None else [s for s in STAGES if s in set(stages)]
    unknown = set(stages or ()) - set(STAGES) - {"report"}
    if unknown:
        raise InputError(f"unknown stage(s) {sorted(unknown)}; expected some of {list(STAGES)}")
    out = Path(root) / cfg.name
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("metrics.json", "metrics.partial.json", "report.html"):
        (out / stale).unlink(missing_ok=True)
    write_json(out / "config.json", {"demo": cfg.to_dict(),
                                     "command": "speakerloc demo" + (" --quick" if cfg.preset == "quick" else ""),
                                     "speakerloc": _version()})
    t0 = time.perf_counter()
    with demo_warnings(), Bars(progress) as bars:
        ctx = RunContext(bars=bars)
        for name in wanted:
            fn, needs = STAGES[name]
            missing = [n for n in needs if n in ctx.results and ctx.results[n].status != "ok"]
            s0 = time.perf_counter()
            if missing:
                r = StageResult(name, status="skipped", error=f"needs the {', '.join(missing)} stage, which did not finish")
            else:
                try:
                    r = fn(cfg, out, ctx)
                except KeyboardInterrupt:
                    ctx.results[name] = StageResult(name, status="failed", error="interrupted",
                                                    seconds=time.perf_counter() - s0)
                    write_json(out / "metrics.partial.json", _metrics_doc(cfg, ctx, out, final=False, t0=t0))
                    raise
                except Exception as exc:  # a crash is recorded, not hidden: the report says so
                    kind = "" if isinstance(exc, SpeakerlocError) else f"{type(exc).__name__}: "
                    r = StageResult(name, status="failed", error=f"{kind}{exc}")
                    r.metrics["traceback"] = traceback.format_exc(limit=6)
            r.seconds = time.perf_counter() - s0
            ctx.results[name] = r
            write_json(out / "metrics.partial.json", _metrics_doc(cfg, ctx, out, final=False, t0=t0))
            msg = f"{name:<10} {r.status:<7} {r.seconds:6.1f} s" + (f"  {r.error}" if r.error else "")
            bars.log(msg)
            if log is not None and not progress:
                log(msg)
        s0 = time.perf_counter()
        rep = stage_report(cfg, out, ctx)
        rep.seconds = time.perf_counter() - s0
    ctx.results["report"] = rep
    doc = _metrics_doc(cfg, ctx, out, final=True, t0=t0)
    doc["headlines"] = [finite(asdict(h)) for h in headlines(cfg, ctx.results)]
    write_json(out / "metrics.json", doc)
    (out / "metrics.partial.json").unlink(missing_ok=True)
    return doc


def _version() -> str:
    try:
        return metadata.version("speakerloc")
    except metadata.PackageNotFoundError:
        return "unknown"
