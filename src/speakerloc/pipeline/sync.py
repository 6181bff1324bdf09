"""Stage ``sync``: who is talking on the demo scene (paper Figs. 3-5) and the active-speaker accuracy."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import signal

from ..audio.envelope import hilbert_envelope
from ..config import CameraConfig
from ..errors import InputError, SpeakerlocError
from ..report.sync import plot_annotated_frame, plot_mouth_envelope, plot_r_windows
from ..sync import active_speaker, correlate_windows
from ..sync.decision import SpeakerHMM
from ..sync.evaluate import SR as EVAL_SR
from ..sync.evaluate import AVScene, decide, sync_evidence
from ..sync.model import default_model, mouth_matrix
from ..vision import cached_face_tracks, read_av
from .config import DemoConfig
from .context import RunContext, StageResult
from .fmt import pct
from .scene import scene_objects

__all__ = ["MouthTrack", "stage_sync"]


@dataclass(frozen=True)
class MouthTrack:
    """A face's mouth area over time, as the figures of :mod:`speakerloc.report.sync` draw it."""

    track_id: int
    t: np.ndarray
    mouth_area: np.ndarray


def _annotated_clip_frame(out: Path, talker, name: str) -> tuple[Path, dict]:
    """Fig. 3: a real frame of a talker's clip with its face box and 68 landmarks."""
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


def decision_windows(scene, faces, y, sr: int, truth, ends) -> dict:
    """The ``"cca"`` decision (:mod:`speakerloc.sync.decision`) over the scene's faces, read at the
    end of each window: right face named, wrong face named, right face ranked first by the
    posterior, over the single-talker windows (``truth``: (centre, talker or -1) per window).

    The faces' mouth features come from the scene's landmarks (the camera's), the audio is both
    ears averaged (the head turns during the scene, so no beam is steered), at 16 kHz.
    """
    fps = CameraConfig().fps
    t = np.arange(0.0, scene.duration_s - 1.0 / fps, 1.0 / fps)
    model = default_model()
    feats, area = [], []
    for i in faces:
        a, lm = scene.mouth_sample(i, t)
        feats.append(mouth_matrix(model, t, landmarks=lm, area=a))
        area.append(a)
    y16 = signal.resample_poly(np.asarray(y, float), EVAL_SR, int(sr), axis=-1) if int(sr) != EVAL_SR else y
    av = AVScene(t, feats, area, np.asarray(y16, float), EVAL_SR, (), (), tuple(str(i) for i in faces))
    tr = decide(sync_evidence(av, model), SpeakerHMM(), window_s=0.0)
    tt = np.asarray(tr.t)
    right = wrong = ranked = n = 0
    for (_, talker), e in zip(truth, ends, strict=True):
        if talker < 0 or not tt.size:
            continue
        i = int(np.argmin(np.abs(tt - e)))
        if abs(tt[i] - e) > 0.11:
            continue
        n += 1
        who = None if tr.who[i] is None else faces[tr.who[i]]
        best = None if tr.ranked[i] is None else faces[tr.ranked[i]]
        right += who == talker
        wrong += who is not None and who != talker
        ranked += best == talker
    return {"single_talker_windows": n, "named_right": round(right / n, 4) if n else None,
            "named_wrong": round(wrong / n, 4) if n else None, "ranked_right": round(ranked / n, 4) if n else None}


def stage_sync(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Who is talking on the demo scene: Figs. 3-5 and the active-speaker accuracy."""
    scene, y, sr, _, _ = scene_objects(cfg, out, ctx)
    faces = [i for i, p in enumerate(scene.people) if p.has_face and p.speaks]
    names = {i: scene.people[i].name for i in faces}
    fps = CameraConfig().fps  # the simulated camera's rate: the mouth tracks are sampled at it
    t = np.arange(0.0, scene.duration_s - 1.0 / fps, 1.0 / fps)
    upd = ctx.bars.task("sync: R_corr per face", len(faces) + 1)
    env, env_rate, offset = hilbert_envelope(y, sr)
    env_t = offset + np.arange(env.shape[1]) / env_rate
    per_face, tracks = {}, []
    for j, i in enumerate(faces):
        m = scene.mouth_area(i, t)
        tracks.append(MouthTrack(i, t, m))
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
    f5 = plot_r_windows(out / "fig5_correlation.png", per_face, names=names, talker_windows=truth,
                        title=f"R_corr per face, {cfg.corr_window_s:g} s windows every {cfg.corr_hop_s:g} s "
                              "(filled: calibrated p < 0.05)")
    upd(len(faces) + 1)
    figs = []
    m = {"faces": len(faces), "windows": len(ws), "single_talker_windows": n_single,
         "active_speaker_accuracy": round(hits / n_single, 4) if n_single else None,
         "significant_and_right": round(sig_hits / n_single, 4) if n_single else None,
         "chance": round(1.0 / len(faces), 4), "window_s": cfg.corr_window_s, "sync": cfg.sync}
    m["decision"] = decision_windows(scene, faces, y, sr, truth, [w.t1 for w in ws])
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
    d = m["decision"]
    text = (f"In {n_single} windows with one talker, the face whose mouth correlates best with the "
            f"envelope is the talker in {pct(m['active_speaker_accuracy'])} (chance "
            f"{pct(m['chance'])}); with the calibrated test at p < 0.05 required, "
            f"{pct(m['significant_and_right'])} are both significant and right. Both ears hear every "
            "talker, the room and the noise: the envelope is the mixture's. The loop's sequential "
            "decision (--sync cca: mouth features against band envelopes at each face's tracked lag) "
            f"names the talker at the window's end in {pct(d['named_right'])}, a wrong face in "
            f"{pct(d['named_wrong'])}, and ranks it first in {pct(d['ranked_right'])}.")
    return StageResult("sync", m, figs, text)
