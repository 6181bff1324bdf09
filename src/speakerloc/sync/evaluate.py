"""Who-is-talking scenes with the truth known by construction, and the scores of each teacher on them.

A scene puts 2 or 3 real clips side by side (:func:`composite`): every face keeps moving its
lips all the time, each in sync with its own recording (the faces that are not heard are real
talking faces, the hardest listener), and the soundtrack takes turns, with silent gaps where
nobody talks. This is :func:`speakerloc.vision.compose.side_by_side` done on the measured mouth
tracks instead of on pixels (the same face tracks the world uses), for any number of faces, and
heard either directly (mono) or through the robot's ears (:func:`binaural`: the world's room
acoustics, head model and diffuse noise at a given RT60 and SNR, each face at its own azimuth).

:func:`run_teacher` replays a scene step by step (0.2 s, as the RL loop) through

- ``"paper"``: the paper's R_corr, lag 0, independent windows (:func:`~speakerloc.sync.r_corr_env`),
  named = largest r with calibrated p < 0.05;
- ``"lagged"``: the same at each face's tracked lag (no holdout; Perception's default);
- ``"sync"``: the canonical-correlation synchrony (:mod:`~speakerloc.sync.model`) over 1 s windows
  (:data:`~speakerloc.sync.decision.EVIDENCE_WINDOW_S`) at each face's tracked lag
  (:func:`~speakerloc.sync.decision.sync_lag_tracker`: held out one window, each window's curve
  weighted by :func:`~speakerloc.sync.decision.talk_weights`, kept for the track), on the beam steered at the face
  when the audio is binaural, then the :class:`~speakerloc.sync.decision.SpeakerHMM`;

and :func:`score` reads the answers at the end of 2 s windows tiling each turn: right face
named, wrong face named, right face ranked first (by the window's synchrony, and by the
decision's posterior), "nobody" in the gaps, and the delay from a turn change to the first right
answer. :func:`mismatched_fpr` and :func:`unseen_voice_fpr` measure the calibration on
non-matching audio (per window, and of the decision).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..audio.envelope import hilbert_envelope
from ..config import SR as WORLD_SR
from ..data import av_clips, noise_files
from ..errors import InputError
from ..vision import cached_face_tracks, read_frames
from ..vision.flow import FLOW_FEATURES, mouth_flow_features
from ..world.acoustics import SceneAudio, make_renderer
from ..world.scene import Person, Room, Scene, Turn
from ..world.voices import load_noise, load_talker, speaker_track
from .decision import (
    EVIDENCE_WINDOW_S,
    LAG_WINDOW_S,
    SYNC_MAX_LAG_S,
    SpeakerHMM,
    sync_lag_tracker,
    update_lags,
    z_score,
)
from .features import MOUTH_FEATURES, band_envelopes, mouth_features, sample_at
from .model import SyncModel, fit_sync_model, sync_lag_curve, sync_window
from .paper import LagTracker, estimate_lag, lag_curve, r_corr_env

SR = 16_000
FPS = 25.0


@dataclass(frozen=True, eq=False)
class Clip:
    """One real talking-face clip: its voiced loop and the mouth of every frame.

    ``t`` (n,) frame times on the loop clock (s), ``feats`` (n, len(feature_names)) mouth
    features (:data:`~speakerloc.sync.features.MOUTH_FEATURES`, then the flow's when loaded with
    ``flow=True``), ``area`` (n,) mouth area, ``audio`` (samples,) mono at ``sr``; ``family`` is
    the data folder.
    """

    name: str
    family: str
    t: np.ndarray
    feats: np.ndarray
    area: np.ndarray
    audio: np.ndarray
    sr: int
    talker: object = None
    feature_names: tuple = MOUTH_FEATURES

    @property
    def duration(self) -> float:
        return self.audio.size / self.sr

    def index(self, loop_t) -> np.ndarray:
        """Nearest frame index of loop time(s) ``loop_t`` (s), the loop wrapping."""
        return self.talker.mouth_index(loop_t)


def load_clip(path, *, sr: int = SR, cache_dir=None, flow: bool = False) -> Clip:
    """A clip of ``shared/data/av`` via :func:`speakerloc.world.voices.load_talker` (cached tracks).

    With ``flow`` the mouth features also hold :func:`talker_flow` (the video is decoded again).
    """
    from pathlib import Path

    path = Path(path)
    tal = load_talker(path, sr=sr, cache_dir=cache_dir)
    if tal.landmarks is None:
        raise InputError(f"{path.name}: the face track has no landmarks")
    feats, names = mouth_features(tal.mouth_t, tal.landmarks), MOUTH_FEATURES
    if flow:
        feats, names = np.concatenate([feats, talker_flow(tal, cache_dir=cache_dir)], axis=1), \
            (*MOUTH_FEATURES, *FLOW_FEATURES)
    return Clip(path.stem, path.parent.name, np.asarray(tal.mouth_t), feats, np.asarray(tal.mouth_area),
                np.asarray(tal.audio), int(sr), tal, names)


def talker_flow(tal, *, cache_dir=None) -> np.ndarray:
    """:func:`~speakerloc.vision.flow.mouth_flow_features` of a talker's mouth frames.

    The flow is computed on the talker's video (``tal.source``) with the pixel landmarks of the
    face track its mouth samples come from (:func:`~speakerloc.world.voices.speaker_track`), then
    read at the mouth samples' frames (``tal.mouth_t + tal.loop_t0``).

    Returns
    -------
    ndarray, shape (len(tal.mouth_t), len(FLOW_FEATURES))
    """
    track, _ = speaker_track(cached_face_tracks(tal.source, cache_dir=cache_dir))
    times, frames = read_frames(tal.source)
    tt = np.asarray(track.t, float)
    if tt.size > times.size or not np.allclose(times[: tt.size], tt, atol=1e-6):
        raise InputError(f"{tal.name}: the cached face track's frame times do not match the video's")
    fl = mouth_flow_features(tt, frames[: tt.size], track.landmarks)
    u = np.asarray(tal.mouth_t, float) + tal.loop_t0
    i = np.clip(np.searchsorted(tt, u - 1e-6), 0, tt.size - 1)
    if not np.allclose(tt[i], u, atol=1e-6):
        raise InputError(f"{tal.name}: the talker's mouth samples are not frames of its face track")
    return fl[i]


def clip_lag(clip: Clip, *, max_lag_s: float = 0.3) -> float:
    """The clip's own audio-video lag (s), by the paper's lag search over the whole clip."""
    env, rate, off = hilbert_envelope(clip.audio[None], clip.sr)
    lag, _, _ = estimate_lag(clip.t, clip.area, env, rate, off, max_lag_s=max_lag_s, lag_step_s=0.02,
                             window_s=4.0, hop_s=1.0)
    return float(lag)


def fit_on(clips, *, fitted_on=()) -> SyncModel:
    """Fit a :class:`~speakerloc.sync.model.SyncModel` on clips' own audio, each at its own lag.

    The lag of each clip is first found with the paper's measure, then refined with the model
    fitted at those lags (one round); no label other than "this audio goes with this face".
    The model weighs the clips' ``feature_names`` (all clips must have the same).
    """
    names = {c.feature_names for c in clips}
    if len(names) != 1:
        raise InputError(f"the clips have different mouth features: {sorted(names)}")
    extra = next(iter(names))[len(MOUTH_FEATURES):]

    def pairs(lags):
        out = []
        for c, lg in zip(clips, lags, strict=True):
            env, rate, t0 = band_envelopes(c.audio[None], c.sr)
            out.append((c.t, c.feats, sample_at(c.t + lg, env, rate, t0)))
        return out

    lags = [clip_lag(c) for c in clips]
    model = fit_sync_model(pairs(lags), fitted_on=fitted_on, extra_features=extra)
    grid = np.arange(-15, 16) * 0.02
    new = []
    for c, lg in zip(clips, lags, strict=True):
        env, rate, t0 = band_envelopes(c.audio[None], c.sr)
        r, _ = sync_lag_curve(model, c.t, c.feats, env, rate, t0, grid)
        new.append(float(grid[int(np.nanargmax(r))]) if np.any(np.isfinite(r)) else lg)
    return fit_sync_model(pairs(new), fitted_on=fitted_on, extra_features=extra)


#: The clip families the shipped model (``models/sync/cca.json``) is fitted on.
SHIPPED_FAMILIES = ("grid",)


def fit_families(families=SHIPPED_FAMILIES, *, flow: bool = False, cache_dir=None) -> SyncModel:
    """The shipped sync model's recipe: :func:`fit_on` every clip of ``families`` (folders of
    ``shared/data/av``), each at its own lag; ``speakerloc make-models sync``.

    Raises
    ------
    InputError
        No family named, or one that ``shared/data/av`` does not hold (the message lists those it does).
    """
    fams = tuple(str(f) for f in families)
    paths = av_clips()
    have = sorted({p.parent.name for p in paths})
    if not fams or any(f not in have for f in fams):
        raise InputError(f"clip families must be some of {have}, got {list(fams)}")
    clips = [load_clip(p, flow=flow, cache_dir=cache_dir) for p in paths if p.parent.name in fams]
    return fit_on(clips, fitted_on=fams)


@dataclass(frozen=True, eq=False)
class AVScene:
    """A composed scene: ``times`` (n,) frame times, ``feats[k]`` (n, model.n_mouth) / ``area[k]`` (n,) of each
    face, ``audio`` (channels, samples) from t = 0 at ``sr``, ``turns`` ((t0, t1, face or -1)),
    ``azimuths`` (deg, + left) of the faces, ``names``."""

    times: np.ndarray
    feats: list
    area: list
    audio: np.ndarray
    sr: int
    turns: tuple
    azimuths: tuple
    names: tuple
    binaural: bool = False
    meta: dict = field(default_factory=dict)

    def truth(self, t: float) -> int:
        for a, b, k in self.turns:
            if a <= t < b:
                return int(k)
        return -1


def make_turns(n_faces: int, *, n_turns: int, turn_s: tuple[float, float], gap_s: float, rng) -> list:
    """Random turns: each turn a random face other than the last, lengths uniform in ``turn_s``;
    one silent gap of ``gap_s`` (face -1) after the middle turn."""
    out, t, last = [], 0.0, -1
    for i in range(n_turns):
        k = int(rng.choice([j for j in range(n_faces) if j != last]))
        d = float(rng.uniform(*turn_s))
        out.append((t, t + d, k))
        t += d
        last = k
        if gap_s > 0 and i == n_turns // 2 - 1:
            out.append((t, t + gap_s, -1))
            t += gap_s
    return out


def composite(clips, turns, *, sr: int = SR, fps: float = FPS, rng=None, azimuths=None) -> AVScene:
    """Faces side by side, all moving, the soundtrack taking ``turns`` (mono).

    Each face plays its clip in a loop from a random phase (so that short clips do not open and
    close their mouths in lockstep); during face k's turn the audio is clip k's own audio at the
    same loop instant, so that face is in sync with what is heard and the others are not.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    duration = max(b for _, b, _ in turns)
    times = np.arange(int(math.floor(duration * fps))) / fps
    phases = [float(rng.uniform(0, c.duration)) for c in clips]
    feats, area = [], []
    for c, ph in zip(clips, phases, strict=True):
        j = c.index(times + ph)
        feats.append(c.feats[j])
        area.append(c.area[j])
    n = int(round(duration * sr))
    audio = np.zeros(n)
    ramp = max(1, int(0.01 * sr))
    for a, b, k in turns:
        if k < 0:
            continue
        i0, i1 = int(round(a * sr)), int(round(b * sr))
        idx = (np.arange(i0, i1) + int(round(phases[k] * sr))) % clips[k].audio.size
        seg = clips[k].audio[idx].copy()
        w = np.minimum(1.0, np.minimum(np.arange(seg.size) + 0.5, seg.size - np.arange(seg.size) - 0.5) / ramp)
        audio[i0:i1] += seg * w
    az = tuple(azimuths) if azimuths is not None else tuple(np.linspace(20, -20, len(clips)) if len(clips) > 1
                                                            else (0.0,))
    return AVScene(times, feats, area, audio[None], int(sr), tuple(turns), az, tuple(c.name for c in clips),
                   meta={"phases": phases, "clips": clips})


