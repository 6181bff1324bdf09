"""Training the head policy with Stable-Baselines3 (PPO by default, DQN optional) in the fast world.

Everything that shapes a run is in one :class:`TrainConfig` (algorithm hyper-parameters, the
environment's :class:`~speakerloc.rl.env.EnvConfig`, the episodes' scenario, seeds), written to
``<out>/config.json``. A run folder holds

``config.json``          the full configuration (reproduces the run)
``monitor.csv``          one line per training episode (return, length, perceived success)
``checkpoints/``         ``model_<steps>_steps.pt`` every ``checkpoint_every`` steps (atomic)
``model.pt``             the final model (:mod:`~speakerloc.rl.policyfile`; written atomically)
``errormodel.json``      the attention error model the fast world used
``learning_curve.png``   return and perceived success against steps (drawn by the command from
                        :func:`learning_curve`: learning draws no figures)
``train.json``           wall-clock time, steps/s, final numbers

A run is resumable: calling :func:`train` again on the same folder continues from the latest
checkpoint up to ``total_steps``.
"""

from __future__ import annotations

import csv
import json
import re
import time
from pathlib import Path

import numpy as np

from ..atomic import atomic_path, write_json
from ..errors import CorruptFileError, InputError, ModelFileError, ModelMismatchError
from .baselines import ScriptedController
from .config import TrainConfig
from .env import SpeakerEnv
from .errormodel import ErrorModel, load_default
from .fast import FastWorld
from .policyfile import build_algo, load_algo, read_policy, resolve_policy, save_policy


def make_fast_env(config: TrainConfig | None = None, *, error_model: ErrorModel | None = None,
                  monitor: str | None = None, rank: int = 0):
    """One fast training environment (wrapped in SB3's Monitor when ``monitor`` is a file)."""
    cfg = config if config is not None else TrainConfig()
    env = SpeakerEnv(FastWorld(error_model, config=cfg.env), scenario=cfg.scenario, config=cfg.env)
    env.reset(seed=cfg.seed * 1000 + rank)
    if monitor is not None:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env, monitor, info_keywords=("is_success",))
    return env


def _latest_checkpoint(ckpt_dir: Path) -> tuple[Path | None, int]:
    best, best_n = None, -1
    for p in ckpt_dir.glob("model_*_steps.pt"):
        m = re.match(r"model_(\d+)_steps\.pt$", p.name)
        if m and int(m.group(1)) > best_n:
            best, best_n = p, int(m.group(1))
    if best is None and any(ckpt_dir.glob("model_*_steps.zip")):
        raise ModelFileError(
            f"{ckpt_dir} holds only Stable-Baselines3 checkpoints (pickled .zip files, which are not "
            "loaded: they could run code); start over with --fresh or another --out")
    return best, max(best_n, 0)


def _load_checkpoint(ckpt: Path, env, **kw):
    """Load a checkpoint to resume from; a damaged one is refused with what to do."""
    try:
        return load_algo(ckpt, env, **kw)[0]
    except ModelFileError as exc:
        raise CorruptFileError(
            f"checkpoint {ckpt} is damaged ({exc}); delete it to resume from the previous checkpoint, "
            "or start over with --fresh") from exc


def _save_atomic(model, path: Path, cfg: TrainConfig) -> None:
    save_policy(model, path, cfg)


