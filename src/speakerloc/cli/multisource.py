"""``speakerloc train-multi-localiser`` and ``localise-sources``: the multi-source deep localiser."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from ..errors import InputError
from ._app import app
from ._checks import check_writable
from ._options import FromConfig, json_option, quiet_option

_CFG = "speakerloc.localiser.multisource:MultiTrainConfig"


@app.command("train-multi-localiser")
def train_multi_localiser(
    datasets: list[Path] = typer.Argument(..., help="Dataset folders of single-talker chunks (one head, one rate)."),
    out: Path = typer.Option(..., "--out", "-o", help="Model file to write (.pt); its provenance JSON goes beside it."),
    mixtures: int = typer.Option(FromConfig(f"{_CFG}.n_mixtures"), "--mixtures", min=16,
                                 help="Training mixtures made from the chunks (validation: --val-fraction of this)."),
    max_talkers: int = typer.Option(FromConfig(f"{_CFG}.max_talkers"), "--max-talkers", min=1,
                                    help="Mixtures of 1..N talkers (equal shares of 2..N, the rest single)."),
    epochs: int = typer.Option(FromConfig(f"{_CFG}.epochs"), "--epochs", min=1, help="Training epochs."),
    seed: int = typer.Option(FromConfig(f"{_CFG}.seed"), "--seed", help="Random seed (mixtures, torch)."),
    lr: float = typer.Option(FromConfig(f"{_CFG}.lr"), "--lr", help="Peak learning rate (one-cycle schedule)."),
    false_alarm: float = typer.Option(FromConfig(f"{_CFG}.false_alarm_rate"), "--false-alarm",
                                      help="Share of validation mixtures with a false peak the threshold is set to."),
    full_circle: bool = typer.Option(False, "--full-circle",
                                     help="Keep front and back apart (a head with pinna cues); default: fold onto the front."),
    time_limit: float = typer.Option(FromConfig(f"{_CFG}.time_limit_s"), "--time-limit",
                                     help="Stop training after this many seconds."),
    no_cues: bool = typer.Option(False, "--no-cues",
                                 help="GCC only: the level / spectral-shape cues zeroed (a free-field pair has no head shadow)."),
    no_swap: bool = typer.Option(False, "--no-swap", help="Do not swap the ears (label negated) of mixed chunks (an asymmetric head)."),
    remix_every: int = typer.Option(FromConfig(f"{_CFG}.remix_every"), "--remix-every", min=0,
                                    help="Fresh training mixtures every N epochs (0: one set)."),
    init_from: str = typer.Option(None, "--init-from",
                                  help="Start from a single-source localiser of the same head and features "
                                       "(model:icub or a train-localiser file)."),
    as_json: bool = json_option(),
    quiet: bool = quiet_option(),
) -> None:
    """Train the multi-source localiser on mixtures of a dataset's single-talker chunks (its labels only)."""
    from ..localiser.multisource import MultiTrainConfig, check_multi_config, train_multi

    if out.suffix != ".pt":
        raise InputError(f"--out must end in .pt, got {out}")
    check_writable(out, "--out")
    k = int(max_talkers)
    weights = (1.0,) if k == 1 else (0.2,) + (0.8 / (k - 1),) * (k - 1)
    cfg = MultiTrainConfig(datasets=tuple(str(d) for d in datasets), out=str(out), n_mixtures=mixtures,
                           max_talkers=k, talker_weights=weights, epochs=epochs, seed=seed, lr=lr,
                           false_alarm_rate=false_alarm, front_only=not full_circle, time_limit_s=time_limit,
                           init_from=init_from, use_cues=not no_cues, swap_ears=not no_swap,
                           remix_every=remix_every,
                           progress=not (quiet or as_json), command="speakerloc " + " ".join(sys.argv[1:]))
    check_multi_config(cfg)
    r = train_multi(cfg)
    res = {"model": str(r.model_path), "threshold": round(r.threshold, 4), "best_epoch": r.best_epoch,
           "validation": r.validation, "n_params": r.n_params, "model_bytes": r.model_path.stat().st_size,
           "train_seconds": round(r.train_seconds, 1)}
    if as_json:
        typer.echo(json.dumps(res, indent=2))
        return
    v = r.validation
    lines = ", ".join(f"{k} talker(s) P {c['precision']:.2f} R {c['recall']:.2f} F1 {c['f1']:.2f}"
                      for k, c in v.items() if k != "all")
    typer.echo(f"wrote {r.model_path} ({res['model_bytes'] / 1e6:.2f} MB, {r.n_params:,} parameters): threshold "
               f"{r.threshold:.3f} (calibrated), validation mixtures: {lines}")


@app.command("localise-sources")
def localise_sources_cmd(
    file: Path = typer.Argument(..., help="Binaural recording (2 channels, channel 0 = left ear)."),
    model: str = typer.Option("model:multi-icub", "--localiser",
                              help="Multi-source model: model:multi-icub (shipped) or a file from train-multi-localiser."),
    window: float = typer.Option(0.5, "--window", help="Window length (s)."),
    hop: float = typer.Option(0.25, "--hop", help="Hop between windows (s)."),
    threshold: float = typer.Option(None, "--threshold", help="Detection threshold in [0, 1] [default: the model's calibrated one]."),
    as_json: bool = json_option("the detections"),
) -> None:
    """Every talker heard in each window of a recording (the count is not given): azimuth and score."""
    from ..audio.io import load_audio
    from ..localiser.multisource import MultiSourceLocaliser

    if threshold is not None and not 0.0 <= threshold <= 1.0:
        raise InputError(f"--threshold must be in [0, 1], got {threshold}")
    loc = MultiSourceLocaliser.load(model)
    y, sr = load_audio(file, sr=None, channels=2)
    track = loc.localise(y, sr, win_s=window, hop_s=hop, threshold=threshold)
    if as_json:
        typer.echo(json.dumps({"file": str(file), "model": str(model), "threshold": loc.threshold if threshold is None
                               else threshold, "windows": [{"t": round(t, 4), "sources": [
                                   {"azimuth_deg": round(p.azimuth_deg, 2), "score": round(p.score, 4)} for p in ps]}
                                   for t, ps in track]}, indent=1))
        return
    for t, ps in track:
        typer.echo(f"{t:7.2f} s  " + ("  ".join(f"{p.azimuth_deg:+6.1f}° ({p.score:.2f})" for p in ps) or "—"))
