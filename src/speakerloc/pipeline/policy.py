"""Stage ``policy``: the head policy (shipped, or trained in the run) against the scripted and random
baselines on the same full-fidelity episodes.

The episodes' perception runs the demo's attention (:attr:`DemoConfig.attention`, through
``EnvConfig.attention``); the policy's state does not depend on it (the five fuzzy labels), so a
policy trained with another attention still reads the same observation layout.
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

from ..atomic import atomic_path
from ..report.policy import plot_trajectory
from ..rl.baselines import RandomController, ScriptedController
from ..rl.env import EnvConfig
from ..rl.evaluate import evaluate
from ..rl.policy import PolicyController, default_model_dir
from ..rl.train import TrainConfig, train
from .config import DemoConfig
from .context import RunContext, StageResult

__all__ = ["env_config", "policy_dir", "stage_policy"]


def env_config(cfg: DemoConfig, controller: PolicyController) -> EnvConfig:
    """The environment of the run's episodes: the policy's own, with the demo's attention and who-is-talking measure."""
    return replace(controller.env_config, attention=cfg.attention, sync=cfg.sync)


def _learning_curve_fig(src_dir: Path, out: Path) -> Path | None:
    src = Path(src_dir) / "learning_curve.png"
    if not src.exists():
        return None
    dst = out / "fig_learning_curve.png"
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)
    return dst


def policy_dir(cfg: DemoConfig, out: Path) -> Path:
    """The policy folder of the run: ``out/policy`` when trained here, else the shipped one."""
    trained = out / "policy"
    if cfg.train_policy or (trained / "model.pt").exists() and (trained / "config.json").exists():
        return trained
    return default_model_dir()


def stage_policy(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Train (``cfg.train_policy``) or load the head policy; evaluate it against the baselines."""
    train_info = None
    if cfg.train_policy:
        upd = ctx.bars.task(f"policy: training {cfg.policy_steps} steps", None)
        tc = TrainConfig(total_steps=cfg.policy_steps, seed=cfg.seed, env=EnvConfig(attention=cfg.attention))
        train_info = train(out / "policy", tc, resume=False, progress=False)
        upd(1, total=1)
        model_dir = out / "policy"
    else:
        model_dir = default_model_dir()
    pc = PolicyController(model_dir)
    env = env_config(cfg, pc)
    ctls = {"policy": pc, "scripted": ScriptedController(), "random": RandomController(cfg.seed)}
    upd = ctx.bars.task("policy: full-fidelity episodes", cfg.policy_episodes * len(ctls))
    res = evaluate(ctls, episodes=cfg.policy_episodes, seed=cfg.policy_seed, fidelity="full",
                   env_config=env, progress=lambda d, n: upd(d, n), keep_records=True, trace_first=True)
    ctx.objects["policy_records"] = {k: v.pop("records") for k, v in res.items()}
    ctx.objects["policy_env_config"] = env
    ctx.objects["policy_attention"] = pc.env_config.attention
    ctx.objects["policy_dir"] = model_dir
    traces = {k: v.pop("trace", None) for k, v in res.items()}
    figs = []
    if traces.get("policy"):
        figs.append(("The policy's head trajectory in the first evaluation episode beside the talkers' "
                     "directions (thick while talking; dots: a talker centred)",
                     plot_trajectory(traces["policy"], out / "fig_policy_trajectory.png",
                                     title=f"learned policy, episode {cfg.policy_seed} (full fidelity)")))
    if traces.get("scripted"):
        figs.append(("The scripted baseline on the same episode",
                     plot_trajectory(traces["scripted"], out / "fig_scripted_trajectory.png",
                                     title=f"scripted baseline, episode {cfg.policy_seed} (full fidelity)")))
    lc = _learning_curve_fig(model_dir, out)
    if lc is not None:
        figs.append(("Learning curve of the policy in the fast world (return and perceived success)"
                     + ("" if cfg.train_policy else ": the shipped policy's training run"), lc))
    src = "trained in this run" if cfg.train_policy else "the default policy shipped with the package"
    m = {"policy": src, "model": str(model_dir / "model.pt") if cfg.train_policy else "shipped",
         "episodes": cfg.policy_episodes, "seeds": [cfg.policy_seed, cfg.policy_seed + cfg.policy_episodes - 1],
         "controllers": res, "attention": env.attention.to_dict(),
         "policy_attention": pc.env_config.attention.to_dict()}
    if train_info is not None:
        m["train"] = {k: train_info[k] for k in ("steps", "wall_s", "final_mean_return", "final_success")}
    rows = [[k, v["success_rate"], v["median_time_to_fixation_s"], v["frac_time_speaker_in_view"],
             v["refixation_rate"], v["mean_return"]] for k, v in res.items()]
    table = (f"{cfg.policy_episodes} full-fidelity episodes (binaural rendering, real perception), seeds "
             f"{cfg.policy_seed}..{cfg.policy_seed + cfg.policy_episodes - 1}",
             ["controller", "success ≤ 10 s", "median time to fixation (s)", "speaker in view",
              "re-fixation rate", "mean return"], rows)
    text = (f"The head policy ({src}) against a scripted controller (turn toward the nearest face, "
            "centre it) and a random one, on the same episodes. Metrics come from the simulator's "
            "ground truth; the controllers only see the perception.")
    return StageResult("policy", m, figs, text, [table])
