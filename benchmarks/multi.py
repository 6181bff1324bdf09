"""Several talkers at once: localisation of 2-3 simultaneous talkers, tracking, turning to a new talker.

Three tables (``--parts loc,track,turn``):

- **loc**: 2 and 3 simultaneous talkers (real speech, equal level, at least 30° apart in the front
  hemifield), 0.5 s segments, 10 dB real diffuse noise, heard through measured heads (ARI NH898,
  MIT KEMAR HRIRs, Surrey pseudo-anechoic BRIRs) and by the iCub's free-field pair in
  pyroomacoustics image-source rooms (6×5×3 m, RT60 0.3 and 0.6 s). Precision / recall / F1 within
  10° (one-to-one matching) of the mixture map's sources (:mod:`speakerloc.audio.multisource`,
  count not given: the default explain-away read-out over onset-gated band-frames, each source's
  direction chosen on the bands from 850 Hz up and the source scored by its band-frames continued
  in time; the same choosing on all bands, the read-out before it; the same scored by its share of
  the band-frames, the one before that; the prominence of the one map's peaks, the one before
  that; and the default's sources counted at the largest gap of their scores above a floor,
  ``count="gap"``, its regulariser calibrated like the thresholds) beside pyroomacoustics SRP-PHAT
  and NormMUSIC given the true ``num_src`` (their top-``num_src`` spectral peaks). Each read-out's
  detection threshold is calibrated on NH898 alone (one-talker segments, 10 % of them with a false
  peak); the read-outs' other settings were chosen on NH898 and on a tuning room that is not
  these (see :data:`speakerloc.audio.multisource.SEGMENT_READOUT`); the other heads and the two
  rooms are held out. Beside them,
  the deep multi-source localiser (:mod:`speakerloc.localiser.multisource`, count not given,
  its threshold calibrated when it was trained on its own validation mixtures) on the conditions
  whose ears are the model's (the shipped ``multi-icub`` model: the iCub's free-field pair, i.e.
  the two rooms); it was trained on mixtures of self-labelled chunks collected by the simulated
  robot (GRID voices, never the shared speech used here).
- **track**: synthetic-from-real scenes (KEMAR, real speech, 10 dB noise): two or three talkers
  taking turns with overlaps, one walking, while the head turns; OSPA (c = 30°, p = 1) over time
  and identity switches per minute of :class:`speakerloc.tracking.TalkerTracker` fed with the
  mixture map's sources (the explain-away streaming read-out; the same choosing each direction on
  the bands from 850 Hz up, as the segment read-out does; and the peaks by height at the
  false-alarm-calibrated threshold, the read-out before it), beside the same tracker fed with the
  single maximum of the Bayesian map. The thresholds were chosen on the first two ±80° scenes of
  each head; the table also reports the other scenes alone (held out).
- **turn**: median time to fixation and re-fixation of the track-driven controller
  (:class:`speakerloc.rl.tracks.TrackController`, with the explain-away streaming read-out and with
  the height read-out before it) beside the shipped policy, the scripted
  controller and the localiser bypass, on the same full-fidelity episodes
  (:func:`speakerloc.rl.evaluate.evaluate`).

    python benchmarks/multi.py [--quick] [--parts loc,track,turn] [--mixtures N] [--multi-model PATH]
                               [--track-pick-threshold T]

Prints the tables and writes ``benchmarks/results/multi.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy import signal

from speakerloc.atomic import write_json
from speakerloc.audio.doa import SPECTRUM_GRID_DEG, make_localiser
from speakerloc.audio.headmodel import FreeFieldHead, MeasuredHead
from speakerloc.audio.hrir import load_sofa
from speakerloc.audio.io import load_audio
from speakerloc.audio.multisource import (
    EXPLAIN_GAP_FLOOR,
    PICK_FMIN_HZ,
    TRACKING_EXPLAIN_PICK_THRESHOLD,
    TRACKING_EXPLAIN_THRESHOLD,
    TRACKING_THRESHOLD,
    calibrate_threshold,
    count_by_gap,
    localise_sources,
)
from speakerloc.audio.render import (
    NOISE_TAPS,
    diffuse_filters,
    diffuse_noise,
    free_field_spectra,
    mix_at_snr,
    render_direction,
)
from speakerloc.config import MIC_DISTANCE_M, SPEED_OF_SOUND
from speakerloc.data import data_path, noise_files, speech_files
from speakerloc.evaluation import active_segment_starts

SR = 48_000
SNR_DB = 10.0
SEGMENT_S = 0.5
TOL_DEG = 10.0
MIN_SEP_DEG = 30.0
FALSE_ALARM = 0.10
HEADS = {
    "NH898": ("hrtf", "hrtf_c_nh898.sofa"),
    "KEMAR": ("hrtf", "MIT_KEMAR_normal_pinna.sofa"),
    "Surrey": ("brir", "UniS_Anechoic_BRIR_48k.sofa"),
}
ROOMS = {"room RT60 0.3": 0.3, "room RT60 0.6": 0.6}
#: The read-outs' tuning room (never reported as a test): another shoebox, head off-centre, talkers
#: at 1.2 m slightly below the ears (tests/test_multisource_room.py's), RT60 0.3 and 0.5 s.
TUNE_ROOM = {"size": (4.5, 5.5, 2.7), "centre": (1.9, 2.9, 1.3), "distance": 1.2, "rise": -0.08}
TUNE_ROOMS = {"tuning room RT60 0.3": 0.3, "tuning room RT60 0.5": 0.5}
TUNE = "NH898"
#: The mixture map's segment read-outs: the default (sources explained away one at a time, over
#: onset-gated band-frames, each direction chosen on the bands from PICK_FMIN_HZ up, scored by their
#: band-frames continued in time), the same choosing on all bands (the read-out before it), the
#: same scored by their share of all band-frames (the one before that), and the prominence of the
#: one map's peaks (the one before that).
READOUTS = {"map": {}, "map_allbands": {"pick_fmin_hz": None},
            "map_share": {"explain_score": "share", "pick_fmin_hz": None},
            "map_prominence": {"readout": "map", "onset_db": None}}
#: The default read-out with the count at the largest gap of its sources' scores above a floor
#: (``count="gap"``): its regulariser ``gap_eps`` is what is calibrated to the false-alarm rate.
GAP_READOUT = {"count": "gap", "threshold": EXPLAIN_GAP_FLOOR}
#: The ``gap_eps`` values a calibration segment is tried at.
GAP_EPS_GRID = np.geomspace(1e-4, 1.0, 401)


def _gap_false_eps(peaks, truths):
    """The largest ``gap_eps`` (of :data:`GAP_EPS_GRID`) at which the gap count keeps a false
    source among ``peaks`` (every source above the floor), 0 when none."""
    s = np.array([p.score for p in peaks])
    false = np.array([min(abs(p.azimuth_ego - a) for a in truths) > TOL_DEG for p in peaks])
    if not false.any():
        return 0.0
    order = np.argsort(-s, kind="stable")
    bad = [e for e in GAP_EPS_GRID if false[order[: count_by_gap(s, eps=float(e))]].any()]
    return float(max(bad, default=0.0))


# ------------------------------------------------------------------------------------------------
# rendering

class _HeadCondition:
    """A measured head: HRIR convolution, the head's own diffuse-field noise."""

    model_head = None  # no multi-source model is trained on these ears

    def __init__(self, name, parts):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.hr = load_sofa(data_path(*parts)).resampled(SR)
        self.name = name
        self.head = MeasuredHead.from_hrir(self.hr)
        fr = self.hr.horizontal_front()
        self.directions = np.array([a for a in fr.azimuth_deg if abs(a) <= 80.0 and abs(a - round(a / 5) * 5) < 1e-6])

    def render(self, x, az):
        return render_direction(x, self.hr, az)

    def noise(self, noise, n, rng):
        return diffuse_noise(noise, self.hr, n, rng=rng)


