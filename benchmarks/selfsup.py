"""Self-supervised labels and the shipped deep localisers, measured.

1. Label quality of a fresh collection (scenes never used for training: other seeds), per head:
   2-3 people taking turns, RT60 0.3 s, diffuse noise at 10 dB; label MAE against the
   simulator's truth and the share of labels pointing at the wrong person.
2. ``model:cortex`` on the real measured anechoic Surrey set (``evaluate-localisation``'s code):
   0.5 s segments, diffuse real noise at 10 dB, held-out voices (``shared/data/speech``, none of
   which is ever in a collection scene), −90…90°; against GCC-PHAT with a free-field, a
   spherical and the measured head map, and the same network trained on ground-truth labels of
   the same evidence (the upper bound).
3. ``model:icub`` on the iCub free-field pair in a simulated room (RT60 0.3 s): the collection
   scenes' room (unseen voices and distance), and another room and head position; each written
   as a SOFA set so that
   ``speakerloc evaluate-localisation --sofa`` reproduces it; against GCC-PHAT and SRP-PHAT.

Run ``python benchmarks/selfsup.py [--quick]``; writes ``benchmarks/results/selfsup.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results" / "selfsup.json"
PLOTS = ROOT / "results" / "plots"  # error by azimuth, one figure per set and head map


#: The collection scenes' room (6 x 5 x 3 m, head at 40 % of x, centred, 1.2 m high) and another one.
ROOMS = {"collection room": ((6.0, 5.0, 3.0), (2.4, 2.5, 1.2)),
         "another room": ((5.2, 4.4, 2.8), (2.1, 2.2, 1.25))}


def room_sofa(path: Path, *, rt60_s: float = 0.3, sr: int = 48_000, distance_m: float = 1.5,
              room: str = "another room") -> Path:
    """Write the iCub free-field pair's responses in a shoebox room (image sources) as a SOFA set:
    azimuth −90…90° in 5° steps at elevation 0, ``distance_m`` from the head."""
    import sofar

    from speakerloc.world.acoustics import FreeFieldRoomRenderer
    from speakerloc.world.scene import Person, Room, Scene

    az = np.arange(-90.0, 90.1, 5.0)
    people = tuple(Person(f"src{a:+.0f}", float(a), 0.0, distance_m, None, False, "silent") for a in az)
    size, head = ROOMS[room]
    scene = Scene(Room(size, rt60_s), head, people, (), 1.0, sr=sr)
    rend = FreeFieldRoomRenderer(scene)
    irs = [rend.ir_at(i, 0.0, 0.0) for i in range(len(people))]
    n = max(h.shape[-1] for h in irs)
    ir = np.stack([np.pad(h, ((0, 0), (0, n - h.shape[-1]))) for h in irs])
    s = sofar.Sofa("SimpleFreeFieldHRIR")
    s.Data_IR = ir
    s.Data_SamplingRate = float(sr)
    s.SourcePosition = np.c_[az, np.zeros_like(az), np.full_like(az, distance_m)]
    s.ReceiverPosition = np.array([[0.0, 0.0725, 0.0], [0.0, -0.0725, 0.0]])
    s.GLOBAL_Title = (f"iCub free-field pair (0.145 m) in a {size} m room, head at {head}, RT60 {rt60_s} s "
                      "(image sources)")
    path.parent.mkdir(parents=True, exist_ok=True)
    sofar.write_sofa(str(path), s, compression=4)
    return path


#: Collection settings measured for label quality: the defaults, and those of the shipped models'
#: newest sessions (glances near a neck limit, an angle gate), which label more lateral directions.
LABEL_SETTINGS = {"defaults": {}, "edges + angle gate": {"explore_mode": "edges", "consistency_mode": "azimuth"}}


def label_quality(head: str, *, scenes: int, seed: int, out: Path, settings: str = "defaults") -> dict:
    from speakerloc.data import data_path
    from speakerloc.dataset import Dataset
    from speakerloc.selfsup.collect import CollectConfig, collect

    h = "icub" if head == "icub" else str(data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"))
    cfg = CollectConfig(max_label_azimuth_deg=None if head == "icub" else 90.0, **LABEL_SETTINGS[settings])
    t0 = time.perf_counter()
    r = collect(out, samples=10**9, head=h, config=cfg, seed=seed, max_scenes=scenes, overwrite=True)
    wall = time.perf_counter() - t0
    az = Dataset.open(out).arrays(fields=("azimuth_deg",))["azimuth_deg"]
    return {"head": head, "settings": settings, "lateral_share": round(float(np.mean(np.abs(az) > 60)), 3),
            "scenes": r["scenes"], "simulated_s": r["simulated_seconds"], "wall_s": round(wall, 1),
            "real_time_factor": round(wall / max(r["simulated_seconds"], 1e-9), 3),
            "onsets": r["onsets"], "kept": r["kept"], "labelled": r["labelled"], "dropped": r["dropped"],
            "dropped_by_reason": r["dropped_by_reason"], **r["quality"]}


def _portable_method(name: str) -> str:
    from speakerloc.data import portable_path

    return f"model:{portable_path(name[6:])}" if name.startswith("model:") else name


def localisation(sofa, methods_by_head: dict, *, max_segments: int, head_label: str, key: str) -> dict:
    from speakerloc.errors import SofaConventionWarning
    from speakerloc.evaluation import evaluate_localisation
    from speakerloc.report.localisation import plot_error_by_azimuth
    from speakerloc.selfsup.collect import test_speech_files

    speech = test_speech_files()
    out = {}
    for head_model, methods in methods_by_head.items():
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SofaConventionWarning)  # the Surrey sign correction is expected
            res = evaluate_localisation(sofa=sofa, speech_files=speech, snr_db=10.0, segment_s=0.5,
                                        methods=list(methods), head_model=head_model,
                                        max_segments_per_file=max_segments, seed=0)
        d = res.to_dict()
        plot = PLOTS / f"selfsup_{key}_{head_model}.png"
        plot.parent.mkdir(parents=True, exist_ok=True)
        plot_error_by_azimuth(res, plot, title=f"{head_label}, {head_model} head map")
        for name, s in d["methods"].items():
            label = methods[name]
            out[label] = {**s, "head_model": head_model, "method": _portable_method(name)}
        out.setdefault("_config", {})[head_model] = {k: d["config"][k] for k in (
            "sofa", "sr", "segment_s", "snr_db", "speech_files", "segments_per_direction")}
        out["_config"][head_model]["wall_s"] = round(time.perf_counter() - t0, 1)
    out["_config"]["set"] = head_label
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer scenes and segments")
    ap.add_argument("--skip-labels", action="store_true", help="skip the (slow) fresh collection")
    ap.add_argument("--work", type=Path, default=Path("runs/bench_selfsup"))
    a = ap.parse_args(argv)
    from rich.console import Console
    from rich.table import Table

    from speakerloc.data import data_path
    from speakerloc.selfsup.defaults import default_model_dir, resolve_model

    con = Console()
    mdir = default_model_dir()
    results: dict = {"quick": a.quick}
    scenes = 2 if a.quick else 8
    segs = 2 if a.quick else 6
    if not a.skip_labels:
        results["labels"] = {
            (h if st == "defaults" else f"{h}, {st}"): label_quality(
                h, scenes=scenes, seed=900 + k, settings=st,
                out=a.work / f"labels-{h}{'' if st == 'defaults' else '-' + st.split()[0]}")
            for st in LABEL_SETTINGS for k, h in enumerate(("cortex", "icub"))}
        t = Table(title="self-supervised labels on fresh scenes (2-3 talkers, RT60 0.3 s, SNR 10 dB)")
        for c in ("head, settings", "labels", "kept", "dropped", "label MAE (°)", "wrong person (%)",
                  "|az| > 60° (%)", "RTF"):
            t.add_column(c, justify="right")
        for h, q in results["labels"].items():
            t.add_row(h, str(q["labelled"]), str(q["kept"]), str(q["dropped"]), f"{q['label_mae_deg']}",
                      f"{100 * (q['wrong_person_share'] or 0):.1f}", f"{100 * q['lateral_share']:.1f}",
                      f"{q['real_time_factor']}")
        con.print(t)

    ub = mdir / "upper-bound"
    cortex = {"measured": {f"model:{resolve_model('model:cortex')}": "model:cortex (self-supervised)",
                           "gcc-phat": "gcc-phat (measured head)"},
              "free-field": {"gcc-phat": "gcc-phat (free-field head)"},
              "spherical": {"gcc-phat": "gcc-phat (spherical head)"}}
    if (ub / "cortex-truth.pt").is_file():
        cortex["measured"][f"model:{ub / 'cortex-truth.pt'}"] = "same net, ground-truth labels"
    surrey = data_path("brir", "UniS_Anechoic_BRIR_48k.sofa")
    results["cortex"] = localisation(surrey, cortex, max_segments=segs, head_label="Surrey anechoic (measured)",
                                    key="cortex")

    for key, room_name in (("icub", "collection room"), ("icub_other_room", "another room")):
        room = room_sofa(a.work / f"icub_{room_name.replace(' ', '_')}_rt60_0.3.sofa", room=room_name)
        icub = {"free-field": {f"model:{resolve_model('model:icub')}": "model:icub (self-supervised)",
                               "gcc-phat": "gcc-phat (free-field)", "srp-phat": "srp-phat (free-field)"}}
        if (ub / "icub-truth.pt").is_file():
            icub["free-field"][f"model:{ub / 'icub-truth.pt'}"] = "same net, ground-truth labels"
        results[key] = localisation(room, icub, max_segments=segs,
                                    head_label=f"iCub free-field pair, {room_name}, RT60 0.3 s ({room})",
                                    key=key)

    for key in ("cortex", "icub", "icub_other_room"):
        t = Table(title=f"{results[key]['_config']['set']} · 0.5 s · diffuse noise 10 dB · held-out voices")
        for c in ("method", "MAE (°)", "≤5° (%)", "≤10° (%)", "ms/segment", "n"):
            t.add_column(c, justify="left" if c == "method" else "right")
        for label, s in results[key].items():
            if label.startswith("_"):
                continue
            t.add_row(label, f"{s['mae_deg']:.2f}", f"{s['within_5']:.1f}", f"{s['within_10']:.1f}",
                      f"{s['ms_per_segment']:.1f}", str(s["n"]))
        con.print(t)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    from speakerloc.atomic import write_text

    write_text(RESULTS, json.dumps(results, indent=1))
    con.print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
