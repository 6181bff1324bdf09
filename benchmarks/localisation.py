"""Localisation baselines on three measured heads × three head models.

Renders real speech from the measured directions of the MIT KEMAR and ARI NH898 HRIR sets and the
Surrey pseudo-anechoic BRIR set (all at 48 kHz), adds a diffuse field of real noise at 10 dB SNR,
cuts 0.5 s segments, and scores every method with the measured, spherical and free-field head
models on the very same segments.

    python benchmarks/localisation.py [--quick]

Prints a table and writes ``benchmarks/results/localisation.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from speakerloc.audio.doa import make_localiser
from speakerloc.audio.headmodel import MeasuredHead, make_head_model
from speakerloc.audio.hrir import load_sofa
from speakerloc.audio.io import load_audio
from speakerloc.data import data_path, noise_files, speech_files
from speakerloc.evaluation import iter_segments, score_localisers, select_directions

SETS = {
    "KEMAR": ("hrtf", "MIT_KEMAR_normal_pinna.sofa"),
    "NH898": ("hrtf", "hrtf_c_nh898.sofa"),
    "Surrey": ("brir", "UniS_Anechoic_BRIR_48k.sofa"),
}
HEADS = ("measured", "spherical", "free-field")
SR = 48_000
SNR_DB = 10.0
SEGMENT_S = 0.5


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="15° steps and 4 speech files instead of 10° and 16")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "localisation.json")
    args = ap.parse_args()

    methods = ["gcc-phat", "srp-phat", "music"]
    if importlib.util.find_spec("speakerloc.audio.attention") is not None:
        methods.insert(0, "bayes")
    speech_paths = speech_files()[:: 4] if args.quick else speech_files()
    # The Bayesian map costs ~0.12 s of CPU per 0.5 s segment and head model: 10° steps and one
    # segment per recording keep the full run to a few CPU minutes.
    step = 15 if args.quick else 10
    per_file = 1
    console = Console(width=max(Console().width, 120))
    speech = [(p.name, load_audio(p, sr=SR, channels=1)[0][0]) for p in speech_paths]
    noise = [load_audio(p, sr=SR, channels=1)[0][0] for p in noise_files()]

    results: dict = {}
    table = Table(title=f"localisation, {SEGMENT_S:g} s segments, diffuse real noise at {SNR_DB:g} dB SNR")
    for col in ("set", "head model", "method", "MAE (°)", "≤5° (%)", "≤10° (%)", "front/back (%)",
                "ms/segment", "RTF", "n"):
        table.add_column(col, justify="left" if col in ("set", "head model", "method") else "right")
    t_start = time.perf_counter()
    for set_name, parts in SETS.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the Surrey sign correction is expected here
            hr = load_sofa(data_path(*parts)).resampled(SR)
        heads = {h: (MeasuredHead.from_hrir(hr) if h == "measured" else make_head_model(h)) for h in HEADS}
        localisers = {
            f"{h}/{m}": make_localiser(m, head_model=head, sr=SR) for h, head in heads.items() for m in methods
        }
        # Classic PHAT (beta = 1) beside the default PHAT-beta, measured head only.
        localisers["measured/gcc-phat(β=1)"] = make_localiser("gcc-phat", head_model=heads["measured"], beta=1.0)
        directions = select_directions(hr, np.arange(-90, 91, step))
        total, segs = iter_segments(
            hr, speech, directions=directions, segment_s=SEGMENT_S, noise=noise, snr_db=SNR_DB,
            seed=0, max_segments_per_file=per_file,
        )
        with Progress(TextColumn(f"[bold]{set_name}[/bold]"), BarColumn(), MofNCompleteColumn(),
                      TimeRemainingColumn(), console=console, transient=True) as bar:
            task = bar.add_task(set_name, total=total)
            scores = score_localisers(segs, localisers, total=total,
                                      progress=lambda d, t, bar=bar, task=task: bar.update(task, completed=d))
        results[set_name] = {"sofa": hr.name, "directions": int(directions.size), "heads": {}}
        for key, sc in scores.items():
            head, method = key.split("/", 1)
            s = sc.summary()
            s["rtf"] = round(s["ms_per_segment"] / (SEGMENT_S * 1e3), 4)
            s["mae_by_azimuth"] = {
                f"{a:g}": round(float(sc.error_deg[sc.true_azimuth_deg == a].mean()), 2)
                for a in np.unique(sc.true_azimuth_deg)
            }
            results[set_name]["heads"].setdefault(head, {})[method] = s
            table.add_row(
                set_name, head, method, f"{s['mae_deg']:.2f}", f"{s['within_5']:.1f}", f"{s['within_10']:.1f}",
                f"{s['front_back']:.1f}", f"{s['ms_per_segment']:.1f}", f"{s['rtf']:.3f}", str(s["n"]),
            )
        table.add_section()
    console.print(table)
    out = {
        "config": {
            "quick": args.quick, "sr": SR, "snr_db": SNR_DB, "segment_s": SEGMENT_S, "azimuth_step_deg": step,
            "segments_per_file": per_file, "speech_files": [p.name for p in speech_paths],
            "noise_files": [p.name for p in noise_files()], "methods": methods,
            "note": "MAE = front-hemifield absolute error; within_*, front_back in percent; "
                    "rtf = time per segment / segment length (one core, shared machine)",
            "wall_s": round(time.perf_counter() - t_start, 1),
        },
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from speakerloc.atomic import write_text

    write_text(args.out, json.dumps(out, indent=2) + "\n")
    console.print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
