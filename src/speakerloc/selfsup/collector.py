"""The collector's state machine: one control step at a time, on any body.

A controller (the learned policy, or the scripted baseline) drives the head of any
:class:`~speakerloc.robot.base.Robot`; a :class:`~speakerloc.perception.Perception` turns each
step's Observation into a Percept. The :class:`Collector` is in one of the
:class:`CollectorState` states:

``IDLE``     waiting for the attention to report a speech onset; the head stays where it is.
``CAPTURE``  speech onset: the head is held still for ``capture_s`` and the binaural evidence x
             (``chunks_per_onset`` chunks of ``chunk_s`` seconds from the onset, ``chunk_hop_s``
             apart) is kept with the head pose at its recording time.
``SEEK``     the controller turns the head, looking for the talker's face.
``CONFIRM``  a face is centred in the image and its speech–mouth correlation is significant at
             the calibrated level ``alpha`` of :mod:`speakerloc.sync` (with the perception's
             ``sync="cca"``: the sequential decision names that face, ``Percept.speaker``,
             :mod:`speakerloc.sync.decision`); held for ``confirm_s``
             seconds (the same face, significant on every step), the face is *fixated* and the
             kept evidence is labelled with its direction relative to the head pose at
             recording time. A step that breaks the fixation goes back to ``SEEK``. Evidence
             that no fixation confirms within ``seek_timeout_s``, or whose talker falls silent
             for ``silence_drop_s`` first, is dropped (and counted, per reason).
``EXPLORE``  after a label (or a drop) the head is sent to a random pose within its limits and
             onsets are ignored until it gets there, so that the next onset is heard from
             another direction and the labels cover the egocentric range densely.

The label comes only from what the robot senses (:mod:`speakerloc.selfsup.geometry`): ground
truth is never read here; the truth of a simulated run is attached afterwards by
:func:`speakerloc.selfsup.quality.attach_truth`, for label-quality metadata only.

References
----------
Gonzalez-Billandon, Grasse, Tata, Sciutti, Rea (2020), "Self-supervised reinforcement learning
for speaker localisation with the iCub humanoid robot", Sec. IV (self-supervised labelling of
the binaural evidence by the fixated face).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from ..angles import mirror_to_front
from ..audio.doa import make_localiser
from ..audio.io import resample
from ..errors import HeadLimitWarning, RobotError
from ..perception import Perception
from ..rl.env import EnvConfig, StateStack, action_delta
from .buffers import AudioRing, EnergyGate, Significance
from .config import CollectConfig
from .geometry import box_direction, mean_direction, pose_at, relative_direction

__all__ = ["CollectorState", "Collector", "Evidence", "SceneResult", "collect_scene", "DROP_REASONS",
           "DROPPED_AFTER_KEEP"]


@dataclass(frozen=True, eq=False)
class Evidence:
    """One kept chunk and, once confirmed, its self-supervised label.

    Attributes
    ----------
    x : ndarray, shape (2, n)
        Binaural chunk at the evidence rate (channel 0 = left).
    t : float
        Time (s) of its first sample, on the robot's clock.
    pan_deg, tilt_deg : float
        Head pose while it was recorded.
    azimuth_deg, elevation_deg : float
        Label: direction of the fixated face relative to that pose (deg).
    labelled_id : int
        Track id of the fixated face (the person the label points at, as the robot tracks it).
    onset : int
        Index of the onset within the scene (chunks of one onset share it).
    """

    x: np.ndarray
    t: float
    pan_deg: float
    tilt_deg: float
    azimuth_deg: float = math.nan
    elevation_deg: float = math.nan
    labelled_id: int = -1
    onset: int = -1


#: Why evidence is dropped. Before it is kept: ``no_speech`` (the attention reported speech on
#: too few capture steps; counted per chunk the onset would have given), ``head_moved`` (the
#: head moved while a chunk was recorded). After it was kept (``kept == labelled + these``):
#: ``timeout`` (no fixation confirmed it in time), ``silence`` (the talk stopped before a
#: fixation), ``out_of_range`` (label beyond ``max_label_azimuth_deg``), ``inconsistent`` (the
#: chunk's own GCC-PHAT azimuth disagrees with the label, see ``consistency_deg``), ``end_of_run``.
DROP_REASONS = ("no_speech", "head_moved", "timeout", "silence", "out_of_range", "inconsistent",
                "end_of_run")
#: The reasons that apply to kept evidence.
DROPPED_AFTER_KEEP = ("timeout", "silence", "out_of_range", "inconsistent", "end_of_run")


class CollectorState(Enum):
    """What the collector is doing (see the module docstring)."""

    IDLE = "idle"
    CAPTURE = "capture"
    SEEK = "seek"
    CONFIRM = "confirm"
    EXPLORE = "explore"


@dataclass
class SceneResult:
    """What one run on a robot produced: labelled evidence and the counts.

    ``kept == len(labelled) + sum(dropped[r] for r in DROPPED_AFTER_KEEP)``.
    """

    labelled: list[Evidence] = field(default_factory=list)
    onsets: int = 0
    kept: int = 0
    dropped: dict = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    steps: int = 0
    seconds: float = 0.0
    #: Why the run ended early (the body's RobotError), None when it ran its course.
    error: str | None = None
    #: The state changes: ``(t, state)``, ``t`` the end (s, robot clock) of the step that entered it.
    states: list = field(default_factory=list)

    @property
    def n_dropped(self) -> int:
        return int(sum(self.dropped.values()))


@dataclass
class _Step:
    """What one control step sensed."""

    obs: object
    percept: object
    action: int
    t_end: float
    now: tuple[float, float]
    still: bool
    loud: bool


class Collector:
    """Run ``controller`` on ``robot`` and label the evidence of every speech onset.

    Only the Robot protocol is used (``read``, ``step_head``, ``move``, ``head``, ``camera``,
    ``limits``): no ground truth.

    Parameters
    ----------
    robot : Robot
    controller : Controller
        ``reset()``, ``act(state, percept) -> action`` (:mod:`speakerloc.rl.baselines`).
    config : CollectConfig
    env_config : EnvConfig, optional
        The controller's environment config (step length, head steps, state layout, attention).
    perception : Perception, optional
        Built when omitted (:meth:`Perception.for_body`), from ``robot.sr`` when the body has one
        (the simulator), else from the first Observation's rate (a real body's rate is known only
        from its stream).
    rng : numpy Generator or int, optional
        Exploration poses.
    t_offset : float
        Added to every recording time (the collection clock, see
        :data:`~speakerloc.selfsup.config.SCENE_T_STRIDE`).
    keep_perception : bool
        Do not reset a given ``perception``: the body's stream goes on from an earlier run (a
        segment of a long collection), so its faces' lags and the decision carry over.
    """

    def __init__(self, robot, controller, *, config: CollectConfig = CollectConfig(), env_config=None,
                 perception=None, rng=None, t_offset: float = 0.0, keep_perception: bool = False):
        cfg = self.cfg = config
        self.robot, self.controller = robot, controller
        self.ecfg = env_config if env_config is not None else EnvConfig()
        self.step_s = float(self.ecfg.step_s)
        self.rng = np.random.default_rng(rng)
        self.t_offset = float(t_offset)
        self.camera, self.limits = robot.camera, robot.limits
        if perception is None and getattr(robot, "sr", None):
            perception = self._build_perception(int(robot.sr))
        # else: a real body's rate is known only from its stream; built at the first Observation
        if perception is not None and not keep_perception:
            perception.reset()
        self.perception = perception
        controller.reset()
        self.stack = StateStack(self.ecfg, self.limits)
        self.ring = AudioRing(cfg.sr, keep_s=max(cfg.corr_window_s + 0.5, cfg.capture_s + self.step_s + 0.5))
        self.sig = Significance(cfg.corr_window_s)
        self.vad = EnergyGate(cfg.vad_db)
        self.n_chunk = int(round(cfg.chunk_s * cfg.sr))
        self.confirm_steps = max(1, int(math.ceil(cfg.confirm_s / self.step_s - 1e-9)))
        # the consistency gate uses the robot's own ear model (a calibration of the body, not truth)
        self.gate = None if cfg.consistency_deg is None else make_localiser(
            "gcc-phat", head_model=robot.head_model() if hasattr(robot, "head_model") else None, sr=cfg.sr)
        self.result = SceneResult()
        self.state = CollectorState.IDLE
        self.result.states.append((0.0, self.state))
        self.pending: list[Evidence] = []
        self.capture_t0 = self.capture_end = self.onset_t = 0.0
        self.capture_steps = self.capture_active = 0
        self.last_active_t = -math.inf
        self.fix_tid, self.fix_dirs = None, []
        self.explore_target, self.explore_stalls = None, 0
        self.prev_now = None
        self._handlers = {CollectorState.IDLE: self._idle, CollectorState.CAPTURE: self._capture,
                          CollectorState.SEEK: self._seek, CollectorState.CONFIRM: self._seek,
                          CollectorState.EXPLORE: self._explore}

    def _build_perception(self, sr: int) -> Perception:
        # The collector needs the attention (onsets, L) and the face boxes; with the paper's
        # measures the Percept's own R_corr is not used (the calibrated test is done here), so
        # its window is kept minimal. The "cca" decision is the gate itself: its window is the
        # env's (the lag curves need 1.6 s).
        window = None if self.ecfg.sync == "cca" else 0.4
        return Perception.for_body(int(sr), robot=self.robot, env_config=self.ecfg, window_s=window)

    # ------------------------------------------------------------------------------ the run
    def run(self, *, max_seconds: float | None = None, progress=None) -> SceneResult:
        """Step until ``max_seconds`` of robot time (default: until a simulated scene ends).

        ``progress``: called with the step length after every step. Returns the
        :class:`SceneResult`; its ``error`` holds the RobotError of a body that stopped answering
        after the first step (the run then ends with what it labelled; a failure on the first
        read is raised).
        """
        res = self.result
        while self._budget(max_seconds) >= self.step_s - 1e-9:
            try:
                obs = self.robot.read(self.step_s)
            except RobotError as exc:
                if res.steps == 0:
                    raise
                # a body that went away (or stopped streaming) ends the run; what is labelled stays
                res.error = str(exc)
                break
            if self.perception is None:
                self.perception = self._build_perception(int(obs.audio.sr))
            res.steps += 1
            res.seconds += self.step_s
            if progress is not None:
                progress(self.step_s)
            self.step(obs)
        if self.pending:
            self._drop("end_of_run", len(self.pending))
            self.pending = []
        return res

    def _budget(self, max_seconds) -> float:
        if max_seconds is not None:
            return max_seconds - self.result.seconds
        return float(getattr(self.robot, "remaining", math.inf))

    def step(self, obs) -> None:
        """One control step on an Observation: sense, let the controller act, run the state."""
        self._handlers[self.state](self._sense(obs))

    def _sense(self, obs) -> _Step:
        cfg = self.cfg
        y = np.asarray(obs.audio.samples, dtype=np.float64)
        if int(obs.audio.sr) != cfg.sr:
            y = resample(y, int(obs.audio.sr), cfg.sr)
        t_end = float(obs.audio.t0) + self.step_s
        self.ring.push(y, float(obs.audio.t0), obs.head_track or (obs.head,))
        self.sig.push(obs.frames)
        p = self.perception.update(obs)
        loud = self.vad.update(y)
        if loud:
            self.last_active_t = t_end
        action = self.controller.act(self.stack.push(p), p)
        now = (float(obs.head.pan_deg), float(obs.head.tilt_deg))
        prev, self.prev_now = self.prev_now, now
        still = prev is not None and max(abs(now[0] - prev[0]), abs(now[1] - prev[1])) < 0.05
        return _Step(obs, p, action, t_end, now, still, loud)

    # ------------------------------------------------------------------------------ the states
    def _enter(self, state: CollectorState, t: float) -> None:
        if state is not self.state:
            self.state = state
            self.result.states.append((float(t), state))

    def _idle(self, s: _Step) -> None:
        # the head stays where it glanced, listening
        if s.percept.speech_onset:
            self._start_capture(s)
            self._capture(s)

    def _explore(self, s: _Step) -> None:
        # a deliberate glance away: onsets are ignored until the head gets there
        target = self.explore_target
        if max(abs(s.now[0] - target[0]), abs(s.now[1] - target[1])) < 0.5:
            self._end_explore(s.t_end)
        elif s.still:
            # stopped short of the glance: a real body's watchdog stops a neck that gets no
            # command for a while (YarpRobot, 1 s). Send it again; after a few tries, give the
            # glance up and listen from here rather than wait for ever.
            self.explore_stalls += 1
            if self.explore_stalls > 3:
                self._end_explore(s.t_end)
            else:
                self._move(*target)

    def _end_explore(self, t: float) -> None:
        self.explore_target = None
        self._enter(CollectorState.IDLE, t)

    def _start_capture(self, s: _Step) -> None:
        cfg = self.cfg
        self.result.onsets += 1
        self._move(*s.now)  # stop and listen
        track = s.obs.head_track or (s.obs.head,)
        moved = max(abs(h.pan_deg - s.now[0]) + abs(h.tilt_deg - s.now[1]) for h in track)
        # the onset step itself is kept when the head was still during it
        self.capture_t0 = s.t_end - self.step_s if moved <= cfg.still_tol_deg else s.t_end
        self.capture_end = self.capture_t0 + cfg.capture_s
        self.capture_steps = self.capture_active = 0
        self.onset_t = s.t_end
        self.pending = []
        self._enter(CollectorState.CAPTURE, s.t_end)

    def _capture(self, s: _Step) -> None:
        cfg = self.cfg
        self.capture_steps += 1
        self.capture_active += bool(s.loud)
        if s.t_end + 1e-9 < self.capture_end:
            return  # hold the head still: the controller's action is not applied
        if self.capture_active < cfg.min_active_share * self.capture_steps:
            # too few loud steps during the capture: not the evidence of a talker
            self._drop("no_speech", cfg.chunks_per_onset)
            self._start_explore(s.t_end)
            return
        for k in range(cfg.chunks_per_onset):
            a = self.capture_t0 + k * cfg.chunk_hop_s
            x = self.ring.chunk(a, self.n_chunk)
            if x is None:
                continue
            poses = self.ring.poses(a, a + cfg.chunk_s)
            if float(np.max(np.ptp(poses, axis=0))) > cfg.still_tol_deg:
                self._drop("head_moved", 1)
                continue
            m = poses.mean(axis=0)
            self.pending.append(Evidence(x.astype(np.float32), a + self.t_offset, float(m[0]), float(m[1]),
                                         onset=self.result.onsets - 1))
        self.result.kept += len(self.pending)
        self.fix_tid, self.fix_dirs = None, []
        if not self.pending:
            self._start_explore(s.t_end)
            return
        self._enter(CollectorState.SEEK, s.t_end)
        self._apply(s.action)

    def _seek(self, s: _Step) -> None:
        """SEEK and CONFIRM: the same centred face, significant R_corr, for ``confirm_s``."""
        cfg = self.cfg
        face_dir = self._fixation_sample(s)
        if face_dir is None:
            self.fix_tid, self.fix_dirs = None, []
        else:
            if self.fix_tid != s.percept.centre_face:
                self.fix_tid, self.fix_dirs = s.percept.centre_face, []
            self.fix_dirs.append(face_dir)
        self._enter(CollectorState.CONFIRM if self.fix_dirs else CollectorState.SEEK, s.t_end)
        if self.fix_dirs and len(self.fix_dirs) >= self.confirm_steps:
            # the face's world direction: mean of the confirming frames (unit vectors)
            az_w, el_w = mean_direction(self.fix_dirs)
            self._label(az_w, el_w)
            self._start_explore(s.t_end, az_w)
            return
        if s.t_end - self.onset_t > cfg.seek_timeout_s:
            self._drop_pending("timeout", s.t_end)
            return
        if s.t_end - self.last_active_t >= cfg.silence_drop_s:
            self._drop_pending("silence", s.t_end)
            return
        self._apply(s.action)

    def _fixation_sample(self, s: _Step):
        """World direction (az, el) of the centred face on this step when it may confirm the
        evidence (inside the image, and R_corr significant since the evidence began or, with the
        ``"cca"`` perception, the decision naming that face), else None."""
        p, obs, camera = s.percept, s.obs, self.camera
        if not (p.centred and p.centre_face is not None and obs.frames):
            return None
        last = obs.frames[-1]
        face = next((f for f in last.faces if int(f.track_id) == p.centre_face), None)
        inside = face is not None and face.box[0] > 0 and face.box[1] > 0 and \
            face.box[0] + face.box[2] < camera.width and face.box[1] + face.box[3] < camera.height
        if not inside:
            return None
        if p.speaker is not None:
            # the decision: calibrated over its windows, "nobody" when no face goes with the sound
            if p.speaker.who != p.centre_face:
                return None
        else:
            r = self.sig.test(p.centre_face, self.ring, s.t_end,
                              since=self.capture_t0 + self.cfg.min_evidence_lead_s)
            if r is None or not r.significant(self.cfg.alpha):
                return None
        return relative_direction(*box_direction(face.box, camera), pose_at(obs, last.t), (0.0, 0.0))

    def _label(self, az_w: float, el_w: float) -> None:
        """Label the pending evidence with the fixated face's world direction (through the gates)."""
        cfg = self.cfg
        for ev in self.pending:
            az, el = relative_direction(az_w, el_w, (0.0, 0.0), (ev.pan_deg, ev.tilt_deg))
            if cfg.max_label_azimuth_deg is not None and abs(az) > cfg.max_label_azimuth_deg:
                self._drop("out_of_range", 1)
                continue
            if self.gate is not None and self._inconsistent(ev, az):
                self._drop("inconsistent", 1)
                continue
            self.result.labelled.append(Evidence(ev.x, ev.t, ev.pan_deg, ev.tilt_deg, az, el, int(self.fix_tid),
                                                 ev.onset))
        self.pending = []

    def _inconsistent(self, ev: Evidence, az: float) -> bool:
        """Does the chunk's own GCC-PHAT azimuth disagree with the label (folded onto the front)?"""
        cfg = self.cfg
        a_est = self.gate.locate(ev.x.astype(np.float64), cfg.sr).azimuth_ego_deg
        fa, fe = float(mirror_to_front(az)), float(mirror_to_front(a_est))
        if cfg.consistency_mode == "itd":  # as far apart as the gate's angle is at the front
            return abs(math.sin(math.radians(fa)) - math.sin(math.radians(fe))) > \
                math.sin(math.radians(cfg.consistency_deg))
        return abs(fa - fe) > cfg.consistency_deg

    def _drop_pending(self, reason: str, t: float) -> None:
        self._drop(reason, len(self.pending))
        self.pending = []
        self._start_explore(t)

    def _drop(self, reason: str, n: int) -> None:
        self.result.dropped[reason] += n

    def _start_explore(self, t: float, face_world: float | None = None) -> None:
        """After a label or a drop: glance to a new pose (EXPLORE), or listen from here (IDLE)."""
        if not self.cfg.explore:
            self._enter(CollectorState.IDLE, t)
            return
        pan, tilt = self._glance_pose(face_world)
        self._move(pan, tilt)
        self.explore_target, self.explore_stalls = (pan, tilt), 0
        self._enter(CollectorState.EXPLORE, t)

    def _glance_pose(self, face_world: float | None) -> tuple[float, float]:
        cfg, rng, limits = self.cfg, self.rng, self.limits
        lo, hi = limits.yaw_min_deg, limits.yaw_max_deg
        pan = float(rng.uniform(lo, hi))
        if cfg.explore_mode == "edges":
            edge = hi if rng.random() < 0.5 else lo
            pan = float(edge - np.sign(edge) * rng.uniform(0.0, 0.3) * (hi - lo) / 2)
        if cfg.explore_mode == "away" and face_world is not None:
            # glance away from the face just confirmed (it often keeps talking): the next onset
            # is heard from 30-100 degrees off, where labels are rarest
            off = float(rng.uniform(30.0, 100.0))
            sides = [face_world - off, face_world + off]
            if rng.random() < 0.5:
                sides.reverse()
            best = max(sides, key=lambda p: -abs(p - np.clip(p, lo, hi)))
            pan = float(np.clip(best, lo, hi))
        tilt = float(np.clip(rng.uniform(-cfg.explore_tilt_deg, cfg.explore_tilt_deg),
                             limits.pitch_min_deg, limits.pitch_max_deg))
        return pan, tilt

    # ------------------------------------------------------------------------------ the head
    def _apply(self, action) -> None:
        d_pan, d_tilt = action_delta(int(action), self.ecfg)
        if d_pan or d_tilt:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", HeadLimitWarning)  # the controller steps into a limit
                self.robot.step_head(d_pan, d_tilt)

    def _move(self, pan: float, tilt: float) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HeadLimitWarning)  # poses within the limits; rounding at an edge
            self.robot.move(pan, tilt)


def collect_scene(robot, controller, *, config: CollectConfig = CollectConfig(), env_config=None,
                  perception=None, rng=None, t_offset: float = 0.0, max_seconds: float | None = None,
                  progress=None) -> SceneResult:
    """A :class:`Collector` on ``robot``, run for ``max_seconds`` (default: to a simulated scene's end).

    Parameters as :class:`Collector` and :meth:`Collector.run`; ``progress``: callable(seconds_done).
    """
    return Collector(robot, controller, config=config, env_config=env_config, perception=perception, rng=rng,
                     t_offset=t_offset).run(max_seconds=max_seconds, progress=progress)
