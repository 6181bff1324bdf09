"""Issue 12 downstream: the loop with the paper's lagged R_corr against the cca decision, same seeds.

    python benchmarks/teacher_downstream.py [--quick] [--only collect,policy,demo]

Before (``--sync lagged``, the paper's R_corr at each face's tracked lag, the collector gating on
the calibrated R_corr test) and after (``--sync cca``, the sequential decision of
:mod:`speakerloc.sync.decision` for the collector's gate, the policy's R_corr and the tracks
controller), on the same scenes and episodes:

1. collection (``speakerloc collect``, scripted head, the default CollectConfig: 40 s scenes of
   2-3 people taking turns, RT60 0.3 s, SNR 10 dB, training voices): share of labels pointing at
   the wrong person (the simulator's truth, attached after the run), labels per simulated minute,
   label MAE;
2. the head policy in the full world (``speakerloc evaluate-policy --fidelity full``, the eval
   scenario, the shipped policy and the tracks controller): success within 10 s, median time to
   fixation and to re-fixation after a speaker change, re-fixation rate (ground-truth metrics);
3. the demo scene (``speakerloc demo``'s sync stage, 3 faces, 20 s, several seeds): in the
   single-talker 2 s windows, the right face picked by the paper's R_corr (best r; best r and
   calibrated p < 0.05) and by the decision (named at the window's end; ranked first).

Writes benchmarks/results/teacher_downstream.json.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from speakerloc.atomic import write_text  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "teacher_downstream.json"
SYNCS = ("lagged", "cca")


def collection(sync: str, *, scenes: int, seed: int, work: Path) -> dict:
    from speakerloc.selfsup.collect import CollectConfig, collect

    t = time.perf_counter()
    r = collect(work / f"collect_{sync}", samples=1 << 30, head="icub", config=CollectConfig(), policy="scripted",
                seed=seed, overwrite=True, max_scenes=scenes, sync=sync)
    q = r["quality"]
    return {"scenes": r["scenes"], "simulated_s": r["simulated_seconds"], "onsets": r["onsets"],
            "labels": r["samples"], "labels_per_min": round(60.0 * r["samples"] / r["simulated_seconds"], 2),
            "wrong_person_share": q["wrong_person_share"], "label_mae_deg": q["label_mae_deg"],
            "dropped_by_reason": r["dropped_by_reason"], "wall_s": round(time.perf_counter() - t, 1)}


def policy(sync: str, *, episodes: int, seed: int) -> dict:
    import torch

    from speakerloc.rl.evaluate import evaluate
    from speakerloc.rl.policy import PolicyController
    from speakerloc.rl.tracks import TrackController

    torch.set_num_threads(1)
    pc = PolicyController()
    cfg = replace(pc.env_config, sync=sync)
    ctls = {"policy": pc, "tracks": TrackController(pan_step_deg=cfg.pan_step_deg, attention=cfg.attention)}
    t = time.perf_counter()
    res = evaluate(ctls, episodes=episodes, seed=seed, fidelity="full", scenario="eval", env_config=cfg)
    keys = ("success_rate", "median_time_to_fixation_s", "frac_time_speaker_in_view", "median_refixation_s",
            "refixation_rate", "episodes")
    out = {name: {k: res[name].get(k) for k in keys} for name in ctls}
    out["wall_s"] = round(time.perf_counter() - t, 1)
    return out


def demo_scene(seeds, work: Path) -> dict:
    from speakerloc.pipeline import DemoConfig
    from speakerloc.pipeline.context import RunContext
    from speakerloc.pipeline.sync import stage_sync

    per, pooled = {}, {"n": 0, "paper_best": 0, "paper_signif": 0, "named": 0, "wrong": 0, "ranked": 0}
    for s in seeds:
        out = work / f"demo_{s}"
        out.mkdir(parents=True, exist_ok=True)
        m = stage_sync(DemoConfig.full(seed=s), out, RunContext()).metrics
        d, n = m["decision"], m["single_talker_windows"]
        per[s] = {"single_talker_windows": n, "paper_best_r": m["active_speaker_accuracy"],
                  "paper_best_r_and_p05": m["significant_and_right"], "decision_named_right": d["named_right"],
                  "decision_named_wrong": d["named_wrong"], "decision_ranked_right": d["ranked_right"]}
        if n and d["single_talker_windows"] == n:
            pooled["n"] += n
            pooled["paper_best"] += round(m["active_speaker_accuracy"] * n)
            pooled["paper_signif"] += round(m["significant_and_right"] * n)
            pooled["named"] += round(d["named_right"] * n)
            pooled["wrong"] += round(d["named_wrong"] * n)
            pooled["ranked"] += round(d["ranked_right"] * n)
    n = max(pooled["n"], 1)
    return {"seeds": list(seeds), "per_seed": per, "single_talker_windows": pooled["n"],
            "paper_best_r": round(pooled["paper_best"] / n, 4), "paper_best_r_and_p05": round(pooled["paper_signif"] / n, 4),
            "decision_named_right": round(pooled["named"] / n, 4), "decision_named_wrong": round(pooled["wrong"] / n, 4),
            "decision_ranked_right": round(pooled["ranked"] / n, 4)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer scenes, episodes and demo seeds")
    ap.add_argument("--only", default="collect,policy,demo", help="comma list of collect, policy, demo")
    ap.add_argument("--work", type=Path, default=None, help="folder for the datasets (default: a temporary one)")
    args = ap.parse_args(argv)
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    con = Console()
    warnings.simplefilter("ignore")
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    n_scenes, n_ep, demo_seeds = (6, 4, (0, 1)) if args.quick else (30, 20, (0, 1, 2, 3, 4))
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        if "collect" in only:
            results["collect"] = {s: collection(s, scenes=n_scenes, seed=1000, work=work) for s in SYNCS}
            results["collect"]["settings"] = {"scenes": n_scenes, "seed": 1000, "policy": "scripted", "head": "icub"}
        if "policy" in only:
            results["policy"] = {s: policy(s, episodes=n_ep, seed=0) for s in SYNCS}
            results["policy"]["settings"] = {"episodes": n_ep, "seed": 0, "fidelity": "full", "scenario": "eval"}
        if "demo" in only:
            results["demo"] = demo_scene(demo_seeds, work)
    results["quick"] = bool(args.quick)

    if "collect" in results:
        t = Table(title="collection: scripted head, same scenes (truth attached after the run)")
        for c in ("sync", "scenes", "labels", "labels / sim. min", "wrong person", "label MAE (deg)"):
            t.add_column(c, justify="right")
        for s in SYNCS:
            r = results["collect"][s]
            t.add_row(s, str(r["scenes"]), str(r["labels"]), f"{r['labels_per_min']:.2f}",
                      f"{100 * r['wrong_person_share']:.1f} %", f"{r['label_mae_deg']:.2f}")
        con.print(t)
    if "policy" in results:
        t = Table(title="head policy, full world, same episodes (ground-truth metrics)")
        for c in ("sync", "controller", "success", "median TTF (s)", "median refix (s)", "refix rate", "in view"):
            t.add_column(c, justify="right")
        for s in SYNCS:
            for name in ("policy", "tracks"):
                v = results["policy"][s][name]
                t.add_row(s, name, f"{v['success_rate']:.2f}", str(v["median_time_to_fixation_s"]),
                          str(v["median_refixation_s"]), str(v["refixation_rate"]), f"{v['frac_time_speaker_in_view']:.2f}")
        con.print(t)
    if "demo" in results:
        d = results["demo"]
        t = Table(title=f"demo scene, {d['single_talker_windows']} single-talker 2 s windows, seeds {d['seeds']}")
        for c in ("paper: best r", "paper: best r, p<0.05", "decision: named right", "named wrong", "ranked right"):
            t.add_column(c, justify="right")
        t.add_row(*(f"{100 * d[k]:.0f} %" for k in ("paper_best_r", "paper_best_r_and_p05", "decision_named_right",
                                                    "decision_named_wrong", "decision_ranked_right")))
        con.print(t)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    write_text(RESULTS, json.dumps(results, indent=1, default=lambda o: o.item() if isinstance(o, np.generic) else str(o)))
    con.print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
