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

    python benchmarks/mouth.py --teacher [--quick] [--folds grid]

The who-is-talking teacher of issue 12 (``speakerloc.sync``: CCA synchrony over 1 s windows at the
tracked lag, beam at the face, HMM decision) against its previous setting (2 s windows, "sync v1"),
Perception's default ``lagged`` (the paper's R_corr at each face's tracked lag, named at calibrated
p < 0.05) and the paper's R_corr (2 s and 10 s windows, lag 0), on scenes made of the shared clips'
measured mouth tracks (:mod:`speakerloc.sync.evaluate`):
6. cross-family: the CCA fitted on one family, the decision's priors tuned on that family only
   (its clips in two halves, composites of one half scored with a model fitted on the other; the
   setting naming the most right faces among those naming no wrong one and naming a face for an
   unseen voice in at most 2.5 % of the reads), then 2- and 3-face
   composites of the other families (every face moving, audio taking turns of 4-8 s, one 3 s
   silence); answers read at the end of 2 s windows tiling each turn; "ranked right" by the
   window's synchrony and by the decision's posterior;
7. the same held-out scenes through the robot's ears (world renderer, RT60 0.3/0.6 s, SNR 10/0 dB),
   model fitted and decision tuned on GRID (the shipped ones), with and without the beam;
8. calibration: mismatched (face, other clip's audio) pairs of each held-out family, nominal 5 %,
   2 s and 1 s windows; and how often the decision names a face while a voice none of the visible
   faces makes is heard.
Writes benchmarks/results/mouth_teacher.json.

    python benchmarks/mouth.py --teacher --flow [--folds grid]

The same with the mouth crop's optical flow (:mod:`speakerloc.vision.flow`) as five more mouth
columns of the CCA (:func:`speakerloc.sync.evaluate.load_clip` with ``flow=True``), and the
flow's frames per second per face (one core, at each clip's size and at 720x576); the models it
fits are not shipped (the live loop has no pixels of the mouths). Writes
benchmarks/results/mouth_teacher[_folds]_flow.json.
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


def _row(d: dict) -> list[str]:
    return [f"{d['named_right']:.2f}", f"{d['named_wrong']:.3f}", f"{d['undecided']:.2f}", f"{d['ranked_right']:.2f}",
            f"{d['ranked_decision']:.2f}", f"{d['nobody_right']:.2f}", f"{d['median_delay_s']:.1f}", str(d["n_talk"])]


_COLS = ("named right", "named wrong", "undecided", "ranked right (window)", "ranked right (decision)",
         "nobody in gaps", "median delay (s)", "windows")
#: The decision settings searched when tuning on a training family (gain, mu, turn_s, confidence).
_TUNE_GRID = [(g, mu, turn, conf) for g in (2.0, 4.0, 8.0) for mu in (1.0, 1.5, 2.0) for turn in (2.0, 4.0, 8.0)
              for conf in (0.8, 0.9, 0.95)]
#: The false-fire budget of a tuned decision: how often it may name a face while a voice none of
#: the visible faces makes is heard (the training family's unseen-voice scenes, 16 of them on
#: GRID): half the nominal 5 %, as a margin for a rate measured on so few scenes. With the full
#: 5 % the GRID search took gain 4, mu 2, turns of 8 s, confidence 0.95 (4.98 % on GRID), which
#: named a wrong face in 5 % of held-out LRS2 2-face windows (tests/test_sync_cca.py).
_UNSEEN_BUDGET = 0.025


