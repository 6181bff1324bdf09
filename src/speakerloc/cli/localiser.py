"""``speakerloc render-dataset``, ``train-localiser`` and ``localise``: the deep localiser's commands."""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import typer

from ..config import MIC_DISTANCE_M
from ..data import data_path, noise_files, speech_files
from ..errors import InputError, SofaConventionWarning
from ._app import app
from ._checks import check_writable
from ._options import FromConfig, json_option, localiser_option, quiet_option

_TRAIN = "speakerloc.localiser.train:LocaliserTrainConfig"
_LOCALISE = "speakerloc.localiser.infer:DeepLocaliser.localise_file"
_RENDER = "speakerloc.dataset.render:render_dataset"


@app.command("train-localiser")
def train_localiser(
    dataset: Path = typer.Argument(..., help="Dataset folder (speakerloc.dataset)."),
    out: Path = typer.Option(..., "--out", "-o", help="Model file to write (.pt); curve JSON/PNG go beside it."),
    epochs: int = typer.Option(FromConfig(f"{_TRAIN}.epochs"), "--epochs", min=1, help="Training epochs."),
    seed: int = typer.Option(FromConfig(f"{_TRAIN}.seed"), "--seed", help="Random seed (numpy, torch, augmentation)."),
    batch_size: int = typer.Option(FromConfig(f"{_TRAIN}.batch_size"), "--batch-size", min=2,
                                   help="Samples per training batch."),
    lr: float = typer.Option(FromConfig(f"{_TRAIN}.lr"), "--lr", help="Peak learning rate (one-cycle schedule)."),
    augment_copies: int = typer.Option(FromConfig(f"{_TRAIN}.augment_copies"), "--augment-copies", min=0,
                                       help="Noisy, re-levelled copies per sample."),
    members: int = typer.Option(FromConfig(f"{_TRAIN}.members"), "--members", min=1,
                                help="Networks trained side by side; their posteriors are averaged."),
    clean: float = typer.Option(FromConfig(f"{_TRAIN}.clean_deg"), "--clean", min=1.0,
                                help="Label cleaning: refit without the self-labels a first fit disagrees with "
                                     "by more than this (deg)."),
    sigma_az: float = typer.Option(FromConfig(f"{_TRAIN}.sigma_az_deg"), "--sigma-az", min=0.5,
                                   help="Width (deg) of the Gaussian azimuth target."),
    itd_prior: bool = typer.Option(False, "--itd-prior",
                                   help="A physical prior: the network learns a residual over the GCC read at each "
                                        "direction's head-model delay (from the dataset's microphone distance)."),
    itd_prior_head: str = typer.Option(FromConfig(f"{_TRAIN}.itd_prior_head"), "--itd-prior-head",
                                       help="Head model of --itd-prior: free-field (a bare pair) or spherical "
                                            "(Woodworth; a head that shadows)."),
    val_fraction: float = typer.Option(FromConfig(f"{_TRAIN}.val_fraction"), "--val-fraction",
                                       help="Most recent share of samples kept for validation."),
    time_limit: float = typer.Option(FromConfig(f"{_TRAIN}.time_limit_s"), "--time-limit",
                                     help="Stop training after this many seconds."),
    max_samples: int = typer.Option(FromConfig(f"{_TRAIN}.max_samples"), "--max-samples",
                                    help="Use only the first N samples."),
    as_json: bool = json_option(),
    quiet: bool = quiet_option(),
) -> None:
    """Train the deep localiser on a dataset's labels (never on its truth group)."""
    # torch: not at `speakerloc --help`
    from ..localiser.train import LocaliserTrainConfig, check_config, train

    if out.suffix != ".pt":
        raise InputError(f"--out must end in .pt, got {out}")
    check_writable(out, "--out")
    cfg = LocaliserTrainConfig(dataset=str(dataset), out=str(out), seed=seed, epochs=epochs, batch_size=batch_size,
                      lr=lr, augment_copies=augment_copies, members=members, sigma_az_deg=sigma_az,
                      clean_deg=clean, itd_prior=itd_prior, itd_prior_head=itd_prior_head,
                      val_fraction=val_fraction,
                      time_limit_s=time_limit, max_samples=max_samples, progress=not (quiet or as_json),
                      command="speakerloc " + " ".join(sys.argv[1:]))
    check_config(cfg)  # before the dataset is read: --lr nan / -1 / 1e8 and the like
    r = train(cfg)
    res = {"model": str(r.model_path), "curve_json": str(r.curve_json),
           "curve_png": None if r.curve_png is None else str(r.curve_png), "best_epoch": r.best_epoch,
           "best_val_mae_deg": round(r.best_val_mae_deg, 3), "epochs_run": len(r.curve),
           "n_params": r.n_params, "model_bytes": r.model_path.stat().st_size,
           "train_seconds": round(r.train_seconds, 1)}
    if as_json:
        typer.echo(json.dumps(res, indent=2))
        return
    from rich.console import Console

    Console().print(
        f"wrote [bold]{r.model_path}[/] ({res['model_bytes'] / 1e6:.2f} MB, {r.n_params:,} parameters): "
        f"best epoch {r.best_epoch}, validation MAE {r.best_val_mae_deg:.2f}°, "
        f"{r.train_seconds:.0f} s of training; curve in {r.curve_png or r.curve_json}"
    )