def binaural(scene: AVScene, *, rt60_s: float, snr_db: float | None, distance_m: float = 1.5, seed: int = 0,
             head="icub") -> AVScene:
    """The same scene heard through the robot's ears (the world's renderer, head still at pan 0).

    Each face becomes a :class:`~speakerloc.world.scene.Person` at its azimuth talking in its
    turns (its loop started where the composite's is, so lips and voice stay in sync), in a
    6 x 5 x 3 m room of ``rt60_s``, with the real diffuse noise at ``snr_db``; the ears' signals
    are decimated to the scene's rate.
    """
    from scipy import signal

    clips, phases = scene.meta["clips"], scene.meta["phases"]
    people = []
    for k, c in enumerate(clips):
        tal = c.talker
        if tal.sr != WORLD_SR:
            tal = load_talker(tal.source, sr=WORLD_SR)
        people.append(Person(f"{c.name}#{k}", float(scene.azimuths[k]), 0.0, distance_m, tal, True, "turns"))
    turns = tuple(Turn(int(k), float(a), float(b), float(phases[k] + a)) for a, b, k in scene.turns if k >= 0)
    duration = float(scene.audio.shape[1] / scene.sr)
    rng = np.random.default_rng(seed)
    noise, offs = (), ()
    if snr_db is not None:
        noise = tuple(load_noise(p) for p in noise_files())
        offs = tuple((int(r), int(rng.integers(0, noise[int(r)].size))) for r in rng.integers(0, len(noise), size=8))
    # the world's image-source model caps the reflection order: a long RT60 needs a larger room
    size, head_pos = ((6.0, 5.0, 3.0), (2.4, 2.5, 1.2)) if rt60_s <= 0.4 else ((10.0, 8.0, 4.0), (4.0, 4.0, 1.2))
    sc = Scene(Room(size, float(rt60_s)), head_pos, tuple(people), turns, duration, int(seed),
               snr_db=snr_db, noise=noise, noise_offsets=offs)
    sa = SceneAudio(sc, make_renderer(sc, head))
    y = sa.render(0, int(round(duration * sc.sr)), lambda t: np.zeros((np.size(t), 2)))
    y = signal.resample_poly(y, scene.sr, sc.sr, axis=-1)
    return AVScene(scene.times, scene.feats, scene.area, y, scene.sr, scene.turns, scene.azimuths, scene.names,
                   binaural=True, meta={**scene.meta, "rt60_s": rt60_s, "snr_db": snr_db,
                                        "head_model": sa.renderer.head_model()})


