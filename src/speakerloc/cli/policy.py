"""``speakerloc train-policy``, ``evaluate-policy`` and ``measure-error-model``: the head policy."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from ..errors import HeadLimitWarning, InputError
from ._app import app


def _progress(total: int, what: str):
    """A rich progress bar on stderr and its update callback ``cb(done, total)``."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    prog = Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TimeRemainingColumn(), console=Console(stderr=True), transient=True)
    task = prog.add_task(what, total=total)
    return prog, (lambda done, n: prog.update(task, completed=done, total=n))


@app.command("train-policy")
def train_policy_cmd(
    steps: int = typer.Option(300_000, "--steps", help="Environment steps (fast world)."),
    out: Path = typer.Option(Path("runs/policy"), "--out", help="Run folder (config, checkpoints, model, curve)."),
    algo: str = typer.Option("ppo", "--algo", help="ppo | dqn."),
    seed: int = typer.Option(0, "--seed", help="Training seed."),
    n_envs: int = typer.Option(8, "--n-envs", help="Parallel fast environments."),
    subproc: bool = typer.Option(False, "--subproc", help="Step the --n-envs environments in their own "
                                 "processes (one core each; the same rollouts and policy)."),
    bc_steps: int = typer.Option(60_000, "--bc-steps", help="Scripted-rule steps cloned before RL (0 = none)."),
    error_model: Path | None = typer.Option(
        None, "--error-model", help="Attention error model JSON (default: the shipped measured one)."),
    fresh: bool = typer.Option(False, "--fresh", help="Ignore checkpoints in --out and start over."),
    resume_from: Path | None = typer.Option(
        None, "--resume", help="Continue training this saved policy (a policy folder or its model.pt, "
                               "'default' = the shipped one) on --robot: domain adaptation."),
    robot: str = typer.Option(None, "--robot", help="With --resume: the body to train on, sim | yarp "
                                                   "(default sim)."),
    prefix: str = typer.Option("/icub", "--prefix", help="YARP robot port prefix: /icub or /icubSim."),
    server: str = typer.Option(None, "--server", help="YARP name server host:port [default: $SPEAKERLOC_YARP_SERVER, "
                                                      "the YARP config, or 127.0.0.1:10000]."),
    transport: str = typer.Option("auto", "--transport", help="YARP client: auto | bindings | pure."),
    faces: str = typer.Option("dlib", "--faces", help="YARP: face detector on the camera images: dlib | none."),
    timeout: float = typer.Option(2.0, "--timeout", min=0.1, help="YARP: seconds for each network operation."),
    n_steps: int | None = typer.Option(
        None, "--n-steps", help="With --resume: PPO rollout length (default: the model's own)."),
    as_json: bool = typer.Option(False, "--json", help="Print the run summary as JSON."),
) -> None:
    """Train the head policy (PPO) in the fast world, whose attention follows the measured error
    model. Resumes from the latest checkpoint in --out. The default policy shipped with the
    package was made with ``speakerloc train-policy --out runs/policy`` (the defaults).

    With ``--resume PATH --robot yarp`` it continues training a saved policy on the iCub
    (the paper's domain adaptation on the real body): perception from the robot's own senses,
    the reward from the percept (R_face + R_corr), PPO updates with the model's rollout length,
    atomic checkpoints in --out (rerun the same command to continue). ``--robot sim`` does the
    same on a simulated scene through the same code path."""
    from ..rl.errormodel import ErrorModel
    from ..rl.train import TrainConfig, train
    from ._checks import check_writable

    if steps < 1:
        raise InputError(f"--steps must be >= 1, got {steps}")
    check_writable(out, "--out", folder=True)
    if resume_from is None and (robot is not None or n_steps is not None):
        raise InputError("--robot and --n-steps go with --resume PATH (training a saved policy on a body); "
                         "without --resume, train-policy trains in the fast world")
    if resume_from is not None:
        info = _adapt(out, resume_from, robot=robot or "sim", steps=steps, seed=seed, fresh=fresh,
                      prefix=prefix, server=server, transport=transport, faces=faces, timeout=timeout,
                      n_steps=n_steps, progress=not as_json and sys.stderr.isatty())
        _print_info(info, out, as_json)
        return
    if bc_steps < 0:
        raise InputError(f"--bc-steps must be >= 0, got {bc_steps}")
    cfg = TrainConfig(algo=algo, total_steps=steps, seed=seed, n_envs=n_envs, bc_steps=bc_steps)
    em = ErrorModel.load(error_model) if error_model is not None else None
    info = train(out, cfg, error_model=em, resume=not fresh, progress=not as_json and sys.stderr.isatty(),
                 subproc=subproc)
    _print_info(info, out, as_json)