def _checkpoint_callback(out: Path, every: int, cfg: TrainConfig):
    """Every ``every`` calls (steps of the vectorised env), an atomic checkpoint in our format
    (SB3's CheckpointCallback pickles and writes in place, so a kill mid-save left a file that
    broke every later resume)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Ckpt(BaseCallback):
        def _on_step(self) -> bool:
            if self.n_calls % every == 0:
                save_checkpoint(self.model, out, int(self.model.num_timesteps), cfg)
            return True

    return _Ckpt()


def train(
    out_dir,
    config: TrainConfig | None = None,
    *,
    error_model: ErrorModel | None = None,
    resume: bool = True,
    progress: bool = False,
    verbose: int = 0,
    subproc: bool = False,
) -> dict:
    """Train a policy in the fast world; write the run folder (see the module docstring).

    Parameters
    ----------
    out_dir : str or Path
    config : TrainConfig, optional
        Default hyper-parameters when omitted. When resuming, must equal the saved one.
    error_model : ErrorModel, optional
        Default: the shipped measured model.
    resume : bool
        Continue from the latest checkpoint in ``out_dir/checkpoints`` when there is one.
    progress : bool
        Show SB3's rich progress bar.
    subproc : bool
        Step the ``n_envs`` environments in their own processes (SB3 ``SubprocVecEnv``, one core
        each) instead of in this one: the same seeded environments, so the same rollouts and
        the same policy; worth it when an environment step costs more than the inter-process
        round trip.

    Returns
    -------
    dict
        ``{"steps", "wall_s", "steps_per_s", "model", "final_mean_return", "final_success"}``.
    """
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv


    torch.set_num_threads(1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = config if config is not None else TrainConfig()
    cfg_path = out / "config.json"
    ckpt_dir = out / "checkpoints"
    ckpt, done_steps = _latest_checkpoint(ckpt_dir) if resume else (None, 0)
    if ckpt is not None and cfg_path.exists():
        try:
            saved = TrainConfig.from_dict(json.loads(cfg_path.read_text())["train"])
        except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as exc:
            raise CorruptFileError(f"{cfg_path} is damaged ({exc}); use another --out or --fresh") from exc
        if saved != cfg:
            raise ModelMismatchError(
                f"{out} holds a run with another configuration; use another --out or resume with "
                f"the same settings (saved: {saved.to_dict()})")
    em = error_model if error_model is not None else load_default(cfg.env.sync)
    em.save(out / "errormodel.json")
    write_json(cfg_path, {"train": cfg.to_dict(), "error_model_meta": em.meta})

    mon_dir = out / "monitor"
    mon_dir.mkdir(exist_ok=True)
    part = len(list(mon_dir.glob("*.monitor.csv"))) // max(cfg.n_envs, 1)
    fns = [
        (lambda r=r: make_fast_env(cfg, error_model=em, monitor=str(mon_dir / f"p{part}_e{r}"), rank=r + 100 * part))
        for r in range(cfg.n_envs)
    ]
    if subproc and cfg.n_envs > 1:
        from stable_baselines3.common.vec_env import SubprocVecEnv

        venv = SubprocVecEnv(fns, start_method="forkserver")
    else:
        venv = DummyVecEnv(fns)
    venv.seed(cfg.seed + 7919 * part)
    if ckpt is not None:
        model = _load_checkpoint(ckpt, venv, seed=cfg.seed)
    else:
        model = build_algo(cfg, venv, seed=cfg.seed, verbose=verbose)
    remaining = cfg.total_steps - int(model.num_timesteps)
    t0, c0 = time.time(), time.process_time()
    if ckpt is None and cfg.bc_steps > 0 and cfg.algo == "ppo":
        behaviour_clone(model, cfg, em)
    if remaining > 0:
        cb = _checkpoint_callback(out, max(1, cfg.checkpoint_every // cfg.n_envs), cfg)
        model.learn(total_timesteps=remaining, callback=cb, reset_num_timesteps=ckpt is None,
                    progress_bar=progress)
    wall, cpu = time.time() - t0, time.process_time() - c0
    _save_atomic(model, out / "model.pt", cfg)
    venv.close()
    return _finish(out, model, wall=wall, cpu=cpu, remaining=remaining, resumed_from=done_steps,
                   resumed=ckpt is not None)


def _finish(out: Path, model, *, wall: float, cpu: float, remaining: int, resumed_from: int, resumed: bool,
            **extra) -> dict:
    """train.json of a finished (or stopped) run: times and the last 200 training episodes'
    mean return and perceived success (the curve itself: :func:`learning_curve`)."""
    curve = learning_curve(out)
    tail = curve["return"][-200:] if curve["return"].size else np.zeros(1)
    succ = curve["success"][-200:] if curve["success"].size else np.zeros(1)
    info = {"steps": int(model.num_timesteps), "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
            "steps_per_s": round(max(remaining, 0) / max(wall, 1e-9), 1),
            "model": str(out / "model.pt"), "final_mean_return": float(np.mean(tail)),
            "final_success": float(np.mean(succ)), "resumed_from": int(resumed_from), **extra}
    prev = _read_prev(out / "train.json")
    info["total_wall_s"] = round(prev.get("total_wall_s", 0.0) * resumed + wall, 1)
    write_json(out / "train.json", info)
    return info


def _read_prev(path: Path) -> dict:
    """A run's earlier train.json, or {} when missing or damaged (it only carries a wall time)."""
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return {}
    return d if isinstance(d, dict) else {}


