"""Stage ``attention``: the Bayesian azimuth map over the demo scene (paper Fig. 1), the fuzzy
locations (Fig. 2) and the attended voice (``attended.wav``).

The map is the demo's one attention (:attr:`DemoConfig.attention`), at the rate the loop runs it
for the scene's audio (``attention.rate_for(48000)``: 16 kHz by default), as every other stage.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
from scipy import signal

from ..angles import wrap_deg
from ..audio.attention import BayesianAzimuthMap
from ..audio.io import save_audio
from ..enhance import EnhanceConfig
from ..enhance.scene_eval import enhance_scene, score_in_scene
from ..fuzzy import LOCATIONS, location
from ..perception import body_head_model
from ..report.attention import plot_fuzzy, plot_map
from .config import DemoConfig
from .context import RunContext, StageResult
from .fmt import pct
from .scene import scene_objects

__all__ = ["attention_audio", "attention_head", "attended_voice", "stage_attention"]


def attention_audio(cfg: DemoConfig, y: np.ndarray, sr: int) -> tuple[np.ndarray, int]:
    """The scene's ears at the rate the demo's attention runs at (``cfg.attention.rate_for(sr)``)."""
    rate = cfg.attention.rate_for(sr)
    return (signal.resample_poly(y, 1, sr // rate, axis=-1) if rate != sr else y), rate


def attention_head(cfg: DemoConfig, head_model):
    """The ears of the demo's attention: the rendering body's own (``head_model``: the iCub's
    free-field pair) for ``"body"``, else the named model (:func:`speakerloc.perception.body_head_model`)."""
    return body_head_model(cfg.attention, SimpleNamespace(head_model=lambda: head_model))


def attended_voice(out: Path, scene, y, sr: int, track, res, *, bars=None, method: str | None = None) -> dict:
    """``attended.wav``: the scene's ears enhanced towards the map's maximum (held between detections),
    scored per 1 s segment against the attended talker's own image (:mod:`speakerloc.enhance.scene_eval`)."""
    upd = bars.task("attention: the attended voice", 1) if bars is not None else None
    half = 0.5 * res.frame_length / res.sr
    az, last = np.zeros(res.t.size), 0.0
    for k in range(res.t.size):
        if res.active[k] and np.isfinite(res.azimuth_ego[k]):
            last = float(res.azimuth_ego[k])
        az[k] = last
    steer_t = np.maximum(res.t - half, 0.0)
    cfg = EnhanceConfig() if method is None else EnhanceConfig(method=method)  # None: the default filter
    method = cfg.method
    mono, sr_out, ears = enhance_scene(y, sr, steer_t, az, config=cfg)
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
            + f"; the filter was steered within 10° of a talking person in {pct(a['steered_within_10deg'])} "
            "of them. (benchmarks/enhance.py measures the filter itself on two-talker mixtures.)")


def stage_attention(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """The Bayesian azimuth map over the demo scene (Fig. 1) and the fuzzy locations (Fig. 2)."""
    scene, y, sr, track, head_model = scene_objects(cfg, out, ctx)
    ya, rate = attention_audio(cfg, y, sr)
    amap = BayesianAzimuthMap.from_config(cfg.attention, sr=rate, head_model=attention_head(cfg, head_model))
    n_frames = ya.shape[1] // amap.frame_length
    tc = (np.arange(n_frames) + 0.5) * amap.frame_length / rate
    pans = np.interp(tc, track[:, 0], track[:, 1])
    upd = ctx.bars.task("attention: Bayesian map", n_frames)
    res = amap.run(ya, pans, callback=lambda d, n: upd(d, n))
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
        "attention": cfg.attention.to_dict(), "attention_sr": rate,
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
    a = cfg.attention
    text = (f"The map runs at {rate / 1000:g} kHz with {a.n_bands} gammatone bands ({a.fmin_hz:g}-{a.fmax_hz:g} Hz), "
            f"frames of {a.frame_ms:g} ms and a window of {a.window_frames} frames: the attention every stage "
            f"of this run uses. Frames with exactly one talker and speech detected: {n1} of {res.t.size}. "
            f"The map maximum is within 10° of the talker's true direction in "
            f"{pct(m['within_10deg'])} of them (a random front direction would be in about 11 %); "
            f"the fuzzy location (5 labels) matches the talker's in {pct(m['fuzzy_accuracy'])} "
            f"(chance 20 %). Between turns the map keeps the last talker (its memory is a few frames). "
            + _attended_text(m["attended"]))
    return StageResult("attention", m, [
        ("Fig. 1: the Bayesian map p(θ) over time in the room's frame, its maximum (red), the head's "
         "pan (white) and the talkers' true directions (dashed)", f1),
        ("Fig. 2: the five fuzzy location memberships over the ego azimuth and one frame's estimate", f2),
    ], text)
