"""``speakerloc correlate``: which face in a video is talking (mouth area vs. speech envelope)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer

from ..atomic import write_json
from ..errors import AudioInputError, InputError
from ._app import app
from ._options import FromConfig, Sync, json_option, quiet_option, sync_option

_ANALYSE = "speakerloc.cli.correlate:analyse"


def analyse(
    video: Path,
    *,
    audio: Path | None = None,
    window_s: float = 10.0,
    hop_s: float = 1.0,
    max_lag_s: float = 0.3,
    alpha: float = 0.05,
    detect_every: int = 5,
    use_cache: bool = True,
    progress=None,
    sync: str = "lagged",
) -> dict:
    """Everything ``correlate`` prints, as a dict (the ``--json`` layout plus a few extras under ``_``).

    ``sync`` says who is talking per window: ``"lagged"`` (the paper's R_corr at each face's lag,
    searched within ``±max_lag_s`` over the clip), ``"paper"`` (the same at lag 0) or ``"cca"``
    (the loop's decision, :mod:`speakerloc.sync.decision`: the synchrony of the mouth features
    with the band envelopes over 1 s windows at each face's tracked lag, read at each window's
    end). The per-face table is the paper's R_corr in every case.
    """
    # SciPy's signal tools and OpenCV: not at `speakerloc --help`
    from ..audio.envelope import hilbert_envelope
    from ..sync import active_speaker, correlate_windows, estimate_lag, windows
    from ..vision import cached_face_tracks, extract_face_tracks, probe, read_audio

    if window_s <= 0 or hop_s <= 0 or max_lag_s < 0:
        raise InputError(f"--window and --hop must be > 0 and --max-lag >= 0, got {window_s}, {hop_s}, {max_lag_s}")
    if not (isinstance(alpha, (int, float)) and 0.0 < alpha < 1.0):  # NaN fails too
        raise InputError(f"--alpha {alpha}: expected a significance level in (0, 1), e.g. 0.05")
    if sync not in ("lagged", "paper", "cca"):
        raise InputError(f"--sync {sync!r}: expected one of lagged, paper, cca")
    if sync == "paper":
        max_lag_s = 0.0
    probe(video)  # a clear VideoInputError before anything slow
    y, sr, t0 = read_audio(audio if audio is not None else video)
    if use_cache:
        ft = cached_face_tracks(video, detect_every=detect_every, progress=progress)
    else:
        ft = extract_face_tracks(video, detect_every=detect_every, progress=progress)
    dt = 1.0 / ft.fps if ft.fps > 0 else 0.04
    v_end = float(ft.times[-1] + dt)
    a_end = t0 + y.shape[1] / sr
    tol = max(0.1, 2 * dt)
    if a_end < v_end - tol or t0 > ft.times[0] + tol:
        raise AudioInputError(
            f"audio covers {t0:.2f}-{a_end:.2f} s but the video runs {ft.times[0]:.2f}-{v_end:.2f} s; "
            "expected audio spanning the whole video (trim the video or pass a longer --audio)"
        )
    env, env_rate, off = hilbert_envelope(y, sr)
    env_t0 = t0 + off
    edges = windows(float(ft.times[0]), v_end, window_s=window_s, hop_s=hop_s)
    single = len(edges) == 1
    notes = []
    if window_s >= v_end - ft.times[0]:
        notes.append(f"window {window_s:g} s is not shorter than the clip ({v_end - ft.times[0]:.2f} s): "
                     "the whole clip is one window")
    faces, per_face = [], {}
    for tr in ft.tracks:
        if single or max_lag_s == 0:
            # one window: search the lag inside it so the calibrated p accounts for the search
            ws = correlate_windows(tr.t, tr.mouth_area, env, env_rate, env_t0, window_s=window_s,
                                   hop_s=hop_s, max_lag_s=max_lag_s)
            lags = [w.result.lag_s for w in ws if w.result.defined]
            lag = float(np.median(lags)) if lags else 0.0
        else:
            lag, _, _ = estimate_lag(tr.t, tr.mouth_area, env, env_rate, env_t0, max_lag_s=max_lag_s,
                                     window_s=window_s, hop_s=hop_s)
            ws = correlate_windows(tr.t, tr.mouth_area, env, env_rate, env_t0, window_s=window_s,
                                   hop_s=hop_s, lag_s=lag)
        per_face[tr.track_id] = ws
        rs = np.array([w.result.r for w in ws if w.result.defined])
        faces.append({
            "id": tr.track_id,
            "box": [round(v, 1) for v in tr.median_box()],
            "mean_r": float(rs.mean()) if rs.size else None,
            "sd_r": float(rs.std()) if rs.size else None,
            "frac_significant": float(np.mean([w.result.significant(alpha) for w in ws])),
            "lag_s": round(lag, 4),
            "windows": [
                {"t0": round(w.t0, 3), "t1": round(w.t1, 3),
                 "r": round(w.result.r, 4) if w.result.defined else None,
                 "p": float(w.result.p) if w.result.defined else None,
                 "p_calibrated": float(w.result.p_calibrated) if w.result.defined else None,
                 "channel": w.result.channel if w.result.defined else None}
                for w in ws
            ],
        })
    active = []
    decision = _decide(ft, y, sr, t0) if sync == "cca" and ft.tracks else None
    for wi, (a, b) in enumerate(edges):
        if decision is not None:
            t, who = decision
            i = int(np.argmin(np.abs(t - b))) if t.size else -1
            k = None if i < 0 or who[i] is None else int(who[i])
            active.append({"t0": round(a, 3), "t1": round(b, 3), "face": k})
            continue
        res = [per_face[tr.track_id][wi].result for tr in ft.tracks]
        k = active_speaker(res, alpha=alpha)
        active.append({"t0": round(a, 3), "t1": round(b, 3),
                       "face": ft.tracks[k].track_id if k is not None else None})
    if not ft.tracks:
        notes.append("no face found in the video")
    return {"mouth_rate_hz": round(ft.fps, 3), "sync": sync, "faces": faces, "active": active,
            "_": {"tracks": ft, "per_face": per_face, "env": env, "env_rate": env_rate,
                  "env_t0": env_t0, "notes": notes}}


def _decide(ft, y, sr: int, t0: float):
    """The ``"cca"`` decision replayed over a video's face tracks: (step times (s), track id named or None)."""
    from ..sync.decision import SpeakerHMM
    from ..sync.evaluate import AVScene, decide, sync_evidence
    from ..sync.model import default_model, mouth_matrix

    model = default_model()
    feats, area = [], []
    for tr in ft.tracks:
        lm = np.asarray(tr.landmarks, float)
        feats.append(mouth_matrix(model, tr.t, landmarks=lm if lm.ndim == 3 and lm.shape[1:] == (68, 2) else None,
                                  area=tr.mouth_area))
        area.append(np.asarray(tr.mouth_area, float))
    # the scenes' clock starts with the audio: shift the video times onto it
    scene = AVScene(np.asarray(ft.times, float) - t0, feats, area, np.asarray(y, float), int(sr), (), (),
                    tuple(str(tr.track_id) for tr in ft.tracks))
    trace = decide(sync_evidence(scene, model), SpeakerHMM(), window_s=0.0)
    ids = [tr.track_id for tr in ft.tracks]
    return np.asarray(trace.t) + t0, [None if w is None else ids[w] for w in trace.who]


