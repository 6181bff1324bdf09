"""``speakerloc evaluate-localisation``: the localisation baselines on a measured head."""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import typer

from ..errors import InputError
from ._app import app
from ._checks import check_writable
from ._options import FromConfig, HeadModel, json_option, quiet_option

_EVAL = "speakerloc.evaluation:evaluate_localisation"


def _parse_methods(text: str) -> list[str]:
    names = [m.strip() for m in text.split(",") if m.strip()]
    if not names:
        raise InputError(f"--methods {text!r} names no method; expected a comma list like gcc-phat,music")
    return names


@app.command("evaluate-localisation")
def evaluate_localisation_cmd(
    sofa: Path = typer.Option(..., "--sofa", help="SOFA HRIR/BRIR set (any sample rate; resampled to 48 kHz)."),
    speech: Path | None = typer.Option(None, "--speech", help="Folder of speech recordings [default: shared data speech/]."),
    noise: Path | None = typer.Option(None, "--noise", help="Folder of noise recordings [default: shared data noise/]."),
    snr: float = typer.Option(10.0, "--snr", help="SNR (dB) of the diffuse noise in each segment."),
    no_noise: bool = typer.Option(False, "--no-noise", help="Clean speech: no noise at all."),
    segment: float = typer.Option(FromConfig(f"{_EVAL}(segment_s)"), "--segment", help="Segment length (s)."),
    azimuths: str | None = typer.Option(
        None, "--azimuths", help="Azimuths to test, START:STOP:STEP or A,B,C (deg, + left) [default: all measured in -90..90]."
    ),
    methods: str = typer.Option(FromConfig(f"{_EVAL}(methods)", ",".join), "--methods",
                                help="Comma list of methods (model:icub, model:cortex or model:FILE for a deep "
                                     "localiser)."),
    head_model: HeadModel = typer.Option(FromConfig(f"{_EVAL}(head_model)"), "--head-model",
                                         help="Head model of the baselines: measured | spherical | free-field."),
    max_segments: int | None = typer.Option(None, "--max-segments", help="At most N speech segments per file."),
    seed: int = typer.Option(FromConfig(f"{_EVAL}(seed)"), "--seed", help="Seed of the noise excerpts."),
    out: Path | None = typer.Option(None, "--out", help="Write summary, config and per-segment results as JSON."),
    plot: Path | None = typer.Option(None, "--plot", help="Save a figure of the error by azimuth (PNG/PDF/SVG)."),
    as_json: bool = json_option(help_text="Print the summary as JSON instead of a table."),
    quiet: bool = quiet_option(),
) -> None:
    """Render real speech from each measured direction, add real diffuse noise, and score the
    localisation methods: MAE, % within 5° and 10°, front/back confusions, time per segment."""
    # SciPy's signal tools and rich's renderers: not at `speakerloc --help`
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from ..audio.hrir import load_sofa
    from ..evaluation import audio_files_in, evaluate_localisation, parse_azimuths

    err = Console(stderr=True)

    def show(message, category, filename, lineno, file=None, line=None):
        err.print(f"[yellow]warning:[/yellow] {message}", highlight=False)

    az = parse_azimuths(azimuths) if azimuths is not None else None
    names = _parse_methods(methods)
    if max_segments is not None and max_segments < 1:
        raise InputError(f"--max-segments must be >= 1, got {max_segments}")
    speech_files = audio_files_in(speech, what="speech") if speech is not None else None
    if no_noise and noise is not None:
        raise InputError("--no-noise and --noise exclude each other")
    noise_files = audio_files_in(noise, what="noise") if noise is not None else None
    for p, what in ((out, "--out"), (plot, "--plot")):
        if p is not None and not p.parent.exists():
            raise InputError(f"{what} {p}: folder {p.parent} does not exist")
        if p is not None:
            check_writable(p, what)

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        hr = load_sofa(sofa)  # an azimuth-sign correction is shown to the user here
        # The bar starts with the first scored segment, so that set-up errors print cleanly.
        state: dict = {}

        def progress(done: int, total: int) -> None:
            if quiet or as_json:
                return
            if "bar" not in state:
                state["bar"] = Progress(
                    TextColumn("[bold]evaluating[/bold]"), BarColumn(), MofNCompleteColumn(),
                    TimeRemainingColumn(), console=err, transient=True,
                )
                state["bar"].start()
                state["task"] = state["bar"].add_task("segments", total=total)
            state["bar"].update(state["task"], completed=done, total=total)

        try:
            result = evaluate_localisation(
                sofa=hr, speech_files=speech_files, noise_files=noise_files,
                snr_db=None if no_noise else snr, segment_s=segment, azimuths=az, methods=names,
                head_model=head_model.value, seed=seed, max_segments_per_file=max_segments, progress=progress,
            )
        finally:
            if "bar" in state:
                state["bar"].stop()

    if out is not None:
        result.save_json(out)
    if plot is not None:
        # matplotlib: not at `speakerloc --help`
        from ..report.localisation import plot_error_by_azimuth

        plot_error_by_azimuth(result, plot)
    if as_json:
        sys.stdout.write(json.dumps(result.to_dict()) + "\n")
        return
    _print_table(result)
    for p in (out, plot):
        if p is not None:
            err.print(f"wrote {p}")


def _print_table(result) -> None:
    from rich.console import Console
    from rich.table import Table

    c = result.config
    snr = "clean" if c["snr_db"] is None else f"SNR {c['snr_db']:g} dB"
    t = Table(
        title=f"{c['sofa']} · head model {c['head_model']} · {c['segment_s']:g} s segments · {snr}",
    )
    for col in ("method", "MAE (°)", "≤5° (%)", "≤10° (%)", "front/back (%)", "ms/segment", "n"):
        t.add_column(col, justify="left" if col == "method" else "right")
    for name, s in result.to_dict()["methods"].items():
        t.add_row(
            name, f"{s['mae_deg']:.2f}", f"{s['within_5']:.1f}", f"{s['within_10']:.1f}",
            f"{s['front_back']:.1f}", f"{s['ms_per_segment']:.1f}", str(s["n"]),
        )
    Console().print(t)
