"""A track-driven head controller: turn to a talker as soon as their speech starts.

The localiser bypass (:mod:`.bypass`) waits at each onset for half a second of still-head audio
before it asks the deep localiser where to turn, and the learned policy walks the fuzzy location
one step at a time. Here the robot keeps talkers as tracks in the room's frame
(:class:`~speakerloc.tracking.TalkerTracker`, fed every ``update_s`` with the peaks of a streaming
mixture map, :class:`~speakerloc.audio.multisource.MultiSourceMap`, over the tapped audio, with the
head pan of every frame), so that the direction of a new talker is known within a few frames of
their first word, and the head moves while it keeps listening (the map is in the room's frame: a
turning head does not blur it; it removes the front/back mirror).

Rule, per step:

- the *target* is, among the confirmed active tracks, the one with the most detections over the
  last steps (a leaky count: a new talker overtakes the last one within a few steps of their
  first words); the current target is kept while it is heard at least 70 % as much (hysteresis);
- while the target is more than half a step away, turn toward it at full neck speed (one
  ``pan_step_deg`` action per step: the iCub's 30°/s at 0.2 s steps); a target beyond the neck's
  range is clamped to it;
- near it, centre the face nearest the target's direction (the camera finishes the job, as in the
  scripted controller and the bypass); with no target, hold (or centre the face in view).

:class:`TrackController` follows the :class:`~.baselines.Controller` protocol and, like the bypass,
listens through ``observe(observation)`` (evaluation taps the episode's robot for every controller
with ``observe``, :func:`speakerloc.rl.evaluate.evaluate`).
"""

from __future__ import annotations

import math

import numpy as np

from ..angles import angle_diff_deg, wrap_deg
from ..audio.multisource import TRACKING_EXPLAIN_THRESHOLD, MultiSourceMap
from ..audio.streaming import StreamDecimator
from ..config import ATTENTION, AttentionConfig, CameraConfig, HeadConfig
from ..errors import InputError
from ..tracking import TalkerTracker
from ..vision.grid import centre_cells
from .baselines import DOWN, LEFT, NOTHING, RIGHT, UP, _toward_nearest_face
from .env import EnvConfig

__all__ = ["TrackController", "face_azimuth_ego"]


def face_azimuth_ego(box, camera) -> tuple[float, float]:
    """Ego (azimuth, elevation) in degrees of a face box's centre through the pinhole camera.

    Parameters
    ----------
    box : (x, y, w, h)
        Pixels.
    camera : CameraConfig
    """
    x, y, w, h = box
    W, H = float(camera.width), float(camera.height)
    fx = (W / 2) / math.tan(math.radians(camera.hfov_deg) / 2)
    fy = (H / 2) / math.tan(math.radians(camera.vfov_deg) / 2)
    u, v = x + w / 2, y + h / 2
    return math.degrees(math.atan((W / 2 - u) / fx)), math.degrees(math.atan((H / 2 - v) / fy))


