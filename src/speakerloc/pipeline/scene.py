"""Stage ``scene``: the demo scene from the seed, rendered as the robot's ears hear it while the head turns."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..audio.headmodel import FreeFieldHead
from ..audio.io import load_audio, save_audio
from ..report.scene import plot_scene
from ..robot.sim import SimRobot
from ..world.head import HeadKinematics
from ..world.random_scene import make_scene
from .config import DemoConfig
from .context import Bars, RunContext, StageResult

__all__ = ["build_scene", "head_commands", "render", "scene_objects", "stage_scene"]


def build_scene(cfg: DemoConfig):
    """The demo scene of ``cfg`` (deterministic in ``cfg.seed``)."""
    return make_scene(cfg.n_people, duration_s=cfg.scene_s, seed=cfg.seed, rt60_s=cfg.rt60_s,
                      snr_db=cfg.snr_db, span_deg=50.0, min_separation_deg=25.0, turn_s=(1.5, 3.5))


def head_commands(cfg: DemoConfig) -> list[tuple[float, float]]:
    """The head's pan commands ``(t, pan)`` of the demo scene: still, then left, then right."""
    d = cfg.scene_s
    # on the 0.25 s read grid of the renderer, so that a stage re-deriving the track finds the same one
    return [(round(d / 3 * 4) / 4, cfg.head_turn_deg), (round(2 * d / 3 * 4) / 4, -cfg.head_turn_deg)]


def render(cfg: DemoConfig, scene, bars: Bars):
    """Render the scene with the head turning; returns audio (2, n), sr, head track (t, pan), head model."""
    cmds = head_commands(cfg)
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


def scene_objects(cfg: DemoConfig, out: Path, ctx: RunContext):
    """Scene, audio, head track, head model: from the context, else rebuilt (and the audio read)."""
    o = ctx.objects
    if "scene" not in o:
        o["scene"] = build_scene(cfg)
    if "audio" not in o:
        wav = out / "binaural.wav"
        if wav.exists():
            y, sr = load_audio(wav, sr=None, channels=2)
            o.update(audio=y, sr=sr, head_model=FreeFieldHead())
            t = np.arange(0.0, cfg.scene_s, 0.02)
            kin = HeadKinematics(t0=0.0)
            for tc, p in head_commands(cfg):
                kin.command(p, 0.0, tc)
            o["head_track"] = np.stack([t, kin.pose_at(t)[:, 0]], axis=1)
        else:
            y, sr, track, hm = render(cfg, o["scene"], ctx.bars)
            o.update(audio=y, sr=sr, head_track=track, head_model=hm)
    return o["scene"], o["audio"], o["sr"], o["head_track"], o["head_model"]


def stage_scene(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Build the demo scene and render what the robot hears (``binaural.wav``, ``scene.png``)."""
    scene = build_scene(cfg)
    y, sr, track, head_model = render(cfg, scene, ctx.bars)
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