@dataclass
class Trace:
    """Per step of a replay: ``t`` (s), ``who`` (face named or None), ``best`` (the face ranked first
    by this window's synchrony), ``conf`` (the decision's confidence), ``ranked`` (the face the
    decision ranks first, its posterior's maximum over the faces; the window's ``best`` for the
    paper's teachers)."""

    t: list = field(default_factory=list)
    who: list = field(default_factory=list)
    best: list = field(default_factory=list)
    conf: list = field(default_factory=list)
    ranked: list = field(default_factory=list)


def run_teacher(scene: AVScene, method: str, *, model: SyncModel | None = None, window_s: float = 2.0,
                hop_s: float = 0.2, alpha: float = 0.05, beam: bool = True, hmm: SpeakerHMM | None = None,
                track_lag: bool = True, mu: float | None = None, evidence_s: float = EVIDENCE_WINDOW_S,
                lag_holdout_s: float = EVIDENCE_WINDOW_S) -> Trace:
    """Replay ``scene`` in steps of ``hop_s`` and record each step's answer (module docstring).

    ``window_s`` is the paper's window; the ``"sync"`` teacher's evidence is computed over
    ``evidence_s`` (s) and integrated by the decision (its answers are still read at the ends of
    the 2 s scoring windows). ``lag_holdout_s`` is the lag trackers' holdout for ``"sync"``.
    """
    if method not in ("paper", "lagged", "sync"):
        raise InputError(f"method must be 'paper', 'lagged' or 'sync', got {method!r}")
    tr = Trace()
    K = len(scene.feats)
    t_end = scene.audio.shape[1] / scene.sr
    steps = np.arange(hop_s, t_end + 1e-9, hop_s)
    if method in ("paper", "lagged"):
        env, rate, off = hilbert_envelope(scene.audio, scene.sr)
        # "lagged": Perception's default, each face's lag followed without a holdout
        trackers = [LagTracker() for _ in range(K)]
        for te in steps:
            sel = (scene.times >= te - window_s - 1e-9) & (scene.times < te - 1e-9)
            lags = [0.0] * K
            if method == "lagged" and sel.sum() >= 10:
                lags = [trackers[k].update(te, *lag_curve(scene.times[sel], scene.area[k][sel], env, rate, off,
                                                          trackers[k].lags)) for k in range(K)]
            if te < window_s - 1e-9:
                continue
            rs = [r_corr_env(scene.times[sel], scene.area[k][sel], env, rate, off, lag_s=lags[k]) for k in range(K)]
            best = max(range(K), key=lambda k: rs[k].r if rs[k].defined else -np.inf)
            named = best if rs[best].defined and rs[best].r > 0 and rs[best].p_calibrated < alpha else None
            tr.t.append(float(te))
            tr.who.append(named)
            tr.best.append(best if rs[best].defined else None)
            tr.conf.append(1.0 - rs[best].p_calibrated)
            tr.ranked.append(tr.best[-1])
        return tr
    if model is None:
        raise InputError("method 'sync' needs a SyncModel")
    steps_z = sync_evidence(scene, model, window_s=evidence_s, hop_s=hop_s, beam=beam, track_lag=track_lag,
                            lag_holdout_s=lag_holdout_s)
    hmm = hmm if hmm is not None else SpeakerHMM(hop_s=hop_s, window_s=evidence_s, **({"mu": mu} if mu else {}))
    return decide(steps_z, hmm, window_s=window_s)