class TrackController:
    """Turn straight to the active talker track heard most now, then centre its face.

    Parameters
    ----------
    pan_step_deg : float, optional
        Head step of one action (deg), the environment's ``pan_step_deg`` (default
        ``EnvConfig().pan_step_deg``).
    attention : AttentionConfig, optional
        The run's attention (default :data:`speakerloc.config.ATTENTION`): the map's rate (the
        tapped audio is decimated to ``attention.rate_for(rate)``, as the perception does), bands
        and band edges; its own frame and window are the mixture map's.
    attention_sr, n_bands : int, optional
        Override the attention's rate (which must then divide the audio's) and bands.
    update_s : float
        The tracker takes the map's peaks this often (s).
    threshold : float, optional
        Detection threshold of the map (default: the read-out's,
        :data:`~speakerloc.audio.multisource.TRACKING_EXPLAIN_THRESHOLD` for ``"explain"``, 0.7 for
        ``"map"``).
    readout : {"explain", "map"}
        The mixture map's read-out (:class:`~speakerloc.audio.multisource.MultiSourceMap`): the
        window's sources explained away one at a time, or its peaks by relative height.
    head_model : HeadModel, optional
        Default: the iCub free-field pair.
    limits : HeadConfig, optional
    tracker : TalkerTracker, optional

    Attributes
    ----------
    tracker : TalkerTracker
    history : list of (t, pan_deg, [Track])
        With ``keep_history``: the tracks after every tracker update (for the live loop's figure).
    maps : list of ndarray, shape (360,)
        With ``keep_history``: the mixture map at every tracker update.
    """

    name = "tracks"

    def __init__(self, *, pan_step_deg: float | None = None, attention: AttentionConfig | None = None,
                 attention_sr: int | None = None, n_bands: int | None = None,
                 update_s: float = 0.1, threshold: float | None = None, head_model=None, limits=None,
                 tracker=None, keep_history: bool = False, readout: str = "explain"):
        if pan_step_deg is None:
            pan_step_deg = EnvConfig().pan_step_deg
        if not (math.isfinite(pan_step_deg) and pan_step_deg > 0):
            raise InputError(f"pan_step_deg must be > 0, got {pan_step_deg!r}")
        if not (math.isfinite(update_s) and 0.02 <= update_s <= 1.0):
            raise InputError(f"update_s must be in [0.02, 1] s, got {update_s!r}")
        self.pan_step_deg = float(pan_step_deg)
        self.attention = attention if attention is not None else ATTENTION
        self._fixed_sr = None if attention_sr is None else int(attention_sr)
        self.attention_sr = self._fixed_sr or self.attention.sr
        self.n_bands = int(n_bands) if n_bands is not None else self.attention.n_bands
        self.update_s = float(update_s)
        if readout not in ("explain", "map"):
            raise InputError(f"readout must be 'explain' or 'map', got {readout!r}")
        self.readout = readout
        self.threshold = (TRACKING_EXPLAIN_THRESHOLD if readout == "explain" else 0.7) if threshold is None else threshold
        self.head_model = head_model
        self.limits = limits if limits is not None else HeadConfig()
        self.tracker = tracker if tracker is not None else TalkerTracker()
        self.keep_history = bool(keep_history)
        self.history: list = []
        self._ms = None
        self._sr = None
        self._t_end = None
        self.reset()

    def reset(self) -> None:
        # the stream itself restarts in observe() when its clock jumps (an episode's first read
        # comes before its controller's reset)
        self._target_id = None
        self._recent: dict[int, float] = {}  # per track: detections in the last ~0.5 s (leaky count)
        self._last_hits: dict[int, int] = {}

    # -- audio ---------------------------------------------------------------------------------
    def _start_stream(self, sr: int) -> None:
        self.attention_sr = self._fixed_sr or self.attention.rate_for(sr)
        if sr % self.attention_sr:
            raise InputError(f"attention_sr {self.attention_sr} Hz must divide the audio rate {sr} Hz")
        self._sr = sr
        self._dec = StreamDecimator(sr // self.attention_sr)
        self._ms = MultiSourceMap(self.attention_sr, head_model=self.head_model, n_bands=self.n_bands,
                                  fmin=self.attention.fmin_hz, fmax=self.attention.fmax_hz, window_s=0.3, threshold=self.threshold,
                                  readout=self.readout)
        self._buf = np.zeros((2, 0))
        self._buf_t0 = None
        self._next_update = -math.inf
        self.tracker.reset()
        self.history = []
        self.maps = []
        self.reset()

    def observe(self, obs) -> None:
        """Take one robot Observation: its audio runs through the map, its peaks into the tracker."""
        a = obs.audio
        y = np.asarray(a.samples, dtype=np.float64)
        sr = int(a.sr)
        if self._sr is None or sr != self._sr or abs(float(a.t0) - self._t_end) > 2.0 / sr:
            self._start_stream(sr)
            self._buf_t0 = float(a.t0)
        self._t_end = float(a.t0) + y.shape[1] / sr
        d = self._dec(y)
        self._buf = np.concatenate([self._buf, d], axis=1) if self._buf.size else d
        track = obs.head_track or (obs.head,)
        tt = np.array([h.t for h in track], dtype=np.float64)
        pp = np.array([h.pan_deg for h in track], dtype=np.float64)
        n = self._ms.frame_length
        while self._buf.shape[1] >= n:
            frame, self._buf = self._buf[:, :n], self._buf[:, n:]
            tc = self._buf_t0 + 0.5 * n / self.attention_sr
            self._buf_t0 += n / self.attention_sr
            pan = float(np.interp(tc, tt, pp))
            due = tc >= self._next_update
            sf = self._ms.update(frame, pan, t=tc, detect=due)  # the detections are read at updates only
            if due:
                self._next_update = tc + self.update_s - 1e-9
                dets = [p.azimuth_world for p in sf.peaks] if sf.active else []
                tracks = self.tracker.update(tc, dets, pan_deg=pan)
                if self.keep_history:
                    self.history.append((tc, pan, tracks))
                    self.maps.append(sf.map.astype(np.float32))

    # -- control -------------------------------------------------------------------------------
    def _choose(self, t: float, pan: float, percept):
        faces = []
        cam = getattr(percept, "camera", None)
        if cam is None:
            cam = CameraConfig()
        for fid, box in percept.faces:
            az, el = face_azimuth_ego(box, cam)
            faces.append((fid, az + pan, el))
        dec = getattr(percept, "speaker", None)
        if dec is not None:  # the "cca" perception's decision names the talker (or nobody)
            talking = {fid: fid == dec.who for fid, _ in percept.faces}
        else:
            talking = {fid: bool(d and r > 0.3) for fid, (r, d) in dict(percept.r_corr).items()}
        self.tracker.join_faces(faces, talking)
        tracks = self.tracker.tracks
        # leaky count of each track's recent detections: the talker heard most now
        for k in tracks:
            new = k.hits - self._last_hits.get(k.id, k.hits - 1)
            self._recent[k.id] = 0.6 * self._recent.get(k.id, 0.0) + new
            self._last_hits[k.id] = k.hits
        active = [k for k in tracks if k.active]
        if not active:
            return None
        best = max(active, key=lambda k: self._recent.get(k.id, 0.0))
        cur = next((k for k in active if k.id == self._target_id), None)
        # hysteresis: keep the current target while it is heard about as much as the best
        if cur is not None and self._recent.get(cur.id, 0.0) >= 0.7 * self._recent.get(best.id, 0.0):
            return cur
        return best

    def act(self, obs, percept) -> int:
        if self._ms is None:
            raise InputError("TrackController needs the audio: feed it with observe(observation) "
                             "(e.g. wrap the robot in speakerloc.rl.bypass.AudioTap)")
        pan = float(percept.head[0])
        target = self._choose(float(percept.t), pan, percept)
        if target is not None:
            self._target_id = target.id
        elif self._target_id is not None:
            target = self.tracker.track(self._target_id)
        if target is None:
            return self._centre(percept, None, pan)
        goal = float(np.clip(wrap_deg(target.azimuth_world),
                             self.limits.yaw_min_deg, self.limits.yaw_max_deg))
        d = goal - pan
        # a face on the target's bearing is in view: let the camera finish
        face = self._face_near(percept, target.azimuth_world, pan)
        if face is None and abs(d) > self.pan_step_deg / 2:
            return LEFT if d > 0 else RIGHT
        return self._centre(percept, face, pan)

    def _face_near(self, percept, az_world: float, pan: float, tol_deg: float = 12.0):
        cam = getattr(percept, "camera", None) or CameraConfig()
        best, best_d = None, tol_deg
        for _fid, box in percept.faces:
            az, _ = face_azimuth_ego(box, cam)
            dd = abs(float(angle_diff_deg(az + pan, az_world)))
            if dd <= best_d:
                best, best_d = box, dd
        return best

    def _centre(self, percept, box, pan) -> int:
        if box is None:
            if percept.centred:
                return NOTHING
            return _toward_nearest_face(percept)
        cam = getattr(percept, "camera", None) or CameraConfig()
        m = np.asarray(percept.face_grid)
        rows, cols = m.shape
        rs, cs = centre_cells((cols, rows))
        x, y, w, h = box
        u, v = x + w / 2, y + h / 2
        cw, ch = cam.width / cols, cam.height / rows
        inside_x = cs.start * cw <= u < cs.stop * cw
        inside_y = rs.start * ch <= v < rs.stop * ch
        if inside_x and inside_y:
            return NOTHING
        if not inside_x:
            return RIGHT if u >= cs.stop * cw else LEFT
        return DOWN if v >= rs.stop * ch else UP
