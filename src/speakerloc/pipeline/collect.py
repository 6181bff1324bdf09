"""Stage ``collect``: a self-supervised dataset collected with the run's policy, and its label quality."""

from __future__ import annotations

from pathlib import Path

from ..dataset import Dataset
from ..parallel import collect_parallel
from ..report.selfsup import plot_label_errors
from ..rl.policy import default_model_dir
from ..selfsup.collect import CollectConfig, collect
from .config import DemoConfig
from .context import RunContext, StageResult
from .fmt import deg, pct
from .policy import policy_dir

__all__ = ["stage_collect"]


def stage_collect(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Collect a self-supervised dataset with the policy; report its label quality."""
    model_dir = ctx.objects.get("policy_dir") or policy_dir(cfg, out)
    policy = "default" if Path(model_dir) == default_model_dir() else str(model_dir)
    att = cfg.attention  # the collector perceives with the demo's one attention, whatever its policy saved
    ccfg = CollectConfig(scene_s=cfg.collect_scene_s, explore_mode=cfg.collect_explore)
    upd = ctx.bars.task("collect: self-labelled samples", cfg.collect_samples)

    def progress(ev):
        if "n" in ev:
            upd(min(ev["n"], cfg.collect_samples))

    kw = dict(samples=cfg.collect_samples, head="icub", config=ccfg, policy=policy, seed=cfg.seed,
              overwrite=True, max_scenes=cfg.collect_max_scenes, progress=progress, attention=att, sync=cfg.sync)
    if cfg.collect_workers > 1:
        r = collect_parallel(out / "dataset", workers=cfg.collect_workers, **kw)
    else:
        r = collect(out / "dataset", **kw)
    ds = Dataset.open(out / "dataset", "r")
    a = ds.arrays(fields=("azimuth_deg", "truth"))
    q = r["quality"]
    figs = []
    if len(ds):
        figs.append(("Self-supervised labels against the simulator's truth (metadata only: never used "
                     "for training)", plot_label_errors(out / "fig_label_errors.png", a["azimuth_deg"], a["truth"],
                                                        title=f"{len(ds)} self-labelled samples")))
    m = {"samples": r["samples"], "scenes": r["scenes"], "simulated_seconds": r["simulated_seconds"],
         "onsets": r["onsets"], "labelled": r["labelled"], "dropped": r["dropped"],
         "dropped_by_reason": r["dropped_by_reason"], "policy": policy, "head": r["head"], "sr": r["sr"],
         "attention": att.to_dict(), "sync": r["sync"], "quality": q, "labels_per_simulated_minute": round(60.0 * r["samples"] / max(r["simulated_seconds"], 1e-9), 2)}
    ctx.objects["dataset"] = out / "dataset"
    text = (f"The policy drove the simulated head through {r['scenes']} scenes "
            f"({r['simulated_seconds']:.0f} s, training voices only). Each speech onset's binaural "
            f"evidence was kept and labelled with the direction of the face fixated next, if its mouth "
            f"moved with the speech: {r['samples']} labels. Against the simulator's truth: mean error "
            f"{deg(q.get('label_mae_deg'))}, wrong person {pct(q.get('wrong_person_share'))}.")
    table = ("evidence dropped, by reason", ["reason", "chunks"], [[k, v] for k, v in r["dropped_by_reason"].items()])
    return StageResult("collect", m, figs, text, [table])