@app.command("correlate")
def correlate_cmd(
    video: Path = typer.Argument(..., help="Video file with one or more faces (its own audio track unless --audio)."),
    audio: Path = typer.Option(None, "--audio", help="Separate audio file (WAV) whose t=0 is the video's start."),
    window: float = typer.Option(FromConfig(f"{_ANALYSE}(window_s)"), "--window",
                                 help="Window length (s); longer than the clip = the whole clip."),
    hop: float = typer.Option(FromConfig(f"{_ANALYSE}(hop_s)"), "--hop", help="Hop between windows (s)."),
    max_lag: float = typer.Option(FromConfig(f"{_ANALYSE}(max_lag_s)"), "--max-lag",
                                  help="Search the audio-video lag within ± this (s); 0 = no search."),
    alpha: float = typer.Option(FromConfig(f"{_ANALYSE}(alpha)"), "--alpha",
                                help="Significance level for the calibrated p."),
    detect_every: int = typer.Option(FromConfig(f"{_ANALYSE}(detect_every)"), "--detect-every",
                                     help="Run the face detector every N frames."),
    no_cache: bool = typer.Option(False, "--no-cache", help="Do not read or write the face-track cache."),
    sync: Sync = sync_option(),
    as_json: bool = json_option(help_text="Print JSON instead of tables."),
    quiet: bool = quiet_option(),
    report: Path = typer.Option(None, "--report", help="Write figures (PNG) into this folder."),
) -> None:
    """Correlate each face's mouth area with the speech envelope; say who is talking per window."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
    from rich.table import Table

    console = Console(stderr=True)
    with Progress(TextColumn("faces"), BarColumn(), TextColumn("{task.completed}/{task.total} frames"),
                  TimeRemainingColumn(), console=console, transient=True, disable=as_json or quiet) as prog:
        task = prog.add_task("faces", total=None)

        def progress(done, total):
            prog.update(task, completed=done, total=total)

        out = analyse(video, audio=audio, window_s=window, hop_s=hop, max_lag_s=max_lag, alpha=alpha,
                      detect_every=detect_every, use_cache=not no_cache, progress=progress, sync=sync.value)
    extra = out.pop("_")
    if report is not None:
        _write_report(report, video, out, extra)
    if as_json:
        for n in extra["notes"]:
            typer.echo(f"note: {n}", err=True)
        typer.echo(json.dumps(out, indent=1))
        return
    out_c = Console()
    for n in extra["notes"]:
        out_c.print(f"[yellow]note:[/] {n}")
    tab = Table(title=f"{video.name}: mouth area vs. speech envelope ({out['mouth_rate_hz']:.2f} Hz)")
    for col in ("face", "box (x y w h)", "mean r ± sd", "% significant", "lag (ms)", "windows"):
        tab.add_column(col, justify="right")
    for f in out["faces"]:
        mr = "undefined" if f["mean_r"] is None else f"{f['mean_r']:.2f} ± {f['sd_r']:.2f}"
        tab.add_row(str(f["id"]), " ".join(f"{v:.0f}" for v in f["box"]), mr,
                    f"{100 * f['frac_significant']:.0f}", f"{1000 * f['lag_s']:+.0f}", str(len(f["windows"])))
    out_c.print(tab)
    act = Table(title="active face per window (" + ("the sequential decision at the window's end)"
                                                    if out["sync"] == "cca" else "calibrated p < alpha)"))
    act.add_column("t0 (s)", justify="right")
    act.add_column("t1 (s)", justify="right")
    act.add_column("face", justify="right")
    for a in out["active"]:
        act.add_row(f"{a['t0']:.1f}", f"{a['t1']:.1f}", "none" if a["face"] is None else str(a["face"]))
    out_c.print(act)
    if report is not None:
        out_c.print(f"figures written to {report}")


def _write_report(folder: Path, video: Path, out: dict, extra: dict) -> None:
    # matplotlib and OpenCV: not at `speakerloc --help`
    from ..report.sync import plot_annotated_frame, plot_mouth_envelope, plot_r_windows
    from ..vision import iter_frames

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ft = extra["tracks"]
    env = extra["env"]
    env_t = extra["env_t0"] + np.arange(env.shape[1]) / extra["env_rate"]
    plot_mouth_envelope(folder / "mouth_envelope.png", ft.tracks, env_t, env,
                        lags=[f["lag_s"] for f in out["faces"]], title=video.name)
    plot_r_windows(folder / "r_windows.png", extra["per_face"], title=f"{video.name}: r per window")
    # the frame where the most faces were measured (first such)
    if ft.tracks:
        counts = np.sum([tr.present for tr in ft.tracks], axis=0)
        k = int(np.argmax(counts))
    else:
        k = 0
    for i, (_, rgb) in enumerate(iter_frames(video)):
        if i == k:
            plot_annotated_frame(folder / "faces.png", rgb, ft.tracks, k,
                                 title=f"{video.name} frame {k} (t = {ft.times[k]:.2f} s)")
            break
    write_json(folder / "correlate.json", out)
