"""``speakerloc train-policy``, ``evaluate-policy`` and ``measure-error-model``: the head policy."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
import time
import warnings
from pathlib import Path

import typer

from ..atomic import write_json
from ..config import AttentionConfig
from ..errors import HeadLimitWarning, InputError
from ._app import app
from ._checks import check_writable
from ._options import (
    Algo,
    Fidelity,
    FromConfig,
    Robot,
    Scenario,
    Sync,
    YarpOptions,
    attention_given,
    attention_options,
    json_option,
    localiser_option,
    quiet_option,
    sync_option,
    yarp_options,
)

_TRAIN = "speakerloc.rl.config:TrainConfig"
_EVAL = "speakerloc.rl.evaluate:evaluate"
_MEASURE = "speakerloc.rl.errormodel:measure"


def _progress(total: int, what: str, quiet: bool = False):
    """A rich progress bar on stderr and its update callback ``cb(done, total)`` (``quiet``: none)."""
    if quiet:
        return contextlib.nullcontext(), (lambda done, n: None)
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
@yarp_options
def train_policy_cmd(
    ctx: typer.Context,
    steps: int = typer.Option(FromConfig(f"{_TRAIN}.total_steps"), "--steps", help="Environment steps (fast world)."),
    out: Path = typer.Option(Path("runs/policy"), "--out", help="Run folder (config, checkpoints, model, curve)."),
    algo: Algo = typer.Option(FromConfig(f"{_TRAIN}.algo"), "--algo", help="ppo | dqn."),
    seed: int = typer.Option(FromConfig(f"{_TRAIN}.seed"), "--seed", help="Training seed."),
    n_envs: int = typer.Option(FromConfig(f"{_TRAIN}.n_envs"), "--n-envs", help="Parallel fast environments."),
    subproc: bool = typer.Option(False, "--subproc", help="Step the --n-envs environments in their own "
                                 "processes (one core each; the same rollouts and policy)."),
    bc_steps: int = typer.Option(FromConfig(f"{_TRAIN}.bc_steps"), "--bc-steps",
                                 help="Scripted-rule steps cloned before RL (0 = none)."),
    error_model: Path | None = typer.Option(
        None, "--error-model", help="Attention error model JSON (default: the shipped measured one)."),
    fresh: bool = typer.Option(False, "--fresh", help="Ignore checkpoints in --out and start over."),
    adapt_from: Path | None = typer.Option(
        None, "--adapt", help="Continue training this saved policy (a policy folder or its model.pt, "
                              "'default' = the shipped one) on --robot: domain adaptation."),
    robot: Robot = typer.Option(None, "--robot", help="With --adapt: the body to train on, sim | yarp "
                                                     "(default sim)."),
    n_steps: int | None = typer.Option(
        None, "--n-steps", help="With --adapt: PPO rollout length (default: the model's own)."),
    sync: Sync = sync_option(),
    as_json: bool = json_option("the run summary"),
    quiet: bool = quiet_option(),
    yarp: YarpOptions = None,
) -> None:
    """Train the head policy (PPO) in the fast world, whose attention follows the measured error
    model (by default the shipped one measured with --sync). Resumes from the latest checkpoint in
    --out. The default policy shipped with the package was made with ``speakerloc make-models
    policy`` (``train-policy --sync lagged``, the other settings the defaults).

    With ``--adapt PATH --robot yarp`` it continues training a saved policy on the iCub
    (the paper's domain adaptation on the real body): perception from the robot's own senses,
    the reward from the percept (R_face + R_corr), PPO updates with the model's rollout length,
    atomic checkpoints in --out (rerun the same command to continue). ``--robot sim`` does the
    same on a simulated scene through the same code path."""
    # training loads torch and Stable-Baselines3: not at `speakerloc --help`
    from ..rl.config import TrainConfig
    from ..rl.env import EnvConfig
    from ..rl.errormodel import ErrorModel
    from ..rl.train import train

    if steps < 1:
        raise InputError(f"--steps must be >= 1, got {steps}")
    check_writable(out, "--out", folder=True)
    if adapt_from is None and (robot is not None or n_steps is not None):
        raise InputError("--robot and --n-steps go with --adapt PATH (training a saved policy on a body); "
                         "without --adapt, train-policy trains in the fast world")
    if adapt_from is not None and getattr(ctx.get_parameter_source("sync"), "name", "") == "COMMANDLINE":
        raise InputError("--sync does not go with --adapt: the adapted policy keeps the measure it was "
                         "trained with (its config.json)")
    progress = not (quiet or as_json) and sys.stderr.isatty()
    if adapt_from is not None:
        info = _adapt(out, adapt_from, robot=(robot or Robot.sim).value, steps=steps, seed=seed, fresh=fresh,
                      yarp=yarp, n_steps=n_steps, progress=progress)
        _print_info(info, out, as_json)
        return
    if bc_steps < 0:
        raise InputError(f"--bc-steps must be >= 0, got {bc_steps}")
    cfg = TrainConfig(algo=algo.value, total_steps=steps, seed=seed, n_envs=n_envs, bc_steps=bc_steps,
                      env=EnvConfig(sync=sync.value))
    em = ErrorModel.load(error_model) if error_model is not None else None
    info = train(out, cfg, error_model=em, resume=not fresh, progress=progress, subproc=subproc)
    _print_info(info, out, as_json)


def _print_info(info: dict, out: Path, as_json: bool) -> None:
    # the command draws the run's learning curve (learning itself draws no figures); matplotlib
    # and Stable-Baselines3: not at `speakerloc --help`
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


def _adapt(out: Path, source: Path, *, robot: str, steps: int, seed: int, fresh: bool, yarp: YarpOptions,
           n_steps: int | None, progress: bool) -> dict:
    """``train-policy --adapt PATH --robot sim|yarp``: the saved policy continued on a body."""
    # the loop, the bodies and torch: not at `speakerloc --help`
    from ..live import RobotWorld, make_robot
    from ..rl.env import SpeakerEnv
    from ..rl.policy import default_model_dir, load_config
    from ..rl.scenario import preset
    from ..rl.train import adapt

    if str(source) == "default":
        source = default_model_dir()
    if Path(out).resolve() == Path(source).resolve():
        raise InputError(f"--out {out} is the --adapt folder: write the adapted policy elsewhere")
    cfg = load_config(source)
    env_cfg = cfg.env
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
        body = make_robot("yarp", **yarp.robot_kwargs())
        meta = {"robot": "yarp", "prefix": yarp.prefix, "server": yarp.server,
                "transport": body.transport.describe(), "faces": yarp.faces}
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
@attention_options
def evaluate_policy_cmd(
    ctx: typer.Context,
    model: Path | None = typer.Argument(None, help="Run folder or model.pt (default: the shipped policy)."),
    episodes: int = typer.Option(FromConfig(f"{_EVAL}(episodes)"), "--episodes",
                                 help="Evaluation episodes (the same for every controller)."),
    seed: int = typer.Option(10_000, "--seed", help="Seed of the first episode (away from the training seeds)."),
    fidelity: Fidelity = typer.Option(FromConfig(f"{_EVAL}(fidelity)"), "--fidelity",
                                      help="full (binaural rendering + real perception) | fast."),
    scenario: Scenario = typer.Option(FromConfig(f"{_EVAL}(scenario)"), "--scenario",
                                      help="eval (2-3 people taking turns) | train | hard."),
    controllers: str = typer.Option("policy,scripted,random", "--controllers",
                                    help="Comma list of policy, scripted, random, tracks (turn to the talker track "
                                         "heard most now; full fidelity)."),
    details: Path | None = typer.Option(None, "--details", help="Also write per-episode records (JSON)."),
    plot: Path | None = typer.Option(
        None, "--plot", help="Folder for the first episode's head trajectory, one PNG per controller."),
    localiser: str | None = localiser_option(
        None, "Also evaluate the localiser bypass (head turns straight to this deep localiser's estimate)"),
    workers: int = typer.Option(1, "--workers", min=1, help="Episodes run at once on Ray workers (the metrics "
                                "are the serial ones; not with the random controller)."),
    address: str = typer.Option(None, "--address", help="With --workers: the Ray cluster to join [default: a "
                                "local Ray]."),
    sync: Sync = sync_option(),
    as_json: bool = json_option("the metrics"),
    quiet: bool = quiet_option(),
    attention: AttentionConfig = None,
) -> None:
    """Evaluate the policy and the scripted and random baselines on the same episodes; metrics
    from the simulator's ground truth (success within 10 s, time to fixation, speaker in view,
    re-fixation after a speaker change). The --attention-* options replace the policy's own
    attention when given."""
    # the worlds, the policy and torch: not at `speakerloc --help`
    from ..rl.baselines import RandomController, ScriptedController
    from ..rl.env import with_sync
    from ..rl.evaluate import check_episodes_drawable, evaluate
    from ..rl.policy import PolicyController

    fidelity, scenario, sync = fidelity.value, scenario.value, sync.value
    bypass = localiser
    if episodes < 1:
        raise InputError(f"--episodes must be >= 1, got {episodes}")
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
    for p, what, is_dir in ((details, "--details", False), (plot, "--plot", True)):
        if p is not None:
            check_writable(p, what, folder=is_dir)
    check_episodes_drawable(seed, episodes, scenario)
    pc = PolicyController(model)
    env_config = with_sync(pc.env_config, sync)
    if attention_given(ctx):
        env_config = dataclasses.replace(env_config, attention=attention)
    ctl = {"policy": pc, "scripted": ScriptedController(), "random": RandomController(seed)}
    if "tracks" in names:
        # SciPy's signal tools: not at `speakerloc --help`
        from ..rl.tracks import TrackController

        ctl["tracks"] = TrackController(pan_step_deg=env_config.pan_step_deg, attention=env_config.attention)
    chosen = {n: ctl[n] for n in names}
    if bypass is not None:
        if fidelity != "full":
            raise InputError("--localiser needs --fidelity full (the localiser listens to rendered audio)")
        # torch: not at `speakerloc --help`
        from ..rl.bypass import BypassController

        chosen["bypass"] = BypassController(bypass, pan_step_deg=pc.env_config.pan_step_deg)
    if workers > 1 or address is not None:
        # Ray: not at `speakerloc --help`
        from ..parallel import evaluate_parallel

        if plot is not None:
            raise InputError("--plot draws the first episode's trajectory in this process; leave out --workers")
        if attention_given(ctx):  # the workers build the policy's own env config
            raise InputError("the --attention-* options run in this process; leave out --workers")
        spec = {"names": list(chosen), "model": None if model is None else str(model), "bypass": bypass,
                "fidelity": fidelity, "scenario": scenario, "sync": sync}
        prog, cb = _progress(episodes, f"evaluate ({fidelity}, {workers} workers)", quiet or as_json)
        with prog:
            res = evaluate_parallel(spec, episodes=episodes, seed=seed, workers=workers, address=address,
                                    progress=cb)
        if details is None:
            for v in res.values():
                v.pop("records", None)
    else:
        prog, cb = _progress(episodes * len(chosen), f"evaluate ({fidelity})", quiet or as_json)
        with prog:
            res = evaluate(chosen, episodes=episodes, seed=seed, fidelity=fidelity, scenario=scenario,
                           env_config=env_config, progress=cb, keep_records=details is not None,
                           trace_first=plot is not None)
    if plot is not None:
        # matplotlib: not at `speakerloc --help`
        from ..report.policy import plot_trajectory

        for n, v in res.items():
            plot_trajectory(v.pop("trace"), plot / f"trajectory_{n}_ep{seed}.png",
                            title=f"{n}, episode {seed} ({fidelity} fidelity)")
    if details is not None:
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
@attention_options
def measure_error_model_cmd(
    ctx: typer.Context,
    scenes: int = typer.Option(30, "--scenes", help="Full-fidelity scenes to run (the shipped model: 30)."),
    seed: int = typer.Option(FromConfig(f"{_MEASURE}(seed)"), "--seed", help="Seed of the first scene."),
    out: Path = typer.Option(Path("runs/errormodel.json"), "--out", help="Where to write the JSON."),
    epsilon: float = typer.Option(FromConfig(f"{_MEASURE}(epsilon)"), "--epsilon",
                                  help="Probability of a random head action."),
    sync: Sync = sync_option(),
    quiet: bool = quiet_option(),
    attention: AttentionConfig = None,
) -> None:
    """Measure the fast mode's attention error model on full-fidelity scenes (the fuzzy-L
    confusion given the true talker's ego direction; R_corr of talking and silent faces, or with
    --sync cca the decision's posterior that each face talks). The shipped ones are
    models/policy/errormodel.json (lagged) and errormodel-cca.json."""
    # the full world (SciPy, Gymnasium): not at `speakerloc --help`
    from ..rl.env import EnvConfig
    from ..rl.errormodel import measure

    if scenes < 1:
        raise InputError(f"--scenes must be >= 1, got {scenes}")
    if not 0.0 <= epsilon <= 1.0:
        raise InputError(f"--epsilon must be in [0, 1], got {epsilon}")
    check_writable(out, "--out")
    t0 = time.time()
    prog, cb = _progress(scenes, "measure", quiet)
    with prog:
        env_config = EnvConfig(sync=sync.value)
        if attention_given(ctx):
            env_config = dataclasses.replace(env_config, attention=attention)
        em = measure(scenes, seed=seed, epsilon=epsilon, env_config=env_config, progress=cb)
    em.meta["wall_s"] = round(time.time() - t0, 1)
    # the attention, when not the default, is in meta["env_config"]
    em.meta["command"] = (f"speakerloc measure-error-model --scenes {scenes} --seed {seed} --epsilon {epsilon} "
                          f"--sync {sync.value}")
    em.save(out)
    print(f"wrote {out} ({em.meta['steps']} steps, {em.meta['wall_s']} s)")
