"""Perception: one robot :class:`~speakerloc.robot.base.Observation` in, the paper's state and signals out.

This is the one place the senses are fused. A :class:`Perception` is fed one Observation per
step and keeps, between steps,

- the streaming audio attention (gammatone -> ITD beams -> Bayesian azimuth map in the world
  frame, updated with the head pan; :mod:`speakerloc.audio.attention`), whose map peak gives
  the loudest source's azimuth and its fuzzy location L (:mod:`speakerloc.fuzzy`);
- a ring buffer of the last ``window_s`` seconds of binaural audio, from which the speech
  envelope is taken once per step (:func:`speakerloc.audio.envelope.hilbert_envelope`);
- a ring buffer of each face track's mouth-area samples with their timestamps, correlated with
  that envelope over the same window (:func:`speakerloc.sync.r_corr_env`): the per-face R_corr.

It returns a frozen :class:`Percept`: the map, the loudest source's world and ego azimuth, the
location one-hot, the face grid M of the last camera frame (:func:`speakerloc.vision.grid.face_grid`),
the head pose, the per-face R_corr, the face nearest the image centre and whether it is centred
(its box centre in the grid's centre cells, :func:`speakerloc.vision.grid.centre_cells`), and
the speech activity / onset flags.

Perception reads only the Observation: never a simulator's ground truth.

References
----------
Gonzalez-Billandon et al. (2020), Sec. III (state S = (V, M, Θ), R_corr = Pearson r of mouth
area and speech envelope, min-p channel).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from . import fuzzy
from .audio.envelope import CUTOFF_HZ, ENV_RATE, hilbert_envelope
from .audio.headmodel import MeasuredHead, make_head_model
from .audio.streaming import ChunkedAttention, StreamDecimator
from .config import ATTENTION, AttentionConfig, CameraConfig
from .errors import InputError
from .fuzzy import LOCATIONS
from .robot.base import Observation
from .sync import TRACK_MAX_LAG_S, LagTracker, lag_curve, r_corr_env
from .sync.decision import (
    EVIDENCE_WINDOW_S,
    LAG_WINDOW_S,
    SYNC_MAX_LAG_S,
    SpeakerHMM,
    sync_lag_tracker,
    update_lags,
    z_score,
)
from .sync.features import band_envelopes_multi
from .sync.model import default_model, mouth_matrix, sync_lag_curve, sync_window
from .vision.grid import GRID, centre_cells, face_grid

#: Who-is-talking measures of :class:`Perception` (``sync=``); the first is the default.
SYNC_METHODS = ("cca", "lagged", "paper")

#: Speech counts as active for this long (s) after the attention's last active frame.
ACTIVITY_HOLD_S = 0.5
#: A back-hemifield map peak is replaced by its front mirror when the map's value there is at
#: least this fraction of the peak's (front and back not yet told apart by a head turn).
MIRROR_RATIO = 0.5
#: Default R_corr window (s): long enough for ~40 mouth samples at 25 frames/s, short enough
#: to follow turn-taking.
CORR_WINDOW_S = 1.6
#: Tolerance (s) of the R_corr window's edges. The window is half-open, ``[t_end - window_s,
#: t_end)``, and at 25 frames/s with 0.2 s steps a frame falls exactly on its start in every
#: step; ``t_end`` comes from ``t0 + n / sr`` (or from a text envelope with 15 significant
#: digits, as YARP sends it) and is an ulp or two either side of the frame clock. Compared
#: exactly, that frame was kept or dropped by rounding (39 or 40 samples), and the detrended r
#: of a 1.6 s window moved by up to 0.19 for it. Real frame stamps are never within 1 µs of an
#: edge by chance.
EDGE_TOL_S = 1e-6


@dataclass(frozen=True)
class Percept:
    """What the robot perceived at the end of one step.

    Attributes
    ----------
    t : float
        Time (s) of the end of the step.
    map : ndarray, shape (360,) or None
        World-frame azimuth posterior (1° bins, see :mod:`speakerloc.audio.attention`); ``None``
        in the fast RL mode, whose attention is an error model.
    azimuth_world, azimuth_ego : float or None
        Azimuth (deg, + left) of the map peak in the room and head frames; None before any speech.
    location : ndarray, shape (5,)
        One-hot of the fuzzy location of ``azimuth_ego`` (far_left, left, center, right,
        far_right); zeros before any speech.
    face_grid : ndarray, shape (rows, cols), uint8
        The face grid M of the last camera frame.
    head : (float, float)
        Pan and tilt (deg) at the end of the step.
    r_corr : dict
        ``track_id -> (r, defined)``: R_corr of each face seen in the last frame, over the last
        ``window_s`` seconds (``(0.0, False)`` when undefined: still mouth, silent audio, too
        few samples).
    centre_face : int or None
        Track id of the face nearest the image centre in the last frame.
    centred : bool
        Whether that face's box centre lies in the grid's centre cells.
    speech_active : bool
        Speech was detected during the step.
    speech_onset : bool
        Speech started during the step (none in the previous step).
    faces : tuple
        ``(track_id, (x, y, w, h))`` of the faces in the last frame.
    speaker : Decision or None
        With ``sync="cca"``: the sequential decision of who is talking
        (:class:`~speakerloc.sync.decision.Decision`: the face named at the calibrated
        confidence or None, the posterior of every face and of "nobody"); None with ``"paper"``.
    """

    t: float
    map: np.ndarray | None
    azimuth_world: float | None
    azimuth_ego: float | None
    location: np.ndarray
    face_grid: np.ndarray
    head: tuple[float, float]
    r_corr: dict = field(default_factory=dict)
    centre_face: int | None = None
    centred: bool = False
    speech_active: bool = False
    speech_onset: bool = False
    faces: tuple = ()
    speaker: object = None

    @property
    def label(self) -> str | None:
        """The fuzzy location's name, or None when ``location`` is all zeros."""

        k = np.flatnonzero(self.location)
        return LOCATIONS[int(k[0])] if k.size else None


