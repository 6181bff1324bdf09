"""``speakerloc run``: the live loop on a body (the simulator or the iCub over YARP)."""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import typer

from ..config import AttentionConfig
from ..errors import InputError
from ._app import app
from ._options import (
    AttendFrom,
    EnhanceMethod,
    FromConfig,
    Robot,
    Status,
    Sync,
    YarpOptions,
    _show_range,
    attention_given,
    attention_options,
    draw_count,
    json_option,
    localiser_option,
    robot_option,
    runs_option,
    sync_option,
    talker_range,
    talkers_option,
    yarp_options,
)

_SIM = "speakerloc.robot.factory:make_robot"


@app.command("run")
@attention_options
@yarp_options
def run_cmd(
    ctx: typer.Context,
    robot: Robot = robot_option(),
    policy: str = typer.Option("default", "--policy",
                               help="default (the shipped policy) | scripted | random | tracks (turn to the talker track "
                                    "heard most now) | PATH of a trained policy."),
    localiser: str = localiser_option(None, "Bypass the policy: turn to this deep localiser's estimates"),
    seconds: float = typer.Option(None, "--seconds", help="Robot time to run (s) [sim: 20; yarp: until Ctrl-C]."),
    name: str = typer.Option(None, "--name", help="Run folder name under --runs [default: run-<robot>-<time>]."),
    runs: Path = runs_option(),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace a run folder of the same name."),
    seed: int = typer.Option(0, "--seed", help="Sim: seed of the scene; random policy: its seed."),
    talkers: str = talkers_option(FromConfig(f"{_SIM}(n_people)", _show_range)),
    rt60: float = typer.Option(FromConfig(f"{_SIM}(rt60_s)"), "--rt60", help="Sim: reverberation time (s)."),
    snr: float = typer.Option(FromConfig(f"{_SIM}(snr_db)"), "--snr", help="Sim: diffuse-noise SNR (dB)."),
    realtime: bool = typer.Option(False, "--realtime", help="Sim: pace the loop at wall-clock speed."),
    status: Status = typer.Option(Status.auto, "--status", help="Status line: auto | live | lines | none."),
    sync: Sync = sync_option(),
    as_json: bool = json_option("the run summary"),
    attended: bool = typer.Option(True, "--attended/--no-attended",
                                  help="Write attended.wav: the attended talker's enhanced voice."),
    attend_from: AttendFrom = typer.Option(AttendFrom.auto, "--attend-from",
                                           help="Where attended.wav is steered: auto | track | map | fixation."),
    enhance_method: EnhanceMethod = typer.Option(FromConfig("speakerloc.enhance.core:EnhanceConfig.method"),
                                                 "--enhance-method", help="attended.wav's filter: learned | learned-mvdr | mask | mvdr | ds."),
    attention: AttentionConfig = None,
    yarp: YarpOptions = None,
) -> None:
    """Run the head's live loop: read the senses, perceive (attention map and fuzzy L, faces and
    R_corr), act (the policy, or the localiser bypass), move the head. Writes runs/<name>/
    (config.json with the attention and the rest of the loop's settings under "env", steps.jsonl,
    summary.json, trajectory.png, map.png, map.npz, attended.wav and attended_steering.json).
    The --attention-* options replace the policy's own attention when given. Ctrl-C stops the
    head and closes the run folder."""
    # the loop, its bodies and the policy load SciPy, Gymnasium and torch: not at `speakerloc --help`
    from ..live import make_controller, make_robot, run_live
    from ..rl.env import with_sync

    robot, status, sync = robot.value, status.value, sync.value
    attend_from, enhance_method = attend_from.value, enhance_method.value
    if seconds is not None and not seconds > 0:
        raise InputError(f"--seconds must be > 0, got {seconds}")
    lo, hi = talker_range(talkers)
    if status == "auto":
        status = "none" if as_json else ("live" if sys.stderr.isatty() else "lines")
    if robot == "sim" and seconds is None:
        seconds = 20.0
    controller, env_config = make_controller(policy, localiser=localiser, seed=seed)
    env_config = with_sync(env_config, sync)
    if attention_given(ctx):
        env_config = dataclasses.replace(env_config, attention=attention)
    name = name or f"run-{robot}-{time.strftime('%Y%m%d-%H%M%S')}"
    if "/" in name or name in ("", ".", ".."):
        raise InputError(f"--name {name!r}: expected a plain folder name")
    config = {
        "name": name, "command": "speakerloc " + " ".join(sys.argv[1:]) if sys.argv[1:] else "speakerloc run",
        "robot": robot, "controller": getattr(controller, "name", type(controller).__name__),
        "policy": None if localiser else policy, "localiser": localiser, "seconds": seconds,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    truth = None
    if robot == "sim":
        # one step more than the run reads: the scene must still hold the last step entirely
        n = draw_count(seed, lo, hi)
        body = make_robot("sim", seed=seed, duration_s=seconds + 2 * env_config.step_s, n_people=n,
                          rt60_s=rt60, snr_db=snr)
        truth = body.ground_truth  # the trajectory figure only, read after the run
        config["sim"] = {"seed": seed, "talkers": n, "rt60_s": rt60, "snr_db": snr,
                         "people": truth.people()}
    else:
        body = make_robot("yarp", **yarp.robot_kwargs())
        config["yarp"] = {"prefix": yarp.prefix, "server": yarp.server, "transport": body.transport.describe(),
                          "faces": yarp.faces, "audio_port": body.ports.audio, "camera_port": body.ports.camera,
                          "rpc_port": body.ports.head_rpc, "board_protocol": body.board.protocol,
                          "sound_layout": body.transport.sound_layout}
    voice = None
    if attended:
        # SciPy's signal tools: not at `speakerloc --help`
        from ..enhance import EnhanceConfig
        from ..enhance.attended import AttendedVoice

        # a track-driven controller keeps the talkers' tracks: the attended voice follows them
        tracker = getattr(controller, "tracker", None)
        voice = AttendedVoice(runs / name / "attended.wav", source=attend_from,
                              config=EnhanceConfig(method=enhance_method),
                              tracks=(lambda: tracker.tracks) if hasattr(tracker, "tracks") else None)
        config["attended"] = {"source": attend_from, "method": enhance_method}
    res = run_live(body, controller, env_config=env_config, seconds=seconds, run_dir=runs / name, config=config,
                   overwrite=overwrite, status=status, realtime=realtime, truth=truth, attended=voice)
    res.pop("records", None)
    if as_json:
        sys.stdout.write(json.dumps(res, indent=1, default=str) + "\n")
    else:
        typer.echo(
            f"{res['steps']} steps, {res['robot_seconds']:.1f} s robot time in {res['wall_seconds']:.1f} s "
            f"({res['steps_per_s']} steps/s, real-time factor {res['real_time_factor']}); face centred "
            f"{res['frac_centred']}; actions {res['actions']}; stopped by {res['stopped_by']}"
            + (f" ({res['error']})" if res.get("error") else ""))
        typer.echo(f"run folder: {res.get('run_dir')}")
    if res["interrupted"]:
        raise KeyboardInterrupt