def tune_decision(sets):
    """The decision setting with the most right faces named among those naming no wrong one and
    firing on an unseen voice in at most :data:`_UNSEEN_BUDGET` of the reads.

    ``sets`` is ``[(scenes, model, clips), ...]``: composites of the training family's clips, each
    set scored with a model fitted on the *other* clips of that family (two halves, swapped), so
    that the synchrony the decision is tuned on is as out-of-sample as it will be on a new family;
    ``clips`` (the set's own) make its unseen-voice scenes. Without the budget the search took,
    with the face-kept lags, a gain of 8 on GRID: 0 wrong on GRID's composites, but an unseen
    voice named in 11 % of the reads and 9 % wrong faces on held-out 3-face composites."""
    from speakerloc.sync.decision import SpeakerHMM
    from speakerloc.sync.evaluate import (
        decide,
        named_rate,
        pool,
        score,
        sync_evidence,
        unseen_voice_scenes,
    )

    evs = [(sc, sync_evidence(sc, m)) for scenes, m, _ in sets for sc in scenes]
    unseen = [ev for _, m, cs in sets for nf in (2, 3) if len(cs) > nf
              for ev in unseen_voice_scenes(cs, m, n_faces=nf, n_scenes=4, seed=5 + nf)]
    best = None
    cands = []
    for g, mu, turn, conf in _TUNE_GRID:
        kw = dict(gain=g, mu=mu, turn_s=turn, confidence=conf)
        p = pool([score(sc, decide(ev, SpeakerHMM(**kw), window_s=2.0)) for sc, ev in evs])
        p["unseen_voice_named"] = named_rate(unseen, SpeakerHMM(**kw))["named"] if unseen else 0.0
        key = (p["named_wrong"] <= 0.0 and p["unseen_voice_named"] <= _UNSEEN_BUDGET, p["named_right"],
               -p["median_delay_s"])
        cands.append({**kw, **{k: p[k] for k in ("named_right", "named_wrong", "median_delay_s", "unseen_voice_named")}})
        if best is None or key > best[0]:
            best = (key, kw, p)
    return best[1], {**best[2], "candidates": cands}


def flow_speed(paths, *, n_big: int = 100) -> dict:
    """Frames per second per face of :func:`speakerloc.vision.flow.mouth_flow_features` (one core):
    each clip at its own size, and its first ``n_big`` frames letterboxed to 720x576 (the
    landmarks mapped with them); decoding and face tracking not counted."""
    from speakerloc.vision.flow import mouth_flow_features
    from speakerloc.vision.tracks import cached_face_tracks
    from speakerloc.world.voices import speaker_track

    out = {"native": [0, 0.0], "720x576": [0, 0.0]}
    for p in paths:
        track, _ = speaker_track(cached_face_tracks(p))
        times, frames = read_frames(p)
        n = min(len(track.t), len(frames))
        lm = np.asarray(track.landmarks, float)[:n]
        m = min(n, n_big)
        boxed = [letterbox(f, (720, 576)) for f in frames[:m]]
        sc, off = boxed[0][1], np.asarray(boxed[0][2], float)
        for label, k, fr, pts in (("native", n, frames[:n], lm),
                                  ("720x576", m, np.stack([b[0] for b in boxed]), lm[:m] * sc + off)):
            t = time.perf_counter()
            mouth_flow_features(times[:k], fr, pts)
            out[label][0] += k
            out[label][1] += time.perf_counter() - t
    return {k: {"frames": n, "fps": n / max(dt, 1e-9)} for k, (n, dt) in out.items()}


def _teacher_table(title: str, heads: tuple[str, str], rows: dict) -> Table:
    """One row per ``"A|B|teacher"`` key of ``rows``: the two conditions, the teacher, its scores."""
    t = Table(title=title)
    for c in (*heads, "teacher", *_COLS):
        t.add_column(c, justify="right")
    for key, d in rows.items():
        t.add_row(*key.split("|"), *_row(d))
    return t