def nearest_centre_face(faces, camera: CameraConfig, grid: tuple[int, int] = GRID):
    """The face nearest the image centre and whether its box centre is in the centre cells.

    Parameters
    ----------
    faces : sequence of (track_id, (x, y, w, h))
    camera : CameraConfig
    grid : (columns, rows)

    Returns
    -------
    (track_id or None, centred : bool)
    """
    if not faces:
        return None, False
    W, H = camera.width, camera.height
    best, best_d, best_c = None, math.inf, (0.0, 0.0)
    for tid, (x, y, w, h) in faces:
        cx, cy = x + w / 2, y + h / 2
        d = (cx - W / 2) ** 2 + (cy - H / 2) ** 2
        if d < best_d:
            best, best_d, best_c = int(tid), d, (cx, cy)
    cols, rows = grid
    rs, cs = centre_cells(grid)
    cw, ch = W / cols, H / rows
    cx, cy = best_c
    centred = cs.start * cw <= cx < cs.stop * cw and rs.start * ch <= cy < rs.stop * ch
    return best, bool(centred)


def front_if_ambiguous(post: np.ndarray, azimuth_world: float, azimuth_ego: float, pan_deg: float,
                       *, ratio: float = MIRROR_RATIO) -> tuple[float, float]:
    """Front mirror of a back-hemifield peak when the map has not told front from back.

    A two-ear head hears a source and its mirror image across the ear axis alike until the head
    turns; the map's maximum may then fall on the back image by chance. The camera can only
    ever see the front, so the front image is kept unless the map clearly prefers the back.

    Parameters
    ----------
    post : ndarray, shape (360,)
        World map over 1° bins from -180°.
    azimuth_world, azimuth_ego : float
        The peak (deg); ``|azimuth_ego| > 90``.
    pan_deg : float

    Returns
    -------
    (azimuth_world, azimuth_ego) : the peak or its front mirror.
    """
    e_front = (180.0 - azimuth_ego) if azimuth_ego > 0 else (-180.0 - azimuth_ego)
    w_front = (e_front + pan_deg + 180.0) % 360.0 - 180.0
    i_peak = int(round(azimuth_world + 180.0)) % post.size
    i_front = int(round(w_front + 180.0)) % post.size
    lo, hi = max(0, i_front - 3), min(post.size, i_front + 4)  # the mirror's own peak, ±3°
    if float(np.max(post[lo:hi])) >= ratio * float(post[i_peak]):
        return float(w_front), float(e_front)
    return float(azimuth_world), float(azimuth_ego)


