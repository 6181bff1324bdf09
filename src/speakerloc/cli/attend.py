"""``speakerloc attend``: the audio attention map of a stereo WAV, frame by frame."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import typer

from ..config import AttentionConfig
from ..errors import AudioInputError, HeadModelError, InputError
from ._app import app
from ._checks import check_writable
from ._options import attention_options, json_option, pan_track_option, quiet_option
from ._pantrack import pan_commands, read_pan_track  # noqa: F401 - read_pan_track: speakerloc.cli.attend's, as before

#: Rows of the map kept for ``--plot`` (a longer file's map is the mean of consecutive frames).
MAX_MAP_ROWS = 4000
def analyse(
    file: Path,
    *,
    pan: float | None = None,
    pan_track: str | Path | None = None,
    attention: AttentionConfig | None = None,
    sofa: Path | None = None,
    progress=None,
):
    """Run the attention on a stereo file; returns ``(result, locations, info)``.

    ``attention`` (default: the loop's :data:`speakerloc.config.ATTENTION`) sets the rate, bands,
    frame, window and ear model; its ``head_model="body"`` is the free-field iCub pair (a file
    has no body), ``"measured"`` needs ``sofa``. The file is read at its own rate and decimated
    to ``attention.rate_for(rate)`` (a file below ``attention.sr`` is resampled up to it).
    """
    # the map and the readers load SciPy's signal tools: not at `speakerloc --help`
    from ..audio.attention import BayesianAzimuthMap
    from ..audio.headmodel import make_head_model
    from ..audio.io import audio_info, iter_audio_blocks, resampled_length
    from ..fuzzy import location

    att = attention if attention is not None else AttentionConfig()
    head_model = "free-field" if att.head_model == "body" else att.head_model
    if pan is not None and pan_track is not None:
        raise InputError("give either --pan or --pan-track, not both")
    if head_model == "measured" and sofa is None:
        raise HeadModelError("--attention-head-model measured needs --sofa FILE.sofa (the measured HRIR/BRIR set)")
    if sofa is not None and head_model != "measured":
        raise HeadModelError(f"--sofa is only used with --attention-head-model measured (got {att.head_model})")
    ai = audio_info(file)
    if ai.channels != 2:
        raise AudioInputError(
            f"{Path(file).name} has {ai.channels} channel(s); attend needs a stereo WAV "
            "(channel 0 = left ear, channel 1 = right ear)"
        )
    sr = att.rate_for(ai.sr) if ai.sr >= att.sr else att.sr
    n_samples = resampled_length(ai.frames, ai.sr, sr)
    hm = make_head_model(head_model, sofa=sofa)
    amap = BayesianAzimuthMap.from_config(att, sr=sr, head_model=hm)
    n_frames = n_samples // amap.frame_length
    if n_frames < 1:
        raise AudioInputError(
            f"{Path(file).name} lasts {n_samples / sr:.3f} s, shorter than one {amap.frame_ms:g} ms frame"
        )
    t_frames = (np.arange(n_frames) + 0.5) * amap.frame_length / sr
    if pan_track is not None:
        cmds = pan_commands(pan_track)
        pans = np.interp(t_frames, [c[0] for c in cmds], [c[1] for c in cmds])
    else:
        pans = np.full(n_frames, 0.0 if pan is None else float(pan))
    # Read in blocks and keep a decimated map: memory does not grow with the file's length.
    blocks = iter_audio_blocks(ai.path, sr=sr, block_s=10.0, info=ai)
    res = amap.run_stream(blocks, pans, n_samples=n_samples, callback=progress, max_map_rows=MAX_MAP_ROWS)
    locs = [location(a) for a in res.azimuth_ego]
    info = {
        "file": str(file), "sr_in": int(ai.sr), "sr": int(sr), "frame_ms": amap.frame_ms,
        "head_model": repr(hm), "bands": int(att.n_bands), "beams": amap.n_beams,
        "window_frames": int(att.window_frames), "attention": att.to_dict(),
    }
    return res, locs, info


def _write_json(head: dict, frames) -> None:
    """``{**head, "frames": [...]}`` as JSON on stdout, one frame at a time: two hours of frames
    held as dicts and then as one string cost more memory than the whole analysis."""
    w = sys.stdout.write
    w("{\n")
    for k, v in head.items():
        w(f" {json.dumps(k)}: {json.dumps(v, allow_nan=False)},\n")
    w(' "frames": [')
    for i, r in enumerate(frames):
        w(("," if i else "") + "\n  " + json.dumps(r, allow_nan=False))
    w("\n ]\n}" + os.linesep)


@app.command("attend")
@attention_options
def attend_cmd(
    file: Path = typer.Argument(..., help="Stereo WAV (channel 0 = left ear), any rate; decimated to the "
                                "attention's rate."),
    pan: float = typer.Option(None, "--pan", help="Constant head pan (deg, positive left)."),
    pan_track: str = pan_track_option(),
    json_out: bool = json_option(help_text="Print JSON instead of a table."),
    plot: Path = typer.Option(None, "--plot", help="Write a Fig-1-style map over time (PNG)."),
    sofa: Path = typer.Option(None, "--sofa", help="SOFA HRIR/BRIR set for --attention-head-model measured."),
    quiet: bool = quiet_option(),
    attention: AttentionConfig = None,
) -> None:
    """Audio attention: per frame the world and ego azimuth of the map's maximum, its fuzzy location
    and confidence (Bayesian allocentric map over gammatone ITD beams). The attention is the
    loop's own (the --attention-* defaults) unless told otherwise."""
    # rich's renderers: not at `speakerloc --help`
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    if plot is not None:  # before the work: a finished analysis must not lose its figure
        check_writable(plot, "--plot")
    err = Console(stderr=True)
    kw = dict(pan=pan, pan_track=pan_track, attention=attention, sofa=sofa)
    if json_out or quiet or not sys.stderr.isatty():
        res, locs, info = analyse(file, **kw)
    else:
        with Progress(console=err, transient=True) as prog:
            task = prog.add_task("attending", total=None)

            def cb(done, total):
                prog.update(task, completed=done, total=total)

            res, locs, info = analyse(file, progress=cb, **kw)
    if plot is not None:
        # matplotlib: not at `speakerloc --help`
        from ..report.attention import plot_map

        plot_map(res, plot, title=Path(file).name)
    if json_out:
        head = dict(info, **({"plot": str(plot)} if plot is not None else {}))
        _write_json(head, (dict(r, location=loc) for r, loc in zip(res.iter_rows(), locs, strict=True)))
        return
    rows = [dict(r, location=loc) for r, loc in zip(res.rows(), locs, strict=True)]
    console = Console()
    # A table per 500 rows: rich holds a whole table in memory before it prints it.
    for lo in range(0, len(rows), 500):
        title = f"{Path(file).name}: {info['head_model']}, {info['bands']} bands, {info['beams']} beams"
        table = Table(title=title if lo == 0 else None)
        for col in ("t (s)", "pan", "azimuth_world", "azimuth_ego", "location", "confidence", "active"):
            table.add_column(col, justify="right")
        for r in rows[lo : lo + 500]:
            table.add_row(
                f"{r['t']:.3f}", f"{r['pan_deg']:.1f}", f"{r['azimuth_world']:.1f}", f"{r['azimuth_ego']:.1f}",
                r["location"], f"{r['confidence']:.3f}", "yes" if r["active"] else "",
            )
        console.print(table)
    if plot is not None:
        console.print(f"map written to {plot}")
