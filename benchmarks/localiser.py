"""Deep localiser: accuracy on unheard voices and time per 0.5 s segment on one core.

Renders the shared real speech at every measured direction of the Surrey pseudo-anechoic BRIR
set (48 kHz, azimuth -90..90° in 5° steps), with a diffuse field of real noise at 10 dB SNR per
0.5 s chunk, into two ground-truth datasets: 11 training voices and 6 held-out voices (other
speakers: CMU "axb", SiSec female/male source 4, Spanish). Trains the localiser on the first,
scores it on the second, and times it.

    python benchmarks/localiser.py [--quick] [--model PATH] [--epochs N] [--interp]

``--interp`` adds a run trained on the 10°-grid directions only and scored on the 5° directions
in between (directions never heard in training). Prints a table and writes
``benchmarks/results/localiser.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from speakerloc.atomic import write_text
from speakerloc.audio.hrir import load_sofa
from speakerloc.audio.io import load_audio
from speakerloc.data import data_path, noise_files, portable_path, speech_files
from speakerloc.dataset import Dataset, render_dataset
from speakerloc.errors import SofaConventionWarning
from speakerloc.localiser import DeepLocaliser, LocaliserTrainConfig, train

torch.set_num_threads(1)

SR = 48_000
SNR_DB = 10.0
SEGMENT_S = 0.5
TEST_VOICES = ("cmu_arctic_us_axb_a0004.wav", "cmu_arctic_us_axb_a0005.wav",
               "cmu_arctic_us_axb_a0006.wav", "sisec2011_dev1_female4_src_4.wav",
               "sisec2011_dev1_male4_src_4.wav", "picovoice_test_es.wav")


def _dataset(path: Path, hr, files, noise, *, seconds, directions, seed, console) -> Dataset:
    """Render (or reuse, when the same recipe is already on disk) a ground-truth dataset."""
    recipe = {"voices": [f.name for f in files], "seconds": seconds, "snr_db": SNR_DB,
              "directions": None if directions is None else list(map(int, directions)), "seed": seed}
    if (path / "meta.json").exists():
        ds = Dataset.open(path)
        if ds.metadata.config.get("bench_recipe") == recipe:
            console.print(f"reusing {path} ({len(ds)} samples)")
            return ds
    t = time.perf_counter()
    voices = [load_audio(f, sr=SR, channels=1)[0][0][: None if seconds is None else int(seconds * SR)]
              for f in files]
    ids = [speech_files().index(f) for f in files]
    ds = render_dataset(path, hrirs=hr, speech=voices, noise=noise, mic_distance_m=0.15, snr_db=SNR_DB,
                        chunk_s=SEGMENT_S, hop_s=SEGMENT_S, directions=directions, speaker_ids=ids,
                        rng=seed, overwrite=True)
    # keep the recipe beside the data so a rerun can reuse it
    meta = json.loads((path / "meta.json").read_text())
    cfg = json.loads(meta["config"])
    cfg["bench_recipe"] = recipe
    meta["config"] = json.dumps(cfg, sort_keys=True)
    write_text(path / "meta.json", json.dumps(meta, indent=2))
    console.print(f"rendered {path}: {len(ds)} samples in {time.perf_counter() - t:.0f} s")
    return Dataset.open(path)


def _timing(loc: DeepLocaliser, x: np.ndarray, repeats: int) -> dict:
    """ms per 0.5 s segment: features, network forward (batch of one), and the whole locate()."""
    feats, net, full = [], [], []
    for i in range(repeats):
        seg = x[i % len(x)].astype(np.float64)
        t0 = time.perf_counter()
        f = loc.features(seg[None])
        t1 = time.perf_counter()
        with torch.no_grad():
            loc.net(torch.from_numpy(f.gcc), torch.from_numpy(f.cues))
        t2 = time.perf_counter()
        loc.locate(seg, SR)
        t3 = time.perf_counter()
        feats.append(t1 - t0)
        net.append(t2 - t1)
        full.append(t3 - t2)
    med = lambda v: float(np.median(v) * 1e3)  # noqa: E731 - median resists the shared machine's noise
    return {"features_ms": med(feats), "network_ms": med(net), "locate_ms": med(full),
            "real_time_factor": med(full) / (SEGMENT_S * 1e3), "repeats": repeats}


def _run(name, train_ds, test_ds, args, console, *, model_path: Path) -> dict:
    if args.model and name == "voices":
        loc = DeepLocaliser.load(args.model)
        train_info = loc.info["result"]
    else:
        cfg = LocaliserTrainConfig(dataset=str(train_ds.path), out=str(model_path), epochs=args.epochs,
                          seed=args.seed, progress=True, command=" ".join(["python", *sys.argv]))
        r = train(cfg)
        loc = DeepLocaliser.load(r.model_path)
        train_info = loc.info["result"]
    scores = loc.evaluate(test_ds)
    x = test_ds.arrays(stop=min(len(test_ds), 64))["x"]
    timing = _timing(loc, x, 50 if args.quick else 300)
    return {"name": name, "model": portable_path(loc.path), "model_bytes": loc.path.stat().st_size,
            "n_params": loc.n_params, "train": train_info, "train_samples": len(train_ds),
            "test_samples": len(test_ds), "scores": scores, "timing": timing}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 s per voice, 3 epochs")
    ap.add_argument("--model", type=Path, help="score and time this model instead of training one")
    ap.add_argument("--epochs", type=int, default=None, help="training epochs (default 20, quick 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--interp", action="store_true", help="also train on 10° directions, test between them")
    ap.add_argument("--work", type=Path, default=Path("runs") / "bench-localiser",
                    help="folder for the rendered datasets and models (reused between runs)")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "localiser.json")
    args = ap.parse_args()
    args.epochs = args.epochs or (3 if args.quick else 20)
    console = Console(width=max(Console().width, 120))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SofaConventionWarning)  # the Surrey azimuth-sign correction is expected
        hr = load_sofa(data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"))
    noise = [load_audio(p, sr=SR, channels=1)[0][0] for p in noise_files()]
    files = speech_files()
    test_files = [f for f in files if f.name in TEST_VOICES]
    train_files = [f for f in files if f.name not in TEST_VOICES]
    seconds = 3.0 if args.quick else None
    work = args.work / ("quick" if args.quick else "full")
    work.mkdir(parents=True, exist_ok=True)

    runs = []
    train_ds = _dataset(work / "train", hr, train_files, noise, seconds=seconds, directions=None,
                        seed=1, console=console)
    test_ds = _dataset(work / "test", hr, test_files, noise, seconds=seconds, directions=None,
                       seed=2, console=console)
    runs.append(_run("voices", train_ds, test_ds, args, console, model_path=work / "model.pt"))
    if args.interp:
        order = np.argsort(hr.azimuth_deg)
        even, odd = order[::2], order[1::2]  # -90, -80, ... 90 for training; -85 ... 85 for testing
        tr_i = _dataset(work / "train-10deg", hr, train_files, noise, seconds=seconds, directions=even,
                        seed=1, console=console)
        te_i = _dataset(work / "test-5deg-between", hr, test_files, noise, seconds=seconds,
                        directions=odd, seed=2, console=console)
        runs.append(_run("voices+dirs", tr_i, te_i, args, console,
                         model_path=work / "model-10deg.pt"))

    console.print("test = held-out voices ('voices'); held-out voices at directions between the "
                  "10° training grid ('voices+dirs')")
    t = Table(title=f"deep localiser · Surrey BRIR 48 kHz · {SEGMENT_S:g} s segments · diffuse noise {SNR_DB:g} dB")
    for col in ("test", "MAE °", "median °", "≤5° %", "f/b %", "params", "kB", "train s", "feat ms",
                "net ms", "locate ms", "RTF"):
        t.add_column(col, justify="right")
    for r in runs:
        s, tm = r["scores"], r["timing"]
        t.add_row(r["name"], f"{s['mae_deg']:.2f}", f"{s['median_deg']:.2f}", f"{100 * s['within_5deg']:.1f}",
                  f"{100 * s['front_back_share']:.1f}", f"{r['n_params']:,}", f"{r['model_bytes'] / 1e3:.0f}",
                  f"{r['train'].get('train_seconds', float('nan')):.0f}", f"{tm['features_ms']:.2f}",
                  f"{tm['network_ms']:.2f}", f"{tm['locate_ms']:.2f}", f"{tm['real_time_factor']:.4f}")
    console.print(t)
    result = {"config": {"sofa": hr.name, "sr": SR, "segment_s": SEGMENT_S, "snr_db": SNR_DB,
                         "noise": "diffuse, real recordings", "test_voices": list(TEST_VOICES),
                         "train_voices": [f.name for f in train_files], "quick": args.quick,
                         "epochs": args.epochs, "seed": args.seed, "threads": torch.get_num_threads(),
                         "units": {"mae_deg": "deg, full-circle azimuth error", "*_ms": "median ms per segment"}},
              "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text(args.out, json.dumps(result, indent=2) + "\n")
    console.print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