def teacher(args, console) -> None:
    """Sections 6-8 of the module docstring."""
    import warnings

    from speakerloc.sync.decision import SpeakerHMM
    from speakerloc.sync.evaluate import (
        binaural,
        composite,
        fit_on,
        load_clip,
        make_turns,
        mismatched_fpr,
        pool,
        run_teacher,
        score,
        unseen_voice_fpr,
    )
    from speakerloc.sync.model import default_model

    warnings.simplefilter("ignore")
    t_cpu = time.process_time()
    clips = [load_clip(p, flow=args.flow) for p in av_clips()]
    fams = sorted({c.family for c in clips})
    n_sc = 2 if args.quick else 3
    out = {"cross_family": {}, "binaural": {}, "calibration": {}, "tuned": {}, "flow": args.flow}
    if args.flow:
        out["flow_speed"] = flow_speed([Path(c.talker.source) for c in clips])
        console.print(f"  flow features, frames/s per face (one core): {out['flow_speed']}")

    def v1(sc, model):
        # the decision as it was before this tuning: 2 s evidence held out 2 s, mu 1.5, gain 2, turns of 4 s
        return run_teacher(sc, "sync", model=model, evidence_s=2.0, lag_holdout_s=2.0,
                           hmm=SpeakerHMM(window_s=2.0, mu=1.5, gain=2.0, turn_s=4.0))

    def methods(model, hmm_kw):
        return (("sync", lambda sc: run_teacher(sc, "sync", model=model, hmm=SpeakerHMM(**hmm_kw))),
                ("sync v1 (before)", lambda sc: v1(sc, model)),
                ("lagged 2 s", lambda sc: run_teacher(sc, "lagged", window_s=2.0)),
                ("paper 2 s", lambda sc: run_teacher(sc, "paper", window_s=2.0)),
                ("paper 10 s", lambda sc: run_teacher(sc, "paper", window_s=10.0)))

    def scenes_of(test, k_faces, rng, n=n_sc):
        res = []
        for _ in range(n):
            cs = [test[i] for i in rng.choice(len(test), k_faces, replace=False)]
            res.append(composite(cs, make_turns(k_faces, n_turns=6, turn_s=(4, 8), gap_s=3.0, rng=rng), rng=rng))
        return res

    for tune in [f for f in fams if not args.folds or f in args.folds.split(",")]:
        own = [c for c in clips if c.family == tune]
        model = fit_on(own, fitted_on=(tune,))
        # the decision is tuned on the training family only: its clips in two halves, composites of
        # one half scored with a model fitted on the other
        rng_t = np.random.default_rng(7)
        order = rng_t.permutation(len(own))
        halves = [[own[i] for i in order[: len(own) // 2]], [own[i] for i in order[len(own) // 2:]]]
        sets = [([sc for k in (2, 3) if len(h) >= k for sc in scenes_of(h, k, rng_t, n=6)],
                 fit_on(other, fitted_on=(tune,)), h) for h, other in (halves, halves[::-1])]
        hmm_kw, p_train = tune_decision(sets)
        out["tuned"][tune] = {"decision": hmm_kw, "train": p_train}
        console.print(f"  tuned on {tune}: {hmm_kw} (training-family composites: "
                      f"{ {k: v for k, v in p_train.items() if k != 'candidates'} })")
        test = [c for c in clips if c.family != tune]
        rng = np.random.default_rng(12)
        for k in (2, 3):
            scs = scenes_of(test, k, rng)
            for name, fn in methods(model, hmm_kw):
                out["cross_family"][f"{tune}|{k}|{name}"] = pool([score(sc, fn(sc)) for sc in scs])
            console.print(f"  tuned on {tune}, {k} faces: {out['cross_family'][f'{tune}|{k}|sync']}")
    folds = [f for f in args.folds.split(",") if f]
    if folds:
        _write_teacher(out, t_cpu, args, console)
        return
    model = default_model()
    if args.flow:
        # the shipped model weighs landmarks only; the flow's is fitted on GRID the same way
        model = fit_on([c for c in clips if c.family == "grid"], fitted_on=("grid",))
    grid_kw = out["tuned"].get("grid", {}).get("decision", {})
    rng = np.random.default_rng(13)
    test = [c for c in clips if c.family != "grid"]
    mono = scenes_of(test, 2, rng)
    for rt60 in (0.3, 0.6):
        for snr in (10.0, 0.0):
            bs = [binaural(sc, rt60_s=rt60, snr_db=snr, seed=i) for i, sc in enumerate(mono)]
            for name, fn in (("sync + beam", lambda b: run_teacher(b, "sync", model=model, hmm=SpeakerHMM(**grid_kw))),
                             ("sync, ear mix", lambda b: run_teacher(b, "sync", model=model, beam=False,
                                                                     hmm=SpeakerHMM(**grid_kw))),
                             ("sync v1 (before)", lambda b: v1(b, model)),
                             ("lagged 2 s", lambda b: run_teacher(b, "lagged", window_s=2.0)),
                             ("paper 2 s", lambda b: run_teacher(b, "paper", window_s=2.0)),
                             ("paper 10 s", lambda b: run_teacher(b, "paper", window_s=10.0))):
                out["binaural"][f"{rt60}|{snr}|{name}"] = pool([score(b, fn(b)) for b in bs])
            console.print(f"  binaural RT60 {rt60} SNR {snr}: {out['binaural'][f'{rt60}|{snr}|sync + beam']}")
    out["binaural_decision"] = {"shipped": "grid-tuned defaults", "grid_tuned_here": grid_kw}
    for fam in fams:
        if fam == "grid":
            continue
        fc = [c for c in clips if c.family == fam]
        cal = mismatched_fpr(fc, model, hop_s=1.0)
        cal1 = mismatched_fpr(fc, model, window_s=1.0, hop_s=1.0)
        cal["sync_1s"] = cal1["sync"]
        cal["decision_unseen_voice"] = unseen_voice_fpr(fc, model, n_scenes=4 if args.quick else 6, seed=5,
                                                        hmm_kw=grid_kw)["named"]
        out["calibration"][fam] = cal
    _write_teacher(out, t_cpu, args, console)


def _write_teacher(out: dict, t_cpu: float, args, console) -> None:
    """Print the teacher tables of ``out`` and write them (``--folds``: to mouth_teacher_folds.json)."""
    out["cpu_s"] = time.process_time() - t_cpu
    out["folds"] = args.folds or "all"
    console.print(_teacher_table("who is talking, cross-family (tuned on one family, scenes of the others), "
                                 "answers at 2 s windows", ("tuned on", "faces"), out["cross_family"]))
    console.print(_teacher_table("held-out 2-face scenes through the robot's ears (model and decision tuned on "
                                 "GRID), 2 s windows", ("RT60 (s)", "SNR (dB)"), out["binaural"]))
    t = Table(title="calibration on held-out families (GRID model): face vs. another clip's audio, nominal 5 %")
    for c in ("family", "windows", "FPR sync 2 s", "FPR sync 1 s", "FPR paper 2 s", "decision names a face, unseen voice"):
        t.add_column(c, justify="right")
    for fam, d in out["calibration"].items():
        t.add_row(fam, str(d["n"]), f"{d['sync']:.3f}", f"{d['sync_1s']:.3f}", f"{d['paper']:.3f}",
                  f"{d['decision_unseen_voice']:.3f}")
    console.print(t)
    name = "mouth_teacher" + ("_folds" if args.folds else "") + ("_flow" if args.flow else "")
    path = Path(__file__).resolve().parent / "results" / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(out, indent=1, default=float))
    os.replace(tmp, path)
    console.print(f"wrote {path} ({out['cpu_s']:.0f} s CPU)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer clips and scenes")
    ap.add_argument("--teacher", action="store_true", help="only the who-is-talking teacher tables (6-8)")
    ap.add_argument("--flow", action="store_true", help="with --teacher: the CCA also gets the mouth crop's "
                    "optical-flow features (speakerloc.vision.flow; the JSON name gets _flow)")
    ap.add_argument("--folds", default="", help="with --teacher: only the cross-family rows of these tuning families "
                    "(comma-separated, e.g. grid), no binaural or calibration section; the JSON goes to "
                    "mouth_teacher_folds.json (for iterating: the GRID fold alone takes ~2 min)")
    args = ap.parse_args()
    console = Console()
    if args.teacher:
        teacher(args, console)
        return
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
