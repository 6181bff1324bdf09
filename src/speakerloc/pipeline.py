"""The whole loop in one run: attention → policy → self-labelling → localiser → report.

``speakerloc demo`` (``make demo``) calls :func:`run_demo`, which runs the stages below in order
and writes a run folder ``runs/<name>/``:

``config.json``            the :class:`DemoConfig` that reproduces the run (written first)
``metrics.partial.json``   the metrics of the stages done so far (after every stage), replaced by
``metrics.json``           the headline numbers of every stage (written atomically at the end)
``report.html``            one self-contained page (figures inline, no server needed)
``*.png``                  every figure of the report
``binaural.wav``           the demo scene as the robot's two ears hear it (48 kHz, 0 = left)
``attended.wav``           the voice the map attends to, enhanced (16 kHz mono; attention stage)
``policy/``, ``dataset/``, ``localiser.pt`` ...   the artefacts of the stages

Every stage is a function ``stage_<name>(cfg, out, ctx)`` that can be called alone: it takes the
configuration, the run folder and a :class:`RunContext` (objects earlier stages left behind; a
stage rebuilds what it needs from ``cfg`` and ``out`` when they are absent) and returns a
:class:`StageResult` (its metrics dict, its figures, the text and tables of its report section).

==============  ====================================================================================
stage           what it does
==============  ====================================================================================
scene           a default scene from the seed: 2-3 real talking faces taking turns, a reverberant
                room, diffuse real noise; renders what the iCub's free-field pair hears while
                the head turns
attention       the Bayesian azimuth map over that audio (paper Fig. 1), the fuzzy locations (Fig. 2)
sync            who is talking: a real frame of one talker's clip with its landmarks (Fig. 3),
                mouth area over the speech envelope (Fig. 4), R_corr per face over time (Fig. 5)
policy          the shipped head policy (or a freshly trained one) against the scripted and random
                baselines on the same full-fidelity episodes
collect         a self-supervised dataset collected with that policy, and its label quality
localiser       the deep localiser trained on it, against the Bayesian map and GCC-PHAT on held-out
                voices at fixed directions, and the bypass (localiser → head) against the policy
report          ``report.html`` and ``metrics.json``
==============  ====================================================================================

References
----------
Gonzalez-Billandon, Grasse, Tata, Sciutti, Rea (2020), "Self-supervised reinforcement learning for
speaker localisation with the iCub humanoid robot" (the loop, Figs. 1-5).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import shutil
import subprocess
import tempfile
import time
import traceback
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from .angles import wrap_deg
from .atomic import atomic_path
from .atomic import write_text as atomic_text
from .errors import InputError, SpeakerlocError

__all__ = [
    "DemoConfig", "StageResult", "RunContext", "STAGES", "stage_scene", "stage_attention", "stage_sync",
    "stage_policy", "stage_collect", "stage_localiser", "stage_report", "run_demo", "write_json",
    "icub_room_set", "screenshot_report", "find_chromium",
]


# ---------------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class DemoConfig:
    """Every knob of a demo run (saved as ``config.json``; ``DemoConfig.from_dict`` reads it back).

    Use :meth:`full` (the default run, ≤ 15 min on two cores) or :meth:`quick` (≤ 3 min, the
    end-to-end test) and override fields with keywords.
    """

    name: str = "demo"
    preset: str = "full"
    seed: int = 0
    # scene (the one shown in the attention and sync figures)
    n_people: int = 3
    scene_s: float = 20.0
    rt60_s: float = 0.3
    snr_db: float = 15.0
    head_turn_deg: float = 25.0
    # sync (R_corr windows)
    corr_window_s: float = 2.0
    corr_hop_s: float = 0.5
    # policy
    train_policy: bool = False
    policy_steps: int = 250_000
    policy_episodes: int = 10
    policy_seed: int = 10_000
    # collection, serial by default: 2000 labels with --explore edges on two Ray workers
    # (collect_samples=2000, collect_max_scenes=400, collect_scene_s=40, collect_explore="edges",
    # collect_workers=2, and the mirrored localiser below) took the run to ~15 min on a quiet
    # machine and still lost to GCC-PHAT in this room (6.0 vs 4.9 deg), so the default stays small
    collect_samples: int = 400
    collect_max_scenes: int = 60
    collect_scene_s: float = 30.0
    collect_explore: str = "away"
    collect_workers: int = 1
    # localiser: localiser_mirror=True also trains on the labels' left-right mirror images (the
    # iCub pair is symmetric), as the shipped model:icub was
    localiser_epochs: int = 30
    localiser_time_limit_s: float | None = 120.0
    localiser_mirror: bool = False
    localiser_augment_copies: int = 2
    localiser_sigma_az_deg: float = 4.0
    eval_azimuth_step_deg: float = 10.0
    eval_segments_per_file: int = 2
    eval_voices: int | None = None  # held-out speech recordings used (None: all of them)
    eval_snr_db: float = 10.0
    eval_methods: tuple[str, ...] = ("bayes", "gcc-phat")
    compare_shipped: bool = True
    bypass_episodes: int = 6

    def __post_init__(self):
        if self.preset not in ("full", "quick"):
            raise InputError(f"preset must be 'full' or 'quick', got {self.preset!r}")
        if not self.name or any(c in self.name for c in "/\\") or self.name in (".", ".."):
            raise InputError(f"run name {self.name!r} must be a plain folder name (no slashes)")
        for k in ("scene_s", "collect_scene_s", "corr_window_s", "corr_hop_s", "eval_azimuth_step_deg"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"{k} must be a number > 0, got {v!r}")
        for k in ("n_people", "policy_steps", "policy_episodes", "collect_samples", "collect_max_scenes",
                  "collect_workers", "localiser_epochs", "eval_segments_per_file", "bypass_episodes",
                  "localiser_augment_copies"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"{k} must be a positive integer, got {v!r}")
        if self.collect_explore not in ("away", "random", "edges"):
            raise InputError(f"collect_explore must be away, random or edges, got {self.collect_explore!r}")
        if not (isinstance(self.localiser_sigma_az_deg, (int, float)) and self.localiser_sigma_az_deg > 0):
            raise InputError(f"localiser_sigma_az_deg must be a number > 0, got {self.localiser_sigma_az_deg!r}")
        if not 2 <= self.n_people <= 3:
            raise InputError(f"n_people must be 2 or 3 (the demo scene), got {self.n_people}")
        if self.scene_s < 6:
            raise InputError(f"scene_s must be >= 6 s (the head turns after a third of it), got {self.scene_s}")

    @classmethod
    def full(cls, **kw) -> DemoConfig:
        """The default run (``speakerloc demo``)."""
        return cls(**{"name": "demo", "preset": "full", **kw})

    @classmethod
    def quick(cls, **kw) -> DemoConfig:
        """A few-minute run (``speakerloc demo --quick``): every stage, tiny sizes."""
        base = dict(name="demo-quick", preset="quick", n_people=2, scene_s=8.0, policy_steps=20_000,
                    policy_episodes=2, collect_samples=16, collect_max_scenes=12, collect_scene_s=20.0,
                    collect_explore="away", collect_workers=1, localiser_mirror=False,
                    localiser_augment_copies=2, localiser_sigma_az_deg=4.0,
                    localiser_epochs=8, localiser_time_limit_s=20.0, eval_azimuth_step_deg=30.0,
                    eval_segments_per_file=1, eval_voices=2, compare_shipped=True, bypass_episodes=1)
        return cls(**{**base, **kw})

    def to_dict(self) -> dict:
        d = asdict(self)
        d["eval_methods"] = list(self.eval_methods)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DemoConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise InputError(f"unknown demo settings {sorted(unknown)}; expected some of {sorted(known)}")
        d = dict(d)
        for f in fields(cls):  # a config file is input: each value must have its field's type
            if f.name in d:
                d[f.name] = _typed_setting(f.name, str(f.type), d[f.name])
        return cls(**d)


def _typed_setting(name: str, annotation: str, v):
    """``v`` checked against a DemoConfig field's annotation (``int``, ``float | None``,
    ``tuple[str, ...]``...); NaN and inf are refused. Raises InputError."""
    kinds = [a.strip() for a in annotation.split("|")]
    if v is None and "None" in kinds:
        return None
    kind = kinds[0]
    ok = {"bool": lambda x: isinstance(x, bool),
          "int": lambda x: isinstance(x, int) and not isinstance(x, bool),
          "float": lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x),
          "str": lambda x: isinstance(x, str)}
    if kind.startswith("tuple"):
        if isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v):
            return tuple(v)
    elif kind in ok and ok[kind](v):
        return v
    elif kind not in ok:
        return v
    raise InputError(f"demo setting {name}={v!r}: expected {annotation.replace('tuple[str, ...]', 'a list of names')}")


# ---------------------------------------------------------------------------------------------
# results, context, progress


@dataclass
class StageResult:
    """What a stage returns: its metrics and its part of the report."""

    stage: str
    metrics: dict = field(default_factory=dict)
    figures: list[tuple[str, Path]] = field(default_factory=list)  # (caption, png in the run folder)
    text: str = ""
    tables: list[tuple[str, list[str], list[list]]] = field(default_factory=list)
    seconds: float = 0.0
    status: str = "ok"  # "ok" | "failed" | "skipped"
    error: str = ""


class Bars:
    """Progress bars for the stages (a rich Progress on stderr; silent when disabled)."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self._prog = None

    def __enter__(self):
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
            )

            self._prog = Progress(SpinnerColumn(), TextColumn("{task.description:<34}"), BarColumn(),
                                  MofNCompleteColumn(), TimeElapsedColumn(),
                                  console=Console(stderr=True))
            self._prog.start()
        return self

    def __exit__(self, *exc):
        if self._prog is not None:
            self._prog.stop()
            self._prog = None

    def task(self, description: str, total: float | None = None) -> Callable:
        """A new bar; returns ``update(done, total=None)``."""
        if self._prog is None:
            return lambda done, total=None: None
        tid = self._prog.add_task(description, total=total)

        def update(done, total=None):
            kw = {"completed": done}
            if total is not None:
                kw["total"] = total
            self._prog.update(tid, **kw)

        return update

    def log(self, text: str) -> None:
        if self._prog is not None:
            self._prog.console.print(text, highlight=False)


