"""The attended voice in two-talker mixtures: SI-SDR and STOI gains over the better ear, and WER.

Two real talkers at equal level (``speakerloc.enhance.mixture``: continuously speaking people of
the virtual world, 1.0-2.0 m from a still head, at least 25° apart within ±60°) in an image-source
room with RT60 0.3 s, plus a diffuse field of real noise at 10 dB SNR, at 16 kHz. Every method is
steered by the true target direction (the ideal tracker; ``speakerloc enhance --track`` takes a
real one):

* ours: ``learned`` (the default: the mask of a small causal network reading the interaural
  evidence relative to the target direction, :mod:`speakerloc.enhance.learned`, trained by
  ``speakerloc make-models enhance`` on self-made mixtures of the tuning head, room and voices
  only, plus the Surrey Cortex head and bare microphone pairs of other spacings than the iCub's), ``learned-mvdr`` (that
  mask's target and noise covariances → Souden's MVDR → the mask), ``mask`` (binaural
  time-frequency mask from the head's own interaural cues, its grid tuned below), ``mvdr``
  (that mask weighting the noise covariance of an MVDR steered by the head's RTF, then the mask
  as post-filter), ``ds`` (delay-and-sum on the head's RTF + the mask);
* oracle bounds: MVDR on the head's RTF given the true interferer+noise covariance, and the
  ideal ratio mask on the reference ear (the ceiling of any mask on one ear);
* pyroomacoustics' ``Beamformer`` on a free-field pair with the head's ITD range: delay-and-sum
  (``far_field_weights``) and time-domain MVDR (``rake_mvdr_filters``, given the true interferer
  direction too: more than ours gets).

Tuned on one head and room: the MIT KEMAR set in a 6×5×3 m room with SiSec 2011 voices (a small
grid over the mask's concentration and width, and whether it learns where the others are). Reported on others: the ARI NH898
set and the iCub's free-field pair in a 7×5.5×3.2 m room, with CMU ARCTIC sentences (a0001-a0006)
as targets and other SiSec / VCTK voices as interferers — voices, heads and room never tuned on.

Scores (each output aligned by cross-correlation within ±60 ms first):
SI-SDR (``fast-bss-eval``) against the target's direct path + first 50 ms of reflections at the
output ear (late reverberation counts as distortion), and against its full reverberant image;
STOI (``pystoi``) against the early image; the gain is over the better of the two unprocessed
ears. WER of PocketSphinx (its US-English model) against the published ARCTIC prompts
(``tests/data/arctic_prompts.txt``), scored by ``jiwer``.

    python benchmarks/enhance.py [--quick] [--model DIR] [--learned-only] [--no-wer]

(``--model``: another learned mask model's folder than the shipped one; ``--learned-only``: only
the learned methods and the oracle ceilings, no tuning; ``--no-wer``: no recogniser: for
comparing trained models.)

Prints tables and writes ``benchmarks/results/enhance.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from speakerloc.atomic import write_json
from speakerloc.audio.headmodel import FreeFieldHead, MeasuredHead
from speakerloc.audio.hrir import load_sofa
from speakerloc.config import MIC_DISTANCE_M, SPEED_OF_SOUND
from speakerloc.data import data_path
from speakerloc.enhance import EnhanceConfig, enhance
from speakerloc.enhance.metrics import align, si_sdr, stoi, transcribe, wer
from speakerloc.enhance.mixture import two_talker_mixture

SR = 16_000
RT60 = 0.3
SNR_DB = 10.0
TUNE_ROOM = (6.0, 5.0, 3.0)
TEST_ROOM = (7.0, 5.5, 3.2)
PROMPTS = Path(__file__).resolve().parents[1] / "tests" / "data" / "arctic_prompts.txt"
TUNE_VOICES = [
    ("sisec2011_dev1_female4_src_1.wav", "sisec2011_dev1_male4_src_1.wav"),
    ("sisec2011_dev1_male4_src_2.wav", "sisec2011_dev1_female4_src_2.wav"),
    ("sisec2011_dev1_female4_src_2.wav", "sisec2011_dev1_male4_src_2.wav"),
    ("sisec2011_dev1_male4_src_1.wav", "sisec2011_dev1_female4_src_1.wav"),
]
TEST_INTERFERERS = ["sisec2011_dev1_female4_src_3.wav", "sisec2011_dev1_male4_src_3.wav",
                    "sisec2011_dev1_female4_src_4.wav", "sisec2011_dev1_male4_src_4.wav",
                    "vctk_p286_011.wav", "sisec2011_dev1_female4_src_3.wav"]
TEST_TARGETS = ["cmu_arctic_us_aew_a0001.wav", "cmu_arctic_us_aew_a0002.wav", "cmu_arctic_us_aew_a0003.wav",
                "cmu_arctic_us_axb_a0004.wav", "cmu_arctic_us_axb_a0005.wav", "cmu_arctic_us_axb_a0006.wav"]


def read_prompts(path: Path = PROMPTS) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            k, text = line.split(" ", 1)
            out[k.replace("arctic_", "")] = text.strip()
    return out


def draw_geometry(rng: np.random.Generator) -> tuple[float, float, float]:
    """Target and interferer azimuths (deg) at least 25° apart within ±60°, and a distance (m)."""
    while True:
        a, b = rng.uniform(-60.0, 60.0, 2)
        if abs(a - b) >= 25.0:
            return float(a), float(b), float(rng.uniform(1.0, 2.0))


def pra_pair(head) -> np.ndarray:
    """Free-field microphone pair (2-D, (2, 2)) with the head's largest ITD: left at +y."""
    hm = MeasuredHead.from_hrir(head) if not isinstance(head, str) else FreeFieldHead()
    d = hm.max_itd * SPEED_OF_SOUND if not isinstance(head, str) else MIC_DISTANCE_M
    return np.array([[0.0, 0.0], [d / 2, -d / 2]])


