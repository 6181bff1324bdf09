"""Does the fast training world predict the full-fidelity one? Perceived success per measure.

    python benchmarks/fast_world.py [--episodes 80] [--seed 200] [--syncs lagged,cca]

The policy is trained in the fast world (:mod:`speakerloc.rl.fast`), whose R_corr (or, with the
``cca`` perception, whose decision) is drawn from an error model measured in full fidelity
(``models/policy/errormodel*.json``). What the reward and ``info["is_success"]`` see must then
behave as in full fidelity. For each measure this runs the scripted rule on the same eval
episodes (seeds ``seed .. seed+episodes-1``; the cca model's measuring scenes used seeds
1000-1029 of the train scenario, and its random-move share was chosen on eval seeds 0-119) in
both worlds and reports:

- perceived success: share of episodes in which a centred face was perceived as the talker
  (R_corr >= success_r; with ``cca``: the decision named it);
- median step of the first perceived success (0.2 s steps);
- mean perceived R_corr of the centred face while a face is centred;
- wall time.

Writes benchmarks/results/fast_world.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import warnings
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from speakerloc.atomic import write_text  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "fast_world.json"


def run(world_name: str, sync: str, *, episodes: int, seed: int) -> dict:
    from speakerloc.errors import HeadLimitWarning
    from speakerloc.rl.baselines import ScriptedController
    from speakerloc.rl.env import EnvConfig, SpeakerEnv
    from speakerloc.rl.fast import FastWorld
    from speakerloc.rl.full import FullWorld

    cfg = EnvConfig(sync=sync)
    world = FullWorld(config=cfg) if world_name == "full" else FastWorld(config=cfg)
    env = SpeakerEnv(world, scenario="eval", config=cfg)
    ctl = ScriptedController()
    wins, first, rc = [], [], []
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeadLimitWarning)
        for s in range(seed, seed + episodes):
            obs, _ = env.reset(seed=s)
            ctl.reset()
            done, k, f = False, 0, None
            while not done:
                obs, _, term, trunc, info = env.step(ctl.act(obs, env.percept))
                k += 1
                if info["centred"]:
                    rc.append(info["r_corr"])
                if info["is_success"] and f is None:
                    f = k
                done = term or trunc
            wins.append(bool(info["is_success"]))
            if f is not None:
                first.append(f)
    env.close()
    return {"episodes": episodes, "perceived_success": round(float(np.mean(wins)), 3),
            "median_first_success_step": float(np.median(first)) if first else None,
            "mean_centred_r_corr": round(float(np.mean(rc)), 3) if rc else None,
            "wall_s": round(time.perf_counter() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=80)
    ap.add_argument("--seed", type=int, default=200)
    ap.add_argument("--syncs", default="lagged,cca")
    a = ap.parse_args()
    rows = {}
    for sync in a.syncs.split(","):
        for w in ("fast", "full"):
            rows[f"{sync}/{w}"] = run(w, sync, episodes=a.episodes, seed=a.seed)
    tab = Table(title=f"scripted rule, eval episodes {a.seed}-{a.seed + a.episodes - 1}")
    for c in ("measure / world", "perceived success", "median first success (step)", "mean centred R_corr",
              "wall (s)"):
        tab.add_column(c)
    for k, r in rows.items():
        tab.add_row(k, f"{r['perceived_success']:.3f}", str(r["median_first_success_step"]),
                    str(r["mean_centred_r_corr"]), str(r["wall_s"]))
    Console().print(tab)
    doc = {"rows": rows, "episodes": a.episodes, "seed": a.seed,
           "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                       "python": platform.python_version()},
           "command": f"python benchmarks/fast_world.py --episodes {a.episodes} --seed {a.seed} --syncs {a.syncs}"}
    write_text(RESULTS, json.dumps(doc, indent=1))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