def _print_info(info: dict, out: Path, as_json: bool) -> None:
    # the command draws the run's learning curve (learning itself draws no figures)
    from ..report.policy import plot_learning_curve
    from ..rl.train import learning_curve

    plot_learning_curve(learning_curve(out), Path(out) / "learning_curve.png")
    if as_json:
        print(json.dumps(info, indent=1))
        return
    from rich.console import Console

    c = Console()
    c.print(f"trained {info['steps']} steps in {info['wall_s']} s ({info['steps_per_s']} steps/s)"
            + (f", {info['adapted_steps']} of them on the body" if "adapted_steps" in info else ""))
    c.print(f"last 200 training episodes: mean return {info['final_mean_return']:.2f}, "
            f"perceived success {info['final_success']:.2f}")
    c.print(f"model: {info['model']}  curve: {Path(out) / 'learning_curve.png'}")


def _adapt(out: Path, source: Path, *, robot: str, steps: int, seed: int, fresh: bool, prefix: str,
           server: str | None, transport: str, faces: str, timeout: float, n_steps: int | None,
           progress: bool) -> dict:
    """``train-policy --resume PATH --robot sim|yarp``: the saved policy continued on a body."""
    import math
    import warnings

    from ..live import ROBOTS, RobotWorld, make_robot
    from ..rl.env import SpeakerEnv
    from ..rl.policy import default_model_dir, load_config
    from ..rl.scenario import preset
    from ..rl.train import adapt
    from .run import parse_server

    if robot not in ROBOTS:
        raise InputError(f"--robot {robot!r}: expected one of {', '.join(ROBOTS)}")
    if str(source) == "default":
        source = default_model_dir()
    if Path(out).resolve() == Path(source).resolve():
        raise InputError(f"--out {out} is the --resume folder: write the adapted policy elsewhere")
    cfg = load_config(source)
    env_cfg = cfg.env
    host, port = parse_server(server)
    settle_s = 1.0
    if robot == "sim":
        # the simulated scene must hold every episode's sensing: each one is the scenario's
        # length plus the home move's settling, and PPO rounds the run up to whole rollouts
        sc = preset(cfg.scenario)
        per_ep = sc.duration_s + settle_s + env_cfg.step_s
        max_steps = max(1, int(math.floor(sc.duration_s / env_cfg.step_s + 1e-6)) - 1)
        total = steps + (n_steps or cfg.n_steps)
        duration = (total // max_steps + 2) * per_ep + 2.0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HeadLimitWarning)  # a start pose beyond the neck is clamped
            body = make_robot("sim", seed=seed, duration_s=duration)
        meta = {"robot": "sim", "seed": seed, "duration_s": duration}
    else:
        body = make_robot("yarp", prefix=prefix, transport=transport, host=host, port=port,
                          timeout=timeout, face_detector=faces)
        meta = {"robot": "yarp", "prefix": prefix, "server": server, "transport": body.transport.describe(),
                "faces": faces}
    try:
        env = SpeakerEnv(RobotWorld(body, config=env_cfg, settle_s=settle_s), scenario=cfg.scenario,
                         config=env_cfg)
    except BaseException:
        body.close()
        raise
    meta["command"] = "speakerloc " + " ".join(sys.argv[1:]) if sys.argv[1:] else "speakerloc train-policy"
    return adapt(out, source, env, steps=steps, n_steps=n_steps, resume=not fresh, progress=progress,
                 meta=meta)


@app.command("evaluate-policy")
def evaluate_policy_cmd(
    model: Path | None = typer.Argument(None, help="Run folder or model.pt (default: the shipped policy)."),
    episodes: int = typer.Option(20, "--episodes", help="Evaluation episodes (the same for every controller)."),
    seed: int = typer.Option(10_000, "--seed", help="Seed of the first episode."),
    fidelity: str = typer.Option("full", "--fidelity", help="full (binaural rendering + real perception) | fast."),
    scenario: str = typer.Option("eval", "--scenario", help="eval (2-3 people taking turns) | train | hard."),
    controllers: str = typer.Option("policy,scripted,random", "--controllers",
                                    help="Comma list of policy, scripted, random, tracks (turn to the talker track "
                                         "heard most now; full fidelity)."),
    details: Path | None = typer.Option(None, "--details", help="Also write per-episode records (JSON)."),
    plot: Path | None = typer.Option(
        None, "--plot", help="Folder for the first episode's head trajectory, one PNG per controller."),
    bypass: str | None = typer.Option(
        None, "--bypass", help="Also evaluate the localiser bypass (head turns straight to this deep "
        "localiser's estimate): model:icub, model:cortex or a model file."),
    workers: int = typer.Option(1, "--workers", min=1, help="Episodes run at once on Ray workers (the metrics "
                                "are the serial ones; not with the random controller)."),
    address: str = typer.Option(None, "--address", help="With --workers: the Ray cluster to join [default: a "
                                "local Ray]."),
    sync: str = typer.Option("lagged", "--sync", help="Who-is-talking measure: lagged (the paper's R_corr at each "
                             "face's tracked audio-video lag) | paper (the paper's R_corr, lag 0) | cca "
                             "(mouth features vs. beamed band envelopes + sequential decision)."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON."),
) -> None:
    """Evaluate the policy and the scripted and random baselines on the same episodes; metrics
    from the simulator's ground truth (success within 10 s, time to fixation, speaker in view,
    re-fixation after a speaker change)."""
    from ..rl.baselines import RandomController, ScriptedController
    from ..rl.evaluate import check_episodes_drawable, evaluate
    from ..rl.policy import PolicyController

    if episodes < 1:
        raise InputError(f"--episodes must be >= 1, got {episodes}")
    if fidelity not in ("full", "fast"):
        raise InputError(f"--fidelity must be 'full' or 'fast', got {fidelity!r}")
    names = [c.strip() for c in controllers.split(",") if c.strip()]
    unknown = set(names) - {"policy", "scripted", "random", "tracks"}
    if not names or unknown:
        raise InputError(f"--controllers {controllers!r}: expected a comma list of policy, scripted, random, tracks")
    if "tracks" in names and fidelity != "full":
        raise InputError("--controllers tracks needs --fidelity full (the tracker listens to rendered audio)")
    if details is not None and not details.parent.exists():
        raise InputError(f"--details {details}: folder {details.parent} does not exist")
    if plot is not None and plot.exists() and not plot.is_dir():
        raise InputError(f"--plot {plot} exists and is not a folder")
    from ._checks import check_writable

    for p, what, is_dir in ((details, "--details", False), (plot, "--plot", True)):
        if p is not None:
            check_writable(p, what, folder=is_dir)
    check_episodes_drawable(seed, episodes, scenario)
    pc = PolicyController(model)
    from ..rl.env import with_sync

    env_config = with_sync(pc.env_config, sync)
    ctl = {"policy": pc, "scripted": ScriptedController(), "random": RandomController(seed)}
    if "tracks" in names:
        from ..rl.tracks import TrackController

        ctl["tracks"] = TrackController(pan_step_deg=pc.env_config.pan_step_deg)
    chosen = {n: ctl[n] for n in names}
    if bypass is not None:
        if fidelity != "full":
            raise InputError("--bypass needs --fidelity full (the localiser listens to rendered audio)")
        from ..rl.bypass import BypassController

        chosen["bypass"] = BypassController(bypass, pan_step_deg=pc.env_config.pan_step_deg)
    if workers > 1 or address is not None:
        from ..parallel import evaluate_parallel

        if plot is not None:
            raise InputError("--plot draws the first episode's trajectory in this process; leave out --workers")
        spec = {"names": list(chosen), "model": None if model is None else str(model), "bypass": bypass,
                "fidelity": fidelity, "scenario": scenario, "sync": sync}
        prog, cb = _progress(episodes, f"evaluate ({fidelity}, {workers} workers)")
        with prog:
            res = evaluate_parallel(spec, episodes=episodes, seed=seed, workers=workers, address=address,
                                    progress=cb)
        if details is None:
            for v in res.values():
                v.pop("records", None)
    else:
        prog, cb = _progress(episodes * len(chosen), f"evaluate ({fidelity})")
        with prog:
            res = evaluate(chosen, episodes=episodes, seed=seed, fidelity=fidelity, scenario=scenario,
                           env_config=env_config, progress=cb, keep_records=details is not None,
                           trace_first=plot is not None)
    if plot is not None:
        from ..report.policy import plot_trajectory

        for n, v in res.items():
            plot_trajectory(v.pop("trace"), plot / f"trajectory_{n}_ep{seed}.png",
                            title=f"{n}, episode {seed} ({fidelity} fidelity)")
    if details is not None:
        from ..atomic import write_json

        write_json(details, res, default=float)
        for v in res.values():
            v.pop("records", None)
    if as_json:
        print(json.dumps(res, indent=1))
        return
    from rich.console import Console
    from rich.table import Table

    tab = Table(title=f"{episodes} episodes, {fidelity} fidelity, scenario {scenario}, seeds {seed}..{seed + episodes - 1}")
    for col in ("controller", "success", "median TTF (s)", "speaker in view", "median refix (s)", "refix rate"):
        tab.add_column(col)
    for n, v in res.items():
        tab.add_row(n, f"{v['success_rate']:.2f}", str(v["median_time_to_fixation_s"]),
                    f"{v['frac_time_speaker_in_view']:.2f}", str(v["median_refixation_s"]), str(v["refixation_rate"]))
    Console().print(tab)


@app.command("measure-error-model")
def measure_error_model_cmd(
    scenes: int = typer.Option(30, "--scenes", help="Full-fidelity scenes to run."),
    seed: int = typer.Option(1000, "--seed", help="Seed of the first scene."),
    out: Path = typer.Option(Path("runs/errormodel.json"), "--out", help="Where to write the JSON."),
    epsilon: float = typer.Option(0.3, "--epsilon", help="Probability of a random head action."),
) -> None:
    """Measure the fast mode's attention error model on full-fidelity scenes (the fuzzy-L
    confusion given the true talker's ego direction; R_corr of talking and silent faces)."""
    import time

    from ..rl.errormodel import measure

    if scenes < 1:
        raise InputError(f"--scenes must be >= 1, got {scenes}")
    if not 0.0 <= epsilon <= 1.0:
        raise InputError(f"--epsilon must be in [0, 1], got {epsilon}")
    from ._checks import check_writable

    check_writable(out, "--out")
    t0 = time.time()
    prog, cb = _progress(scenes, "measure")
    with prog:
        em = measure(scenes, seed=seed, epsilon=epsilon, progress=cb)
    em.meta["wall_s"] = round(time.time() - t0, 1)
    em.meta["command"] = f"speakerloc measure-error-model --scenes {scenes} --seed {seed} --epsilon {epsilon}"
    em.save(out)
    print(f"wrote {out} ({em.meta['steps']} steps, {em.meta['wall_s']} s)")
