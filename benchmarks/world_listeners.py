"""Silent faces as listeners, talkers nobody hears, and the robot-ears evaluation set: measured.

1. Every shared clip (GRID, LRS2, retalking, VoxCeleb2): a silent face's mouth-area track over
   60 s at 25 frames/s, the listener (:func:`speakerloc.world.voices.listener_track`) against the
   loop the world played before (reconstructed here as it was: the frames whose 40 ms of audio is
   30 dB below the clip's peak, or the clip's most closed quarter when fewer than 5, in a loop). Columns: largest frame-to-frame change, and how many changes per minute exceed the
   90th percentile of the same clip's speaking mouth ("spikes"); the largest autocorrelation of
   the changes at lags 0.08-4 s (a loop scores about 1 at its period); spread (std) relative to
   the speaking mouth's.
2. The demo's scene (``speakerloc demo``, seed 0): the same measures on every face while it is not
   talking (listener frames, edges included).
3. The robot-ears set (:func:`speakerloc.world.avtest.evaluation_set`, 2 and 3 faces from all
   families, RT60 0.3/0.6 s, SNR 10/0 dB): ITD error of each talker's rendered image and of the
   ears' mixture (GCC-PHAT-β 0.7 over the talker's turns) against its direction, and the
   achieved SNR. CPU time of rendering (one thread).

Usage: ``python benchmarks/world_listeners.py [--quick]``; writes
``benchmarks/results/world_listeners.json``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from speakerloc.atomic import write_json
from speakerloc.audio.doa import gcc_phat  # noqa: E402
from speakerloc.audio.headmodel import FreeFieldHead  # noqa: E402
from speakerloc.world.avtest import evaluation_set  # noqa: E402
from speakerloc.world.scene import Person, Room, Scene  # noqa: E402
from speakerloc.world.voices import available_clips, load_talker  # noqa: E402

FPS = 25.0


def _acf_max(d: np.ndarray) -> float:
    x = d - d.mean()
    den = float(np.dot(x, x))
    if den <= 0:
        return 0.0
    return max(float(np.dot(x[:-k], x[k:]) / den) for k in range(2, min(101, x.size - 1)))


def _measure(a: np.ndarray, speaking: np.ndarray) -> dict:
    d = np.abs(np.diff(a[np.isfinite(a)]))
    spk = np.abs(np.diff(speaking[np.isfinite(speaking)]))
    thr = np.percentile(spk, 90)
    return {"max_step": float(d.max()), "speaker_p90_step": float(thr),
            "spikes_per_min": float(np.sum(d > thr) / (d.size / FPS / 60)),
            "acf_max": _acf_max(d), "std_vs_speaking": float(np.std(a) / np.nanstd(speaking))}


def _old_loop(clip, n: int) -> np.ndarray:
    """The silent face the world showed before the listener: the clip's silent frames in a loop."""
    from speakerloc.vision.tracks import cached_face_tracks
    from speakerloc.vision.video import read_audio
    from speakerloc.world.voices import _frame_energy_db, speaker_track

    y, sr, t0 = read_audio(clip, sr=16_000)
    y = y.mean(axis=0)
    tr, _ = speaker_track(cached_face_tracks(clip))
    t, area = np.asarray(tr.t), np.asarray(tr.mouth_area)
    db, m = _frame_energy_db(y, sr, frame_s=0.04)
    fi = np.clip(((t - t0) * sr / m).astype(np.int64), 0, db.size - 1)
    silent = (db[fi] < db.max() - 30.0) & np.isfinite(area)
    if silent.sum() >= 5:
        idle = np.flatnonzero(silent)
    else:
        ok = np.flatnonzero(np.isfinite(area))
        idle = np.sort(ok[np.argsort(area[ok])[: max(5, ok.size // 4)]])
    return np.resize(area[idle], n)


def listeners() -> list[dict]:
    rows = []
    t = np.arange(0, 60.0, 1 / FPS)
    for clip in available_clips():
        tal = load_talker(clip)
        sc = Scene(Room(), (2.4, 2.5, 1.2), (Person("l", 0.0, 0.0, 1.5, tal, True, "silent"),), (), 60.0)
        new = sc.mouth_area(0, t)
        old = _old_loop(clip, t.size)
        rows.append({"clip": f"{clip.parent.name}/{clip.stem}", "new": _measure(new, tal.mouth_area),
                     "old_loop": _measure(old, tal.mouth_area), "quiet_frames": int(tal.idle_area.size)})
    return rows


def demo_scene() -> list[dict]:
    from speakerloc.pipeline import DemoConfig, build_scene

    sc = build_scene(DemoConfig.full())
    t = np.arange(0.0, sc.duration_s - 1 / FPS, 1 / FPS)
    out = []
    for i, p in enumerate(sc.people):
        if not p.has_face:
            continue
        a = sc.mouth_area(i, t)
        quiet = ~sc.speaking(t)[:, i]
        d = np.abs(np.diff(a))[quiet[1:] | quiet[:-1]]
        spk = np.abs(np.diff(p.talker.mouth_area[np.isfinite(p.talker.mouth_area)]))
        thr = np.percentile(spk, 90)
        out.append({"face": p.name, "not_talking_s": float(quiet.sum() / FPS), "max_step": float(d.max()),
                    "speaker_p90_step": float(thr),
                    "spikes_per_min": float(np.sum(d > thr) / max(quiet.sum() / FPS / 60, 1e-9))})
    return out


def robot_ears(quick: bool) -> list[dict]:
    head = FreeFieldHead()
    rows = []
    for n_faces in (2, 3):
        for meta, c in _timed(evaluation_set(n_faces=n_faces, per_condition=1 if quick else 3,
                                             duration_s=12.0 if quick else 20.0, seed=n_faces)):
            who = c.talker_at(c.audio_t)
            err_s, err_m = [], []
            for k in range(c.n_faces):
                if not np.any(who == k):
                    continue
                want = float(head.itd(c.azimuth_ego[k]))
                for y, errs in ((c.speech, err_s), (c.audio, err_m)):
                    lags, cc = gcc_phat(y[:, who == k], c.sr, max_lag_s=head.max_itd, beta=0.7, frame=1024)
                    errs.append(abs(float(lags[np.argmax(cc)]) - want) * 1e6)
            rows.append({**meta, "n_faces": n_faces, "cpu_s": meta["cpu_s"], "snr_achieved_db": c.snr_db,
                         "itd_err_image_us": float(np.max(err_s)), "itd_err_mixture_us": float(np.max(err_m))})
    return rows


def _timed(it):
    while True:
        t0 = time.process_time()
        try:
            meta, c = next(it)
        except StopIteration:
            return
        meta["cpu_s"] = time.process_time() - t0
        yield meta, c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="one composite per condition, 12 s")
    args = ap.parse_args()
    console = Console(width=170)
    res = {"listeners": listeners(), "demo": demo_scene(), "robot_ears": robot_ears(args.quick)}
    t = Table(title="silent face over 60 s: listener (new) vs loop of quiet frames (old)")
    for c in ("clip", "max step new/old", "speaker p90", "spikes/min new/old", "acf max new/old", "std/speaking new"):
        t.add_column(c, justify="right")
    for r in res["listeners"]:
        n, o = r["new"], r["old_loop"]
        t.add_row(r["clip"], f"{n['max_step']:.4f} / {o['max_step']:.4f}", f"{n['speaker_p90_step']:.4f}",
                  f"{n['spikes_per_min']:.0f} / {o['spikes_per_min']:.0f}", f"{n['acf_max']:.2f} / {o['acf_max']:.2f}",
                  f"{n['std_vs_speaking']:.2f}")
    console.print(t)
    t = Table(title="demo scene (seed 0): faces while not talking")
    for c in ("face", "not talking (s)", "max step", "speaker p90", "spikes/min"):
        t.add_column(c, justify="right")
    for r in res["demo"]:
        t.add_row(r["face"], f"{r['not_talking_s']:.1f}", f"{r['max_step']:.4f}", f"{r['speaker_p90_step']:.4f}",
                  f"{r['spikes_per_min']:.0f}")
    console.print(t)
    t = Table(title="robot-ears set: ITD error of the talkers (µs; 1° ≈ 7 µs at the front) and SNR")
    for c in ("faces", "RT60", "SNR", "clips", "image ITD err", "mixture ITD err", "SNR achieved", "CPU s"):
        t.add_column(c, justify="right")
    for r in res["robot_ears"]:
        t.add_row(str(r["n_faces"]), f"{r['rt60_s']:g}", f"{r['snr_db']:g}", " ".join(r["clips"]),
                  f"{r['itd_err_image_us']:.0f}", f"{r['itd_err_mixture_us']:.0f}", f"{r['snr_achieved_db']:.2f}",
                  f"{r['cpu_s']:.1f}")
    console.print(t)
    out = Path(__file__).parent / "results" / "world_listeners.json"
    write_json(out, res, indent=1)
    console.print(f"wrote {out}")


if __name__ == "__main__":
    main()
