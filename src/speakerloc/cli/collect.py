"""``speakerloc collect``: the robot labels its own audio (self-supervised dataset)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from ..config import AttentionConfig
from ..errors import InputError
from ._app import app
from ._options import (
    Explore,
    FromConfig,
    Gate,
    Robot,
    Sync,
    YarpOptions,
    _show_range,
    attention_given,
    attention_options,
    head_option,
    json_option,
    quiet_option,
    resolve_head,
    robot_option,
    sync_option,
    talker_range,
    talkers_option,
    yarp_options,
)

_CFG = "speakerloc.selfsup.collect:CollectConfig"
_COLLECT = "speakerloc.selfsup.collect:collect"


def _check_resume(ctx, out: Path, given: dict) -> None:
    """``--resume`` continues with the stored settings: an option given on the command line with
    another value than the stored one is refused, with the difference (it was silently ignored)."""
    # SciPy and h5py: not at `speakerloc --help`
    from ..dataset import Dataset

    explicit = {k: v for k, v in given.items()
                if getattr(ctx.get_parameter_source(k), "name", "") in ("COMMANDLINE", "ENVIRONMENT")}
    if not explicit or not (out / "meta.json").is_file():
        return  # collect() says what is wrong with the folder
    ds = Dataset.open(out, "r")
    try:
        stored = dict(ds.metadata.config)
    finally:
        ds.close()
    diff = []
    for name, (keys, value) in explicit.items():
        v = stored
        for k in keys:
            v = v.get(k) if isinstance(v, dict) else None
        if v is None:
            continue
        same = (float(v) == float(value)) if isinstance(value, (int, float)) and isinstance(v, (int, float)) \
            else (list(v) == list(value) if isinstance(value, list) else str(v) == str(value))
        if not same:
            opt = "--" + ctx.command.params[[p.name for p in ctx.command.params].index(name)].opts[0].lstrip("-")
            diff.append(f"{opt} {value} (stored: {v})")
    if diff:
        raise InputError(f"--resume: {out} was collected with other settings: {'; '.join(diff)}; "
                         "drop these options to continue it, or collect into a new folder")


@app.command("collect")
@attention_options
@yarp_options
def collect_cmd(
    ctx: typer.Context,
    out: Path = typer.Option(..., "--out", "-o", help="Dataset folder to write (or to continue with --resume)."),
    robot: Robot = robot_option("Body: sim (simulated scenes) | yarp (the iCub over YARP)."),
    seconds: float = typer.Option(None, "--seconds", help="YARP: stop after this much robot time (s) "
                                  "[default: at --samples or Ctrl-C]."),
    segment: float = typer.Option(FromConfig(f"{_COLLECT}(segment_s)"), "--segment-seconds",
                                  help="YARP: commit the labels every this many seconds of robot time."),
    head: str = head_option(),
    samples: int = typer.Option(2000, "--samples", "-n", help="Stop once the dataset holds this many labels "
                                "(YARP: checked after each segment)."),
    policy: str = typer.Option(FromConfig(f"{_COLLECT}(policy)"), "--policy", help="scripted | random | default | PATH of a trained policy."),
    seed: int = typer.Option(0, "--seed", help="Seed of the scenes and the exploration."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted dataset (same config)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing dataset at --out."),
    rt60: float = typer.Option(FromConfig(f"{_CFG}.rt60_s"), "--rt60", help="Room reverberation time (s)."),
    snr: float = typer.Option(FromConfig(f"{_CFG}.snr_db"), "--snr", help="Diffuse-noise SNR (dB)."),
    talkers: str = talkers_option(FromConfig(f"{_CFG}.n_talkers", _show_range), "Talking faces per scene"),
    scene_s: float = typer.Option(FromConfig(f"{_CFG}.scene_s"), "--scene-seconds",
                                  help="Length of one simulated scene (s)."),
    max_label_azimuth: float = typer.Option(
        None, "--max-label-azimuth",
        help="Drop labels beyond ±this azimuth (deg) [default: 90 for a measured set covering only -90..90, "
             "none for icub]."),
    sr: int = typer.Option(FromConfig(f"{_CFG}.sr"), "--sr", help="Sim: rate (Hz) of the stored evidence and of the rendering "
                           "(YARP: the evidence is stored at the sound stream's rate)."),
    explore: Explore = typer.Option(FromConfig(f"{_CFG}.explore_mode"), "--explore", help="Glances after a label: away (from the confirmed "
                                "face) | random (anywhere in the neck's range) | edges (near a neck limit: more labels beyond ±60°)."),
    gate: Gate = typer.Option(FromConfig(f"{_CFG}.consistency_mode"), "--gate", help="Consistency gate with the chunk's GCC-PHAT: itd (sines) | "
                             "azimuth (angles) | off."),
    max_scenes: int = typer.Option(None, "--max-scenes", help="Stop after this many scenes in this session."),
    workers: int = typer.Option(1, "--workers", min=1, help="Sim: scenes run at once on Ray workers (the "
                                "dataset is the serial one for the same seed)."),
    address: str = typer.Option(None, "--address", help="With --workers: the Ray cluster to join (ray start "
                                "--head prints it) [default: a local Ray]."),
    sync: Sync = sync_option(),
    as_json: bool = json_option("the counts and the label quality"),
    quiet: bool = quiet_option(),
    attention: AttentionConfig = None,
    yarp: YarpOptions = None,
) -> None:
    """Run a policy on the robot; label the binaural evidence of each speech onset with the
    direction of the face it then fixates; write the dataset (append-safe, resumable).

    On the iCub (--robot yarp) there is no ground truth: the label-quality fields are null,
    with the reason; Ctrl-C stops the head and keeps every committed segment (--resume continues)."""
    # the collector runs the loop (SciPy, Gymnasium, torch): not at `speakerloc --help`
    from ..selfsup.collect import CollectConfig, collect

    robot, explore, gate, sync = robot.value, explore.value, gate.value, sync.value
    if robot != "sim" and (workers > 1 or address is not None):
        raise InputError("--workers and --address spread simulated scenes; a body (--robot yarp) collects serially")
    if seconds is not None and not seconds > 0:
        raise InputError(f"--seconds must be positive, got {seconds}")
    lo, hi = talker_range(talkers)
    h = resolve_head(head)
    if max_label_azimuth is None and h != "icub":
        max_label_azimuth = 90.0
    # --gate off: no consistency gate; otherwise CollectConfig's own tolerance
    gate_kw = {"consistency_deg": None} if gate == "off" else {"consistency_mode": gate}
    cfg = CollectConfig(sr=sr, rt60_s=rt60, snr_db=snr, n_talkers=(lo, hi), scene_s=scene_s,
                        max_label_azimuth_deg=max_label_azimuth, explore_mode=explore, **gate_kw)
    # the policy's own attention unless the --attention-* options say otherwise
    extra = {"attention": attention} if attention_given(ctx) else {}
    # the fixation gate's measure; a resume without --sync goes on with the stored one
    sync_given = getattr(ctx.get_parameter_source("sync"), "name", "") in ("COMMANDLINE", "ENVIRONMENT")
    if sync_given or not resume:
        extra["sync"] = sync
    if resume and overwrite:
        raise InputError("--resume and --overwrite exclude each other")
    if resume:
        given = {"snr": (("collect", "snr_db"), snr), "sr": (("collect", "sr"), sr),
                 "rt60": (("collect", "rt60_s"), rt60), "seed": (("seed",), seed), "policy": (("policy",), policy),
                 "scene_s": (("collect", "scene_s"), scene_s), "talkers": (("collect", "n_talkers"), [lo, hi]),
                 "explore": (("collect", "explore_mode"), explore), "head": (("head",), h)}
        _check_resume(ctx, out, given)
    bar = None
    if not (quiet or as_json):
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        unit = "scene" if robot == "sim" else "segment"
        bar = Progress(TextColumn("[bold]collecting[/bold]"), BarColumn(), MofNCompleteColumn(),
                       TextColumn(f"labels · {unit} {{task.fields[scene]}}"), TimeElapsedColumn(),
                       console=Console(stderr=True))
        task = bar.add_task("labels", total=samples, scene=0)

    def progress(ev: dict) -> None:
        if bar is not None and "n" in ev:
            bar.update(task, completed=min(ev["n"], samples), scene=ev["scene"])

    if bar is not None:
        bar.start()
    try:
        if robot == "sim" and (workers > 1 or address is not None):
            # Ray: not at `speakerloc --help`
            from ..parallel import collect_parallel

            res = collect_parallel(out, workers=workers, address=address, samples=samples, head=h, config=cfg,
                                   policy=policy, seed=seed, resume=resume, overwrite=overwrite,
                                   max_scenes=max_scenes, progress=progress, **extra)
        elif robot == "sim":
            res = collect(out, samples=samples, head=h, config=cfg, policy=policy, seed=seed, resume=resume,
                          overwrite=overwrite, max_scenes=max_scenes, progress=progress, **extra)
        else:
            kw = yarp.robot_kwargs()
            res = collect(out, samples=samples, config=cfg, policy=policy, seed=seed, resume=resume,
                          overwrite=overwrite, progress=progress, robot="yarp", prefix=kw.pop("prefix"),
                          host=kw.pop("host"), port=kw.pop("port"), transport=kw.pop("transport"),
                          timeout=kw.pop("timeout"), face_detector=kw.pop("face_detector"),
                          seconds=seconds, segment_s=segment, yarp_options=kw, **extra)
    finally:
        if bar is not None:
            bar.stop()
    if as_json:
        sys.stdout.write(json.dumps(res, indent=1) + "\n")
        return
    if robot != "sim":
        typer.echo(
            f"{res['dataset']}: {res['samples']} labelled samples ({res['head']}, {res['sr']} Hz); this session "
            f"{res['robot_seconds']:.0f} s of robot time in {res['segments']} segments in all; onsets "
            f"{res['onsets']}, kept {res['kept']}, labelled {res['labelled']}, dropped {res['dropped']} "
            f"{res['dropped_by_reason']}" + (" (interrupted)" if res["interrupted"] else "")
        )
        if res["error"]:
            typer.echo(f"the robot stopped answering: {res['error']}", err=True)
        typer.echo(f"label quality: none ({res['quality']['reason']})")
        return
    q = res["quality"]
    typer.echo(
        f"{res['dataset']}: {res['samples']} labelled samples ({res['head']}, {res['sr']} Hz) from "
        f"{res['scenes']} scenes / {res['simulated_seconds']:.0f} s; in all: onsets {res['onsets']}, "
        f"kept {res['kept']}, labelled {res['labelled']}, dropped {res['dropped']} {res['dropped_by_reason']}"
    )
    if q.get("label_mae_deg") is not None:
        typer.echo(f"label quality (simulator truth, metadata only): MAE {q['label_mae_deg']:.2f}°, "
                   f"wrong person {100 * q['wrong_person_share']:.1f}%, no talker {100 * q['no_speaker_share']:.1f}%")