class _RoomCondition:
    """The iCub's free-field pair in a pyroomacoustics shoebox (image sources + ray-free Sabine)."""

    model_head = "icub-free-field"  # the head name of datasets the simulated iCub collects

    def __init__(self, name, rt60, *, size=(6.0, 5.0, 3.0), centre=(2.6, 2.3, 1.2), distance=1.5, rise=0.05):
        import pyroomacoustics as pra

        self.name, self.rt60 = name, rt60
        self.head = FreeFieldHead(MIC_DISTANCE_M)
        self.directions = np.arange(-80.0, 81.0, 5.0)
        size, centre = np.asarray(size, dtype=float), np.asarray(centre, dtype=float)
        e_abs, order = pra.inverse_sabine(rt60, size)
        room = pra.ShoeBox(size, fs=SR, materials=pra.Material(e_abs), max_order=min(order, 17))
        d = MIC_DISTANCE_M / 2
        room.add_microphone_array(np.array([centre + [0, d, 0], centre + [0, -d, 0]]).T)  # left = +y
        for az in self.directions:
            a = np.deg2rad(az)
            room.add_source(centre + distance * np.array([np.cos(a), np.sin(a), rise]))
        room.compute_rir()
        L = max(len(room.rir[m][s]) for m in range(2) for s in range(len(self.directions)))
        self.irs = {}
        for s, az in enumerate(self.directions):
            ir = np.zeros((2, L))
            for m in range(2):
                ir[m, : len(room.rir[m][s])] = room.rir[m][s]
            self.irs[float(az)] = ir
        freqs = np.fft.rfftfreq(2 * NOISE_TAPS, 1.0 / SR)
        self.firs = diffuse_filters(*free_field_spectra(freqs, mic_distance_m=MIC_DISTANCE_M, c=SPEED_OF_SOUND))

    def render(self, x, az):
        return signal.fftconvolve(x[None, :], self.irs[float(az)], axes=-1)[:, : x.size]

    def noise(self, noise, n, rng):
        # the free-field pair's diffuse field: diffuse_noise's shaping, with sinc coherence
        need = n + NOISE_TAPS - 1

        def excerpt():
            r = noise[rng.integers(len(noise))]
            r = np.tile(r, int(np.ceil(need / r.size))) if r.size < need else r
            s = rng.integers(0, r.size - need + 1)
            return r[s : s + need]

        x1, x2 = excerpt(), excerpt()
        f = self.firs
        left = signal.fftconvolve(x1, f[0], mode="valid")
        right = signal.fftconvolve(x1, f[1], mode="valid") + signal.fftconvolve(x2, f[2], mode="valid")
        return np.stack([left, right])