def behaviour_clone(model, cfg: TrainConfig, error_model: ErrorModel) -> float:
    """Fit ``model``'s policy to the scripted controller's actions in the fast world.

    Returns the final mean cross-entropy (nats).
    """
    import torch

    env = make_fast_env(cfg, error_model=error_model, rank=10_000)
    ctl = ScriptedController()
    obs_l, act_l = [], []
    obs, _ = env.reset(seed=cfg.seed + 10_000)
    for k in range(cfg.bc_steps):
        a = ctl.act(obs, env.percept)
        obs_l.append(obs)
        act_l.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            obs, _ = env.reset(seed=cfg.seed + 10_000 + k + 1)
    x = torch.as_tensor(np.asarray(obs_l, dtype=np.float32))
    y = torch.as_tensor(np.asarray(act_l, dtype=np.int64))
    pol = model.policy
    opt = torch.optim.Adam(pol.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(cfg.seed)
    loss_v = float("nan")
    for _ in range(cfg.bc_epochs):
        perm = torch.randperm(len(y), generator=gen)
        tot, n = 0.0, 0
        for i in range(0, len(y), 256):
            idx = perm[i : i + 256]
            dist = pol.get_distribution(x[idx])
            loss = -dist.log_prob(y[idx]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * len(idx)
            n += len(idx)
        loss_v = tot / n
    return loss_v


def learning_curve(run_dir) -> dict:
    """Training episodes of a run in time order: steps, return, perceived success (arrays)."""
    rows = []
    for p in sorted(Path(run_dir, "monitor").glob("*.monitor.csv")):
        m = re.match(r"p(\d+)_e", p.name)
        part = int(m.group(1)) if m else 0  # one part per (re)start; "t" restarts with each
        with open(p) as f:
            next(f, None)  # the JSON header line
            for row in csv.DictReader(f):
                rows.append((part, float(row["t"]), float(row["r"]), int(row["l"]),
                             row.get("is_success", "False") == "True"))
    rows.sort()
    if not rows:
        return {"steps": np.zeros(0), "return": np.zeros(0), "success": np.zeros(0)}
    _, t, r, length, s = (np.array(v) for v in zip(*rows, strict=True))
    return {"steps": np.cumsum(length), "return": r, "success": s.astype(float)}


# ---------------------------------------------------------------------------------------------
# domain adaptation: continuing a trained policy on a body
def _adapt_checkpoint_callback(out: Path, every: int, base, cfg: TrainConfig):
    """An SB3 callback that writes ``checkpoints/model_<steps>_steps.pt`` atomically.

    It saves at the start of a rollout, i.e. right after the previous update (a checkpoint
    taken at a rollout's end would hold the weights from before that rollout's update), once
    at least ``every`` steps have passed since the last one.
    """
    class _Ckpt(base):
        def __init__(self):
            super().__init__()
            self.last = None
            self.updated_at = None  # steps at the last update (the weights' own count)

        def _on_training_start(self) -> None:
            self.last = self.updated_at = int(self.model.num_timesteps)

        def _on_rollout_start(self) -> None:
            n = self.updated_at = int(self.model.num_timesteps)
            if n - self.last >= every:
                save_checkpoint(self.model, out, n, cfg)
                self.last = n

        def _on_step(self) -> bool:
            return True

    return _Ckpt()


def save_checkpoint(model, out_dir, steps: int, cfg: TrainConfig) -> Path:
    """Write ``<out_dir>/checkpoints/model_<steps>_steps.pt`` atomically; returns its path."""
    d = Path(out_dir) / "checkpoints"
    p = d / f"model_{int(steps)}_steps.pt"
    _save_atomic(model, p, cfg)
    return p


def adapt(
    out_dir,
    source,
    env,
    *,
    steps: int,
    n_steps: int | None = None,
    checkpoint_every: int | None = None,
    resume: bool = True,
    progress: bool = False,
    callback=None,
    meta: dict | None = None,
) -> dict:
    """Continue training a saved PPO policy on another world (the paper's domain adaptation).

    The model is rebuilt from ``source``'s configuration with its weights, optimiser state and
    step count (:func:`~speakerloc.rl.policyfile.load_algo`), attached to ``env`` (typically
    ``SpeakerEnv(RobotWorld(make_robot("yarp"), config=cfg), config=cfg)`` with ``cfg`` the
    source's :class:`~speakerloc.rl.env.EnvConfig`), and trained for ``steps`` more
    environment steps with ``reset_num_timesteps=False``. ``out_dir`` gets the files
    :func:`train` writes (``config.json`` with the source's TrainConfig plus an ``"adapt"``
    section, ``errormodel.json`` when the source has one, ``monitor/``, ``checkpoints/``,
    ``model.pt``, ``learning_curve.png`` of the adaptation episodes, ``train.json``); it is a
    policy folder (:class:`~speakerloc.rl.policy.PolicyController`, ``--policy``). Calling
    again on the same folder with the same arguments continues from its latest checkpoint.

    Parameters
    ----------
    out_dir : str or Path
    source : str or Path
        A policy folder (``model.pt`` + ``config.json``) or its ``model.pt``.
    env : SpeakerEnv
        Built with the source's EnvConfig (checked). Closed at the end (the head is stopped).
    steps : int
        Environment steps to add. PPO collects whole rollouts of ``n_steps``, so the run ends
        at the first rollout boundary at or past ``steps``.
    n_steps : int, optional
        Rollout length; default the model's own (256 for the shipped policy, ~51 s of robot
        time at 0.2 s per step). A shorter one (>= 2) gives more frequent updates on a slow body;
        the minibatch is capped to it.
    checkpoint_every : int, optional
        Steps between checkpoints (default: every rollout).
    resume : bool
        Continue from ``out_dir/checkpoints`` when a run with the same source, steps and
        rollout length is there.
    progress : bool
        SB3's rich progress bar.
    callback : BaseCallback, optional
        Extra SB3 callback (e.g. to record what the policy does).
    meta : dict, optional
        Stored in ``config.json["adapt"]`` (e.g. the robot and its options).

    Returns
    -------
    dict
        As :func:`train`, plus ``"source_steps"`` (steps of the source model) and
        ``"adapted_steps"`` (steps done on ``env`` so far, this folder's runs together).

    Raises
    ------
    ModelMismatchError
        The source is not a PPO policy, ``env`` was built with another EnvConfig, or
        ``out_dir`` holds an adaptation run with other settings.
    InputError
        Bad ``steps``, ``n_steps`` or ``checkpoint_every``.
    """
    import shutil

    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from stable_baselines3.common.monitor import Monitor


    torch.set_num_threads(1)
    for name, v, lo in (("steps", steps, 1), ("n_steps", n_steps, 2), ("checkpoint_every", checkpoint_every, 1)):
        if v is None and name != "steps":
            continue
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise InputError(f"{name} must be an integer >= {lo}, got {v!r}")
    src_zip, src_cfg = resolve_policy(source)
    src_meta, cfg, _ = read_policy(src_zip)
    if cfg.algo != "ppo":
        raise ModelMismatchError(f"{src_zip} is a {cfg.algo} policy; adaptation continues PPO only")
    env_cfg = getattr(env, "config", None)
    if env_cfg != cfg.env:
        raise ModelMismatchError(
            f"the environment uses {env_cfg}, the policy {src_zip} was trained with {cfg.env}: "
            "build it with the policy's EnvConfig (speakerloc.rl.policy.load_config(path).env)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_dir = out / "checkpoints"
    cfg_path = out / "config.json"
    src_steps = int(src_meta["num_timesteps"])
    want = {"source": str(src_zip.resolve()), "source_steps": src_steps, "steps": int(steps),
            "n_steps": None if n_steps is None else int(n_steps)}
    ckpt, _ = _latest_checkpoint(ckpt_dir) if resume else (None, 0)
    if ckpt is not None and cfg_path.exists():
        try:
            saved = json.loads(cfg_path.read_text()).get("adapt", {})
        except (json.JSONDecodeError, AttributeError, UnicodeDecodeError) as exc:
            raise CorruptFileError(f"{cfg_path} is damaged ({exc}); use another --out or --fresh") from exc
        if {k: saved.get(k) for k in want} != want:
            raise ModelMismatchError(
                f"{out} holds an adaptation run with other settings ({ {k: saved.get(k) for k in want} }); "
                f"use another --out, --fresh, or the same arguments ({want})")
    if not resume:  # start over: this folder's earlier adaptation must not be resumed or plotted
        for p in [*ckpt_dir.glob("model_*_steps.pt"), *(out / "monitor").glob("*.monitor.csv")]:
            p.unlink()
    adapt_meta = {**want, **(meta or {})}
    write_json(cfg_path, {"train": cfg.to_dict(), "adapt": adapt_meta}, default=str)
    if (src_cfg.parent / "errormodel.json").exists() and src_cfg.parent.resolve() != out.resolve():
        with atomic_path(out / "errormodel.json") as tmp:
            shutil.copyfile(src_cfg.parent / "errormodel.json", tmp)

    mon_dir = out / "monitor"
    mon_dir.mkdir(exist_ok=True)
    part = len(list(mon_dir.glob("*.monitor.csv")))
    menv = Monitor(env, str(mon_dir / f"p{part}_e0"), info_keywords=("is_success",))
    custom = {}
    if n_steps is not None:
        custom = {"n_steps": int(n_steps), "batch_size": min(int(cfg.batch_size), int(n_steps))}
    if ckpt is not None:
        model = _load_checkpoint(ckpt, menv, **custom)
    else:
        model = load_algo(src_zip, menv, **custom)[0]
    model.set_random_seed(cfg.seed + 7919 * (part + 1))
    target = src_steps + int(steps)
    remaining = target - int(model.num_timesteps)
    every = int(checkpoint_every) if checkpoint_every is not None else int(model.n_steps)
    ckpt_cb = _adapt_checkpoint_callback(out, every, BaseCallback, cfg)
    cbs = [ckpt_cb]
    if callback is not None:
        cbs.append(callback)
    t0, c0 = time.time(), time.process_time()
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=CallbackList(cbs),
                        reset_num_timesteps=False, progress_bar=progress)
    finally:
        # the latest weights survive a Ctrl-C or a lost robot; the head is stopped either way.
        # Stopped inside a rollout, the weights are those of the last update: count the steps
        # up to it only, so that a resumed run collects the unfinished rollout again.
        if int(model.num_timesteps) < target and ckpt_cb.updated_at is not None:
            model.num_timesteps = ckpt_cb.updated_at
        save_checkpoint(model, out, int(model.num_timesteps), cfg)
        _save_atomic(model, out / "model.pt", cfg)
        menv.close()
    wall, cpu = time.time() - t0, time.process_time() - c0
    return _finish(out, model, wall=wall, cpu=cpu, remaining=remaining, resumed_from=int(target - remaining),
                   resumed=ckpt is not None, source_steps=src_steps,
                   adapted_steps=int(model.num_timesteps) - src_steps, n_steps=int(model.n_steps))
