"""Head-policy speed: fast-world env steps/s, PPO training steps/s, full-fidelity step cost; and
the shipped policy against the scripted and random baselines on fast episodes.

- fast world: raw ``SpeakerEnv(FastWorld)`` steps per second with the scripted controller
  (what the RL loop must afford: thousands per second);
- training: PPO steps per second (8 fast envs, the shipped hyper-parameters) over a short run;
- full world: seconds per environment step (0.2 s of sensing: binaural rendering of real voices
  in a reverberant room, the streaming attention, envelopes and R_corr) and its real-time factor;
- accuracy: success rate, median time to fixation, speaker in view, in the fast world.

Wall and CPU (process) times are both given: the machine is shared, and CPU time is what one
core would need alone.

Usage: ``python benchmarks/policy.py [--quick]``; writes ``benchmarks/results/policy.json``.

The issue's full-fidelity evaluation (200 episodes, 2-3 people taking turns, RT60 0.3 s, SNR
10 dB; the shipped policy against the scripted and random baselines on the same episodes) is
long, so it runs in resumable shards of ``--shard`` episodes, each written to
``benchmarks/results/policy_full/shard_<first>.json`` (finished shards are skipped on a rerun;
several processes can share the work with ``--part K/N``), then merged into
``benchmarks/results/policy_full.json``::

    python benchmarks/policy.py --full-eval 200 [--shard 10] [--part 1/2]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from speakerloc.atomic import write_text  # noqa: E402


def fast_env_speed(steps: int) -> dict:
    from speakerloc.rl.baselines import ScriptedController
    from speakerloc.rl.env import SpeakerEnv
    from speakerloc.rl.fast import FastWorld

    env = SpeakerEnv(FastWorld())
    ctl = ScriptedController()
    obs, _ = env.reset(seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(steps):
        obs, r, term, trunc, _ = env.step(ctl.act(obs, env.percept))
        if term or trunc:
            obs, _ = env.reset(seed=k)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"steps": steps, "steps_per_s_wall": round(steps / wall, 1), "steps_per_s_cpu": round(steps / cpu, 1)}


def train_speed(steps: int) -> dict:
    from speakerloc.rl.train import TrainConfig, train

    with tempfile.TemporaryDirectory() as d:
        t0, c0 = time.perf_counter(), time.process_time()
        info = train(d, TrainConfig(total_steps=steps, checkpoint_every=10**9, bc_steps=0))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"steps": info["steps"], "steps_per_s_wall": round(info["steps"] / wall, 1),
            "steps_per_s_cpu": round(info["steps"] / cpu, 1)}


def full_step_cost(episodes: int) -> dict:
    from speakerloc.rl.baselines import ScriptedController
    from speakerloc.rl.env import SpeakerEnv
    from speakerloc.rl.full import FullWorld

    env = SpeakerEnv(FullWorld(), scenario="eval")
    ctl = ScriptedController()
    n, wall, cpu = 0, 0.0, 0.0
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep, options={"episode": 20_000 + ep})
        done = False
        t0, c0 = time.perf_counter(), time.process_time()
        while not done:
            obs, r, term, trunc, _ = env.step(ctl.act(obs, env.percept))
            done = term or trunc
            n += 1
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
    step_s = env.config.step_s
    return {"steps": n, "s_per_step_wall": round(wall / n, 4), "s_per_step_cpu": round(cpu / n, 4),
            "real_time_factor_cpu": round(cpu / n / step_s, 3)}


def fast_accuracy(episodes: int) -> dict:
    from speakerloc.rl.baselines import RandomController, ScriptedController
    from speakerloc.rl.evaluate import evaluate
    from speakerloc.rl.policy import PolicyController

    pc = PolicyController()
    return evaluate({"policy": pc, "scripted": ScriptedController(), "random": RandomController(0)},
                    episodes=episodes, seed=10_000, fidelity="fast", env_config=pc.env_config)


FULL_SEED = 10_000


def full_eval(episodes: int, shard: int, part: str) -> dict:
    """Run (or resume) the sharded full-fidelity evaluation; merge what is done."""
    from speakerloc.rl.baselines import RandomController, ScriptedController
    from speakerloc.rl.evaluate import evaluate, merge
    from speakerloc.rl.policy import PolicyController

    k, n = (int(v) for v in part.split("/"))
    d = Path(__file__).resolve().parent / "results" / "policy_full"
    d.mkdir(parents=True, exist_ok=True)
    starts = list(range(FULL_SEED, FULL_SEED + episodes, shard))
    pc = PolicyController()
    for j, s0 in enumerate(starts):
        f = d / f"shard_{s0}.json"
        if j % n != k - 1 or f.exists():
            continue
        m = min(shard, FULL_SEED + episodes - s0)
        ctl = {"policy": pc, "scripted": ScriptedController(), "random": RandomController(s0)}
        t0 = time.time()
        res = evaluate(ctl, episodes=m, seed=s0, fidelity="full", scenario="eval", env_config=pc.env_config,
                       keep_records=True)
        write_text(f, json.dumps(res, default=float))
        print(f"shard {s0}: {m} episodes in {time.time() - t0:.0f} s", flush=True)
    done = [json.loads(p.read_text()) for p in sorted(d.glob("shard_*.json"))]
    merged = merge(done) if done else {}
    out = d.parent / "policy_full.json"
    write_text(out, json.dumps({"scenario": "eval", "seeds_from": FULL_SEED, "episodes_planned": episodes,
                                "results": merged}, indent=1))
    return merged


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps and episodes")
    ap.add_argument("--full-eval", type=int, default=0, metavar="N", help="sharded full-fidelity evaluation of N episodes")
    ap.add_argument("--shard", type=int, default=10, help="episodes per shard (--full-eval)")
    ap.add_argument("--part", default="1/1", help="K/N: this process runs every N-th shard from the K-th")
    args = ap.parse_args()
    if args.full_eval:
        res = full_eval(args.full_eval, args.shard, args.part)
        print(json.dumps(res, indent=1))
        return
    q = args.quick
    import torch

    torch.set_num_threads(1)
    res = {
        "fast_env": fast_env_speed(3000 if q else 20000),
        "train": train_speed(8192 if q else 40960),
        "full_env": full_step_cost(1 if q else 3),
        "fast_accuracy": fast_accuracy(30 if q else 200),
    }
    from rich.console import Console
    from rich.table import Table

    c = Console()
    t = Table(title="head policy: speed")
    for col in ("what", "wall", "cpu"):
        t.add_column(col)
    t.add_row("fast env (steps/s)", str(res["fast_env"]["steps_per_s_wall"]), str(res["fast_env"]["steps_per_s_cpu"]))
    t.add_row("PPO training (steps/s)", str(res["train"]["steps_per_s_wall"]), str(res["train"]["steps_per_s_cpu"]))
    t.add_row("full env (s/step of 0.2 s)", str(res["full_env"]["s_per_step_wall"]), str(res["full_env"]["s_per_step_cpu"]))
    c.print(t)
    a = Table(title="fast world, eval scenario")
    for col in ("controller", "success", "median TTF (s)", "speaker in view", "median refix (s)"):
        a.add_column(col)
    for n, v in res["fast_accuracy"].items():
        a.add_row(n, str(v["success_rate"]), str(v["median_time_to_fixation_s"]),
                  str(v["frac_time_speaker_in_view"]), str(v["median_refixation_s"]))
    c.print(a)
    out = Path(__file__).resolve().parent / "results" / "policy.json"
    out.parent.mkdir(exist_ok=True)
    write_text(out, json.dumps(res, indent=1))
    c.print(f"wrote {out}")


if __name__ == "__main__":
    main()