def _draw_directions(rng, pool, k):
    while True:
        az = list(rng.choice(pool, size=k, replace=False))
        if all(abs(a - b) >= MIN_SEP_DEG for i, a in enumerate(az) for b in az[:i]):
            return [float(a) for a in az]


def mixtures(cond, speech, noise, k, n_mix, seed):
    """(true azimuths, binaural 0.5 s mixture) of ``k`` equal-level talkers, ``n_mix`` of them."""
    rng = np.random.default_rng(seed)
    n = int(SEGMENT_S * SR)
    hist = int(0.3 * SR)  # the IR's (room's) history before the segment
    for _ in range(n_mix):
        az = _draw_directions(rng, cond.directions, k)
        talkers = rng.choice(len(speech), size=k, replace=False)
        y = np.zeros((2, n))
        for a, ti in zip(az, talkers, strict=True):
            x, starts = speech[ti]
            s = int(starts[rng.integers(starts.size)])
            seg = np.concatenate([x[max(0, s - hist) : s], x[s : s + n]])
            part = cond.render(seg, a)[:, -n:]
            y += part / np.sqrt(np.mean(part**2))
        yield az, 0.1 * mix_at_snr(y, cond.noise(noise, n, rng), SNR_DB)


def _match(est, truth):
    used, hits = set(), 0
    pairs = sorted((abs(e - t), i, j) for i, e in enumerate(est) for j, t in enumerate(truth))
    ti = set()
    for d, i, j in pairs:
        if d <= TOL_DEG and i not in used and j not in ti:
            used.add(i)
            ti.add(j)
            hits += 1
    return hits


