"""``speakerloc attend``: the audio attention map of a stereo WAV, frame by frame."""

from __future__ import annotations

import csv
import json
import os
import sys
from pathlib import Path

import numpy as np
import typer

from ._app import app


def read_pan_track(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a pan track CSV with columns ``t`` (s) and ``pan_deg`` (deg, positive left).

    Returns
    -------
    t, pan_deg : ndarray, shape (rows,)
        ``t`` strictly increasing.

    Raises
    ------
    InputError
        Missing file or columns, non-numeric or non-finite values, no rows, ``t`` not increasing.
    """
    from ..errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(f"pan track {path} does not exist; expected a CSV with columns t,pan_deg")
    try:
        return _read_pan_rows(path)
    except (UnicodeDecodeError, csv.Error) as exc:  # a binary file or a broken quote
        raise InputError(f"pan track {path.name} is not a text CSV ({exc}); expected columns t,pan_deg") from exc


def _read_pan_rows(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from ..errors import InputError

    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        cols = [c.strip() for c in (reader.fieldnames or [])]
        if "t" not in cols or "pan_deg" not in cols:
            raise InputError(f"pan track {path.name} has columns {cols}; expected a header with t,pan_deg")
        ts, ps = [], []
        for line, row in enumerate(reader, start=2):
            row = {k.strip(): v for k, v in row.items() if k is not None}
            try:
                t, p = float(row["t"]), float(row["pan_deg"])
            except (TypeError, ValueError) as exc:
                raise InputError(
                    f"pan track {path.name} line {line}: t={row.get('t')!r}, pan_deg={row.get('pan_deg')!r} "
                    "are not numbers"
                ) from exc
            if not (np.isfinite(t) and np.isfinite(p)):
                raise InputError(f"pan track {path.name} line {line}: values must be finite, got t={t}, pan_deg={p}")
            ts.append(t)
            ps.append(p)
    if not ts:
        raise InputError(f"pan track {path.name} has no rows; expected at least one t,pan_deg row")
    t, p = np.array(ts), np.array(ps)
    if np.any(np.diff(t) <= 0):
        raise InputError(f"pan track {path.name}: t must be strictly increasing (s)")
    return t, p


#: Rows of the map kept for ``--plot`` (a longer file's map is the mean of consecutive frames).
MAX_MAP_ROWS = 4000
#: Upper limits of the size options (memory and time grow with them; beyond, nothing is gained).
MAX_BANDS = 256
MAX_FRAME_MS = 1000.0
MAX_WINDOW_FRAMES = 200


def _check_sizes(*, bands, frame_ms, window_frames) -> None:
    """Refuse size options beyond their limits before any work (typed InputError)."""
    from ..errors import InputError

    if not 1 <= int(bands) <= MAX_BANDS:
        raise InputError(f"--bands {bands}: expected 1..{MAX_BANDS} gammatone bands")
    if not (np.isfinite(frame_ms) and 0 < frame_ms <= MAX_FRAME_MS):
        raise InputError(f"--frame-ms {frame_ms}: expected a frame of (0, {MAX_FRAME_MS:g}] ms")
    if not 1 <= int(window_frames) <= MAX_WINDOW_FRAMES:
        raise InputError(f"--window {window_frames}: expected 1..{MAX_WINDOW_FRAMES} frames")


def analyse(
    file: Path,
    *,
    pan: float | None = None,
    pan_track: Path | None = None,
    frame_ms: float = 85.0,
    head_model: str = "free-field",
    sofa: Path | None = None,
    bands: int = 64,
    window_frames: int = 12,
    progress=None,
):
    """Run the attention on a stereo file; returns ``(result, locations, info)``."""
    from ..audio.attention import BayesianAzimuthMap
    from ..audio.headmodel import make_head_model
    from ..audio.io import audio_info, iter_audio_blocks, resampled_length
    from ..config import SR
    from ..errors import AudioInputError, HeadModelError, InputError
    from ..fuzzy import location

    if pan is not None and pan_track is not None:
        raise InputError("give either --pan or --pan-track, not both")
    if head_model == "measured" and sofa is None:
        raise HeadModelError("--head-model measured needs --sofa FILE.sofa (the measured HRIR/BRIR set)")
    if sofa is not None and head_model != "measured":
        raise HeadModelError(f"--sofa is only used with --head-model measured (got --head-model {head_model})")
    _check_sizes(bands=bands, frame_ms=frame_ms, window_frames=window_frames)
    ai = audio_info(file)
    if ai.channels != 2:
        raise AudioInputError(
            f"{Path(file).name} has {ai.channels} channel(s); attend needs a stereo WAV "
            "(channel 0 = left ear, channel 1 = right ear)"
        )
    n_samples = resampled_length(ai.frames, ai.sr, SR)
    hm = make_head_model(head_model, sofa=sofa)
    att = BayesianAzimuthMap(SR, head_model=hm, n_bands=bands, frame_ms=frame_ms, window_frames=window_frames)
    n_frames = n_samples // att.frame_length
    if n_frames < 1:
        raise AudioInputError(
            f"{Path(file).name} lasts {n_samples / SR:.3f} s, shorter than one {att.frame_ms:g} ms frame"
        )
    t_frames = (np.arange(n_frames) + 0.5) * att.frame_length / SR
    if pan_track is not None:
        tt, pp = read_pan_track(pan_track)
        pans = np.interp(t_frames, tt, pp)
    else:
        pans = np.full(n_frames, 0.0 if pan is None else float(pan))
    # Read in blocks and keep a decimated map: memory does not grow with the file's length.
    blocks = iter_audio_blocks(ai.path, sr=SR, block_s=10.0, info=ai)
    res = att.run_stream(blocks, pans, n_samples=n_samples, callback=progress, max_map_rows=MAX_MAP_ROWS)
    locs = [location(a) for a in res.azimuth_ego]
    info = {
        "file": str(file), "sr_in": int(ai.sr), "sr": SR, "frame_ms": att.frame_ms,
        "head_model": repr(hm), "bands": int(bands), "beams": att.n_beams, "window_frames": window_frames,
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
def attend_cmd(
    file: Path = typer.Argument(..., help="Stereo WAV (channel 0 = left ear); resampled to 48 kHz."),
    pan: float = typer.Option(None, "--pan", help="Constant head pan (deg, positive left)."),
    pan_track: Path = typer.Option(None, "--pan-track", help="CSV with columns t,pan_deg (interpolated per frame)."),
    frame_ms: float = typer.Option(85.0, "--frame-ms", help="Frame length (ms)."),
    json_out: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
    plot: Path = typer.Option(None, "--plot", help="Write a Fig-1-style map over time (PNG)."),
    head_model: str = typer.Option("free-field", "--head-model", help="free-field | spherical | measured"),
    sofa: Path = typer.Option(None, "--sofa", help="SOFA HRIR/BRIR set for --head-model measured."),
    bands: int = typer.Option(64, "--bands", help="Number of gammatone bands."),
    window_frames: int = typer.Option(12, "--window", help="Frames in the map's sliding window."),
) -> None:
    """Audio attention: per frame the world and ego azimuth of the map's maximum, its fuzzy location
    and confidence (Bayesian allocentric map over gammatone ITD beams)."""
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    if plot is not None:  # before the work: a finished analysis must not lose its figure
        from ._checks import check_writable

        check_writable(plot, "--plot")
    err = Console(stderr=True)
    if json_out or not sys.stderr.isatty():
        res, locs, info = analyse(
            file, pan=pan, pan_track=pan_track, frame_ms=frame_ms, head_model=head_model, sofa=sofa,
            bands=bands, window_frames=window_frames,
        )
    else:
        with Progress(console=err, transient=True) as prog:
            task = prog.add_task("attending", total=None)

            def cb(done, total):
                prog.update(task, completed=done, total=total)

            res, locs, info = analyse(
                file, pan=pan, pan_track=pan_track, frame_ms=frame_ms, head_model=head_model, sofa=sofa,
                bands=bands, window_frames=window_frames, progress=cb,
            )
    if plot is not None:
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
