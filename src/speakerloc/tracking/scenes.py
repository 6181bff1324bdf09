"""Synthetic-from-real tracking scenes, and the two trackers compared on them.

A scene is real speech from measured directions of an HRIR set (horizontal plane, full circle),
talkers taking turns with overlaps, some walking, heard by a head that turns: rendered block by
block (the impulse response of each block is that of the measured direction nearest the talker's
ego direction at the block's centre, overlap-added), plus a diffuse field of real noise.

:func:`track_scene` runs the tracker on such audio fed either by the mixture map's peaks
(:class:`~speakerloc.audio.multisource.MultiSourceMap`) or by the single maximum of the Bayesian map
(:class:`~speakerloc.audio.attention.BayesianAzimuthMap`), and :func:`score_tracking` gives OSPA
over time and identity switches per minute against the scene's truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from ..audio.attention import BayesianAzimuthMap
from ..audio.multisource import TRACKING_EXPLAIN_THRESHOLD, TRACKING_THRESHOLD, MultiSourceMap
from ..audio.render import diffuse_noise, mix_at_snr
from ..errors import InputError
from .metrics import identity_switches, ospa
from .tracker import TalkerTracker

__all__ = ["Talker", "Scene", "render_scene", "TrackingRun", "track_audio", "track_scene", "score_tracking"]


@dataclass(frozen=True)
class Talker:
    """One talker: a world-azimuth path and turns.

    Attributes
    ----------
    azimuth_deg : tuple of (t, azimuth)
        Breakpoints (s, deg world) of a piecewise-linear path (one point: standing still).
    turns : tuple of (start, end)
        When the talker speaks (s).
    """

    azimuth_deg: tuple
    turns: tuple

    def azimuth_at(self, t) -> np.ndarray:
        p = np.asarray(self.azimuth_deg, dtype=np.float64).reshape(-1, 2)
        return np.interp(t, p[:, 0], p[:, 1])

    def speaking(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        return np.any([(t >= a) & (t < b) for a, b in self.turns], axis=0) if self.turns else np.zeros(t.shape, bool)


@dataclass(frozen=True)
class Scene:
    """Talkers, a head pan path and a duration.

    Attributes
    ----------
    talkers : tuple of Talker
    pan_deg : tuple of (t, pan)
        Breakpoints of the head's pan (s, deg).
    seconds : float
    """

    talkers: tuple
    pan_deg: tuple = ((0.0, 0.0),)
    seconds: float = 10.0
    snr_db: float = 10.0
    extra: dict = field(default_factory=dict)

    def pan_at(self, t) -> np.ndarray:
        p = np.asarray(self.pan_deg, dtype=np.float64).reshape(-1, 2)
        return np.interp(t, p[:, 0], p[:, 1])

    def truth(self, t: float) -> list[tuple[int, float]]:
        """(talker index, world azimuth) of those speaking at ``t``."""
        return [(i, float(k.azimuth_at(t))) for i, k in enumerate(self.talkers) if k.speaking(t)]


def render_scene(scene: Scene, hrirs, speech, noise, *, rng=0, block: int = 1024) -> np.ndarray:
    """Render a scene through a measured head.

    Parameters
    ----------
    scene : Scene
    hrirs : HRIRSet
        Needs horizontal-plane directions all around (e.g. MIT KEMAR).
    speech : sequence of ndarray
        Mono real speech at ``hrirs.sr``, one per talker (looped as needed).
    noise : sequence of ndarray
        Mono real noise recordings for the diffuse field.
    block : int
        Samples per rendering block.

    Returns
    -------
    ndarray, shape (2, samples), channel 0 = left.
    """

    if len(speech) < len(scene.talkers):
        raise InputError(f"need one speech recording per talker ({len(scene.talkers)}), got {len(speech)}")
    sr = hrirs.sr
    n = int(round(scene.seconds * sr))
    el0 = hrirs.elevation_deg[np.argmin(np.abs(hrirs.elevation_deg))]
    ring = np.flatnonzero(np.abs(hrirs.elevation_deg - el0) < 1e-6)
    ring_az = hrirs.azimuth_deg[ring]
    taps = hrirs.ir.shape[-1]
    y = np.zeros((2, n + taps))
    t_samp = np.arange(n) / sr
    for i, talker in enumerate(scene.talkers):
        x = np.asarray(speech[i], dtype=np.float64)
        x = np.tile(x, int(np.ceil(n / x.size)))[:n] / (np.sqrt(np.mean(x**2)) + 1e-12)
        x = x * talker.speaking(t_samp)
        for b0 in range(0, n, block):
            seg = x[b0 : b0 + block]
            if not np.any(seg):
                continue
            tc = (b0 + seg.size / 2) / sr
            ego = (float(talker.azimuth_at(tc)) - float(scene.pan_at(tc)) + 180.0) % 360.0 - 180.0
            d = np.abs((ring_az - ego + 180.0) % 360.0 - 180.0)
            ir = hrirs.ir[ring[int(np.argmin(d))]]
            y[:, b0 : b0 + seg.size + taps - 1] += signal.fftconvolve(seg[None, :], ir, axes=-1)
    y = y[:, :n]
    return 0.1 * mix_at_snr(y, diffuse_noise(noise, hrirs, n, rng=np.random.default_rng(rng)), scene.snr_db)


@dataclass
class TrackingRun:
    """A tracker's run over a signal.

    Attributes
    ----------
    t : ndarray, shape (updates,)
        Tracker update times (s).
    pan_deg : ndarray, shape (updates,)
    map : ndarray, shape (updates, 360) or None
        The detector's world map at each update (the mixture map, or the Bayesian posterior).
    history : list of (t, pan, [Track])
        The confirmed tracks after each update.
    """

    t: np.ndarray
    pan_deg: np.ndarray
    map: np.ndarray | None
    history: list


def track_audio(y, sr: int, pan_at, *, head_model=None, method: str = "multi", n_bands: int = 32,
                step_s: float = 0.1, tracker: TalkerTracker | None = None, threshold: float | None = None,
                keep_map: bool = False, progress=None, readout: str = "explain",
                pick_fmin_hz: float | None = None) -> TrackingRun:
    """Run the tracker over a binaural signal heard by a (possibly turning) head.

    Parameters
    ----------
    y : ndarray, shape (2, samples)
    sr : int
    pan_at : callable
        ``pan_at(t) -> pan (deg)``: the head's own pan (what the robot knows of its body).
    method : {"multi", "single-max"}
        Detections from the mixture map's peaks, or the Bayesian map's single maximum.
    step_s : float
        The tracker is updated every ``step_s`` seconds with the detections of that instant.
    threshold : float, optional
        Detection threshold of the mixture map; default
        :data:`~speakerloc.audio.multisource.TRACKING_EXPLAIN_THRESHOLD` (``"explain"``) or
        :data:`~speakerloc.audio.multisource.TRACKING_THRESHOLD` (``"map"``, the false-alarm-calibrated one).
    keep_map : bool
        Keep the map at every update (for figures).
    progress : callable, optional
        ``progress(done, total)`` in frames.
    readout : {"explain", "map"}
        The mixture map's read-out (:class:`~speakerloc.audio.multisource.MultiSourceMap`): the
        window's sources explained away one at a time (the segment read-out's, on world azimuths),
        or its peaks by relative height.
    pick_fmin_hz : float or None
        The ``"explain"`` read-out chooses directions on the bands centred at or above this (Hz)
        only (:class:`~speakerloc.audio.multisource.MultiSourceMap`); ``None``: on all bands.
    """

    tr = tracker if tracker is not None else TalkerTracker()
    tr.reset()
    if method == "multi":
        if threshold is None:
            threshold = TRACKING_EXPLAIN_THRESHOLD if readout == "explain" else TRACKING_THRESHOLD
        ms = MultiSourceMap(sr, head_model=head_model, n_bands=n_bands, window_s=0.3, readout=readout,
                            threshold=threshold, pick_fmin_hz=pick_fmin_hz)
    elif method == "single-max":
        ms = BayesianAzimuthMap(sr, head_model=head_model, n_bands=n_bands)
    else:
        raise InputError(f"method must be 'multi' or 'single-max', got {method!r}")
    frame_n = ms.frame_length
    y = np.ascontiguousarray(np.asarray(y, dtype=np.float64))
    n_frames = y.shape[1] // frame_n
    next_t = step_s
    ts, pans, maps, hist = [], [], [], []
    for j in range(n_frames):
        tc = (j + 0.5) * frame_n / sr
        pan = float(pan_at(tc))
        due = tc + 1e-9 >= next_t
        if method == "multi":  # the detections are read at the tracker's updates only
            f = ms.update(y[:, j * frame_n : (j + 1) * frame_n], pan, t=tc, detect=due)
        else:
            f = ms.update(y[:, j * frame_n : (j + 1) * frame_n], pan, t=tc)
        if progress is not None and (j % 50 == 0 or j + 1 == n_frames):
            progress(j + 1, n_frames)
        if not due:
            continue
        next_t += step_s
        if method == "multi":
            dets = [p.azimuth_world for p in f.peaks] if f.active else []
        else:
            dets = [f.azimuth_world] if f.active else []
        tracks = tr.update(tc, dets, pan_deg=pan)
        ts.append(tc)
        pans.append(pan)
        hist.append((tc, pan, tracks))
        if keep_map:
            maps.append(f.map if method == "multi" else f.posterior)
    return TrackingRun(np.asarray(ts), np.asarray(pans), np.asarray(maps) if keep_map else None, hist)


def track_scene(y, sr: int, scene: Scene, *, head_model, method: str = "multi", n_bands: int = 32,
                step_s: float = 0.1, tracker: TalkerTracker | None = None, threshold: float | None = None,
                hold_s: float = 0.5, readout: str = "explain", pick_fmin_hz: float | None = None):
    """Run a tracker over a rendered :class:`Scene` (:func:`track_audio` with the scene's pan).

    Returns
    -------
    list of (t, [(track_id, azimuth_world)])
        The tracks updated within the last ``hold_s`` seconds (for scoring).
    """
    run = track_audio(y, sr, scene.pan_at, head_model=head_model, method=method, n_bands=n_bands,
                      step_s=step_s, tracker=tracker, threshold=threshold, readout=readout,
                      pick_fmin_hz=pick_fmin_hz)
    return [(tc, [(k.id, k.azimuth_world) for k in tracks if tc - k.t_last <= hold_s])
            for tc, _, tracks in run.history]


def score_tracking(frames, scene: Scene, *, c: float = 30.0) -> dict:
    """OSPA over time and identity switches of a :func:`track_scene` output against the truth.

    Returns
    -------
    dict
        ``ospa_mean_deg``, ``ospa_deg`` (per frame), ``t``, ``id_switches``, ``id_switches_per_min``,
        ``minutes``.
    """
    if not frames:
        raise InputError("no tracker frames to score")
    t = np.array([f[0] for f in frames])
    d = np.array([ospa([a for _, a in tracks], [a for _, a in scene.truth(tt)], c=c) for tt, tracks in frames])
    sw = identity_switches([(tracks, scene.truth(tt)) for tt, tracks in frames])
    minutes = float(t[-1] - t[0] + (t[1] - t[0] if t.size > 1 else 0.0)) / 60.0
    return {"ospa_mean_deg": round(float(d.mean()), 2), "ospa_deg": [round(float(v), 2) for v in d],
            "t": [round(float(v), 2) for v in t], "id_switches": int(sw),
            "id_switches_per_min": round(sw / max(minutes, 1e-9), 2), "minutes": round(minutes, 3)}