def sync_evidence(scene: AVScene, model: SyncModel, *, window_s: float = EVIDENCE_WINDOW_S, hop_s: float = 0.2,
                  beam: bool = True, track_lag: bool = True, lag_holdout_s: float = EVIDENCE_WINDOW_S,
                  lag_window_s: float = LAG_WINDOW_S, max_lag_s: float = SYNC_MAX_LAG_S) -> list:
    """``[(t, {face: z or None}), ...]``: each step's synchrony z of every face (tracked lag, beam).

    Each face's lag tracker takes a window's curve only once the window has passed
    (``lag_holdout_s`` = the window), so the z read at the tracked lag keeps the null of a single
    lag. Taking every curve at once (0) ranks the right face first a little more often on the
    held-out composites (0.84 vs 0.79 of the 1 s windows), but with it a decision (mu 1, gain 4,
    turns of 2 s) named a face while an unseen voice talked in 6 % of the reads on GRID and 6-8 %
    on the other families, against 3 % held out (:func:`unseen_voice_fpr`). Each lag curve is
    computed over the last ``lag_window_s`` seconds, lags within ``±max_lag_s``
    (:data:`~speakerloc.sync.decision.LAG_WINDOW_S`, :data:`~speakerloc.sync.decision.SYNC_MAX_LAG_S`;
    Perception's ``"cca"`` mode does the same).
    """
    K = len(scene.feats)
    t_end = scene.audio.shape[1] / scene.sr
    envs = []
    for k in range(K):
        itd = None
        if beam and scene.binaural:
            itd = float(scene.meta["head_model"].itd(scene.azimuths[k]))
        envs.append(band_envelopes(scene.audio, scene.sr, itd_s=itd))
    trackers = [sync_lag_tracker(holdout_s=lag_holdout_s, max_lag_s=max_lag_s) for _ in range(K)]
    out = []
    for te in np.arange(hop_s, t_end + 1e-9, hop_s):
        sel = (scene.times >= te - window_s - 1e-9) & (scene.times < te - 1e-9)
        lsel = (scene.times >= te - max(window_s, lag_window_s) - 1e-9) & (scene.times < te - 1e-9)
        if sel.sum() < 10:
            continue
        z = {}
        lags = [0.0] * K
        if track_lag:
            curves = [sync_lag_curve(model, scene.times[lsel], scene.feats[k][lsel], *envs[k], trackers[k].lags)
                      for k in range(K)]
            # each face's curve weighted by how likely it is the talker of this window
            lags = update_lags(trackers, te, curves)
        for k in range(K):
            e, rate, e0 = envs[k]
            res = sync_window(model, scene.times[sel], scene.feats[k][sel], e, rate, e0, lag_s=lags[k])
            z[k] = z_score(res.r, res.n_eff) if res.defined else None
        out.append((float(te), z))
    return out


