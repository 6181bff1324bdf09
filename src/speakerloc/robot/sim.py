"""The simulated robot: the :class:`~speakerloc.robot.base.Robot` interface backed by the world.

``SimRobot`` renders what the iCub would hear (binaural, 48 kHz) and see (face boxes and mouth
areas at 25 frames/s) in a :class:`~speakerloc.world.scene.Scene`, while its neck obeys the
iCub's limits and speed. Time advances only with :meth:`SimRobot.read`; head commands take
effect at the current simulated time and the head keeps moving during the next reads.

Ground truth (who speaks, where everyone is in world and ego coordinates) is NOT part of the
Observation. It lives in a separate :class:`GroundTruth` object, reached through
``sim.ground_truth`` (or ``sim.truth(t)``), for evaluation only: a policy or the data collector
must never call it, and tests prove so by wrapping it.

Fast mode: ``SimRobot(scene, render_audio=False)`` skips the acoustics entirely; every
Observation then carries *silence of the right length* (zeros, shape (2, n), same ``sr`` and
``t0``) so downstream shapes and clocks stay valid, and an RL trainer replaces the audio pipeline
with an attention error model fed from :class:`GroundTruth`. Camera frames and head motion are
simulated as usual (they are cheap).
"""

from __future__ import annotations

import math

import numpy as np

from ..audio.headmodel import FreeFieldHead
from ..config import CameraConfig, HeadConfig
from ..errors import InputError, RobotError
from ..world.acoustics import Renderer, SceneAudio, make_renderer
from ..world.camera import Camera
from ..world.head import HeadKinematics
from ..world.scene import Scene, SceneState
from .base import AudioChunk, HeadPose, Observation


class GroundTruth:
    """Evaluation-only truth of a simulated run: who speaks and where, for any time.

    Parameters
    ----------
    scene : Scene
    head : HeadKinematics
        The robot's head trajectory (past and planned poses).
    """

    def __init__(self, scene: Scene, head: HeadKinematics):
        self._scene, self._head = scene, head

    def at(self, t: float) -> SceneState:
        """Who speaks at ``t`` (s) and each person's world and ego direction for the head pose then."""
        pan, tilt = (float(v) for v in self._head.pose_at(float(t)))
        return self._scene.state(float(t), pan, tilt)

    def speaking(self, t) -> np.ndarray:
        """Bool array (people,) or (n, people): who speaks, heard, at time(s) ``t``."""
        return self._scene.speaking(t)

    def talking(self, t) -> np.ndarray:
        """Bool array (people,) or (n, people): whose mouth moves with speech at time(s) ``t``,
        heard or not (muted screens and whisperers too: talking and not speaking = not heard)."""
        return self._scene.talking(t)

    def voice_level(self, t0: float, t1: float) -> np.ndarray:
        """RMS (full scale, before distance and head) of each person's dry voice over ``[t0, t1)`` s.

        Turn-level truth says a person holds the floor; this says whether their voice actually
        carries energy in a window (real speech has pauses between words). A voice at its normal
        level reads :data:`speakerloc.world.voices.LEVEL_RMS`.
        """
        sr = self._scene.sr
        n0, n1 = int(round(t0 * sr)), int(round(t1 * sr))
        if n1 <= n0:
            raise InputError(f"window [{t0}, {t1}) s is empty")
        return np.array([
            0.0 if self._scene.is_silent(i, n0, n1) else float(np.sqrt(np.mean(self._scene.dry(i, n0, n1) ** 2)))
            for i in range(len(self._scene.people))
        ])

    def turns(self) -> list[dict]:
        """The schedule: one dict per turn (person, name, start, end in s, heard), in time order.

        ``heard`` is False for the talkers nobody hears (a whisperer's bursts, a muted screen's
        whole scene): their mouths move with speech, but they are not who is talking."""
        ppl = self._scene.people
        out = [
            {"person": tr.person, "name": ppl[tr.person].name,
             "start": float(tr.start), "end": float(tr.end), "heard": ppl[tr.person].speaks}
            for tr in sorted(self._scene.turns, key=lambda x: x.start)
        ]
        for i, p in enumerate(ppl):
            if p.mode in ("continuous", "muted"):
                out.append({"person": i, "name": p.name, "start": 0.0, "end": float(self._scene.duration_s),
                            "heard": p.speaks})
        return sorted(out, key=lambda d: d["start"])

    def people(self) -> list[dict]:
        """Static description of everyone: name, kind, world direction and distance."""
        return [
            {"person": i, "name": p.name, "mode": p.mode, "has_face": p.has_face,
             "azimuth_world": float(p.azimuth_deg), "elevation_world": float(p.elevation_deg),
             "distance_m": float(p.distance_m), "voice": p.talker.source if p.talker else None,
             "heard": p.speaks, "level_db": float(p.level_db)}
            for i, p in enumerate(self._scene.people)
        ]

    def head_pose(self, t) -> np.ndarray:
        """Head (pan, tilt) in degrees at time(s) ``t``."""
        return self._head.pose_at(t)