def _prf(rows):
    tp = sum(h for h, _, _ in rows)
    ne = sum(e for _, e, _ in rows)
    nt = sum(t for _, _, t in rows)
    p = tp / ne if ne else 0.0
    r = tp / nt if nt else 0.0
    f = 2 * p * r / (p + r) if p + r else 0.0
    return {"precision": round(p, 3), "recall": round(r, 3), "f1": round(f, 3), "segments": len(rows)}


def _top_k(spectrum, k):
    s = np.asarray(spectrum)
    idx = [i for i in range(s.size) if (i == 0 or s[i] >= s[i - 1]) and (i == s.size - 1 or s[i] > s[i + 1])]
    idx = sorted(idx, key=lambda i: -s[i])[:k]
    return [float(SPECTRUM_GRID_DEG[i]) for i in idx]


def run_loc(console, speech, noise, quick, multi_model=None, n_mixtures=None):
    n_mix = n_mixtures if n_mixtures is not None else (8 if quick else 30)
    deep = None
    if multi_model is not None:
        from speakerloc.localiser.multisource import MultiSourceLocaliser

        deep = MultiSourceLocaliser.load(multi_model)
    conds = [_HeadCondition(n, p) for n, p in HEADS.items()] + [_RoomCondition(n, r) for n, r in ROOMS.items()]
    out = {"config": {"segment_s": SEGMENT_S, "snr_db": SNR_DB, "tol_deg": TOL_DEG, "min_separation_deg": MIN_SEP_DEG,
                      "mixtures_per_cell": n_mix, "tuned_on": TUNE, "false_alarm_rate": FALSE_ALARM,
                      "readout_tuned_on": "NH898 and an image-source room not benchmarked here (4.5 x 5.5 x 2.7 m, "
                                          "head off-centre, talkers at 1.2 m, RT60 0.3 and 0.5 s)",
                      "deep_model": None if deep is None else {
                          "file": Path(multi_model).name, "head": deep.head, "sr": deep.sr,
                          "threshold": round(deep.threshold, 3), "calibrated_on": deep.info["detection"]["calibrated_on"],
                          "datasets": [d["path"] for d in deep.info["datasets"]],
                          "train_command": deep.info["train"]["command"]}}}
    # calibration: one-talker segments of the tuning head, the strongest false peak's score, per read-out
    tune = conds[0]
    false_scores = {key: [] for key in READOUTS}
    for az, y in mixtures(tune, speech, noise, 1, 2 * n_mix, seed=100):
        for key, kw in READOUTS.items():
            peaks, _ = localise_sources(y, SR, head_model=tune.head, threshold=0.0, **kw)
            fs = [p.score for p in peaks if min(abs(p.azimuth_ego - a) for a in az) > TOL_DEG]
            false_scores[key].append(max(fs, default=0.0))
        peaks, _ = localise_sources(y, SR, head_model=tune.head, threshold=GAP_READOUT["threshold"])
        false_scores.setdefault("map_gap", []).append(_gap_false_eps(peaks, az))
    thr = {key: calibrate_threshold(v, false_alarm_rate=FALSE_ALARM) for key, v in false_scores.items()}
    gap_eps = thr.pop("map_gap")
    out["gap_readout"] = {"floor": GAP_READOUT["threshold"], "gap_eps": round(gap_eps, 5)}
    out["threshold"] = round(thr["map"], 3)
    out["threshold_all_bands_readout"] = round(thr["map_allbands"], 3)
    out["threshold_share_readout"] = round(thr["map_share"], 3)
    out["threshold_prominence_readout"] = round(thr["map_prominence"], 3)
    console.print(f"thresholds calibrated on {TUNE} one-talker segments ({FALSE_ALARM:.0%} of segments with a "
                  f"false peak): explain-away {thr['map']:.3f}, choosing on all bands {thr['map_allbands']:.3f}, "
                  f"by share {thr['map_share']:.3f}, "
                  f"prominence {thr['map_prominence']:.3f}; gap count eps {gap_eps:.5f} over the floor "
                  f"{GAP_READOUT['threshold']:g}")
    table = Table(title=f"{SEGMENT_S:g} s segments, {SNR_DB:g} dB diffuse noise: P / R / F1 within {TOL_DEG:g}°")
    for col in ("condition", "talkers", f"mixture map, explain-away, thr {thr['map']:.3f}",
                f"explain-away, gap count, eps {gap_eps:.4f}",
                f"explain-away, all bands (before), thr {thr['map_allbands']:.3f}",
                f"explain-away by share (before), thr {thr['map_share']:.2f}",
                f"mixture map, prominence, thr {thr['map_prominence']:.2f}", "deep multi-source",
                "SRP-PHAT, num_src", "MUSIC, num_src", "n"):
        table.add_column(col)
    res = {}
    for cond in conds:
        srp = make_localiser("srp-phat", head_model=cond.head, sr=SR)
        music = make_localiser("music", head_model=cond.head, sr=SR)
        res[cond.name] = {}
        for k in (1, 2, 3):
            use_deep = deep is not None and cond.model_head == deep.head
            rows = {"map": [], "map_gap": [], "map_allbands": [], "map_share": [], "map_prominence": [], "srp-phat": [],
                    "music": []}
            if use_deep:
                rows["deep"] = []
            t_cpu = dict.fromkeys(rows, 0.0)
            for az, y in mixtures(cond, speech, noise, k, n_mix, seed=k):
                for key, kw in READOUTS.items():
                    c0 = time.process_time()
                    peaks, _ = localise_sources(y, SR, head_model=cond.head, threshold=thr[key], **kw)
                    t_cpu[key] += time.process_time() - c0
                    est = [p.azimuth_ego for p in peaks]
                    rows[key].append((_match(est, az), len(est), k))
                c0 = time.process_time()
                peaks, _ = localise_sources(y, SR, head_model=cond.head, gap_eps=gap_eps, **GAP_READOUT)
                t_cpu["map_gap"] += time.process_time() - c0
                est = [p.azimuth_ego for p in peaks]
                rows["map_gap"].append((_match(est, az), len(est), k))
                if use_deep:
                    c0 = time.process_time()
                    est = [p.azimuth_deg for p in deep.locate(y, SR)]
                    t_cpu["deep"] += time.process_time() - c0
                    rows["deep"].append((_match(est, az), len(est), k))
                for name, loc in (("srp-phat", srp), ("music", music)):
                    c0 = time.process_time()
                    e = _top_k(loc.locate(y, SR).spectrum, k)
                    t_cpu[name] += time.process_time() - c0
                    rows[name].append((_match(e, az), len(e), k))
            cell = {name: {**_prf(r), "cpu_ms_per_segment": round(1e3 * t_cpu[name] / len(r), 1)} for name, r in rows.items()}
            res[cond.name][str(k)] = cell
            fmt = lambda c: f"{c['precision']:.2f} / {c['recall']:.2f} / {c['f1']:.2f}"  # noqa: E731
            held = "" if cond.name != TUNE else " (tuning)"
            table.add_row(cond.name + held, str(k), fmt(cell["map"]), fmt(cell["map_gap"]), fmt(cell["map_allbands"]),
                          fmt(cell["map_share"]), fmt(cell["map_prominence"]),
                          fmt(cell["deep"]) if "deep" in cell else "—", fmt(cell["srp-phat"]),
                          fmt(cell["music"]), str(cell["map"]["segments"]))
        table.add_section()
    console.print(table)
    out["results"] = res
    return out