def decide(steps_z: list, hmm: SpeakerHMM, *, window_s: float = 2.0) -> Trace:
    """Run the decision over :func:`sync_evidence`'s steps (from a reset)."""
    hmm.reset()
    tr = Trace()
    for te, z in steps_z:
        d = hmm.update(z)
        if te < window_s - 1e-9:
            continue
        tr.t.append(float(te))
        tr.who.append(d.who)
        # ranked first: the face whose mouth goes best with the sound in this window (the
        # posterior's maximum follows a turn change only as fast as evidence accumulates)
        zz = {k: v for k, v in z.items() if v is not None}
        tr.best.append(max(zz, key=zz.get) if zz else None)
        tr.conf.append(d.confidence)
        tr.ranked.append(d.best)
    return tr


def score(scene: AVScene, trace: Trace, *, eval_s: float = 2.0) -> dict:
    """Rates over the 2 s windows tiling each turn (answer at each window's end) and turn delays.

    Returns
    -------
    dict
        ``named_right``, ``named_wrong``, ``undecided``, ``ranked_right`` (the window's synchrony),
        ``ranked_decision`` (the decision's posterior) (fractions of the talk windows),
        ``nobody_right`` (fraction of gap windows answered "nobody"), ``delays`` (s, from each
        turn change to the first step naming the right face; the turn's length when it never
        did), ``n_talk``, ``n_gap``.
    """
    t = np.asarray(trace.t)
    out = {"right": 0, "wrong": 0, "undecided": 0, "ranked": 0, "ranked_d": 0, "n_talk": 0, "gap_right": 0,
           "n_gap": 0, "delays": []}
    for a, b, k in scene.turns:
        n_win = int(math.floor((b - a) / eval_s + 1e-9))
        for w in range(n_win):
            e = a + (w + 1) * eval_s
            i = int(np.argmin(np.abs(t - e))) if t.size else -1
            if i < 0 or abs(t[i] - e) > 0.11:
                continue
            who, best = trace.who[i], trace.best[i]
            if k < 0:
                out["n_gap"] += 1
                out["gap_right"] += who is None
                continue
            out["n_talk"] += 1
            out["right"] += who == k
            out["wrong"] += who is not None and who != k
            out["undecided"] += who is None
            out["ranked"] += best == k
            out["ranked_d"] += (trace.ranked[i] if trace.ranked else best) == k
        if k >= 0 and a > 0:
            sel = np.flatnonzero((t >= a) & (t < b))
            hit = [t[i] - a for i in sel if trace.who[i] == k]
            out["delays"].append(float(hit[0]) if hit else float(b - a))
    nt = max(out["n_talk"], 1)
    return {"named_right": out["right"] / nt, "named_wrong": out["wrong"] / nt, "undecided": out["undecided"] / nt,
            "ranked_right": out["ranked"] / nt, "ranked_decision": out["ranked_d"] / nt,
            "nobody_right": out["gap_right"] / max(out["n_gap"], 1),
            "delays": out["delays"], "n_talk": out["n_talk"], "n_gap": out["n_gap"]}


