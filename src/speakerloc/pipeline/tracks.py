"""Stage ``tracks``: several talkers at once, as tracks over the mixture map (Fig. 6).

The mixture map and the single-maximum map both run at the rate and with the bands of the demo's
attention (:attr:`DemoConfig.attention`); the mixture map keeps its own frame and window (its
peaks need them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..report.tracks import plot_tracks
from ..tracking import identity_switches, ospa
from ..tracking.scenes import track_audio
from .attention import attention_audio, attention_head
from .config import DemoConfig
from .context import RunContext, StageResult
from .scene import scene_objects

__all__ = ["stage_tracks"]


def stage_tracks(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Talker tracks over the demo scene (mixture-map peaks -> Kalman/GNN tracker), beside the
    same tracker fed with the Bayesian map's single maximum; the figure of the tracks over the map."""
    scene, y, sr, track, head_model = scene_objects(cfg, out, ctx)
    y16, tsr = attention_audio(cfg, y, sr)
    head = attention_head(cfg, head_model)
    n_bands = cfg.attention.n_bands
    pan_at = lambda t: float(np.interp(t, track[:, 0], track[:, 1]))  # noqa: E731
    upd = ctx.bars.task("tracks: mixture map + tracker, then the single-maximum tracker", 2.0)
    run = track_audio(y16, tsr, pan_at, head_model=head, n_bands=n_bands, keep_map=True,
                      progress=lambda d, n: upd(d / n))
    single = track_audio(y16, tsr, pan_at, head_model=head, n_bands=n_bands, method="single-max",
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