# ------------------------------------------------------------------------------------------------
# tracking

TRACK_SR = 16_000


def _random_scene(rng, seconds=20.0, spread=120.0):
    from speakerloc.tracking.scenes import Scene, Talker

    while True:
        az = rng.uniform(-spread, spread, size=3)
        if all(abs(a - b) >= 40 for i, a in enumerate(az) for b in az[:i]):
            break
    order, t, turns = [], 0.3, {0: [], 1: [], 2: []}
    last = None
    while t < seconds - 1.0:
        who = int(rng.choice([k for k in range(3) if k != last]))
        d = float(rng.uniform(2.0, 4.0))
        turns[who].append((t, min(seconds, t + d)))
        order.append(who)
        last = who
        t += d - float(rng.uniform(0.0, 0.7))  # overlaps up to 0.7 s
    walker = int(rng.integers(3))
    talkers = []
    for k in range(3):
        path = ((0.0, float(az[k])),) if k != walker else ((0.0, float(az[k])), (seconds, float(az[k] + rng.choice([-30, 30]))))
        talkers.append(Talker(path, tuple(turns[k])))
    pans, tt, p = [(0.0, 0.0)], 0.0, 0.0
    while tt < seconds:
        q = float(rng.uniform(-40, 40))
        tt += abs(q - p) / 30.0
        pans.append((tt, q))
        tt += float(rng.uniform(0.5, 2.0))
        pans.append((tt, q))
        p = q
    return Scene(talkers=tuple(talkers), pan_deg=tuple(pans), seconds=seconds)