def pool(scores: list[dict]) -> dict:
    """Window-weighted totals of several :func:`score` results (median delay over all turns)."""
    nt = sum(s["n_talk"] for s in scores)
    ng = sum(s["n_gap"] for s in scores)
    out = {k: sum(s[k] * s["n_talk"] for s in scores) / max(nt, 1)
           for k in ("named_right", "named_wrong", "undecided", "ranked_right", "ranked_decision")}
    out["nobody_right"] = sum(s["nobody_right"] * s["n_gap"] for s in scores) / max(ng, 1)
    d = [x for s in scores for x in s["delays"]]
    out["median_delay_s"] = float(np.median(d)) if d else float("nan")
    out["n_talk"], out["n_gap"], out["n_turns"] = nt, ng, len(d)
    return out


def mismatched_fpr(clips, model: SyncModel, *, window_s: float = 2.0, hop_s: float = 1.0, alpha: float = 0.05,
                   track_lag: bool = True, max_lag_s: float = SYNC_MAX_LAG_S,
                   lag_window_s: float | None = None, lag_holdout_s: float | None = None) -> dict:
    """Fraction of windows where a face is declared in sync (p < alpha, r > 0) with another clip's audio.

    Every ordered pair (face of clip i, audio of clip j != i), both looped to a common 10 s, at
    the lag each face's tracker settles on over the pair (the honest case: the tracker searches
    ``±max_lag_s`` on the wrong audio as well, its curves over ``lag_window_s``, default the
    window, held out ``lag_holdout_s``, default one window). Returns ``{"sync": fpr, "paper": fpr, "n": windows}``.
    """
    lw = window_s if lag_window_s is None else max(window_s, float(lag_window_s))
    dur = 10.0
    times = np.arange(int(dur * FPS)) / FPS
    hits = {"sync": 0, "paper": 0}
    n = 0
    for i, ci in enumerate(clips):
        fi = ci.feats[ci.index(times)]
        ai = ci.area[ci.index(times)]
        for j, cj in enumerate(clips):
            if i == j:
                continue
            y = cj.audio[np.arange(int(dur * cj.sr)) % cj.audio.size][None]
            e, rate, e0 = band_envelopes(y, cj.sr)
            env, er, eo = hilbert_envelope(y, cj.sr)
            tracker = sync_lag_tracker(holdout_s=window_s if lag_holdout_s is None else float(lag_holdout_s),
                                       max_lag_s=max_lag_s)
            for te in np.arange(window_s, dur + 1e-9, hop_s):
                sel = (times >= te - window_s - 1e-9) & (times < te - 1e-9)
                lsel = (times >= te - lw - 1e-9) & (times < te - 1e-9)
                lag = 0.0
                if track_lag:
                    c = sync_lag_curve(model, times[lsel], fi[lsel], e, rate, e0, tracker.lags)
                    lag = update_lags([tracker], te, [c])[0]
                res = sync_window(model, times[sel], fi[sel], e, rate, e0, lag_s=lag)
                pr = r_corr_env(times[sel], ai[sel], env, er, eo)
                n += 1
                hits["sync"] += res.significant(alpha)
                hits["paper"] += pr.significant(alpha)
    return {"sync": hits["sync"] / max(n, 1), "paper": hits["paper"] / max(n, 1), "n": n}


