"""``speakerloc run``: the live loop on a body (the simulator or the iCub over YARP)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import typer

from ..errors import InputError
from ._app import app


def parse_server(server: str | None) -> tuple[str | None, int | None]:
    """``host:port`` -> (host, port); None -> (None, None) (YARP config / environment)."""
    if not server:
        return None, None
    host, _, p = server.rpartition(":")
    if not p.isdigit() or not host:
        raise InputError(f"--server must be host:port, e.g. 127.0.0.1:10000, got {server!r}")
    return host, int(p)


@app.command("run")
def run_cmd(
    robot: str = typer.Option("sim", "--robot", help="Body: sim (a simulated scene) | yarp (the iCub)."),
    prefix: str = typer.Option("/icub", "--prefix", help="YARP robot port prefix: /icub or /icubSim."),
    policy: str = typer.Option("default", "--policy",
                               help="default (the shipped policy) | scripted | random | tracks (turn to the talker track "
                                    "heard most now) | PATH of a trained policy."),
    localiser: str = typer.Option(None, "--localiser",
                                  help="Bypass the policy: turn to this deep localiser's estimates "
                                       "(model:icub, model:cortex or a model file)."),
    seconds: float = typer.Option(None, "--seconds", help="Robot time to run (s) [sim: 20; yarp: until Ctrl-C]."),
    name: str = typer.Option(None, "--name", help="Run folder name under --runs [default: run-<robot>-<time>]."),
    runs: Path = typer.Option(Path("runs"), "--runs", help="Parent folder of the run folders."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace a run folder of the same name."),
    seed: int = typer.Option(0, "--seed", help="Sim: seed of the scene; random policy: its seed."),
    talkers: int = typer.Option(2, "--talkers", help="Sim: talking faces in the scene."),
    rt60: float = typer.Option(0.3, "--rt60", help="Sim: reverberation time (s)."),
    snr: float = typer.Option(20.0, "--snr", help="Sim: diffuse-noise SNR (dB)."),
    realtime: bool = typer.Option(False, "--realtime", help="Sim: pace the loop at wall-clock speed."),
    server: str = typer.Option(None, "--server", help="YARP name server host:port [default: $SPEAKERLOC_YARP_SERVER, "
                                                      "the YARP config, or 127.0.0.1:10000]."),
    transport: str = typer.Option("auto", "--transport", help="YARP client: auto | bindings | pure."),
    faces: str = typer.Option("dlib", "--faces", help="YARP: face detector on the camera images: dlib | none."),
    audio_port: str = typer.Option(None, "--audio-port", help="YARP sound port [<prefix>/microphone/audio:o]."),
    camera_port: str = typer.Option(None, "--camera-port", help="YARP image port [<prefix>/cam/left]."),
    rpc_port: str = typer.Option(None, "--rpc-port", help="YARP control-board RPC port [detected: "
                                 "<prefix>/head/nws/rpc:i (4.x) or <prefix>/head/rpc:i (3.x)]."),
    command_port: str = typer.Option(None, "--command-port", help="YARP control-board streaming port "
                                     "[<prefix>/head/command:i]."),
    timeout: float = typer.Option(2.0, "--timeout", min=0.1, help="YARP: seconds for each network operation."),
    status: str = typer.Option("auto", "--status", help="Status line: auto | live | lines | none."),
    sync: str = typer.Option("lagged", "--sync", help="Who-is-talking measure: lagged (the paper's R_corr at each "
                             "face's tracked audio-video lag) | paper (the paper's R_corr, lag 0) | cca "
                             "(mouth features vs. beamed band envelopes + sequential decision)."),
    as_json: bool = typer.Option(False, "--json", help="Print the run summary as JSON."),
    attended: bool = typer.Option(True, "--attended/--no-attended",
                                  help="Write attended.wav: the attended talker's enhanced voice."),
    attend_from: str = typer.Option("auto", "--attend-from",
                                    help="Where attended.wav is steered: auto | track | map | fixation."),
    enhance_method: str = typer.Option("mask", "--enhance-method", help="attended.wav's filter: mask | mvdr | ds."),
) -> None:
    """Run the head's live loop: read the senses, perceive (attention map and fuzzy L, faces and
    R_corr), act (the policy, or the localiser bypass), move the head. Writes runs/<name>/
    (config.json, steps.jsonl, summary.json, trajectory.png, map.png, map.npz, attended.wav and
    attended_steering.json). Ctrl-C stops the head and closes the run folder."""
    from ..live import ROBOTS, make_controller, make_robot, run_live
    from ..rl.env import with_sync

    if robot not in ROBOTS:
        raise InputError(f"--robot {robot!r}: expected one of {', '.join(ROBOTS)}")
    if seconds is not None and not seconds > 0:
        raise InputError(f"--seconds must be > 0, got {seconds}")
    if status not in ("auto", "live", "lines", "none"):
        raise InputError(f"--status must be auto, live, lines or none, got {status!r}")
    if status == "auto":
        status = "none" if as_json else ("live" if sys.stderr.isatty() else "lines")
    if robot == "sim" and seconds is None:
        seconds = 20.0
    host, port = parse_server(server)
    controller, env_config = make_controller(policy, localiser=localiser, seed=seed)
    env_config = with_sync(env_config, sync)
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
        body = make_robot("sim", seed=seed, duration_s=seconds + 2 * env_config.step_s, n_people=talkers,
                          rt60_s=rt60, snr_db=snr)
        truth = body.ground_truth  # the trajectory figure only, read after the run
        config["sim"] = {"seed": seed, "talkers": talkers, "rt60_s": rt60, "snr_db": snr,
                         "people": truth.people()}
    else:
        body = make_robot("yarp", prefix=prefix, transport=transport, host=host, port=port, timeout=timeout,
                          face_detector=faces, audio_port=audio_port, camera_port=camera_port,
                          rpc_port=rpc_port, command_port=command_port)
        config["yarp"] = {"prefix": prefix, "server": server, "transport": body.transport.describe(),
                          "faces": faces, "audio_port": body.ports.audio, "camera_port": body.ports.camera,
                          "rpc_port": body.ports.head_rpc, "board_protocol": body.board.protocol,
                          "sound_layout": body.transport.sound_layout}
    voice = None
    if attended:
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