class _MouthBuffer:
    """Timestamps and mouth areas of one face track over the last seconds."""

    __slots__ = ("t", "a", "lm", "last_seen")

    def __init__(self):
        self.t: deque = deque()
        self.a: deque = deque()
        self.lm: deque = deque()
        self.last_seen = -math.inf

    def add(self, t: float, area: float, landmarks=None):
        if self.t and t <= self.t[-1]:
            return
        self.t.append(t)
        self.a.append(area)
        self.lm.append(None if landmarks is None else np.asarray(landmarks, dtype=np.float64))
        self.last_seen = t

    def trim(self, t_min: float):
        """Drop samples before ``t_min`` (s), keeping those within :data:`EDGE_TOL_S` of it."""
        t_min = t_min - EDGE_TOL_S
        while self.t and self.t[0] < t_min:
            self.t.popleft()
            self.a.popleft()
            self.lm.popleft()


class Perception:
    """Streaming fusion of audio, faces and head pose into :class:`Percept` objects.

    Parameters
    ----------
    sr : int
        Audio sample rate (Hz) of the body.
    head_model : HeadModel, optional
        ITD model of the ears (default: the iCub free-field pair).
    camera : CameraConfig, optional
        Used when an Observation does not carry one.
    grid : (int, int)
        Face grid (columns, rows).
    window_s : float
        R_corr window (s).
    lag_s : float
        Audio-video lag (s) applied in R_corr (positive = audio late): the prior of every face's
        lag tracker, or the fixed lag when ``max_lag_s`` is 0.
    max_lag_s : float, optional
        Each face track's lag is followed within ``lag_s ± max_lag_s`` (s) by a
        :class:`~speakerloc.sync.LagTracker` (its r-vs-lag curve accumulated over the windows),
        and R_corr is read at that lag. Real recordings and a robot's camera and microphones
        carry offsets of about 100 ms, at which the lag-0 correlation of a talking face is
        negative. 0 = the paper's R_corr at the fixed ``lag_s``. Default:
        :data:`~speakerloc.sync.TRACK_MAX_LAG_S` (0.3 s), and for ``"cca"``
        :data:`~speakerloc.sync.decision.SYNC_MAX_LAG_S` (0.4 s).
    sync : {"lagged", "cca", "paper"}
        Who-is-talking measure. ``"lagged"``: the paper's R_corr (mouth area vs. the
        broadband envelope, min-p ear) at each face's tracked lag. ``"paper"``: the same at the
        fixed ``lag_s`` (the paper's R_corr; ``max_lag_s`` is ignored). ``"cca"`` (default): the canonical correlation of eight mouth
        features (from the landmarks; the mouth area alone when a body sends none) with band
        envelopes of a beam steered at each face (:mod:`speakerloc.sync.model`) over the last
        :data:`~speakerloc.sync.decision.EVIDENCE_WINDOW_S` (1 s; at most ``window_s``), at each
        face's tracked lag (its r-vs-lag curves over the last
        :data:`~speakerloc.sync.decision.LAG_WINDOW_S`, 1.6 s, at most ``window_s``, joining the
        estimate one evidence window later, so the p stays calibrated; each window's curve
        weighted by how likely that face is the one talking, and the lag kept for the track:
        :func:`~speakerloc.sync.decision.talk_weights`, :func:`~speakerloc.sync.decision.sync_lag_tracker`), then the
        sequential decision :class:`~speakerloc.sync.decision.SpeakerHMM` (``Percept.speaker``);
        R_corr is the synchrony r of that window.
    sync_model : SyncModel, optional
        The projections for ``"cca"`` (default: the shipped one, :func:`speakerloc.sync.model.default_model`).
    attention : AttentionConfig
        The attention (rate, bands, frame, window; :class:`speakerloc.config.AttentionConfig`).
        The audio is decimated to ``attention.rate_for(sr)`` for the map and the envelope.
    attention_map : object, optional
        A ready streaming attention (see :mod:`speakerloc.audio.attention`); built from
        ``attention`` and ``head_model`` when omitted.

    Examples
    --------
    >>> perc = Perception(robot.sr)                              # doctest: +SKIP
    >>> p = perc.update(robot.read(0.2)); p.label, p.centred    # doctest: +SKIP
    """

    def __init__(self, sr: int, *, head_model=None, camera: CameraConfig | None = None,
                 grid: tuple[int, int] = GRID, window_s: float = CORR_WINDOW_S, lag_s: float = 0.0,
                 max_lag_s: float | None = None, sync: str = "cca", sync_model=None,
                 attention: AttentionConfig = ATTENTION, attention_map=None):
        if not (isinstance(sr, (int, np.integer)) and sr > 0):
            raise InputError(f"sr must be a positive integer (Hz), got {sr!r}")
        if not (math.isfinite(window_s) and 0.4 <= window_s <= 20.0):
            raise InputError(f"window_s must be in [0.4, 20] s, got {window_s!r}")
        self.sr = int(sr)
        self.camera = camera if camera is not None else CameraConfig()
        self.grid = tuple(grid)
        self.window_s = float(window_s)
        self.lag_s = float(lag_s)
        if max_lag_s is None:
            max_lag_s = SYNC_MAX_LAG_S if sync == "cca" else TRACK_MAX_LAG_S
        if not (math.isfinite(max_lag_s) and 0.0 <= max_lag_s <= 1.0):
            raise InputError(f"max_lag_s must be in [0, 1] s, got {max_lag_s!r}")
        self.max_lag_s = float(max_lag_s)
        if sync not in SYNC_METHODS:
            raise InputError(f"sync must be one of {SYNC_METHODS}, got {sync!r}")
        self.sync = sync
        if sync == "paper":
            self.max_lag_s = 0.0
        self._sync_model = sync_model
        if sync == "cca" and sync_model is None:
            self._sync_model = default_model()
        if sync == "cca" and self._sync_model.extra_features:
            # the mouth buffers keep landmarks and areas, not the camera's pixels
            raise InputError(f"Perception cannot give the sync model's extra mouth features "
                             f"{self._sync_model.extra_features} (it buffers landmarks only)")
        self._head_model = head_model
        if not isinstance(attention, AttentionConfig):
            raise InputError(f"attention must be a speakerloc.config.AttentionConfig, got {type(attention).__name__}")
        self.attention = attention
        self._env_sr = attention.rate_for(self.sr)
        self._env_dec = StreamDecimator(self.sr // self._env_sr)
        self._attention = (attention_map if attention_map is not None
                           else ChunkedAttention(self.sr, head_model, attention, hold_s=ACTIVITY_HOLD_S))
        self.reset()

    @classmethod
    def for_body(cls, sr: int, *, robot=None, env_config=None, window_s: float | None = None) -> Perception:
        """The Perception of a body whose audio arrives at ``sr`` Hz: the one way the loop builds it.

        Parameters
        ----------
        sr : int
            The body's audio rate (Hz); a real body's is known from its first Observation.
        robot : Robot, optional
            Gives the camera and, for ``attention.head_model == "body"``, the ears
            (``robot.head_model()``, e.g. the simulator's measured HRIRs; the free-field iCub pair
            when the body has none).
        env_config : EnvConfig, optional
            Face grid, R_corr window, who-is-talking measure and the attention
            (:class:`speakerloc.rl.env.EnvConfig`; the same defaults when omitted).
        window_s : float, optional
            R_corr window (s) instead of ``env_config.corr_window_s`` (the collector keeps its
            own test and needs only a short one).
        """
        # EnvConfig lives a layer above (rl); read as plain data, its defaults equal these
        att = getattr(env_config, "attention", ATTENTION)
        camera = getattr(robot, "camera", None) if robot is not None else None
        if window_s is None:
            window_s = getattr(env_config, "corr_window_s", CORR_WINDOW_S)
        return cls(int(sr), head_model=body_head_model(att, robot), camera=camera,
                   grid=tuple(getattr(env_config, "grid", GRID)), window_s=float(window_s),
                   sync=getattr(env_config, "sync", SYNC_METHODS[0]), attention=att)

    def reset(self) -> None:
        """Forget everything (a new episode)."""
        if hasattr(self._attention, "reset"):
            self._attention.reset()
        self._env_dec.reset()
        self._audio: deque = deque()
        self._audio_n = 0
        self._audio_t_end = None
        self._mouths: dict[int, _MouthBuffer] = {}
        self._lags: dict[int, LagTracker] = {}
        self._hmm = None
        if self.sync == "cca":
            self._hmm = SpeakerHMM(window_s=self._evidence_s())
        self._was_active = False
        self._last = None

    # ---- audio -------------------------------------------------------------------------------
    def _push_audio(self, samples: np.ndarray, t0: float):
        """Keep the last ``window_s`` (+ margin) of audio, decimated to the envelope rate."""
        y = self._env_dec(samples)
        sr = self._env_sr
        if self._audio_t_end is not None and abs(t0 - self._audio_t_end) > 1.5 / self.sr:
            # a gap or overlap in the stream: the old samples are no longer contiguous
            self._audio.clear()
            self._audio_n = 0
            self._env_dec.reset()
        self._audio.append(y)
        self._audio_n += y.shape[1]
        self._audio_t_end = t0 + samples.shape[1] / self.sr
        keep = int(math.ceil((self.window_s + 0.3 + abs(self.lag_s) + self.max_lag_s) * sr))
        while self._audio and self._audio_n - self._audio[0].shape[1] >= keep:
            self._audio_n -= self._audio.popleft().shape[1]

    def _envelope(self):
        """Envelope (channels, m), its rate and the time of its first value; None if too short."""
        if not self._audio:
            return None
        y = np.concatenate(list(self._audio), axis=1)
        t0 = self._audio_t_end - y.shape[1] / self._env_sr
        if y.shape[1] < int(0.25 * self._env_sr) or not np.any(y):
            return None
        env, rate, off = hilbert_envelope(y, self._env_sr, cutoff_hz=CUTOFF_HZ, rate=ENV_RATE)
        return env, rate, t0 + off

    # ---- main --------------------------------------------------------------------------------
    def update(self, obs: Observation) -> Percept:
        """Take one Observation (the step's audio, frames and head track); return the Percept.

        Raises
        ------
        InputError
            Not an Observation, or audio at another sample rate than ``sr``.
        """

        if not isinstance(obs, Observation):
            raise InputError(f"expected a speakerloc.robot.Observation, got {type(obs).__name__}")
        chunk = obs.audio
        if int(chunk.sr) != self.sr:
            raise InputError(f"audio at {chunk.sr} Hz but this Perception runs at {self.sr} Hz")
        samples = np.asarray(chunk.samples, dtype=np.float64)
        camera = obs.camera if obs.camera is not None else self.camera
        t_end = float(chunk.t0 + samples.shape[-1] / self.sr)

        # audio attention (world-frame map, fuzzy location of its peak, speech activity)
        att = self._attention.update(samples, chunk.t0, obs.head_track or (obs.head,))
        active = bool(att["active"])
        onset = active and not self._was_active
        self._was_active = active
        pan, tilt = float(obs.head.pan_deg), float(obs.head.tilt_deg)
        az_w = att["azimuth_world"]
        az_e = None if az_w is None else float((az_w - pan + 180.0) % 360.0 - 180.0)
        if az_e is not None and abs(az_e) > 90.0 and att["map"] is not None:
            az_w, az_e = front_if_ambiguous(att["map"], az_w, az_e, pan)
        loc = np.zeros(5, dtype=np.float32)
        if az_e is not None:
            loc[:] = _one_hot(az_e)

        # faces: mouth buffers, last frame's grid
        self._push_audio(samples, float(chunk.t0))
        for fr in obs.frames:
            for f in fr.faces:
                self._mouths.setdefault(int(f.track_id), _MouthBuffer()).add(
                    float(fr.t), float(f.mouth_area), getattr(f, "landmarks", None))
        t_min = t_end - self.window_s
        for tid in list(self._mouths):
            buf = self._mouths[tid]
            buf.trim(t_min)
            if not buf.t:
                del self._mouths[tid]
                self._lags.pop(tid, None)
        last = obs.frames[-1] if obs.frames else None
        faces = tuple((int(f.track_id), tuple(float(v) for v in f.box)) for f in last.faces) if last else ()
        m = face_grid([b for _, b in faces], image_size=(camera.width, camera.height), grid=self.grid)
        centre, centred = nearest_centre_face(faces, camera, self.grid)

        if self.sync == "cca":
            rc, speaker = self._cca(faces, camera, t_end, obs)
            p = Percept(
                t=t_end, map=att["map"], azimuth_world=az_w, azimuth_ego=az_e, location=loc,
                face_grid=m, head=(pan, tilt), r_corr=rc, centre_face=centre, centred=centred,
                speech_active=active, speech_onset=onset, faces=faces, speaker=speaker,
            )
            self._last = p
            return p

        # R_corr of every face in the last frame, one envelope for all
        rc: dict[int, tuple[float, bool]] = {}
        env = self._envelope() if faces else None
        for tid, _ in faces:
            buf = self._mouths.get(tid)
            if env is None or buf is None or len(buf.t) < 10:
                rc[tid] = (0.0, False)
                continue
            bt, ba = np.fromiter(buf.t, float), np.fromiter(buf.a, float)
            lag = self.lag_s
            if self.max_lag_s > 0:
                tr = self._lags.get(tid)
                if tr is None:
                    # no holdout: R_corr as a reward wants the lag as soon as one window shows
                    # it (in a 4 s scene a held-out lag arrives after 3 s); the price is an r of
                    # non-matching faces biased upward by the peak search (the "cca" mode, whose p
                    # gates decisions, holds the current window out)
                    tr = self._lags[tid] = LagTracker(max_lag_s=self.max_lag_s, prior_lag_s=self.lag_s)
                lag = tr.update(t_end, *lag_curve(bt, ba, env[0], env[1], env[2], tr.lags))
            res = r_corr_env(bt, ba, env[0], env[1], env[2], lag_s=lag)
            rc[tid] = (float(res.r), bool(res.defined))

        p = Percept(
            t=t_end, map=att["map"], azimuth_world=az_w, azimuth_ego=az_e, location=loc,
            face_grid=m, head=(pan, tilt), r_corr=rc, centre_face=centre, centred=centred,
            speech_active=active, speech_onset=onset, faces=faces,
        )
        self._last = p
        return p

    def _cca(self, faces, camera, t_end: float, obs):
        """Synchrony r of every face (beam at its direction, tracked lag) and the decision."""

        rc: dict[int, tuple[float, bool]] = {}
        z: dict[int, float | None] = {}
        ew = self._evidence_s()
        y = np.concatenate(list(self._audio), axis=1) if self._audio else np.zeros((2, 0))
        ok_audio = y.shape[1] >= int(0.25 * self._env_sr) and bool(np.any(y))
        envs = None
        if faces and ok_audio:
            y_t0 = self._audio_t_end - y.shape[1] / self._env_sr
            fx = (camera.width / 2) / math.tan(math.radians(camera.hfov_deg) / 2)
            itds = []
            for _, (x, _, w, _) in faces:
                az = math.degrees(math.atan(((camera.width / 2) - (x + w / 2)) / fx))
                itds.append(float(self._itd_model().itd(az)))
            envs, rate, e0 = band_envelopes_multi(y, self._env_sr, y_t0, itds=itds)
        ready = []  # (k, tid, times, features) of the faces with enough mouth samples
        for k, (tid, _) in enumerate(faces):
            buf = self._mouths.get(tid)
            if envs is None or buf is None or len(buf.t) < 10:
                rc[tid] = (0.0, False)
                z[tid] = None
                continue
            bt = np.fromiter(buf.t, float)
            if all(lm is not None and lm.shape == (68, 2) for lm in buf.lm):
                feats = mouth_matrix(self._sync_model, bt, landmarks=np.stack(list(buf.lm)))
            else:
                feats = mouth_matrix(self._sync_model, bt, area=np.fromiter(buf.a, float))
            ready.append((k, tid, bt, feats))
        lags = {tid: self.lag_s for _, tid, _, _ in ready}
        for _, tid, _, _ in ready:
            if tid not in self._lags:
                self._lags[tid] = sync_lag_tracker(max_lag_s=self.max_lag_s, prior_lag_s=self.lag_s, holdout_s=ew)
        if self.max_lag_s > 0 and ready:
            # the lag curve over the last LAG_WINDOW_S of the buffer: the longer window's curve has one
            # clear peak where a 1 s window's repeats with the syllable rhythm; held out for
            # the evidence window, so no sample of the window it is read on went into it; each
            # face's curve weighted by how likely it is the one talking (the others' curves of
            # the same window compete), and kept for the track (sync.decision.SYNC_LAG_TAU_S)
            curves = []
            for k, tid, bt, feats in ready:
                lsel = bt >= t_end - LAG_WINDOW_S - 1e-9
                curves.append(sync_lag_curve(self._sync_model, bt[lsel], feats[lsel], envs[k], rate, e0,
                                             self._lags[tid].lags))
            tids = [tid for _, tid, _, _ in ready]
            lags.update(zip(tids, update_lags([self._lags[tid] for tid in tids], t_end, curves), strict=True))
        for k, tid, bt, feats in ready:
            # the evidence window (the last EVIDENCE_WINDOW_S of the buffer): less smeared
            # across a turn change; the decision integrates the windows
            keep = bt >= t_end - ew - 1e-9
            if keep.sum() < 10:
                rc[tid] = (0.0, False)
                z[tid] = None
                continue
            res = sync_window(self._sync_model, bt[keep], feats[keep], envs[k], rate, e0, lag_s=lags[tid])
            rc[tid] = (float(res.r), bool(res.defined))
            z[tid] = z_score(res.r, res.n_eff) if res.defined else None
        speaker = self._hmm.update(z, dt=None if self._last is None else max(1e-3, t_end - self._last.t))
        return rc, speaker

    def _evidence_s(self) -> float:
        """The ``"cca"`` synchrony window (s): the decision's, within the R_corr window."""

        return min(self.window_s, EVIDENCE_WINDOW_S)

    def _itd_model(self):
        if self._head_model is None:
            self._head_model = make_head_model()
        return self._head_model

    @property
    def lags(self) -> dict:
        """``track_id -> lag (s)``: each face's tracked audio-video lag (the prior until found)."""
        return {tid: float(tr.lag_s) for tid, tr in self._lags.items()}

    @property
    def last(self) -> Percept | None:
        """The last Percept returned (None after reset)."""
        return self._last


def _one_hot(azimuth_ego: float) -> np.ndarray:

    return np.asarray(fuzzy.one_hot(azimuth_ego), dtype=np.float32).reshape(5)


def body_head_model(attention: AttentionConfig, robot=None):
    """The ear model the attention's beams use on ``robot`` (``None``: the free-field iCub pair).

    ``attention.head_model == "body"`` takes the body's own (``robot.head_model()``) when it has
    one; another name builds that model (:func:`speakerloc.audio.headmodel.make_head_model`).

    Raises
    ------
    InputError
        ``"measured"`` is asked for but the body has no measured ears.
    """

    own = robot.head_model() if robot is not None and hasattr(robot, "head_model") else None
    name = attention.head_model
    if name == "body":
        return own
    if name == "measured":
        if isinstance(own, MeasuredHead):
            return own
        raise InputError("attention head_model 'measured' needs a body with measured ears (the simulator); "
                         "use 'body', 'free-field' or 'spherical'")
    return make_head_model(name)