@dataclass
class RunContext:
    """Objects shared between the stages of one run (each stage can rebuild its own)."""

    bars: Bars = field(default_factory=lambda: Bars(False))
    objects: dict = field(default_factory=dict)
    results: dict = field(default_factory=dict)  # stage name -> StageResult


# ---------------------------------------------------------------------------------------------
# small helpers


def write_json(path, obj) -> Path:
    """Write JSON atomically (:mod:`speakerloc.atomic`)."""
    path = Path(path)
    # allow_nan=False: NaN/inf are not JSON; a number that is not there is null (see _clean).
    atomic_text(path, json.dumps(obj, indent=1, default=_jsonable, allow_nan=False) + "\n")
    return path


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, Path):
        return str(v)
    return str(v)


def _clean(v):
    """Finite JSON: inf/NaN become None (a number that is not there says so)."""
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save_fig(fig, path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    return path


# ---------------------------------------------------------------------------------------------
# stage: scene


def build_scene(cfg: DemoConfig):
    """The demo scene of ``cfg`` (deterministic in ``cfg.seed``)."""
    from .world.scene import make_scene

    return make_scene(cfg.n_people, duration_s=cfg.scene_s, seed=cfg.seed, rt60_s=cfg.rt60_s,
                      snr_db=cfg.snr_db, span_deg=50.0, min_separation_deg=25.0, turn_s=(1.5, 3.5))


def head_commands(cfg: DemoConfig) -> list[tuple[float, float]]:
    """The head's pan commands ``(t, pan)`` of the demo scene: still, then left, then right."""
    d = cfg.scene_s
    # on the 0.25 s read grid of the renderer, so that a stage re-deriving the track finds the same one
    return [(round(d / 3 * 4) / 4, cfg.head_turn_deg), (round(2 * d / 3 * 4) / 4, -cfg.head_turn_deg)]


def _render(cfg: DemoConfig, scene, bars: Bars):
    """Render the scene with the head turning; returns audio (2, n), sr, head track (t, pan)."""
    from .robot.sim import SimRobot

    cmds = head_commands(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = SimRobot(scene, head="icub")
    chunk = 0.25
    n_chunks = int(round(scene.duration_s / chunk))
    upd = bars.task("scene: rendering the ears", n_chunks)
    ys, track = [], []
    k = 0
    try:
        for j in range(n_chunks):
            while k < len(cmds) and cmds[k][0] <= sim.t + 1e-9:
                sim.move(cmds[k][1], 0.0)
                k += 1
            if sim.remaining < chunk - 1e-9:
                break
            obs = sim.read(chunk)
            ys.append(obs.audio.samples)
            track.extend((h.t, h.pan_deg) for h in obs.head_track)
            upd(j + 1)
        head_model = sim.head_model()
    finally:
        sim.close()
    y = np.concatenate(ys, axis=1)
    tr = np.array(sorted(set(track)))
    return y, scene.sr, tr, head_model


def stage_scene(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Build the demo scene and render what the robot hears (``binaural.wav``, ``scene.png``)."""
    from .audio.io import save_audio
    from .cli.simulate import plot_scene

    scene = build_scene(cfg)
    y, sr, track, head_model = _render(cfg, scene, ctx.bars)
    save_audio(out / "binaural.wav", y, sr)
    people = [{"person": i, "name": p.name, "mode": p.mode, "has_face": p.has_face,
               "azimuth_world": float(p.azimuth_deg), "elevation_world": float(p.elevation_deg),
               "distance_m": float(p.distance_m), "clip": Path(p.talker.source).name if p.talker else None}
              for i, p in enumerate(scene.people)]
    turns = [{"person": t.person, "name": scene.people[t.person].name, "start": float(t.start),
              "end": float(t.end)} for t in sorted(scene.turns, key=lambda x: x.start)]
    head_rows = [{"t": float(t), "pan_deg": float(p)} for t, p in track]
    fig = plot_scene(out / "scene.png", [], people, head_rows, turns,
                     title=f"demo scene (seed {cfg.seed}): talkers, turns and the head's pan")
    ctx.objects.update(scene=scene, audio=y, sr=sr, head_track=track, head_model=head_model)
    m = {"people": people, "turns": len(turns), "duration_s": cfg.scene_s, "rt60_s": cfg.rt60_s,
         "snr_db": cfg.snr_db, "sr": sr, "head": "icub free-field pair (0.145 m) in an image-source room",
         "head_commands": head_commands(cfg)}
    text = (f"{len(scene.people)} real talking faces (their own voices and measured mouth tracks) take "
            f"{len(turns)} turns in a 6×5×3 m room with RT60 {cfg.rt60_s:g} s and a diffuse field of "
            f"real noise at {cfg.snr_db:g} dB SNR. The head is still for the first third, then turns to "
            f"+{cfg.head_turn_deg:g}° and to −{cfg.head_turn_deg:g}°. binaural.wav is what its ears hear.")
    table = ("people", ["name", "clip", "azimuth (°, + left)", "elevation (°)", "distance (m)"],
             [[p["name"], p["clip"], round(p["azimuth_world"], 1), round(p["elevation_world"], 1),
               round(p["distance_m"], 2)] for p in people])
    return StageResult("scene", m, [("The scene: each talker's direction, thick while speaking; the "
                                     "head's pan and the camera's field of view", fig)], text, [table])


def _scene_objects(cfg: DemoConfig, out: Path, ctx: RunContext):
    """Scene, audio, head track, head model: from the context, else rebuilt (and the audio read)."""
    o = ctx.objects
    if "scene" not in o:
        o["scene"] = build_scene(cfg)
    if "audio" not in o:
        wav = out / "binaural.wav"
        if wav.exists():
            from .audio.headmodel import FreeFieldHead
            from .audio.io import load_audio

            y, sr = load_audio(wav, sr=None, channels=2)
            o.update(audio=y, sr=sr, head_model=FreeFieldHead())
            t = np.arange(0.0, cfg.scene_s, 0.02)
            from .world.head import HeadKinematics

            kin = HeadKinematics(t0=0.0)
            for tc, p in head_commands(cfg):
                kin.command(p, 0.0, tc)
            o["head_track"] = np.stack([t, kin.pose_at(t)[:, 0]], axis=1)
        else:
            y, sr, track, hm = _render(cfg, o["scene"], ctx.bars)
            o.update(audio=y, sr=sr, head_track=track, head_model=hm)
    return o["scene"], o["audio"], o["sr"], o["head_track"], o["head_model"]


# ---------------------------------------------------------------------------------------------
# stage: attention


def attended_voice(out: Path, scene, y, sr: int, track, res, *, bars=None, method: str = "mask") -> dict:
    """``attended.wav``: the scene's ears enhanced towards the map's maximum (held between detections),
    scored per 1 s segment against the attended talker's own image (:mod:`speakerloc.enhance.scene_eval`)."""
    from .audio.io import save_audio
    from .enhance import EnhanceConfig
    from .enhance.scene_eval import enhance_scene, score_in_scene

    upd = bars.task("attention: the attended voice", 1) if bars is not None else None
    half = 0.5 * res.frame_length / res.sr
    az, last = np.zeros(res.t.size), 0.0
    for k in range(res.t.size):
        if res.active[k] and np.isfinite(res.azimuth_ego[k]):
            last = float(res.azimuth_ego[k])
        az[k] = last
    steer_t = np.maximum(res.t - half, 0.0)
    mono, sr_out, ears = enhance_scene(y, sr, steer_t, az, config=EnhanceConfig(method=method))
    save_audio(out / "attended.wav", mono[None, :], sr_out)
    doc = score_in_scene(scene, mono, ears, sr_out, track, steer_t, az, sr_in=sr)
    doc.update(file="attended.wav", sr=sr_out, method=method, steered_by="the map's maximum (ego), held between detections")
    if upd is not None:
        upd(1)
    return doc


def _attended_text(a: dict) -> str:
    if not a.get("segments"):
        return "attended.wav holds the attended voice (no speech segment to score it on)."
    ov, si = a.get("median_si_sdr_gain_overlap_db"), a.get("median_si_sdr_gain_single_db")
    parts = []
    if ov is not None:
        parts.append(f"{ov:+.1f} dB in the {a['overlap_segments']} segments where talkers overlap")
    if si is not None:
        parts.append(f"{si:+.1f} dB where one talks alone (nothing to remove there but reverberation, "
                     "which the reference keeps: a mask can only lose)")
    return (f"attended.wav is the voice the map attends to, enhanced (binaural time-frequency mask from "
            f"the head's interaural cues, steered by the map's maximum). Against the attended talker's own "
            f"reverberant image, over {a['segments']} one-second segments with speech, its median SI-SDR "
            f"gain over the better ear is " + "; ".join(parts)
            + f"; the filter was steered within 10° of a talking person in {_pct(a['steered_within_10deg'])} "
            "of them. (benchmarks/enhance.py measures the filter itself on two-talker mixtures.)")


def stage_attention(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """The Bayesian azimuth map over the demo scene (Fig. 1) and the fuzzy locations (Fig. 2)."""
    from .audio.attention import attend
    from .config import FRAME_MS
    from .fuzzy import LOCATIONS, location
    from .report.attention import plot_fuzzy, plot_map

    scene, y, sr, track, head_model = _scene_objects(cfg, out, ctx)
    frame_length = int(round(FRAME_MS * sr / 1000))
    n_frames = y.shape[1] // frame_length
    tc = (np.arange(n_frames) + 0.5) * frame_length / sr
    pans = np.interp(tc, track[:, 0], track[:, 1])
    upd = ctx.bars.task("attention: Bayesian map", 1)
    res = attend(y, sr, pan_deg=pans, head_model=head_model)
    upd(1)
    true_az = np.array([p.azimuth_deg for p in scene.people])
    sp = scene.speaking(res.t)  # (frames, people)
    single = (sp.sum(axis=1) == 1) & res.active
    who = np.argmax(sp, axis=1)
    err = np.abs(wrap_deg(res.azimuth_world - true_az[who]))
    true_ego = wrap_deg(true_az[who] - res.pan_deg)
    est_loc = np.array([location(a) for a in res.azimuth_ego])
    true_loc = np.array([location(a) for a in true_ego])
    n1 = int(single.sum())
    m = {
        "frames": int(res.t.size), "single_talker_frames": n1,
        "median_error_deg": round(float(np.median(err[single])), 2) if n1 else None,
        "within_10deg": round(float(np.mean(err[single] <= 10.0)), 4) if n1 else None,
        "fuzzy_accuracy": round(float(np.mean(est_loc[single] == true_loc[single])), 4) if n1 else None,
        "fuzzy_chance": round(1.0 / len(LOCATIONS), 4),
        "head_model": res.head_model,
    }
    names = [p.name for p in scene.people]
    f1 = plot_map(res, out / "fig1_attention_map.png", true_azimuth_world=true_az,
                  title="Bayesian azimuth map over the demo scene (dashed: the talkers' true directions)")
    # the fuzzy figure at the last frame of the longest single-talker stretch
    k = int(np.flatnonzero(single)[-1]) if n1 else n_frames - 1
    f2 = plot_fuzzy(out / "fig2_fuzzy.png", azimuth_ego=float(res.azimuth_ego[k]),
                    title=f"t = {res.t[k]:.1f} s, {names[who[k]]} talking")
    ctx.objects["attention"] = res
    att = attended_voice(out, scene, y, sr, track, res, bars=ctx.bars)
    m["attended"] = {k: v for k, v in att.items() if k != "rows"}
    text = (f"Frames of {FRAME_MS:g} ms with exactly one talker and speech detected: {n1} of {res.t.size}. "
            f"The map maximum is within 10° of the talker's true direction in "
            f"{_pct(m['within_10deg'])} of them (a random front direction would be in about 11 %); "
            f"the fuzzy location (5 labels) matches the talker's in {_pct(m['fuzzy_accuracy'])} "
            f"(chance 20 %). Between turns the map keeps the last talker (its memory is a few frames). "
            + _attended_text(m["attended"]))
    return StageResult("attention", m, [
        ("Fig. 1: the Bayesian map p(θ) over time in the room's frame, its maximum (red), the head's "
         "pan (white) and the talkers' true directions (dashed)", f1),
        ("Fig. 2: the five fuzzy location memberships over the ego azimuth and one frame's estimate", f2),
    ], text)


def _pct(v) -> str:
    return "—" if v is None else f"{100 * float(v):.0f} %"


# ---------------------------------------------------------------------------------------------
# stage: tracks (several talkers at once)


def stage_tracks(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Talker tracks over the demo scene (mixture-map peaks -> Kalman/GNN tracker), beside the
    same tracker fed with the Bayesian map's single maximum; the figure of the tracks over the map."""
    from scipy import signal as _signal

    from .report.tracks import plot_tracks
    from .tracking import identity_switches, ospa
    from .tracking.scenes import track_audio

    scene, y, sr, track, head_model = _scene_objects(cfg, out, ctx)
    tsr = 16_000 if sr % 16_000 == 0 else sr  # the perception's attention rate
    y16 = _signal.resample_poly(y, 1, sr // tsr, axis=-1) if tsr != sr else y
    pan_at = lambda t: float(np.interp(t, track[:, 0], track[:, 1]))  # noqa: E731
    upd = ctx.bars.task("tracks: mixture map + tracker, then the single-maximum tracker", 2.0)
    run = track_audio(y16, tsr, pan_at, head_model=head_model, keep_map=True, progress=lambda d, n: upd(d / n))
    single = track_audio(y16, tsr, pan_at, head_model=head_model, method="single-max",
                         progress=lambda d, n: upd(1.0 + d / n))
    true_az = np.array([p.azimuth_deg for p in scene.people])
    names = [p.name for p in scene.people]

    def scored(r):
        sp = scene.speaking(r.t)
        frames = [([(k.id, k.azimuth_world) for k in tr if tc - k.t_last <= 0.5],
                   [(j, float(true_az[j])) for j in np.flatnonzero(sp[i])]) for i, (tc, _, tr) in enumerate(r.history)]
        d = np.array([ospa([a for _, a in e], [a for _, a in g]) for e, g in frames])
        minutes = max(float(r.t[-1] - r.t[0]), 1e-9) / 60.0 if r.t.size > 1 else 1e-9
        return d, identity_switches(frames) / minutes

    d_multi, sw_multi = scored(run)
    d_single, sw_single = scored(single)
    ids = sorted({k.id for _, _, tr in run.history for k in tr})
    m = {"updates": int(run.t.size), "tracks_confirmed": len(ids),
         "ospa_mean_deg": round(float(d_multi.mean()), 2) if d_multi.size else None,
         "ospa_mean_deg_single_max": round(float(d_single.mean()), 2) if d_single.size else None,
         "id_switches_per_min": round(float(sw_multi), 2), "id_switches_per_min_single_max": round(float(sw_single), 2),
         "attention_sr": tsr, "people": names}
    fig = plot_tracks(out / "fig_tracks.png", run.t, run.map, run.history, pan_deg=run.pan_deg,
                      true_azimuth_world=true_az, speaking=scene.speaking(run.t),
                      title="talker tracks (colours: track ids) over the mixture map; dashed: true directions")
    ctx.objects["tracks"] = run
    text = (f"The mixture map's peaks (several per frame, a calibrated threshold, front/back pairs resolved "
            f"by the head's turns) feed a tracker in the room's frame (a Kalman filter per talker, χ² gating, "
            f"global nearest neighbour, birth and death): {len(ids)} tracks confirmed over the scene. "
            f"OSPA (c = 30°) against the sources that sound: {m['ospa_mean_deg']}° on average, against "
            f"{m['ospa_mean_deg_single_max']}° for the same tracker fed with the Bayesian map's single maximum; "
            f"identity switches {m['id_switches_per_min']} / min (single maximum "
            f"{m['id_switches_per_min_single_max']} / min).")
    return StageResult("tracks", m, [
        ("Fig. 6: talker tracks over the mixture map in the room's frame (one colour per track, dots "
         "where it was heard), the head's pan (white) and the true directions (dashed, thick while talking)", fig),
    ], text)


# ---------------------------------------------------------------------------------------------
# stage: sync (who is talking)


@dataclass(frozen=True)
class _MouthTrack:
    track_id: int
    t: np.ndarray
    mouth_area: np.ndarray


def plot_corr_talker(path, windows_per_face: dict, names: dict, talker_windows: list, *,
                     alpha: float = 0.05, title: str = "") -> Path:
    """R_corr per face over time (Fig. 5) with the true talker of each window marked.

    Parameters
    ----------
    windows_per_face : dict face index -> list of WindowCorr
    names : dict face index -> str
    talker_windows : list of (t_centre, face index or -1)
        The ground-truth talker of each window (-1: nobody or several).
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 3.4))
    lo = -0.6
    for j, (fid, ws) in enumerate(windows_per_face.items()):
        tc = np.array([(w.t0 + w.t1) / 2 for w in ws])
        r = np.array([w.result.r if w.result.defined else np.nan for w in ws])
        sig = np.array([w.result.significant(alpha) for w in ws], dtype=bool)
        c = f"C{j % 10}"
        ax.plot(tc, r, "-", color=c, lw=1.2, label=names[fid])
        ax.plot(tc[sig], r[sig], "o", color=c, ms=5)
        ax.plot(tc[~sig], r[~sig], "o", mfc="none", color=c, ms=5)
        tt = np.array([t for t, w in talker_windows if w == fid])
        if tt.size:
            ax.plot(tt, np.full(tt.size, lo + 0.05 + 0.06 * j), "s", color=c, ms=6)
    ax.axhline(0, color="0.7", lw=0.8)
    ax.text(0.005, 0.02, "squares: the true talker of the window", transform=ax.transAxes, fontsize=7)
    ax.set_ylim(lo, 1.0)
    ax.set_xlabel("window centre (s)")
    ax.set_ylabel("Pearson r (mouth, envelope)")
    ax.set_title(title or f"R_corr per face (filled: calibrated p < {alpha})", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    try:
        return _save_fig(fig, path)
    finally:
        plt.close(fig)


def _annotated_clip_frame(out: Path, talker, name: str) -> tuple[Path, dict]:
    """Fig. 3: a real frame of a talker's clip with its face box and 68 landmarks."""
    from .report.sync import plot_annotated_frame
    from .vision import cached_face_tracks, read_av

    src = Path(talker.source)
    tracks = cached_face_tracks(src)
    if not tracks.tracks:
        raise InputError(f"{src.name}: no face track for the annotated frame")
    tr = max(tracks.tracks, key=lambda x: x.coverage)
    ok = np.flatnonzero(np.isfinite(tr.mouth_area))
    # a wide-open mouth: the 90th percentile frame shows the landmarks at work
    k = int(ok[np.argsort(tr.mouth_area[ok])[int(0.9 * (ok.size - 1))]])
    video, _, _, _ = read_av(src)
    img = None
    for i, (_, rgb) in enumerate(video):
        if i == k:
            img = rgb
            break
    if img is None:
        raise InputError(f"{src.name}: frame {k} could not be decoded")
    p = plot_annotated_frame(out / "fig3_annotated_frame.png", img, [tr], k,
                             title=f"{name}: {src.parent.name}/{src.name}, frame {k} (t = {tr.t[k]:.2f} s)")
    return p, {"clip": f"{src.parent.name}/{src.name}", "frame": k, "coverage": round(tr.coverage, 3)}


def stage_sync(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Who is talking on the demo scene: Figs. 3-5 and the active-speaker accuracy."""
    from .audio.envelope import hilbert_envelope
    from .report.sync import plot_mouth_envelope
    from .sync import active_speaker, correlate_windows

    scene, y, sr, _, _ = _scene_objects(cfg, out, ctx)
    faces = [i for i, p in enumerate(scene.people) if p.has_face and p.speaks]
    names = {i: scene.people[i].name for i in faces}
    fps = 25.0
    t = np.arange(0.0, scene.duration_s - 1.0 / fps, 1.0 / fps)
    upd = ctx.bars.task("sync: R_corr per face", len(faces) + 1)
    env, env_rate, offset = hilbert_envelope(y, sr)
    env_t = offset + np.arange(env.shape[1]) / env_rate
    per_face, tracks = {}, []
    for j, i in enumerate(faces):
        m = scene.mouth_area(i, t)
        tracks.append(_MouthTrack(i, t, m))
        per_face[i] = correlate_windows(t, m, env, env_rate, offset, window_s=cfg.corr_window_s,
                                        hop_s=cfg.corr_hop_s)
        upd(j + 1)
    ws = per_face[faces[0]]
    truth, hits, sig_hits, n_single = [], 0, 0, 0
    for k, w in enumerate(ws):
        tt = np.linspace(w.t0, w.t1, 20, endpoint=False)
        share = scene.speaking(tt)[:, faces].mean(axis=0)
        talker = int(faces[int(np.argmax(share))]) if (share.max() >= 0.8 and np.sum(share > 0.2) == 1) else -1
        truth.append(((w.t0 + w.t1) / 2, talker))
        if talker < 0:
            continue
        n_single += 1
        results = [per_face[i][k].result for i in faces]
        a = active_speaker(results, require_significant=False)
        hits += int(a is not None and faces[a] == talker)
        b = active_speaker(results, alpha=0.05, require_significant=True)
        sig_hits += int(b is not None and faces[b] == talker)
    f4 = plot_mouth_envelope(out / "fig4_mouth_envelope.png", tracks, env_t, env,
                             title="mouth area of each face over the speech envelope of both ears (z-scores)")
    f5 = plot_corr_talker(out / "fig5_correlation.png", per_face, names, truth,
                          title=f"R_corr per face, {cfg.corr_window_s:g} s windows every {cfg.corr_hop_s:g} s "
                                "(filled: calibrated p < 0.05)")
    upd(len(faces) + 1)
    figs = []
    m = {"faces": len(faces), "windows": len(ws), "single_talker_windows": n_single,
         "active_speaker_accuracy": round(hits / n_single, 4) if n_single else None,
         "significant_and_right": round(sig_hits / n_single, 4) if n_single else None,
         "chance": round(1.0 / len(faces), 4), "window_s": cfg.corr_window_s}
    try:
        f3, info = _annotated_clip_frame(out, scene.people[faces[0]].talker, names[faces[0]])
        figs.append(("Fig. 3: a real camera frame of the first talker's clip with the face box and the "
                     "68 landmarks (inner lips in red). The simulated camera has no pixels: it shows "
                     "these measured landmarks' mouth areas", f3))
        m["annotated_frame"] = info
    except SpeakerlocError as exc:
        m["annotated_frame"] = {"error": str(exc)}
    figs += [("Fig. 4: mouth area over the speech envelope, one panel per face", f4),
             ("Fig. 5: R_corr per face over time; the squares mark each window's true talker", f5)]
    text = (f"In {n_single} windows with one talker, the face whose mouth correlates best with the "
            f"envelope is the talker in {_pct(m['active_speaker_accuracy'])} (chance "
            f"{_pct(m['chance'])}); with the calibrated test at p < 0.05 required, "
            f"{_pct(m['significant_and_right'])} are both significant and right. Both ears hear every "
            "talker, the room and the noise: the envelope is the mixture's.")
    return StageResult("sync", m, figs, text)


# ---------------------------------------------------------------------------------------------
# stage: policy


def _learning_curve_fig(src_dir: Path, out: Path) -> Path | None:
    src = Path(src_dir) / "learning_curve.png"
    if not src.exists():
        return None
    dst = out / "fig_learning_curve.png"
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)
    return dst


def _policy_dir(cfg: DemoConfig, out: Path) -> Path:
    from .rl.policy import default_model_dir

    trained = out / "policy"
    if cfg.train_policy or (trained / "model.pt").exists() and (trained / "config.json").exists():
        return trained
    return default_model_dir()


def stage_policy(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Train (``cfg.train_policy``) or load the head policy; evaluate it against the baselines."""
    from .report.policy import plot_trajectory
    from .rl.baselines import RandomController, ScriptedController
    from .rl.evaluate import evaluate
    from .rl.policy import PolicyController, default_model_dir

    train_info = None
    if cfg.train_policy:
        from .rl.train import TrainConfig, train

        upd = ctx.bars.task(f"policy: training {cfg.policy_steps} steps", None)
        tc = TrainConfig(total_steps=cfg.policy_steps, seed=cfg.seed)
        train_info = train(out / "policy", tc, resume=False, progress=False)
        upd(1, total=1)
        model_dir = out / "policy"
    else:
        model_dir = default_model_dir()
    pc = PolicyController(model_dir)
    ctls = {"policy": pc, "scripted": ScriptedController(), "random": RandomController(cfg.seed)}
    upd = ctx.bars.task("policy: full-fidelity episodes", cfg.policy_episodes * len(ctls))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = evaluate(ctls, episodes=cfg.policy_episodes, seed=cfg.policy_seed, fidelity="full",
                       env_config=pc.env_config, progress=lambda d, n: upd(d, n), keep_records=True,
                       trace_first=True)
    ctx.objects["policy_records"] = {k: v.pop("records") for k, v in res.items()}
    ctx.objects["policy_env_config"] = pc.env_config
    ctx.objects["policy_dir"] = model_dir
    traces = {k: v.pop("trace", None) for k, v in res.items()}
    figs = []
    if traces.get("policy"):
        figs.append(("The policy's head trajectory in the first evaluation episode beside the talkers' "
                     "directions (thick while talking; dots: a talker centred)",
                     plot_trajectory(traces["policy"], out / "fig_policy_trajectory.png",
                                     title=f"learned policy, episode {cfg.policy_seed} (full fidelity)")))
    if traces.get("scripted"):
        figs.append(("The scripted baseline on the same episode",
                     plot_trajectory(traces["scripted"], out / "fig_scripted_trajectory.png",
                                     title=f"scripted baseline, episode {cfg.policy_seed} (full fidelity)")))
    lc = _learning_curve_fig(model_dir, out)
    if lc is not None:
        figs.append(("Learning curve of the policy in the fast world (return and perceived success)"
                     + ("" if cfg.train_policy else ": the shipped policy's training run"), lc))
    src = "trained in this run" if cfg.train_policy else "the default policy shipped with the package"
    m = {"policy": src, "model": str(model_dir / "model.pt") if cfg.train_policy else "shipped",
         "episodes": cfg.policy_episodes, "seeds": [cfg.policy_seed, cfg.policy_seed + cfg.policy_episodes - 1],
         "controllers": res}
    if train_info is not None:
        m["train"] = {k: train_info[k] for k in ("steps", "wall_s", "final_mean_return", "final_success")}
    rows = [[k, v["success_rate"], v["median_time_to_fixation_s"], v["frac_time_speaker_in_view"],
             v["refixation_rate"], v["mean_return"]] for k, v in res.items()]
    table = (f"{cfg.policy_episodes} full-fidelity episodes (binaural rendering, real perception), seeds "
             f"{cfg.policy_seed}..{cfg.policy_seed + cfg.policy_episodes - 1}",
             ["controller", "success ≤ 10 s", "median time to fixation (s)", "speaker in view",
              "re-fixation rate", "mean return"], rows)
    text = (f"The head policy ({src}) against a scripted controller (turn toward the nearest face, "
            "centre it) and a random one, on the same episodes. Metrics come from the simulator's "
            "ground truth; the controllers only see the perception.")
    return StageResult("policy", m, figs, text, [table])


# ---------------------------------------------------------------------------------------------
# stage: collect


def plot_label_errors(path, label_az, truth: dict, *, title: str = "") -> Path:
    """Self-supervised labels against the simulator's truth: scatter and error histogram."""
    plt = _pyplot()
    la = np.asarray(label_az, dtype=np.float64)
    taz = np.asarray(truth["azimuth_deg"], dtype=np.float64)
    present = np.asarray(truth.get("present", np.ones(la.size, bool)), bool) & np.isfinite(taz)
    wrong = np.asarray(truth["speaker_id"]) != np.asarray(truth["labelled_id"])
    err = np.abs(wrap_deg(la - taz))
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ok = present & ~wrong
    bad = present & wrong
    ax[0].plot(taz[ok], la[ok], "o", ms=3, alpha=0.6, label="right person")
    ax[0].plot(taz[bad], la[bad], "x", ms=5, color="C3", label="wrong person")
    lim = max(45.0, float(np.nanmax(np.abs(np.r_[la, taz[present]]))) + 5) if la.size else 90.0
    ax[0].plot([-lim, lim], [-lim, lim], color="0.6", lw=0.8)
    ax[0].set_xlabel("true talker azimuth at recording (deg, ego)")
    ax[0].set_ylabel("self-supervised label (deg)")
    ax[0].legend(fontsize=8)
    e = err[present]
    ax[1].hist(np.minimum(e, 30.0), bins=np.linspace(0, 30, 31), color="C0")
    ax[1].set_xlabel("label error (deg; the last bin holds ≥ 30°)")
    ax[1].set_ylabel("labels")
    fig.suptitle(title or "label quality", fontsize=10)
    fig.tight_layout()
    try:
        return _save_fig(fig, path)
    finally:
        plt.close(fig)


def stage_collect(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Collect a self-supervised dataset with the policy; report its label quality."""
    from .selfsup.collect import CollectConfig, collect
    from .selfsup.dataset import Dataset

    model_dir = ctx.objects.get("policy_dir") or _policy_dir(cfg, out)
    from .rl.policy import default_model_dir

    policy = "default" if Path(model_dir) == default_model_dir() else str(model_dir)
    ccfg = CollectConfig(scene_s=cfg.collect_scene_s, explore_mode=cfg.collect_explore)
    upd = ctx.bars.task("collect: self-labelled samples", cfg.collect_samples)

    def progress(ev):
        if "n" in ev:
            upd(min(ev["n"], cfg.collect_samples))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kw = dict(samples=cfg.collect_samples, head="icub", config=ccfg, policy=policy, seed=cfg.seed,
                  overwrite=True, max_scenes=cfg.collect_max_scenes, progress=progress)
        if cfg.collect_workers > 1:
            from .parallel import collect_parallel

            r = collect_parallel(out / "dataset", workers=cfg.collect_workers, **kw)
        else:
            r = collect(out / "dataset", **kw)
    ds = Dataset.open(out / "dataset", "r")
    a = ds.arrays(fields=("azimuth_deg", "truth"))
    q = r["quality"]
    figs = []
    if len(ds):
        figs.append(("Self-supervised labels against the simulator's truth (metadata only: never used "
                     "for training)", plot_label_errors(out / "fig_label_errors.png", a["azimuth_deg"], a["truth"],
                                                        title=f"{len(ds)} self-labelled samples")))
    m = {"samples": r["samples"], "scenes": r["scenes"], "simulated_seconds": r["simulated_seconds"],
         "onsets": r["onsets"], "labelled": r["labelled"], "dropped": r["dropped"],
         "dropped_by_reason": r["dropped_by_reason"], "policy": policy, "head": r["head"], "sr": r["sr"],
         "quality": q, "labels_per_simulated_minute": round(60.0 * r["samples"] / max(r["simulated_seconds"], 1e-9), 2)}
    ctx.objects["dataset"] = out / "dataset"
    text = (f"The policy drove the simulated head through {r['scenes']} scenes "
            f"({r['simulated_seconds']:.0f} s, training voices only). Each speech onset's binaural "
            f"evidence was kept and labelled with the direction of the face fixated next, if its mouth "
            f"moved with the speech: {r['samples']} labels. Against the simulator's truth: mean error "
            f"{_deg(q.get('label_mae_deg'))}, wrong person {_pct(q.get('wrong_person_share'))}.")
    table = ("evidence dropped, by reason", ["reason", "chunks"], [[k, v] for k, v in r["dropped_by_reason"].items()])
    return StageResult("collect", m, figs, text, [table])


def _deg(v) -> str:
    return "—" if v is None else f"{float(v):.1f}°"


# ---------------------------------------------------------------------------------------------
# stage: localiser


def icub_room_set(*, azimuths_deg, sr: int = 16_000, rt60_s: float = 0.3, distance_m: float = 1.5,
                  room_size_m=(6.0, 5.0, 3.0), head_position=(2.4, 2.5, 1.2), ring_step_deg: float = 15.0):
    """Binaural room responses of the iCub's free-field pair for given ego azimuths, as an HRIRSet.

    One source at ``distance_m`` straight ahead of the head's rest pose; the head is turned by
    ``-azimuth`` for each direction, so the room's reflections turn with it as they would on the
    robot. Used to score the localiser and the classic methods with
    :func:`speakerloc.evaluation.evaluate_localisation` on the same head the data was collected with.

    The set also holds a ring of directions every ``ring_step_deg`` around the head: the
    evaluation's diffuse noise is played from directions spread over the set, and a set of the
    test directions alone would put the noise sources exactly on them.
    """
    from .audio.hrir import HRIRSet
    from .world.acoustics import FreeFieldRoomRenderer
    from .world.scene import Person, Room, Scene

    ring = np.arange(-180.0 + ring_step_deg, 180.0 + 1e-9, ring_step_deg) if ring_step_deg else np.zeros(0)
    az = np.unique(np.round(np.r_[np.asarray(azimuths_deg, dtype=np.float64), ring], 6))
    scene = Scene(Room(tuple(room_size_m), float(rt60_s)), tuple(head_position),
                  (Person("probe", 0.0, 0.0, float(distance_m), None, False, "silent"),), (), 1.0, 0, int(sr))
    ren = FreeFieldRoomRenderer(scene, yaw_step_deg=0.5)
    irs = [ren.ir_at(0, pan_deg=-float(a)) for a in az]
    n = max(h.shape[1] for h in irs)
    ir = np.zeros((az.size, 2, n))
    for k, h in enumerate(irs):
        ir[k, :, : h.shape[1]] = h
    return HRIRSet(ir, int(sr), az.copy(), np.zeros(az.size), np.full(az.size, float(distance_m)),
                   name=f"icub free-field pair, {room_size_m[0]:g}x{room_size_m[1]:g}x{room_size_m[2]:g} m room, "
                        f"RT60 {rt60_s:g} s, {distance_m:g} m")


def _rename(result, names: dict):
    from .evaluation import EvaluationResult

    methods = {names.get(k, k): replace(v, name=names.get(k, k)) for k, v in result.methods.items()}
    return EvaluationResult(methods, result.config)


def stage_localiser(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Train the deep localiser on the collected dataset; score it against the Bayesian map and
    GCC-PHAT on held-out voices; run the bypass (localiser → head) against the policy."""
    from .audio.headmodel import FreeFieldHead
    from .evaluation import evaluate_localisation
    from .localiser import Localiser, TrainConfig, train
    from .report.localisation import plot_error_by_azimuth
    from .selfsup.collect import test_speech_files

    ds = ctx.objects.get("dataset") or out / "dataset"
    if not (Path(ds) / "meta.json").exists():
        raise InputError(f"no dataset at {ds}: run the collect stage first")
    upd = ctx.bars.task("localiser: training", 1)
    model_path = out / "localiser.pt"
    train_ds = ds
    if cfg.localiser_mirror:
        from .selfsup.defaults import merge_datasets

        train_ds = out / "dataset-mirrored"
        merge_datasets([ds], train_ds, mirror=True, overwrite=True)
    tr = train(TrainConfig(dataset=str(train_ds), out=str(model_path), epochs=cfg.localiser_epochs, seed=cfg.seed,
                           time_limit_s=cfg.localiser_time_limit_s, progress=False,
                           augment_copies=cfg.localiser_augment_copies, sigma_az_deg=cfg.localiser_sigma_az_deg,
                           command=f"speakerloc demo ({cfg.preset} preset)"))
    upd(1)
    loc = Localiser.load(model_path)
    # held-out voices: speech recordings never used in collection (only the clips' voices are)
    voices = test_speech_files()
    if cfg.eval_voices is not None:
        rng = np.random.default_rng(cfg.seed)
        voices = [voices[k] for k in sorted(rng.choice(len(voices), size=min(cfg.eval_voices, len(voices)),
                                                       replace=False))]
    step = cfg.eval_azimuth_step_deg
    az = np.arange(-90.0, 90.0 + 1e-9, step)
    hr = icub_room_set(azimuths_deg=az, sr=loc.sr)
    methods = [f"model:{model_path}"]
    names = {f"model:{model_path}": "localiser (this run)"}
    shipped = None
    if cfg.compare_shipped:
        with contextlib.suppress(SpeakerlocError):
            from .selfsup.defaults import default_model_path

            path = default_model_path("icub")
            Localiser.load(path)  # a shipped model this version cannot read is left out, not fatal
            shipped = path
            methods.append(f"model:{shipped}")
            names[f"model:{shipped}"] = "localiser (shipped, model:icub)"
    methods += list(cfg.eval_methods)
    names.update({"bayes": "Bayesian map", "gcc-phat": "GCC-PHAT"})
    n_seg = len(voices) * az.size * cfg.eval_segments_per_file
    upd = ctx.bars.task("localiser: held-out evaluation", n_seg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ev = evaluate_localisation(sofa=hr, speech_files=voices, snr_db=cfg.eval_snr_db, azimuths=az,
                                   methods=methods, head_model=FreeFieldHead(), seed=cfg.seed,
                                   max_segments_per_file=cfg.eval_segments_per_file, sr=loc.sr,
                                   progress=lambda d, n: upd(d, n))
    ev = _rename(ev, names)
    ev.save_json(out / "localiser_evaluation.json")
    f1 = plot_error_by_azimuth(ev, out / "fig_localiser_error_by_azimuth.png",
                               title=f"held-out voices, iCub pair in a room (RT60 0.3 s), diffuse noise "
                                     f"{cfg.eval_snr_db:g} dB, 0.5 s segments")
    summ = ev.to_dict()["methods"]
    # the directions the robot labelled: a localiser learns only where its labels are
    from .selfsup.dataset import Dataset

    lab = Dataset.open(ds, "r").arrays(fields=("azimuth_deg",))["azimuth_deg"]
    lo_hi = (float(np.percentile(lab, 2.5)), float(np.percentile(lab, 97.5))) if lab.size else (0.0, 0.0)
    covered = {}
    for k, sc in ev.methods.items():
        sel = (sc.true_azimuth_deg >= lo_hi[0]) & (sc.true_azimuth_deg <= lo_hi[1])
        covered[k] = round(float(np.mean(sc.error_deg[sel])), 3) if sel.any() else None
    figs = [("The localiser's error by true azimuth beside the Bayesian map and GCC-PHAT (front "
             "hemifield: two ears cannot tell front from back)", f1)]
    if tr.curve_png is not None and Path(tr.curve_png).exists():
        figs.append(("The localiser's training curve on the self-labelled data", Path(tr.curve_png)))
    m = {"train": {"samples": int(loc.info["dataset"]["n_samples"]), "best_epoch": tr.best_epoch,
                   "epochs_run": len(tr.curve), "best_val_mae_deg": round(float(tr.best_val_mae_deg), 2),
                   "train_seconds": round(tr.train_seconds, 1), "n_params": tr.n_params},
         "evaluation": {"methods": summ, "voices": [p.name for p in voices], "azimuths_deg": az.tolist(),
                        "snr_db": cfg.eval_snr_db, "set": hr.name,
                        "labelled_range_deg": [round(v, 1) for v in lo_hi],
                        "mae_in_labelled_range_deg": covered},
         "shipped_model": None if shipped is None else str(shipped)}
    # the bypass: the localiser's estimate turns the head at each onset
    from .rl.bypass import BypassController, evaluate_with_bypass
    from .rl.evaluate import summarise

    env_cfg = ctx.objects.get("policy_env_config")
    records = ctx.objects.get("policy_records")
    others = {}
    if env_cfg is None or records is None or len(records.get("policy", [])) < cfg.bypass_episodes:
        from .rl.policy import PolicyController

        pc = PolicyController(ctx.objects.get("policy_dir") or _policy_dir(cfg, out))
        env_cfg, others = pc.env_config, {"policy": pc}
    bp = BypassController(model=str(model_path), pan_step_deg=env_cfg.pan_step_deg)
    upd = ctx.bars.task("localiser: bypass episodes", cfg.bypass_episodes * (1 + len(others)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        byp = evaluate_with_bypass(bp, others, episodes=cfg.bypass_episodes, seed=cfg.policy_seed,
                                   env_config=env_cfg, progress=lambda d, n: upd(d, n))
    if not others:
        byp["policy"] = summarise(records["policy"][: cfg.bypass_episodes])
    byp["bypass"].pop("model", None)
    m["bypass"] = byp
    rows = [[names.get(k, k), v["mae_deg"], covered.get(k), v["within_5"], v["within_10"], v["ms_per_segment"],
             v["n"]] for k, v in summ.items()]
    t1 = (f"held-out voices at fixed directions (labelled range: 95 % of the labels lie in "
          f"{lo_hi[0]:.0f}°…{lo_hi[1]:.0f}°)",
          ["method", "MAE, all directions (°)", "MAE in the labelled range (°)", "≤ 5° (%)", "≤ 10° (%)",
           "ms / segment", "segments"], rows)
    t2 = (f"bypass vs policy, {cfg.bypass_episodes} full-fidelity episodes (seeds from {cfg.policy_seed})",
          ["controller", "success ≤ 10 s", "median time to fixation (s)", "speaker in view", "re-fixation rate"],
          [[k, v["success_rate"], v["median_time_to_fixation_s"], v["frac_time_speaker_in_view"],
            v["refixation_rate"]] for k, v in byp.items() if isinstance(v, dict)])
    text = (f"The deep localiser trained for {tr.train_seconds:.0f} s on {m['train']['samples']} self-labelled "
            f"samples; it is scored on {len(voices)} speech recordings never heard in collection, at "
            f"{az.size} fixed directions, with the iCub's pair in a room, against the Bayesian map and "
            "GCC-PHAT on the same segments. It learns only the directions it labelled: 95 % of its "
            f"labels lie in {lo_hi[0]:.0f}°…{lo_hi[1]:.0f}° (where the policy fixated talkers), and "
            "beyond that range its error grows; the table gives the error over all directions and "
            "within that range. The bypass turns the head straight to the localiser's estimate at each "
            "speech onset, no learned policy in the loop.")
    return StageResult("localiser", m, figs, text, [t1, t2])


# ---------------------------------------------------------------------------------------------
# stage: report


def _g(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def headlines(cfg: DemoConfig, results: dict) -> list:
    """The headline table: each number beside what it is compared against."""
    from .report.html import Headline

    H = []
    q = "" if cfg.preset == "full" else " [quick preset]"
    a = results.get("attention")
    if a and a.status == "ok":
        H.append(Headline("attention" + q, "map maximum within 10° of the talker (single-talker frames)",
                          _pct(a.metrics["within_10deg"]), "random front direction ≈ 11 %"))
        H.append(Headline("attention" + q, "fuzzy location right", _pct(a.metrics["fuzzy_accuracy"]),
                          "chance 20 %"))
        av = a.metrics.get("attended") or {}
        if av.get("median_si_sdr_gain_overlap_db") is not None:
            H.append(Headline("attended voice" + q, "SI-SDR gain over the better ear, overlapping talkers "
                              f"(median of {av['overlap_segments']} 1 s segments)",
                              f"{av['median_si_sdr_gain_overlap_db']:+.1f} dB",
                              f"one talker alone {av.get('median_si_sdr_gain_single_db')} dB; the better ear 0 dB"))
    s = results.get("sync")
    if s and s.status == "ok":
        H.append(Headline("who is talking" + q, "best-correlated face is the talker",
                          _pct(s.metrics["active_speaker_accuracy"]), f"chance {_pct(s.metrics['chance'])}"))
    p = results.get("policy")
    if p and p.status == "ok":
        c = p.metrics["controllers"]
        H.append(Headline("policy" + q, f"success ≤ 10 s ({p.metrics['episodes']} episodes)",
                          _pct(_g(c, "policy", "success_rate")),
                          f"scripted {_pct(_g(c, 'scripted', 'success_rate'))}, random {_pct(_g(c, 'random', 'success_rate'))}"))
        H.append(Headline("policy" + q, "median time to fixation (s)", _g(c, "policy", "median_time_to_fixation_s"),
                          f"scripted {_g(c, 'scripted', 'median_time_to_fixation_s')}, random "
                          f"{_g(c, 'random', 'median_time_to_fixation_s')}"))
        H.append(Headline("policy" + q, "time a talker is in view", _pct(_g(c, "policy", "frac_time_speaker_in_view")),
                          f"scripted {_pct(_g(c, 'scripted', 'frac_time_speaker_in_view'))}, random "
                          f"{_pct(_g(c, 'random', 'frac_time_speaker_in_view'))}"))
    c = results.get("collect")
    if c and c.status == "ok":
        qq = c.metrics["quality"]
        H.append(Headline("self-labelling" + q, f"label error, mean ({c.metrics['samples']} labels)",
                          _deg(qq.get("label_mae_deg")), "simulator's truth (metadata only)"))
        H.append(Headline("self-labelling" + q, "labels on the wrong person", _pct(qq.get("wrong_person_share")),
                          "simulator's truth"))
    lo = results.get("localiser")
    if lo and lo.status == "ok":
        ev = lo.metrics["evaluation"]
        ms, cov, (a, b) = ev["methods"], ev["mae_in_labelled_range_deg"], ev["labelled_range_deg"]
        me = "localiser (this run)"
        H.append(Headline("localiser" + q, f"MAE, held-out voices, directions in the labelled range {a:.0f}°…{b:.0f}°",
                          _deg(cov.get(me)), ", ".join(f"{k} {_deg(v)}" for k, v in cov.items() if k != me)))
        H.append(Headline("localiser" + q, "MAE, held-out voices, all directions −90°…90°",
                          _deg(ms.get(me, {}).get("mae_deg")),
                          ", ".join(f"{k} {_deg(v['mae_deg'])}" for k, v in ms.items() if k != me)))
        b = lo.metrics["bypass"]
        H.append(Headline("bypass" + q, "median time to fixation (s)", _g(b, "bypass", "median_time_to_fixation_s"),
                          f"policy {_g(b, 'policy', 'median_time_to_fixation_s')} (same episodes)"))
        H.append(Headline("bypass" + q, "success ≤ 10 s", _pct(_g(b, "bypass", "success_rate")),
                          f"policy {_pct(_g(b, 'policy', 'success_rate'))} (same episodes)"))
    for name, r in results.items():
        if r.status != "ok":
            H.append(Headline(name, "stage " + r.status, r.error[:200], ""))
    return H


_TITLES = {"scene": "1. The scene", "attention": "2. Audio attention (Figs. 1-2)",
           "sync": "3. Who is talking (Figs. 3-5)", "policy": "4. The head policy",
           "collect": "5. Self-supervised labelling", "localiser": "6. The deep localiser and the bypass",
           "tracks": "7. Several talkers: tracks (Fig. 6)"}


def stage_report(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Write ``report.html`` from the stages' results."""
    from .report.html import Section, write_report

    upd = ctx.bars.task("report", 1)
    sections = []
    if cfg.preset == "quick":
        sections.append(Section("About this run", "QUICK PRESET: every stage runs, at toy sizes (a "
                                "short scene, a couple of policy episodes, a few dozen labels, a "
                                "localiser trained for seconds). Its numbers show the loop works, not how "
                                "well; run `speakerloc demo` for the default run."))
    for name, r in ctx.results.items():
        if name == "report":
            continue
        if r.status == "ok":
            sections.append(Section(_TITLES.get(name, name) + f" ({r.seconds:.0f} s)", r.text,
                                    [(c, Path(f)) for c, f in r.figures], r.tables))
        else:
            sections.append(Section(_TITLES.get(name, name) + f" — {r.status.upper()}", r.error))
    total = sum(r.seconds for r in ctx.results.values())
    meta = (f"{time.strftime('%Y-%m-%d %H:%M')} · {platform.node()} · {os.cpu_count()} cores · "
            f"{cfg.preset} preset · seed {cfg.seed} · {total:.0f} s so far")
    path = write_report(out / "report.html", title=f"speakerloc demo: {cfg.name}",
                        headlines=headlines(cfg, ctx.results), sections=sections, config=cfg.to_dict(),
                        meta=meta)
    upd(1)
    return StageResult("report", {"report": path.name}, [], "")


# ---------------------------------------------------------------------------------------------
# the run

#: The stages in order, with the stages each needs.
STAGES: dict[str, tuple[Callable, tuple[str, ...]]] = {
    "scene": (stage_scene, ()),
    "attention": (stage_attention, ("scene",)),
    "sync": (stage_sync, ("scene",)),
    "policy": (stage_policy, ()),
    "collect": (stage_collect, ("policy",)),
    "localiser": (stage_localiser, ("collect",)),
    "tracks": (stage_tracks, ("scene",)),
}


def _relative(fig: Path, out: Path) -> str:
    try:
        return str(Path(fig).resolve().relative_to(out.resolve()))
    except ValueError:
        return str(fig)


def _metrics_doc(cfg: DemoConfig, ctx: RunContext, out: Path, *, final: bool, t0: float) -> dict:
    stages = {}
    for name, r in ctx.results.items():
        stages[name] = {"status": r.status, "seconds": round(r.seconds, 1), "metrics": _clean(r.metrics),
                        "figures": [_relative(f, out) for _, f in r.figures]}
        if r.error:
            stages[name]["error"] = r.error
    return {"name": cfg.name, "preset": cfg.preset, "seed": cfg.seed, "complete": final,
            "wall_s": round(time.perf_counter() - t0, 1), "stages": stages}


def run_demo(cfg: DemoConfig, *, root="runs", progress: bool = True, stages=None,
             log: Callable[[str], None] | None = None) -> dict:
    """Run the demo into ``root/cfg.name`` and return the metrics document (also ``metrics.json``).

    A failing stage is recorded (status, error) and the stages that need it are skipped; the
    others still run, and the report says what failed.

    Parameters
    ----------
    cfg : DemoConfig
    root : path
        Folder of the runs (relative to the working directory by default).
    progress : bool
        Rich progress bars on stderr.
    stages : sequence of str, optional
        Run only these stages (and always the report).
    log : callable(str), optional
        One line per finished stage.
    """
    if not isinstance(cfg, DemoConfig):
        raise InputError(f"cfg must be a DemoConfig, got {type(cfg).__name__}")
    wanted = list(STAGES) if stages is None else [s for s in STAGES if s in set(stages)]
    unknown = set(stages or ()) - set(STAGES) - {"report"}
    if unknown:
        raise InputError(f"unknown stage(s) {sorted(unknown)}; expected some of {list(STAGES)}")
    out = Path(root) / cfg.name
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("metrics.json", "metrics.partial.json", "report.html"):
        (out / stale).unlink(missing_ok=True)
    write_json(out / "config.json", {"demo": cfg.to_dict(),
                                     "command": "speakerloc demo" + (" --quick" if cfg.preset == "quick" else ""),
                                     "speakerloc": _version()})
    t0 = time.perf_counter()
    with Bars(progress) as bars:
        ctx = RunContext(bars=bars)
        for name in wanted:
            fn, needs = STAGES[name]
            missing = [n for n in needs if n in ctx.results and ctx.results[n].status != "ok"]
            s0 = time.perf_counter()
            if missing:
                r = StageResult(name, status="skipped", error=f"needs the {', '.join(missing)} stage, which did not finish")
            else:
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        r = fn(cfg, out, ctx)
                except KeyboardInterrupt:
                    ctx.results[name] = StageResult(name, status="failed", error="interrupted",
                                                    seconds=time.perf_counter() - s0)
                    write_json(out / "metrics.partial.json", _metrics_doc(cfg, ctx, out, final=False, t0=t0))
                    raise
                except Exception as exc:  # a crash is recorded, not hidden: the report says so
                    kind = "" if isinstance(exc, SpeakerlocError) else f"{type(exc).__name__}: "
                    r = StageResult(name, status="failed", error=f"{kind}{exc}")
                    r.metrics["traceback"] = traceback.format_exc(limit=6)
            r.seconds = time.perf_counter() - s0
            ctx.results[name] = r
            write_json(out / "metrics.partial.json", _metrics_doc(cfg, ctx, out, final=False, t0=t0))
            msg = f"{name:<10} {r.status:<7} {r.seconds:6.1f} s" + (f"  {r.error}" if r.error else "")
            bars.log(msg)
            if log is not None and not progress:
                log(msg)
        s0 = time.perf_counter()
        rep = stage_report(cfg, out, ctx)
        rep.seconds = time.perf_counter() - s0
    ctx.results["report"] = rep
    doc = _metrics_doc(cfg, ctx, out, final=True, t0=t0)
    doc["headlines"] = [_clean(asdict(h)) for h in headlines(cfg, ctx.results)]
    write_json(out / "metrics.json", doc)
    (out / "metrics.partial.json").unlink(missing_ok=True)
    return doc


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("speakerloc")
    except Exception:
        return "unknown"


# ---------------------------------------------------------------------------------------------
# the report in a real browser


def find_chromium() -> str | None:
    """Path of a Chromium binary (``chromium``, ``chromium-browser``, ``google-chrome``), or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        p = shutil.which(name)
        if p:
            return p
    return None


_PROBE = """<script>
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0, bad = [];
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; } else { bad.push(imgs[i].alt); }
  }
  var p = document.createElement('pre'); p.id = 'speakerloc-probe';
  p.textContent = 'IMAGES ' + imgs.length + ' DECODED ' + ok + ' BROKEN ' + JSON.stringify(bad);
  document.body.appendChild(p);
});
</script>"""


def screenshot_report(html_path, png_path, *, width: int = 1200, height: int = 3000,
                      chromium: str | None = None, timeout_s: float = 120.0) -> dict:
    """Open a report in headless Chromium: a screenshot, and which images the browser decoded.

    The screenshot is of the page itself. The image check loads a copy of the page with a small
    script that counts, after the load event, the ``<img>`` elements the browser has decoded
    (``complete`` with a natural width), read back with ``--dump-dom``.

    Returns
    -------
    dict
        ``images``, ``decoded``, ``broken`` (alt texts), ``screenshot`` (path), pixel statistics
        of the screenshot: ``std`` (grey levels), ``non_white_share``, ``colours`` (distinct colours
        in a 64-level quantisation), ``size`` (w, h).

    Raises
    ------
    SpeakerlocError
        No Chromium, or it failed.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise SpeakerlocError("no Chromium found (install it: apt-get install -y chromium)")
    if shutil.which(exe) is None:
        raise SpeakerlocError(f"chromium {exe!r} is not an executable (install it: apt-get install -y chromium)")
    html_path = Path(html_path).resolve()
    png_path = Path(png_path).resolve()
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--disable-dev-shm-usage", "--hide-scrollbars", "--allow-file-access-from-files"]
    with tempfile.TemporaryDirectory(prefix="speakerloc-chromium-") as tmp:
        def run(extra, what):
            try:
                return subprocess.run([exe, *flags, f"--user-data-dir={tmp}/profile-{what}", *extra],
                                      capture_output=True, text=True, timeout=timeout_s, check=False)
            except subprocess.TimeoutExpired as exc:
                raise SpeakerlocError(f"chromium took more than {timeout_s:g} s ({what})") from exc

        r = run([f"--screenshot={png_path}", f"--window-size={width},{height}", html_path.as_uri()], "shot")
        if not png_path.exists():
            raise SpeakerlocError(f"chromium wrote no screenshot (exit {r.returncode}): {r.stderr[-500:]}")
        probe = Path(tmp) / "probe.html"
        probe.write_text(html_path.read_text(encoding="utf-8").replace("</body>", _PROBE + "</body>"),
                         encoding="utf-8")
        r = run(["--virtual-time-budget=10000", "--dump-dom", probe.as_uri()], "dom")
    import re

    mm = re.search(r"IMAGES (\d+) DECODED (\d+) BROKEN (\[.*?\])", r.stdout)
    if mm is None:
        raise SpeakerlocError(f"the page's image probe did not run (exit {r.returncode}): {r.stderr[-500:]}")
    from PIL import Image

    img = np.asarray(Image.open(png_path).convert("RGB"), dtype=np.float64)
    grey = img.mean(axis=2)
    q = (img // 4).astype(np.int64)
    colours = int(np.unique(q[..., 0] * 4096 + q[..., 1] * 64 + q[..., 2]).size)
    return {"images": int(mm.group(1)), "decoded": int(mm.group(2)), "broken": json.loads(mm.group(3)),
            "screenshot": str(png_path), "std": float(grey.std()),
            "non_white_share": float(np.mean(grey < 250)), "colours": colours,
            "size": (int(img.shape[1]), int(img.shape[0]))}
