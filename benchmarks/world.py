"""Rendering speed of the virtual environment: seconds of scene per CPU second, one core.

For 1, 2 and 4 talkers (real clips), anechoic and RT60 0.3 s (6 × 5 × 3 m room), 48 kHz
binaural through the iCub free-field pair, diffuse real noise at 20 dB SNR, 0.5 s reads of
``SimRobot``; each with a still head and with a moving head (sweeping ±30° at 30°/s, the neck's
pace under the RL policy, a new command every 2 s; responses are built the first time a pose is
reached, i.e. while rendering). Times are CPU times of this process (``time.process_time``,
one BLAS/OpenMP thread), since the machine is shared; setup (loading clips, image sources, the
responses at the initial pose, the noise calibration) is timed apart from rendering.
Accuracy column (still head only): GCC-PHAT azimuth error (deg) on 0.5 s reads where exactly
one talker speaks (with voice energy, and nobody else during the read or the 0.4 s before it).

Usage: ``python benchmarks/world.py [--quick]``; writes ``benchmarks/results/world.json``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from speakerloc.atomic import write_text
from speakerloc.audio.doa import GccPhat  # noqa: E402
from speakerloc.robot.sim import SimRobot  # noqa: E402
from speakerloc.world.random_scene import make_scene  # noqa: E402
from speakerloc.world.voices import LEVEL_RMS  # noqa: E402

READ_S = 0.5


def run_case(n_talkers: int, rt60: float, seconds: float, *, moving: bool = False, seed: int = 1) -> dict:
    t0 = time.process_time()
    scene = make_scene(n_talkers, duration_s=seconds, seed=seed, rt60_s=rt60, snr_db=20.0)
    sim = SimRobot(scene)
    # setup: image sources and the responses at the initial pose, and the noise calibration
    for i in range(len(scene.people)):
        sim.renderer.ir_at(i, 0.0, 0.0)
    _ = sim._audio.noise_gain
    setup = time.process_time() - t0
    loc = GccPhat(sim.head_model())
    gt = sim.ground_truth
    errors = []
    render = 0.0
    # moving: sweep between +30 and -30 deg (2 s per sweep at 30 deg/s), a new command every 2 s
    plan = [(1.0 + 2.0 * j, 30.0 if j % 2 == 0 else -30.0) for j in range(int(seconds))] if moving else []
    k = 0
    while sim.remaining >= READ_S - 1e-9:
        while k < len(plan) and plan[k][0] <= sim.t + 1e-9:
            sim.move(plan[k][1], 0.0)
            k += 1
        a = time.process_time()
        obs = sim.read(READ_S)
        render += time.process_time() - a
        # accuracy (not timed): one talker speaking with voice energy over the whole read
        spk = gt.speaking(obs.audio.times)
        sp = np.flatnonzero(spk.all(axis=0))
        # nobody else during the read, nor in the 0.4 s before it (their reverberant tail)
        before = gt.speaking(np.arange(obs.audio.t0 - 0.4, obs.audio.t0, 0.01)).any(axis=0)
        alone = len(sp) == 1 and (spk.any(axis=0) | before).sum() == 1
        if alone and not moving:
            lvl = gt.voice_level(obs.audio.t0, obs.audio.t0 + READ_S)
            if lvl[sp[0]] >= 0.3 * LEVEL_RMS:
                est = loc.locate(obs.audio.samples, obs.audio.sr)
                st = gt.at(obs.audio.t0 + READ_S / 2)
                errors.append(abs(est.azimuth_ego_deg - st.people[sp[0]].azimuth_ego))
    rendered = sim.t
    return {
        "talkers": n_talkers,
        "rt60_s": rt60,
        "moving_head": moving,
        "head_speed_deg_s": 30.0 if moving else 0.0,
        "seconds": rendered,
        "setup_s": setup,
        "render_s": render,
        "real_time_factor": rendered / render,
        "ir_taps": int(sim.renderer.ir_at(0, 0.0, 0.0).shape[-1]),
        "responses_cached": len(sim.renderer._cache),
        "gcc_phat_reads": len(errors),
        "gcc_phat_median_err_deg": float(np.median(errors)) if errors else None,
        "gcc_phat_within_5deg": float(np.mean(np.array(errors) < 5.0)) if errors else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="6 s scenes instead of 20 s")
    args = ap.parse_args()
    seconds = 6.0 if args.quick else 20.0
    console = Console()
    rows = []
    for moving in (False, True):
        for rt60 in (0.0, 0.3):
            for n in (1, 2, 4):
                rows.append(run_case(n, rt60, seconds, moving=moving))
                console.print(f"  {n} talker(s), RT60 {rt60} s, {'moving' if moving else 'still'} head: "
                              f"{rows[-1]['real_time_factor']:.1f}x real time")
    table = Table(title=f"world rendering, 48 kHz binaural, one core (CPU time), {seconds:g} s scenes, "
                        f"{READ_S} s reads")
    for col in ("talkers", "RT60 (s)", "head", "taps", "setup (s)", "render CPU (s)", "× real time",
                "GCC-PHAT median err (°)", "≤5°"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(
            str(r["talkers"]), f"{r['rt60_s']:g}",
            "moving 30°/s" if r["moving_head"] else "still",
            str(r["ir_taps"]),
            f"{r['setup_s']:.2f}", f"{r['render_s']:.2f}", f"{r['real_time_factor']:.1f}",
            "-" if r["gcc_phat_median_err_deg"] is None else f"{r['gcc_phat_median_err_deg']:.1f}",
            "-" if r["gcc_phat_within_5deg"] is None else f"{100 * r['gcc_phat_within_5deg']:.0f}% of {r['gcc_phat_reads']}",
        )
    console.print(table)
    ok = True
    for moving in (False, True):
        target = next(r for r in rows if r["talkers"] == 2 and r["rt60_s"] == 0.3 and r["moving_head"] == moving)
        met = target["real_time_factor"] >= 10.0
        ok &= met
        console.print(f"target (2 talkers, RT60 0.3 s, {'moving' if moving else 'still'} head) >= 10x real time: "
                      f"{'met' if met else 'NOT met'} ({target['real_time_factor']:.1f}x)")
    out = Path(__file__).resolve().parent / "results" / "world.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "benchmark": "world", "quick": args.quick, "read_s": READ_S, "sr": 48_000,
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"), "timer": "process_time", "machine": platform.processor() or platform.machine(),
        "rows": rows, "target_10x_met": ok,
    }
    write_text(out, json.dumps(payload, indent=2))
    console.print(f"wrote {out}")


if __name__ == "__main__":
    main()
