"""``speakerloc enhance``: the attended talker's voice from a binaural recording."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import typer

from ..errors import AudioInputError, InputError
from ._app import app
from ._options import EnhanceMethod, FromConfig, json_option, quiet_option, value


def run_enhance(
    file: Path,
    *,
    out: Path,
    azimuth: float | None = None,
    track: Path | None = None,
    track_id: int | None = None,
    method: str | None = None,
    head: str = "icub",
    progress=None,
) -> dict:
    """Enhance ``file`` towards ``azimuth`` (deg) or a track file's direction; write ``out``."""
    # SciPy's signal tools: not at `speakerloc --help`
    from ..audio.io import load_audio, save_audio
    from ..enhance import EnhanceConfig, Enhancer, enhance
    from ..enhance.core import check_azimuth
    from ..enhance.steer import read_track

    if (azimuth is None) == (track is None):
        raise InputError("give exactly one of --azimuth DEG or --track tracks.json")
    cfg = EnhanceConfig() if method is None else EnhanceConfig(method=value(method))
    y, sr = load_audio(file, sr=None)
    if y.shape[0] != 2:
        raise AudioInputError(
            f"{Path(file).name} has {y.shape[0]} channel(s); enhance needs a stereo WAV "
            "(channel 0 = left ear, channel 1 = right ear)"
        )
    steer: dict = {}
    if track is not None:
        t, a, steer = read_track(track, track_id=track_id)
        kwargs = {"azimuth_ego": a, "times": t}
        steer["file"] = str(track)
    else:
        kwargs = {"azimuth_ego": float(check_azimuth(azimuth, name="--azimuth"))}
        steer["azimuth_ego"] = kwargs["azimuth_ego"]
    c0 = time.process_time()
    enhanced = enhance(y, sr, head=head, config=cfg, progress=progress, **kwargs)
    cpu = time.process_time() - c0
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_audio(out, enhanced[None, :], sr)
    lat = Enhancer(sr, head=head, config=cfg).latency_samples / sr
    seconds = y.shape[1] / sr
    return {
        "in": str(file), "out": str(out), "sr": int(sr), "seconds": round(seconds, 3), "head": str(head),
        "steer": steer, "method": cfg.method, "config": cfg.to_dict(), "latency_ms": round(1e3 * lat, 1),
        "cpu_s": round(cpu, 3), "x_real_time_cpu": round(seconds / max(cpu, 1e-9), 1),
    }


@app.command("enhance")
def enhance_cmd(
    file: Path = typer.Argument(..., help="Stereo WAV (channel 0 = left ear), any supported rate."),
    azimuth: float = typer.Option(None, "--azimuth", help="Attended direction (deg, head frame, positive left, [-180, 180])."),
    track: Path = typer.Option(None, "--track", help="JSON track file: {t, azimuth_ego} or track rows (id, t, azimuth_ego, talking)."),
    track_id: int = typer.Option(None, "--track-id", help="Which track of the file (default: the one talking most)."),
    out: Path = typer.Option(Path("attended.wav"), "--out", help="Output mono WAV (24-bit, input rate)."),
    method: EnhanceMethod = typer.Option(FromConfig("speakerloc.enhance.core:EnhanceConfig.method"), "--method",
                                         help="The spatial filter: learned (a learned mask) | learned-mvdr | mask | mvdr | ds."),
    head: str = typer.Option("icub", "--head", help="icub | free-field | spherical | PATH.sofa (whose transfer functions steer)."),
    json_out: bool = json_option("what was done"),
    quiet: bool = quiet_option(),
) -> None:
    """The attended talker's voice: a spatial filter (binaural time-frequency mask from the head's
    interaural cues, optionally an MVDR beamformer) steered by a direction or a track, streaming."""
    from rich.console import Console
    from rich.progress import Progress

    err = Console(stderr=True)
    kw = dict(out=out, azimuth=azimuth, track=track, track_id=track_id, method=method, head=head)
    if json_out or quiet or not sys.stderr.isatty():
        info = run_enhance(file, **kw)
    else:
        with Progress(console=err, transient=True) as prog:
            task = prog.add_task("enhancing", total=None)

            def cb(done, total):
                prog.update(task, completed=done, total=total)

            info = run_enhance(file, progress=cb, **kw)
    if json_out:
        sys.stdout.write(json.dumps(info, indent=1) + os.linesep)
        return
    Console().print(
        f"{info['out']}: {info['seconds']:.1f} s, {info['method']} steered by "
        f"{info['steer'].get('file', str(info['steer'].get('azimuth_ego')) + '°')}, "
        f"latency {info['latency_ms']:.0f} ms, {info['x_real_time_cpu']:.0f}× real time (CPU)"
    )