class SimRobot:
    """A simulated iCub head in a scene.

    Parameters
    ----------
    scene : Scene
    head : str, path, HRIRSet or Renderer
        ``"icub"`` (free-field pair 0.145 m, image-source room), a SOFA path or HRIRSet
        (measured head; plus image-source reflections when the room reverberates), or a ready
        :class:`~speakerloc.world.acoustics.Renderer` of this scene.
    render_audio : bool
        ``False`` skips the acoustics: audio chunks are zeros of the right length (fast RL mode).
    camera : CameraConfig, optional
    limits : HeadConfig, optional
    pan_deg, tilt_deg : float
        Initial head pose.
    yaw_step_deg : float
        Pose quantisation of the cached responses (deg).
    """

    def __init__(
        self,
        scene: Scene,
        *,
        head="icub",
        render_audio: bool = True,
        camera: CameraConfig | None = None,
        limits: HeadConfig | None = None,
        pan_deg: float = 0.0,
        tilt_deg: float = 0.0,
        yaw_step_deg: float = 1.0,
    ):
        if not isinstance(scene, Scene):
            raise InputError(f"scene must be a speakerloc.world.Scene, got {type(scene).__name__}")
        self.scene = scene
        self.camera = camera if camera is not None else CameraConfig()
        self._camera = Camera(self.camera)
        self._kin = HeadKinematics(limits, pan_deg=pan_deg, tilt_deg=tilt_deg, t0=0.0)
        self.limits = self._kin.limits
        self.render_audio = bool(render_audio)
        self.sr = scene.sr
        self._renderer: Renderer | None = None
        self._audio: SceneAudio | None = None
        if self.render_audio:
            self._renderer = head if isinstance(head, Renderer) else make_renderer(
                scene, head, yaw_step_deg=yaw_step_deg)
            self._audio = SceneAudio(scene, self._renderer)
        self._head_spec = head
        self._n = 0
        self._end = int(round(scene.duration_s * scene.sr))
        self._closed = False
        self._truth = GroundTruth(scene, self._kin)

    # ---- clock ------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Current simulated time (s)."""
        return self._n / self.sr

    @property
    def remaining(self) -> float:
        """Seconds left in the scene."""
        return (self._end - self._n) / self.sr

    @property
    def renderer(self) -> Renderer | None:
        """The acoustic renderer (``None`` in fast mode)."""
        return self._renderer

    def head_model(self):
        """ITD model of the simulated head (free-field pair or the measured set's own ITDs)."""
        if self._renderer is None:
            return FreeFieldHead()
        return self._renderer.head_model()

    # ---- Robot interface --------------------------------------------------------------------
    def _check_open(self):
        if self._closed:
            raise RobotError("the simulated robot is closed")

    def read(self, seconds: float) -> Observation:
        """Sense for ``seconds``: binaural audio, the camera frames, and the head's track.

        Raises
        ------
        InputError
            ``seconds`` not a positive finite number.
        RobotError
            Closed robot, or the scene ends before ``seconds`` have passed.
        """
        self._check_open()
        try:
            s = float(seconds)
        except (TypeError, ValueError) as exc:
            raise InputError(f"seconds must be a number, got {seconds!r}") from exc
        if not (math.isfinite(s) and s > 0):
            raise InputError(f"seconds must be > 0 and finite, got {seconds!r}")
        n0 = self._n
        n1 = n0 + int(round(s * self.sr))
        if n1 == n0:
            raise InputError(f"seconds={s} is shorter than one sample at {self.sr} Hz")
        if n1 > self._end:
            raise RobotError(
                f"the scene ends at {self.scene.duration_s:.2f} s; cannot read {s:.3f} s from "
                f"t={self.t:.3f} s ({self.remaining:.3f} s left)"
            )
        if self.render_audio:
            y = self._audio.render(n0, n1, self._kin.pose_at)
            np.clip(y, -1.0, 1.0, out=y)
        else:
            y = np.zeros((2, n1 - n0))
        t0, t1 = n0 / self.sr, n1 / self.sr
        ft = self._camera.frame_times(t0, t1)
        poses = self._kin.pose_at(ft) if ft.size else np.zeros((0, 2))
        frames = tuple(self._camera.observe(self.scene, float(t), float(p), float(q))
                       for t, (p, q) in zip(ft, poses, strict=True))
        track_t = np.unique(np.r_[t0, ft, t1])
        track = tuple(HeadPose(float(p), float(q), float(t))
                      for t, (p, q) in zip(track_t, self._kin.pose_at(track_t), strict=True))
        self._n = n1
        return Observation(
            audio=AudioChunk(samples=y, sr=self.sr, t0=t0),
            frames=frames,
            head=track[-1],
            head_track=track,
            camera=self.camera,
        )

    def move(self, pan_deg: float, tilt_deg: float) -> None:
        """Command an absolute pose (deg); clamped to the limits with a HeadLimitWarning."""
        self._check_open()
        self._kin.command(pan_deg, tilt_deg, self.t)

    def step_head(self, d_pan_deg: float, d_tilt_deg: float) -> None:
        """Command a pose relative to the current one (deg)."""
        self._check_open()
        now = self.head()
        p, q = now.pan_deg, now.tilt_deg
        try:
            dp, dq = float(d_pan_deg), float(d_tilt_deg)
        except (TypeError, ValueError) as exc:
            raise InputError(f"head steps must be numbers of degrees, got {d_pan_deg!r}, {d_tilt_deg!r}") from exc
        self._kin.command(p + dp, q + dq, self.t)

    def head(self) -> HeadPose:
        """The head pose now."""
        p, q = (float(v) for v in self._kin.pose_at(self.t))
        return HeadPose(p, q, self.t)

    def close(self) -> None:
        """Stop the head where it is; later reads and commands raise RobotError."""
        if not self._closed:
            p, q = (float(v) for v in self._kin.pose_at(self.t))
            self._kin.command(p, q, self.t)
            self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- evaluation only --------------------------------------------------------------------
    @property
    def ground_truth(self) -> GroundTruth:
        """Evaluation-only truth (who speaks, where). Never give it to a policy or collector."""
        return self._truth

    def truth(self, t: float | None = None) -> SceneState:
        """Shortcut for ``sim.ground_truth.at(t)`` (``t`` defaults to now)."""
        return self._truth.at(self.t if t is None else t)