def unseen_voice_scenes(clips, model: SyncModel, *, n_faces: int = 2, n_scenes: int = 6, seed: int = 0,
                        hop_s: float = 0.2, lag_holdout_s: float = EVIDENCE_WINDOW_S) -> list:
    """The evidence of :func:`unseen_voice_fpr`'s scenes (``[sync_evidence steps, ...]``), to score
    several decisions on the same scenes (:func:`named_rate`)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_scenes):
        idx = rng.choice(len(clips), n_faces + 1, replace=False)
        cs = [clips[i] for i in idx]
        turns = [(a, b, -1 if k < 0 else n_faces) for a, b, k in
                 make_turns(2, n_turns=4, turn_s=(4, 8), gap_s=3.0, rng=rng)]
        sc = composite(cs, turns, rng=rng)
        seen = AVScene(sc.times, sc.feats[:n_faces], sc.area[:n_faces], sc.audio, sc.sr, tuple(turns),
                       sc.azimuths[:n_faces], sc.names[:n_faces], meta=sc.meta)
        out.append(sync_evidence(seen, model, hop_s=hop_s, lag_holdout_s=lag_holdout_s))
    return out


def named_rate(evidence: list, hmm: SpeakerHMM, *, read_s: float = 1.0) -> dict:
    """How often ``hmm`` names a face on :func:`unseen_voice_scenes`' evidence, read every ``read_s``
    seconds from 2 s on: ``{"named": fraction, "n": reads}``."""
    named = n = 0
    for ev in evidence:
        tr = decide(ev, hmm)
        t = np.asarray(tr.t)
        for te in np.arange(2.0, t[-1] + 1e-9, read_s):
            i = int(np.argmin(np.abs(t - te)))
            n += 1
            named += tr.who[i] is not None
    return {"named": named / max(n, 1), "n": n}


def unseen_voice_fpr(clips, model: SyncModel, *, n_faces: int = 2, n_scenes: int = 6, seed: int = 0,
                     hop_s: float = 0.2, read_s: float = 1.0, hmm_kw=None,
                     lag_holdout_s: float = EVIDENCE_WINDOW_S) -> dict:
    """How often the decision names a face while the voice heard belongs to none of them.

    Each scene shows ``n_faces`` clips side by side (all moving) and plays the audio of another
    clip (turns of that unseen talker with one silence, as :func:`composite`); the answer is read
    every ``read_s`` seconds from 2 s on. Returns ``{"named": fraction of reads naming a face,
    "n": reads}``: the false-fire rate of the sequential decision on non-matching audio.
    """
    ev = unseen_voice_scenes(clips, model, n_faces=n_faces, n_scenes=n_scenes, seed=seed, hop_s=hop_s,
                             lag_holdout_s=lag_holdout_s)
    return named_rate(ev, SpeakerHMM(hop_s=hop_s, **(hmm_kw or {})), read_s=read_s)
