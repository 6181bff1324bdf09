"""Faces + mouth area speed, and who-is-talking accuracy, on the real clips in shared/data/av.

    python benchmarks/mouth.py [--quick]

Measures (one core):
1. frames/s of face tracking + mouth area at each clip's size and upscaled to 720x576;
2. GRID: mean r with the clip's own audio and with every other clip's audio (whole clip = window);
3. false-positive rate of the textbook and the calibrated p on non-matching windows at 25 Hz;
4. lag: the audio delayed by a known 200 ms, estimated lag error;
5. two-speaker scenes composed side by side (audio taking turns): active face accuracy in 5 s
   and 2 s windows. Truth: ``Scene.turns`` (4 turns of 10 s, alternating, left first); windows
   tile the turns exactly, so each window has one talker. The argmax-r face is scored; the
   "+signif" columns also require calibrated p < 0.05 (else "nobody" = wrong).
Writes benchmarks/results/mouth.json.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from speakerloc.atomic import write_text
from speakerloc.audio.envelope import hilbert_envelope  # noqa: E402
from speakerloc.data import av_clips, data_path  # noqa: E402
from speakerloc.sync import active_speaker, correlate_windows, estimate_lag, r_corr_env  # noqa: E402
from speakerloc.vision import letterbox, read_audio, read_frames, track_faces  # noqa: E402
from speakerloc.vision.compose import side_by_side  # noqa: E402

cv2.setNumThreads(1)


def speed(clips, console):
    rows = []
    for p in clips:
        times, frames = read_frames(p)
        for label, fr in (("native", frames), ("720x576", None)):
            if fr is None:
                fr = np.stack([letterbox(f, (720, 576))[0] for f in frames])
            t = time.perf_counter()
            ft = track_faces(zip(times, fr, strict=True))
            dt = time.perf_counter() - t
            rows.append(dict(clip=f"{p.parent.name}/{p.name}", size=f"{fr.shape[2]}x{fr.shape[1]}", mode=label,
                             frames=len(times), fps=len(times) / dt, faces=len(ft.tracks),
                             coverage=float(np.mean([tr.coverage for tr in ft.tracks])) if ft.tracks else 0.0))
            console.print(f"  {rows[-1]['clip']} {rows[-1]['size']}: {rows[-1]['fps']:.0f} frames/s")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer clips and scenes")
    args = ap.parse_args()
    console = Console()
    clips = av_clips()
    grid = [p for p in clips if p.parent.name == "grid"]
    longer = [p for p in clips if p.parent.name != "grid"]

    console.print("[bold]tracking all clips[/]")
    tracks, envs = {}, {}
    for p in clips:
        times, frames = read_frames(p)
        tracks[p.stem] = max(track_faces(zip(times, frames, strict=True)).tracks, key=lambda t: t.coverage)
        y, sr, t0 = read_audio(p)
        env, rate, off = hilbert_envelope(y, sr)
        envs[p.stem] = (env, rate, t0 + off)

    console.print("[bold]speed[/]")
    sp_clips = [grid[0], longer[0], data_path("av", "retalking", "face2.mp4")]
    sp = speed(sp_clips if args.quick else sp_clips + [grid[5], data_path("av", "lrs2", "00016.mp4")], console)

    # GRID own vs mismatched, whole clip, lag fixed at 0 and searched ±300 ms
    grid_res = {}
    for ml in (0.0, 0.3):
        own, mis, fp_t, fp_c, tp_c = [], [], [], [], []
        for a in grid:
            tr = tracks[a.stem]
            for b in grid:
                r = r_corr_env(tr.t, tr.mouth_area, *envs[b.stem], max_lag_s=ml)
                if a == b:
                    own.append(r.r)
                    tp_c.append(r.p_calibrated < 0.05)
                else:
                    mis.append(r.r)
                    fp_t.append(r.p < 0.05)
                    fp_c.append(r.p_calibrated < 0.05)
        grid_res[f"max_lag_{ml}"] = dict(own_mean_r=float(np.mean(own)), own_min_r=float(np.min(own)),
                                         mismatched_mean_r=float(np.mean(mis)), n_mismatched=len(mis),
                                         fpr_textbook=float(np.mean(fp_t)), fpr_calibrated=float(np.mean(fp_c)),
                                         tpr_calibrated=float(np.mean(tp_c)))
    # false positives in windows of every non-matching pair of all clips, 25 Hz, lag fixed
    fpr = {}
    for w in (2.0, 3.0, 5.0):
        fp_t, fp_c = [], []
        for a in clips:
            tr = tracks[a.stem]
            for b in clips:
                if a == b:
                    continue
                for wc in correlate_windows(tr.t, tr.mouth_area, *envs[b.stem], window_s=w, hop_s=w):
                    if wc.result.defined:
                        fp_t.append(wc.result.p < 0.05)
                        fp_c.append(wc.result.p_calibrated < 0.05)
        fpr[f"{w:g}s"] = dict(windows=len(fp_t), fpr_textbook=float(np.mean(fp_t)), fpr_calibrated=float(np.mean(fp_c)))

    # lag: the same audio 200 ms late
    lag_rows = []
    for name in ["00019", "00001", "00016", "lbax4n", "pwij3p", "lrwp9a"]:
        tr = tracks[name]
        env, rate, e0 = envs[name]
        l0, _, _ = estimate_lag(tr.t, tr.mouth_area, env, rate, e0, max_lag_s=0.3, window_s=5)
        l1, _, _ = estimate_lag(tr.t, tr.mouth_area, env, rate, e0 + 0.2, max_lag_s=0.45, window_s=5)
        lag_rows.append(dict(clip=name, lag_own_s=l0, lag_delayed_s=l1, error_vs_200ms_s=l1 - 0.2,
                             error_relative_s=(l1 - l0) - 0.2))

    # two-speaker scenes
    av = data_path("av")
    pairs = [("grid/bbaf2n.mpg", "grid/lrwp9a.mpg"), ("lrs2/00019.mp4", "lrs2/00016.mp4"),
             ("grid/lwbsza.mpg", "lrs2/00001.mp4"), ("grid/pwij3p.mpg", "grid/sbwe5n.mpg"),
             ("retalking/face2.mp4", "grid/lbax4n.mpg"), ("lrs2/00004.mp4", "grid/id2_vcd_swwp2s.mpg"),
             ("grid/sbia1a.mpg", "lrs2/00024.mp4"), ("retalking/face5.mp4", "grid/swiz3n.mpg")]
    if args.quick:
        pairs = pairs[:2]
    scenes = []
    for a, b in pairs:
        console.print(f"  scene {a} | {b}")
        sc = side_by_side(av / a, av / b, turn_s=10.0, n_turns=4)
        ft = track_faces(sc.iter_frames(), max_faces=4)
        env, rate, off = hilbert_envelope(sc.audio, sc.sr)
        sides = [sc.side_of(tr.median_box()) for tr in ft.tracks]
        row = dict(left=a, right=b, faces=len(ft.tracks))
        for w in (5.0, 2.0):
            # each face's own audio-video lag, estimated over the whole scene (as `correlate` does);
            # ±400 ms because LRS2 clip 00024 is about 350 ms out of sync
            lags = [estimate_lag(tr.t, tr.mouth_area, env, rate, off, max_lag_s=0.4, window_s=w)[0]
                    for tr in ft.tracks]
            per = [correlate_windows(tr.t, tr.mouth_area, env, rate, off, window_s=w, hop_s=w, lag_s=lg)
                   for tr, lg in zip(ft.tracks, lags, strict=True)]
            ok = sig = n = 0
            for wi in range(len(per[0]) if per else 0):
                wc = per[0][wi]
                truth = sc.talker_at(np.array([(wc.t0 + wc.t1) / 2]))[0]
                res = [p[wi].result for p in per]
                k = active_speaker(res, require_significant=False)
                ks = active_speaker(res)
                n += 1
                ok += k is not None and sides[k] == truth
                sig += ks is not None and sides[ks] == truth
            row[f"acc_{w:g}s"] = ok / max(n, 1)
            row[f"acc_significant_{w:g}s"] = sig / max(n, 1)
            row[f"windows_{w:g}s"] = n
        scenes.append(row)

    t = Table(title="faces + mouth area speed (one core)")
    for c in ("clip", "size", "frames/s", "faces", "coverage"):
        t.add_column(c, justify="right")
    for r in sp:
        t.add_row(r["clip"], r["size"], f"{r['fps']:.0f}", str(r["faces"]), f"{r['coverage']:.2f}")
    console.print(t)
    t = Table(title="GRID, whole clip (3 s) as the window")
    for c in ("lag search", "own mean r", "own min r", "other-audio mean r", "FPR textbook", "FPR calibrated", "TPR calibrated"):
        t.add_column(c, justify="right")
    for k, v in grid_res.items():
        t.add_row(k, f"{v['own_mean_r']:.3f}", f"{v['own_min_r']:.3f}", f"{v['mismatched_mean_r']:+.3f}",
                  f"{v['fpr_textbook']:.3f}", f"{v['fpr_calibrated']:.3f}", f"{v['tpr_calibrated']:.2f}")
    console.print(t)
    t = Table(title="non-matching windows, all clip pairs, 25 Hz, nominal 5%")
    for c in ("window", "windows", "FPR textbook", "FPR calibrated"):
        t.add_column(c, justify="right")
    for k, v in fpr.items():
        t.add_row(k, str(v["windows"]), f"{v['fpr_textbook']:.3f}", f"{v['fpr_calibrated']:.3f}")
    console.print(t)
    t = Table(title="lag: audio delayed by 200 ms")
    for c in ("clip", "own lag (ms)", "delayed (ms)", "error vs 200 (ms)", "error of the shift (ms)"):
        t.add_column(c, justify="right")
    for r in lag_rows:
        t.add_row(r["clip"], f"{1000 * r['lag_own_s']:+.0f}", f"{1000 * r['lag_delayed_s']:+.0f}",
                  f"{1000 * r['error_vs_200ms_s']:+.0f}", f"{1000 * r['error_relative_s']:+.0f}")
    console.print(t)
    t = Table(title="two-speaker scenes (4 turns of 10 s): talking face chosen")
    for c in ("left", "right", "faces", "acc 5 s", "acc 2 s", "acc+signif 5 s", "acc+signif 2 s"):
        t.add_column(c, justify="right")
    for r in scenes:
        t.add_row(r["left"], r["right"], str(r["faces"]), f"{r['acc_5s']:.2f}", f"{r['acc_2s']:.2f}",
                  f"{r['acc_significant_5s']:.2f}", f"{r['acc_significant_2s']:.2f}")
    w5 = sum(r["acc_5s"] * r["windows_5s"] for r in scenes) / sum(r["windows_5s"] for r in scenes)
    w2 = sum(r["acc_2s"] * r["windows_2s"] for r in scenes) / sum(r["windows_2s"] for r in scenes)
    t.add_row("all", "", "", f"{w5:.2f}", f"{w2:.2f}", "", "")
    console.print(t)

    out = dict(speed=sp, grid=grid_res, false_positives=fpr, lag=lag_rows, scenes=scenes,
               scenes_acc_5s=w5, scenes_acc_2s=w2, quick=args.quick)
    path = Path(__file__).resolve().parent / "results" / "mouth.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(out, indent=1))
    console.print(f"wrote {path}")


if __name__ == "__main__":
    main()