@app.command("localise")
def localise(
    file: Path = typer.Argument(..., help="Binaural recording (2 channels, channel 0 = left ear)."),
    model: str = localiser_option(..., "The deep localiser"),
    hop: float = typer.Option(FromConfig(f"{_LOCALISE}(hop_s)"), "--hop", help="Hop between windows (s)."),
    window: float = typer.Option(FromConfig(f"{_LOCALISE}(win_s)"), "--window", help="Window length (s)."),
    as_json: bool = json_option("the track"),
) -> None:
    """Azimuth and elevation over time from a binaural recording (any sample rate)."""
    # torch: not at `speakerloc --help`
    from ..localiser.infer import SILENT_REASON, DeepLocaliser

    loc = DeepLocaliser.load(model)
    track = loc.localise_file(file, hop_s=hop, win_s=window)
    if as_json:
        typer.echo(json.dumps({"file": str(file), "model": str(model), "sr_model": loc.sr,
                               "head": loc.head, "window_s": window, "hop_s": hop,
                               **track.to_dict()}, indent=1, allow_nan=False))
        return
    from rich.console import Console
    from rich.table import Table

    def fmt(v, spec):
        return format(v, spec) if np.isfinite(v) else "—"

    console = Console()
    # A table per 500 rows: rich holds a whole table in memory before it prints it.
    for lo in range(0, len(track), 500):
        t = Table(title=f"{file.name} · {Path(model).name} ({loc.head}, {loc.sr} Hz)" if lo == 0 else None)
        for col in ("time (s)", "azimuth (°)", "elevation (°)", "confidence", "level (dBFS)"):
            t.add_column(col, justify="right")
        for i in range(lo, min(lo + 500, len(track))):
            t.add_row(f"{track.times[i]:.2f}", fmt(track.azimuth_deg[i], "+.1f"),
                      fmt(track.elevation_deg[i], "+.1f"), fmt(track.confidence[i], ".2f"),
                      f"{track.level_db[i]:.1f}")
        console.print(t)
    if track.n_undefined:
        console.print(f"{track.n_undefined} of {len(track)} window(s) without an estimate (—): {SILENT_REASON}")


@app.command("render-dataset")
def render_dataset_cmd(
    out: Path = typer.Argument(..., help="Dataset folder to create."),
    sofa: Path = typer.Option(None, "--sofa", help="SOFA HRIR/BRIR set (default: the Surrey 48 kHz BRIRs)."),
    exclude: str = typer.Option(None, "--exclude", help="Comma list of speech file names to leave out (held-out voices)."),
    only: str = typer.Option(None, "--only", help="Comma list of speech file names to use (default: all)."),
    snr: float = typer.Option(FromConfig(f"{_RENDER}(snr_db)"), "--snr", help="Diffuse-noise SNR per chunk (dB)."),
    chunk: float = typer.Option(FromConfig(f"{_RENDER}(chunk_s)"), "--chunk", help="Chunk length (s)."),
    hop: float = typer.Option(FromConfig(f"{_RENDER}(hop_s)"), "--hop", help="Hop between chunks (s)."),
    seconds: float = typer.Option(None, "--seconds", help="Use only the first N seconds of each voice."),
    mic_distance: float = typer.Option(MIC_DISTANCE_M, "--mic-distance",
                                       help="Ear distance of the head (m), metadata (the iCub's by default)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the noise excerpts and levels."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing dataset at OUT."),
    quiet: bool = quiet_option(),
) -> None:
    """A ground-truth dataset: the shared real speech rendered at every measured direction, in noise."""
    # rich, SciPy and h5py: not at `speakerloc --help`
    from rich.progress import Progress

    from ..audio.hrir import load_sofa
    from ..audio.io import load_audio
    from ..dataset import render_dataset

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SofaConventionWarning)  # the Surrey sign correction is expected
        hr = load_sofa(sofa or data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"))
    files = speech_files()
    names = {f.name for f in files}
    want = {s.strip() for s in (only or "").split(",") if s.strip()}
    drop = {s.strip() for s in (exclude or "").split(",") if s.strip()}
    unknown = (want | drop) - names
    if unknown:
        raise InputError(f"unknown speech file(s) {sorted(unknown)}; expected names from {sorted(names)}")
    use = [f for f in files if (not want or f.name in want) and f.name not in drop]
    if not use:
        raise InputError("no speech file left after --only/--exclude")
    if seconds is not None and not seconds > 0:
        raise InputError(f"--seconds must be > 0, got {seconds}")
    stop = None if seconds is None else int(seconds * hr.sr)
    voices = [load_audio(f, sr=hr.sr, channels=1)[0][0][:stop] for f in use]
    noise = [load_audio(f, sr=hr.sr, channels=1)[0][0] for f in noise_files()]
    with Progress(disable=quiet) as bar:
        task = bar.add_task("rendering", total=len(use) * len(hr))
        ds = render_dataset(out, hrirs=hr, speech=voices, noise=noise, mic_distance_m=mic_distance,
                            snr_db=snr, chunk_s=chunk, hop_s=hop, rng=seed, overwrite=overwrite,
                            speaker_ids=[files.index(f) for f in use],
                            progress=lambda n: bar.advance(task, n))
    typer.echo(f"wrote {out}: {len(ds)} samples of {chunk:g} s at {hr.sr} Hz from {len(use)} voice(s) "
               f"x {len(hr)} directions ({hr.name})")
