"""``speakerloc demo``: the whole loop in one run (``make demo``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from ..config import AttentionConfig
from ..errors import InputError
from ._app import app
from ._options import (
    FromConfig,
    Sync,
    attention_given,
    attention_options,
    json_option,
    quiet_option,
    runs_option,
    sync_option,
)


@app.command("demo")
@attention_options
def demo_cmd(
    ctx: typer.Context,
    quick: bool = typer.Option(False, "--quick", help="Every stage at toy sizes (about a minute; at most 3)."),
    train: bool = typer.Option(False, "--train", help="Train the head policy instead of loading the shipped one."),
    name: str | None = typer.Option(None, "--name", help="Run folder name under --runs (default: demo, or demo-quick)."),
    runs: Path = runs_option(),
    seed: int = typer.Option(FromConfig("speakerloc.pipeline:DemoConfig.seed"), "--seed",
                             help="Seed of the scene, the collection and the training."),
    stages: str | None = typer.Option(
        None, "--stages", help="Comma list of stages to run (scene,attention,sync,policy,collect,localiser,tracks); "
                               "the report is always written."),
    config: Path | None = typer.Option(None, "--config", help="A config.json of an earlier run to reproduce."),
    screenshot: bool = typer.Option(False, "--screenshot",
                                    help="Also open the report in headless Chromium and save report.png."),
    as_json: bool = json_option(help_text="Print metrics.json to stdout at the end."),
    quiet: bool = quiet_option(),
    sync: Sync = sync_option(),
    attention: AttentionConfig = None,
) -> None:
    """Build a scene, show the audio attention and who is talking, evaluate the head policy
    against the baselines, collect a self-labelled dataset with it, train the deep localiser on
    it and score it against the Bayesian map and GCC-PHAT and in the bypass mode; write
    runs/<name>/ (report.html, every figure as PNG, metrics.json, config.json with the attention
    every stage runs)."""
    # every stage's libraries (SciPy, torch, matplotlib) load from here: not at `speakerloc --help`
    from ..pipeline import DemoConfig, run_demo, screenshot_report

    root = runs
    if config is not None:
        # a reproduced run is the file's configuration: a preset or seed beside it would be
        # silently dropped, so say so instead (only --name may rename the run folder)
        # by name: typer ships its own copy of click, whose ParameterSource is another enum
        given = [f"--{p}" for p in ("quick", "train", "seed", "sync")
                 if getattr(ctx.get_parameter_source(p), "name", "") == "COMMANDLINE"]
        if attention_given(ctx):
            given.append("--attention-*")
        if given:
            raise InputError(f"--config {config} reproduces that run's configuration; {', '.join(given)} "
                             "cannot change it (edit the file, or drop --config)")
        if not config.is_file():
            raise InputError(f"--config {config}: no such file")
        try:
            d = json.loads(config.read_bytes().decode("utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"--config {config} is not JSON (a UTF-8 config.json): {exc}") from exc
        if not isinstance(d, dict) or not isinstance(d.get("demo", d), dict):
            raise InputError(f"--config {config}: expected a JSON object (a demo config.json), "
                             f"got {type(d).__name__}")
        try:
            cfg = DemoConfig.from_dict(d.get("demo", d))
        except (TypeError, ValueError, KeyError) as exc:  # InputError included: name the file
            raise InputError(f"--config {config} is not a demo configuration: {exc}") from exc
        if name is not None:
            cfg = DemoConfig.from_dict({**cfg.to_dict(), "name": name})
    else:
        kw = {"seed": seed, "train_policy": train}
        if name is not None:
            kw["name"] = name
        kw["attention"] = attention
        kw["sync"] = sync.value
        cfg = DemoConfig.quick(**kw) if quick else DemoConfig.full(**kw)
    want = None if stages is None else [s.strip() for s in stages.split(",") if s.strip()]
    progress = not quiet and not as_json and sys.stderr.isatty()

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    doc = run_demo(cfg, root=root, progress=progress, stages=want, log=log)
    out = Path(root) / cfg.name
    if screenshot:
        shot = screenshot_report(out / "report.html", out / "report.png")
        log(f"report.png: {shot['decoded']}/{shot['images']} figures decoded by Chromium")
    failed = [k for k, v in doc["stages"].items() if v["status"] != "ok"]
    if as_json:
        print(json.dumps(doc, indent=1))
    else:
        from rich.console import Console
        from rich.table import Table

        t = Table(title=f"{cfg.name} ({cfg.preset} preset) in {doc['wall_s']:.0f} s")
        for col in ("stage", "metric", "value", "compared with"):
            t.add_column(col)
        for h in doc["headlines"]:
            t.add_row(h["stage"], h["metric"], str(h["value"]), h["compared_with"])
        c = Console()
        c.print(t)
        c.print(f"report: {(out / 'report.html').resolve().as_uri()}")
    if failed:
        log(f"error: stage(s) {', '.join(failed)} did not finish; see {out / 'metrics.json'}")
        raise typer.Exit(1)