#: The tracking table's tuning scenes (the first two ±80° scenes of each head): its thresholds were
#: chosen on them; the others are held out.
TRACK_TUNING_SCENES = 2


def _track_cell(scores):
    d = np.concatenate([sc["ospa_deg"] for sc in scores])
    mins = sum(sc["minutes"] for sc in scores)
    return {"ospa_mean_deg": round(float(d.mean()), 2), "ospa_median_deg": round(float(np.median(d)), 2),
            "id_switches_per_min": round(sum(sc["id_switches"] for sc in scores) / mins, 2), "scenes": len(scores),
            "minutes": round(mins, 2)}


def run_track(console, quick, pick_threshold=TRACKING_EXPLAIN_PICK_THRESHOLD):
    from speakerloc.tracking.scenes import render_scene, score_tracking, track_scene

    n_scenes = 2 if quick else 5
    by = {p.name: p for p in speech_files()}
    voices = [load_audio(by[n], sr=TRACK_SR, channels=1)[0][0] for n in sorted(by) if "picovoice" not in n]
    noise = [load_audio(p, sr=TRACK_SR, channels=1)[0][0] for p in noise_files()]
    res = {}
    table = Table(title="tracking 3 turn-taking talkers (one walking, overlaps) with a turning head, 10 dB: "
                        "OSPA (c = 30°, p = 1) and identity switches; held out: all but the first "
                        f"{TRACK_TUNING_SCENES} ±80° scenes of each head")
    for col in ("head", "tracker fed by", "OSPA mean (°)", "OSPA median (°)", "id switches / min", "scenes", "minutes",
                "held out: OSPA mean / median (°), id sw / min"):
        table.add_column(col)
    kw = {"multi": {"method": "multi"},
          "multi-pick": {"method": "multi", "pick_fmin_hz": PICK_FMIN_HZ, "threshold": pick_threshold},
          "multi-height": {"method": "multi", "readout": "map"}, "single-max": {"method": "single-max"}}
    labels = {"multi": "mixture map, explain-away", "multi-pick": f"explain-away, directions from {PICK_FMIN_HZ:g} Hz",
              "multi-height": "mixture-map peaks by height (before)", "single-max": "single Bayesian-map maximum"}
    held_all = {method: [] for method in kw}
    for head_name, spread in (("KEMAR", 80.0), ("NH898", 80.0), ("KEMAR", 120.0), ("NH898", 120.0)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            hr = load_sofa(data_path(*HEADS[head_name])).resampled(TRACK_SR)
        head = MeasuredHead.from_hrir(hr)
        rng = np.random.default_rng(7 if spread == 80.0 else 8)
        per = {method: [] for method in kw}
        for s in range(n_scenes):
            scene = _random_scene(rng, spread=spread)
            vi = rng.choice(len(voices), size=3, replace=False)
            y = render_scene(scene, hr, [voices[i] for i in vi], noise, rng=s)
            for method in per:
                per[method].append(score_tracking(track_scene(y, TRACK_SR, scene, head_model=head, **kw[method]), scene))
        n_tune = TRACK_TUNING_SCENES if spread == 80.0 else 0
        key = f"{head_name}, talkers within ±{spread:g}°"
        res[key] = {}
        for method, scores in per.items():
            cell = _track_cell(scores)
            if n_tune:
                cell["tuning"] = _track_cell(scores[:n_tune])
            held = scores[n_tune:]
            held_all[method] += held
            cell["held_out"] = _track_cell(held) if held else None
            cell["ospa_over_time_first_scene"] = {"t": scores[0]["t"], "ospa_deg": scores[0]["ospa_deg"]}
            res[key][method] = cell
            h = cell["held_out"]
            table.add_row(key, labels[method], f"{cell['ospa_mean_deg']:.1f}", f"{cell['ospa_median_deg']:.1f}",
                          f"{cell['id_switches_per_min']:.1f}", str(cell["scenes"]), f"{cell['minutes']:.1f}",
                          "—" if h is None else f"{h['ospa_mean_deg']:.1f} / {h['ospa_median_deg']:.1f}, "
                                                f"{h['id_switches_per_min']:.1f}")
        table.add_section()
    res["held out, all heads"] = {m: _track_cell(v) for m, v in held_all.items() if v}
    for method, cell in res["held out, all heads"].items():
        table.add_row("held out, all heads", labels[method], f"{cell['ospa_mean_deg']:.1f}",
                      f"{cell['ospa_median_deg']:.1f}", f"{cell['id_switches_per_min']:.1f}", str(cell["scenes"]),
                      f"{cell['minutes']:.1f}", "")
    console.print(table)
    return {"config": {"sr": TRACK_SR, "snr_db": 10.0, "scenes_per_head": n_scenes, "scene_s": 20.0,
                       "ospa_c_deg": 30.0, "ospa_p": 1, "tracker_update_s": 0.1,
                       "threshold": TRACKING_EXPLAIN_THRESHOLD, "threshold_height_readout": TRACKING_THRESHOLD,
                       "threshold_pick_readout": pick_threshold, "pick_fmin_hz": PICK_FMIN_HZ,
                       "tuning_scenes": f"the first {TRACK_TUNING_SCENES} ±80° scenes of each head",
                       "note": "tracker parameters set by hand on one KEMAR scene (tests/test_tracking.py). "
                               "'multi': the explain-away streaming read-out, its threshold "
                               "(TRACKING_EXPLAIN_THRESHOLD) chosen by a sweep (0.3-0.7) on the first two ±80° "
                               "scenes of each head; 'multi-pick': the same with each direction chosen on the "
                               "bands from PICK_FMIN_HZ up (TRACKING_EXPLAIN_PICK_THRESHOLD, swept the same way "
                               "with --track-pick-threshold); 'multi-height': the read-out before it, peaks by "
                               "relative height at TRACKING_THRESHOLD (the loc table's false-alarm calibration on "
                               "NH898, chosen after a sweep 0.45/0.65/0.8 on the same scenes); 'held_out': the "
                               "±120° scenes and the other scenes, not looked at when choosing"}, "results": res}


# ------------------------------------------------------------------------------------------------
# turning to a new talker

def run_turn(console, episodes):
    from speakerloc.rl.baselines import ScriptedController
    from speakerloc.rl.bypass import BypassController
    from speakerloc.rl.evaluate import evaluate
    from speakerloc.rl.policy import PolicyController
    from speakerloc.rl.tracks import TrackController

    pc = PolicyController()
    cfg = pc.env_config
    ctl = {"tracks": TrackController(pan_step_deg=cfg.pan_step_deg),
           "tracks, height read-out": TrackController(pan_step_deg=cfg.pan_step_deg, readout="map"),
           "policy": pc, "scripted": ScriptedController(),
           "bypass": BypassController("model:icub", pan_step_deg=cfg.pan_step_deg)}
    res = evaluate(ctl, episodes=episodes, seed=0, fidelity="full", scenario="eval", env_config=cfg, keep_records=True)
    table = Table(title=f"turning to a talker: {episodes} full-fidelity episodes (seeds 0..{episodes - 1}, 'eval' scenario)")
    for col in ("controller", "median time to fixation (s)", "median re-fixation (s)", "re-fixation rate",
                "success ≤ 10 s", "speaker changes"):
        table.add_column(col)
    out = {}
    for name, m in res.items():
        recs = m.pop("records")
        out[name] = {**m, "time_to_fixation_s": [r["time_to_fixation_s"] for r in recs],
                     "refixation_s": [x for r in recs for x in r["refixation_s"]]}
        g = lambda v: "—" if v is None else f"{v:.2f}"  # noqa: E731
        table.add_row(name, g(m["median_time_to_fixation_s"]), g(m["median_refixation_s"]), g(m["refixation_rate"]),
                      g(m["success_rate"]), str(m["speaker_changes"]))
    console.print(table)
    return {"config": {"episodes": episodes, "seed": 0, "scenario": "eval", "fidelity": "full"},
            "results": json.loads(json.dumps(out, default=lambda x: None if x != x else x))}


def load_data(quick):
    paths = speech_files()
    speech = []
    for p in paths:
        x = load_audio(p, sr=SR, channels=1)[0][0]
        st = active_segment_starts(x, SR, SEGMENT_S, min_active=0.7)
        st = st[st >= int(0.3 * SR)]
        if st.size:
            speech.append((x, st))
    noise = [load_audio(p, sr=SR, channels=1)[0][0] for p in noise_files()]
    return speech, noise


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer mixtures and episodes")
    ap.add_argument("--parts", default="loc,track,turn", help="comma-separated: loc, track, turn")
    ap.add_argument("--episodes", type=int, default=10, help="full-fidelity episodes of the turn table")
    ap.add_argument("--mixtures", type=int, default=None,
                    help="mixtures per cell of the loc table (default 30, 8 with --quick; the first 30 are "
                         "the default's, the calibration takes twice as many one-talker segments)")
    ap.add_argument("--multi-model", default=None,
                    help="multi-source localiser file for the loc table's deep column (default: the shipped "
                         "multi-icub model when installed; 'none': no deep column)")
    ap.add_argument("--track-pick-threshold", type=float, default=None,
                    help="the track table's threshold of the explain-away read-out choosing directions from "
                         "PICK_FMIN_HZ up (default TRACKING_EXPLAIN_PICK_THRESHOLD; for its sweep)")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "multi.json")
    args = ap.parse_args()
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    if args.mixtures is not None and args.mixtures < 1:
        ap.error(f"--mixtures must be at least 1, got {args.mixtures}")
    if args.multi_model is None:
        from speakerloc.localiser.multisource import default_multi_model_path

        shipped = default_multi_model_path()
        args.multi_model = str(shipped) if shipped.is_file() else None
    console = Console(width=max(Console().width, 130))
    prev = json.loads(args.out.read_text()) if args.out.exists() else {}
    out = dict(prev)
    t0 = time.perf_counter()
    if "loc" in parts:
        speech, noise = load_data(args.quick)
    if "loc" in parts:
        out["localisation"] = run_loc(console, speech, noise, args.quick, n_mixtures=args.mixtures,
                                      multi_model=None if args.multi_model in (None, "none") else args.multi_model)
    if "track" in parts:
        out["tracking"] = run_track(console, args.quick, **(
            {} if args.track_pick_threshold is None else {"pick_threshold": args.track_pick_threshold}))
    if "turn" in parts:
        out["turning"] = run_turn(console, args.episodes if not args.quick else 3)
    out["wall_s_last_run"] = round(time.perf_counter() - t0, 1)
    out["quick"] = args.quick
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, out, indent=2)
    console.print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