def pra_ds(mix, sr, az, R) -> np.ndarray:
    import pyroomacoustics as pra

    bf = pra.Beamformer(R, sr, N=512)
    bf.far_field_weights(np.deg2rad(az))
    bf.filters_from_weights()
    bf.signals = mix
    return bf.process(FD=False)[: mix.shape[1]]


def pra_mvdr(mix, sr, az, az_i, R, noise_power) -> np.ndarray:
    import pyroomacoustics as pra

    Lg = 256
    bf = pra.Beamformer(R, sr, N=512, Lg=Lg)
    src = pra.SoundSource(2.0 * np.array([np.cos(np.deg2rad(az)), np.sin(np.deg2rad(az))]))
    itf = pra.SoundSource(2.0 * np.array([np.cos(np.deg2rad(az_i)), np.sin(np.deg2rad(az_i))]))
    for s in (src, itf):
        s.images = s.position[:, None]
        s.damping = np.ones((1, 1))
    bf.rake_mvdr_filters(src, itf, noise_power * np.eye(Lg * 2), delay=0.015)
    bf.signals = mix
    return bf.process(FD=False)[: mix.shape[1]]


def oracle_mvdr(mx, az, head, ref: int) -> np.ndarray:
    """MVDR steered by the head's RTF with the TRUE interferer+noise covariance (time-invariant):
    what a linear two-ear beamformer can do at best here (not a method: it needs the answer)."""
    from scipy import signal

    from speakerloc.audio.spatial import SteeringTable, mvdr_weights
    from speakerloc.enhance import resolve_head

    N = 512
    kw = dict(fs=mx.sr, nperseg=N, noverlap=3 * N // 4, window="hann")
    X = signal.stft(mx.mix, **kw)[2]
    V = signal.stft(mx.interferer + mx.noise, **kw)[2]
    phi = np.einsum("cbt,dbt->bcd", V, np.conj(V)) / V.shape[-1]
    d = SteeringTable(resolve_head(head), sr=mx.sr, nfft=N).vectors(az, reference=ref)
    w = mvdr_weights(phi, d)
    y = signal.istft(np.einsum("cb,cbt->bt", np.conj(w), X), **kw)[1]
    n = mx.mix.shape[1]
    return np.pad(y[:n], (0, max(0, n - y.size)))


def ideal_ratio_mask(mx, ref: int) -> np.ndarray:
    """The reference ear through the ideal ratio mask ``(|S|²/(|S|²+|N|²))^½`` of its early target
    image ``S`` against everything else ``N`` (late reverberation, the other talker, noise): what
    a mask on one ear can do at best here (an oracle ceiling: it needs the answer)."""
    from scipy import signal

    N = 512
    kw = dict(fs=mx.sr, nperseg=N, noverlap=3 * N // 4, window="hann")
    X = signal.stft(mx.mix[ref], **kw)[2]
    S = signal.stft(mx.target_early[ref], **kw)[2]
    m = np.sqrt(np.abs(S) ** 2 / (np.abs(S) ** 2 + np.abs(X - S) ** 2 + 1e-20))
    y = signal.istft(m * X, **kw)[1]
    n = mx.mix.shape[1]
    return np.pad(y[:n], (0, max(0, n - y.size)))


def score(mx, y, ref: int) -> dict:
    """SI-SDR (early, reverberant) and STOI of one output, and the better ear's."""
    ya = align(mx.target_early[ref], y, mx.sr)
    out = {
        "si_sdr_early": si_sdr(mx.target_early[ref], ya),
        "si_sdr_reverb": si_sdr(mx.target[ref], align(mx.target[ref], y, mx.sr)),
        "stoi": stoi(mx.target_early[ref], ya, mx.sr),
    }
    return out


def ears(mx) -> dict:
    e = [score(mx, mx.mix[k], k) for k in (0, 1)]
    return {k: max(v[k] for v in e) for k in e[0]} | {"better_ear": int(np.argmax([v["si_sdr_early"] for v in e]))}


def tune(kemar, grid, quick: bool) -> tuple[dict, list]:
    rng = np.random.default_rng(100)
    mixes = []
    for tv, iv in TUNE_VOICES[: 2 if quick else 4]:
        a, b, dist = draw_geometry(rng)
        mixes.append(two_talker_mixture(data_path("speech", tv), data_path("speech", iv), target_azimuth=a,
                                        interferer_azimuth=b, head=kemar, rt60_s=RT60, room_size_m=TUNE_ROOM,
                                        distance_m=dist, snr_db=SNR_DB, sr=SR, seed=int(rng.integers(1 << 30)),
                                        duration_s=5.0))
    rows = []
    for g in grid:
        cfg = EnhanceConfig(method="mask", **g)
        gains = []
        for mx in mixes:
            ref = 0 if mx.target_azimuth >= 0 else 1
            y = enhance(mx.mix, SR, azimuth_ego=mx.target_azimuth, head=kemar, config=cfg)
            gains.append(score(mx, y, ref)["si_sdr_early"] - ears(mx)["si_sdr_early"])
        rows.append({"config": g, "delta_si_sdr_early": float(np.mean(gains))})
        print(f"  tune {g}: ΔSI-SDR {rows[-1]['delta_si_sdr_early']:+.2f} dB", flush=True)
    best = max(rows, key=lambda r: r["delta_si_sdr_early"])
    return best["config"], rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 tuning mixtures, 3 test targets, no WER")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "enhance.json")
    ap.add_argument("--model", type=Path, default=None,
                    help="the learned methods' model folder (mask.pt + config.json); default: the shipped one")
    ap.add_argument("--learned-only", action="store_true",
                    help="only the learned methods and the oracles (no tuning, no other baselines)")
    ap.add_argument("--no-wer", action="store_true", help="no recogniser (all test targets, SI-SDR and STOI only)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    t0 = time.process_time()

    kemar = str(data_path("hrtf", "MIT_KEMAR_normal_pinna.sofa"))
    nh898 = str(data_path("hrtf", "hrtf_c_nh898.sofa"))
    grid = [dict(kappa=k, width_deg=w, prior_tau_s=p) for k in (20.0, 40.0, 80.0) for w in (8.0, 12.0, 15.0)
            for p in (0.0, 1.0)]
    if args.quick:
        grid = grid[::4]
    if args.learned_only:
        best, tune_rows = {}, []
    else:
        print("tuning on MIT KEMAR, 6×5×3 m room, SiSec voices")
        best, tune_rows = tune(kemar, grid, args.quick)
        print(f"best: {best}")

    prompts = read_prompts()
    model = str(args.model) if args.model is not None else ""  # "": the shipped one
    methods = {
        # the learned mask's own inputs come from the default direction mask it was trained with
        "ours learned": EnhanceConfig(method="learned", model=model),
        "ours learned-mvdr": EnhanceConfig(method="learned-mvdr", model=model),
    }
    if not args.learned_only:
        methods |= {
            "ours mask": EnhanceConfig(method="mask", **best),
            "ours mvdr": EnhanceConfig(method="mvdr", **best),
            "ours ds+mask": EnhanceConfig(method="ds", **best),
        }
    heads = {"ARI NH898": nh898, "iCub free-field": "icub"}
    targets = TEST_TARGETS[: 3 if args.quick else 6]
    results = {}
    pra = not args.learned_only
    cpu = {k: 0.0 for k in [*methods, *(("pra delay-and-sum", "pra MVDR") if pra else ())]}
    audio_s = 0.0
    for hname, head in heads.items():
        rng = np.random.default_rng(7)
        R = pra_pair(load_sofa(head) if head != "icub" else "icub")
        rows = []
        for tv, iv in zip(targets, TEST_INTERFERERS, strict=False):
            a, b, dist = draw_geometry(rng)
            mx = two_talker_mixture(data_path("speech", tv), data_path("speech", iv), target_azimuth=a,
                                    interferer_azimuth=b, head=head, rt60_s=RT60, room_size_m=TEST_ROOM,
                                    distance_m=dist, snr_db=SNR_DB, sr=SR, seed=int(rng.integers(1 << 30)))
            audio_s += mx.mix.shape[1] / SR
            ref = 0 if a >= 0 else 1
            base = ears(mx)
            row = {"target": tv, "interferer": iv, "target_az": a, "interferer_az": b, "distance_m": dist,
                   "ears": base, "methods": {}}
            outs = {}
            for name, cfg in methods.items():
                t = time.process_time()
                outs[name] = enhance(mx.mix, SR, azimuth_ego=a, head=head, config=cfg)
                cpu[name] += time.process_time() - t
            if pra:
                t = time.process_time()
                outs["pra delay-and-sum"] = pra_ds(mx.mix, SR, a, R)
                cpu["pra delay-and-sum"] += time.process_time() - t
                t = time.process_time()
                outs["pra MVDR"] = pra_mvdr(mx.mix, SR, a, b, R, float(np.mean(mx.noise**2)))
                cpu["pra MVDR"] += time.process_time() - t
            outs["MVDR, true noise covariance (oracle bound)"] = oracle_mvdr(mx, a, head, ref)
            outs["ideal ratio mask (oracle ceiling)"] = ideal_ratio_mask(mx, ref)
            for name, y in outs.items():
                row["methods"][name] = score(mx, y, ref)
            if not (args.quick or args.no_wer):
                key = tv.split("_")[-1].replace(".wav", "")
                text = prompts[key]
                row["wer"] = {
                    "clean (dry target)": wer(text, transcribe(mx.target_dry, SR)),
                    "better ear": wer(text, transcribe(mx.mix[base["better_ear"]], SR)),
                } | {name: wer(text, transcribe(outs[name], SR))
                     for name in ("ours learned", "ours learned-mvdr", "ours mask", "ours mvdr", "pra MVDR")
                     if name in outs}
            rows.append(row)
            print(f"  {hname}: {tv} vs {iv} at {a:+.0f}/{b:+.0f}° {dist:.1f} m: better ear "
                  f"{base['si_sdr_early']:+.1f} dB, ours learned "
                  f"{row['methods']['ours learned']['si_sdr_early']:+.1f} dB", flush=True)
        results[hname] = rows

    con = Console()
    summary = {}
    for hname, rows in results.items():
        tab = Table(title=f"{hname}, {TEST_ROOM[0]}×{TEST_ROOM[1]}×{TEST_ROOM[2]} m, RT60 {RT60} s, "
                          f"{SNR_DB:.0f} dB diffuse noise, 2 talkers at equal level ({len(rows)} mixtures)")
        for c in ("method", "ΔSI-SDR early (dB)", "ΔSI-SDR reverb (dB)", "ΔSTOI", "WER"):
            tab.add_column(c, justify="right" if c != "method" else "left")
        summ = {}
        b_wer = np.mean([r["wer"]["better ear"] for r in rows]) if "wer" in rows[0] else None
        tab.add_row("better ear (unprocessed)", f"{np.mean([r['ears']['si_sdr_early'] for r in rows]):+.2f} abs",
                    f"{np.mean([r['ears']['si_sdr_reverb'] for r in rows]):+.2f} abs",
                    f"{np.mean([r['ears']['stoi'] for r in rows]):.3f} abs",
                    f"{b_wer:.2f}" if b_wer is not None else "-")
        for name in rows[0]["methods"]:
            de = [r["methods"][name]["si_sdr_early"] - r["ears"]["si_sdr_early"] for r in rows]
            dr = [r["methods"][name]["si_sdr_reverb"] - r["ears"]["si_sdr_reverb"] for r in rows]
            ds = [r["methods"][name]["stoi"] - r["ears"]["stoi"] for r in rows]
            w = np.mean([r["wer"][name] for r in rows]) if "wer" in rows[0] and name in rows[0]["wer"] else None
            summ[name] = {"delta_si_sdr_early_db": float(np.mean(de)), "delta_si_sdr_reverb_db": float(np.mean(dr)),
                          "delta_stoi": float(np.mean(ds)), "wer": None if w is None else float(w),
                          "delta_si_sdr_early_min_db": float(np.min(de))}
            tab.add_row(name, f"{np.mean(de):+.2f}", f"{np.mean(dr):+.2f}", f"{np.mean(ds):+.3f}",
                        f"{w:.2f}" if w is not None else "-")
        if "wer" in rows[0]:
            cw = float(np.mean([r["wer"]["clean (dry target)"] for r in rows]))
            tab.add_row("clean dry target (recogniser floor)", "", "", "", f"{cw:.2f}")
            summ["clean (dry target)"] = {"wer": cw}
            summ["better ear"] = {"wer": float(b_wer)}
        con.print(tab)
        summary[hname] = summ
    total = time.process_time() - t0
    rt = {k: audio_s / v for k, v in cpu.items() if v > 0}
    con.print("× real time (CPU, one core): " + ", ".join(f"{k} {v:.0f}" for k, v in rt.items()))
    doc = {
        "benchmark": "enhance", "quick": args.quick, "learned_only": args.learned_only,
        "model": model or "shipped", "sr": SR, "rt60_s": RT60, "snr_db": SNR_DB,
        "tuned_on": {"head": "MIT_KEMAR_normal_pinna.sofa", "room_m": TUNE_ROOM, "voices": TUNE_VOICES,
                     "grid": tune_rows, "best": best},
        "tested_on": {"heads": list(heads), "room_m": TEST_ROOM, "targets": targets},
        "summary": summary, "mixtures": results, "x_real_time_cpu": rt, "cpu_s": total,
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, doc, indent=1, default=float)
    print(f"wrote {args.out} ({total:.0f} s CPU)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
