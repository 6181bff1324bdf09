"""The attended voice of a simulated scene, scored against each talker's own image at the ears.

Used by the demo (``speakerloc demo`` writes ``attended.wav``): the scene's binaural audio is
enhanced at 16 kHz towards a direction over time (the map's maximum, or a track), and, because
the simulator can render every person alone for the same head trajectory, each 1 s segment in
which someone speaks is scored against the image of the speaking person nearest to where the
filter was steered (the attended one) — SI-SDR of the output against that image at the output
ear, beside the better unprocessed ear against its own image of the same person.
"""

from __future__ import annotations

import numpy as np

from ..audio.headmodel import wrap_deg
from ..audio.streaming import StreamDecimator
from ..world.acoustics import SceneAudio, make_renderer
from .attended import OUT_SR
from .core import EnhanceConfig, enhance
from .metrics import si_sdr

SEGMENT_S = 1.0


def enhance_scene(y, sr: int, steer_t, steer_az, *, head="icub", config: EnhanceConfig | None = None):
    """Decimate the ears to 16 kHz (when ``sr`` is a multiple) and enhance towards ``steer_az`` (deg,
    head frame) over ``steer_t`` (s). Returns ``(mono, sr_out, ears_at_sr_out)``."""
    factor = sr // OUT_SR if sr % OUT_SR == 0 else 1
    dec = StreamDecimator(factor, taps_per_phase=24)
    x = dec(np.asarray(y, dtype=np.float64))
    sr_out = sr // factor
    return enhance(x, sr_out, azimuth_ego=steer_az, times=steer_t, head=head, config=config), sr_out, x


def score_in_scene(scene, out, ears, sr_out: int, head_track, steer_t, steer_az, *, sr_in: int) -> dict:
    """Score ``out`` (mono at ``sr_out``) segment by segment against the attended talker's image.

    Parameters
    ----------
    scene : speakerloc.world.scene.Scene
    out : ndarray, shape (n,)
    ears : ndarray, shape (2, n)
        The unprocessed ears at ``sr_out`` (the baseline).
    head_track : ndarray, shape (k, 2)
        ``(t, pan)`` of the head during the scene.
    steer_t, steer_az : ndarray
        The steering over time (s, deg head frame).
    sr_in : int
        The scene's rate (the images are rendered there, then decimated like the ears).
    """

    n = out.size
    factor = sr_in // sr_out
    track = np.asarray(head_track, dtype=np.float64)

    def pose(times):
        t = np.atleast_1d(times)
        return np.stack([np.interp(t, track[:, 0], track[:, 1]), np.zeros(t.size)], axis=1)

    sa = SceneAudio(scene, make_renderer(scene, "icub"))
    images = []
    for i, p in enumerate(scene.people):
        if not p.speaks:
            images.append(None)
            continue
        img = sa.render_source(i, 0, n * factor, pose)
        images.append(StreamDecimator(factor, taps_per_phase=24)(img)[:, :n])
    seg = int(SEGMENT_S * sr_out)
    rows = []
    for s in range(0, n - seg + 1, seg):
        tc = (s + seg / 2) / sr_out
        sp = np.asarray(scene.speaking(np.array([tc])), dtype=bool).reshape(-1)
        talking = [i for i in np.flatnonzero(sp) if images[i] is not None and np.any(images[i][:, s : s + seg])]
        if not talking:
            continue
        j = int(np.searchsorted(steer_t, tc, side="right")) - 1
        az = float(steer_az[max(j, 0)])
        pan = float(np.interp(tc, track[:, 0], track[:, 1]))
        ego = {i: float(wrap_deg(scene.people[i].azimuth_deg - pan)) for i in talking}
        who = min(talking, key=lambda i: abs(float(wrap_deg(ego[i] - az))))
        ref_ear = 0 if az >= 0 else 1
        img = images[who][:, s : s + seg]
        if not np.any(img[ref_ear]):
            continue
        base = max(si_sdr(img[e], ears[e, s : s + seg]) for e in (0, 1))
        rows.append({"t": round(tc, 2), "talkers": len(talking), "attended": scene.people[who].name,
                     "steer_error_deg": round(abs(float(wrap_deg(ego[who] - az))), 1),
                     "si_sdr_better_ear": round(base, 2),
                     "si_sdr_attended": round(si_sdr(img[ref_ear], out[s : s + seg]), 2)})
    if not rows:
        return {"segments": 0}
    gain = np.array([r["si_sdr_attended"] - r["si_sdr_better_ear"] for r in rows])
    over = np.array([r["talkers"] >= 2 for r in rows])
    on = np.array([r["steer_error_deg"] <= 10.0 for r in rows])
    return {
        "segments": len(rows), "overlap_segments": int(over.sum()),
        "steered_within_10deg": round(float(on.mean()), 4),
        "median_si_sdr_gain_db": round(float(np.median(gain)), 2),
        "median_si_sdr_gain_overlap_db": round(float(np.median(gain[over])), 2) if over.any() else None,
        "median_si_sdr_gain_single_db": round(float(np.median(gain[~over])), 2) if (~over).any() else None,
        "median_si_sdr_gain_on_target_db": round(float(np.median(gain[on])), 2) if on.any() else None,
        "reference": "each speaking segment's attended talker (speaking, nearest to the steering), "
                     "its reverberant image at the output ear; baseline the better unprocessed ear",
        "rows": rows,
    }
