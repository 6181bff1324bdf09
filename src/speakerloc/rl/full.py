"""The full-fidelity world: a simulated robot in a rendered scene, seen through the real perception.

Per episode: the :class:`~speakerloc.rl.scenario.EpisodeSpec` becomes a
:class:`~speakerloc.world.scene.Scene` of real voices and real faces
(:func:`~speakerloc.rl.scenario.build_scene`), a :class:`~speakerloc.robot.sim.SimRobot` renders
what its ears hear (binaural, room, noise) and what its camera sees (face boxes, real mouth
tracks), and a :class:`~speakerloc.perception.Perception` turns each step's Observation into a
Percept. Only the Robot protocol is used here (``read``, ``step_head``, ``head``, ``close``): the
ground truth is reached by the evaluation's metrics through ``world.robot``, never by this path.

Several controllers evaluated on the same episode share the scene and its acoustic renderer
(whose responses are cached per head pose), which makes the second and third runs cheaper.
"""

from __future__ import annotations

import warnings

from ..config import CameraConfig, HeadConfig
from ..perception import Perception
from .env import EnvConfig
from .scenario import EpisodeSpec, build_scene


class FullWorld:
    """Binaural rendering -> real attention pipeline -> real mouth tracks.

    Parameters
    ----------
    config : EnvConfig, optional
    camera : CameraConfig, optional
    limits : HeadConfig, optional
    head : str
        Acoustic head of the simulator (``"icub"``: the free-field pair in the room).
    robot_factory : callable, optional
        ``robot_factory(scene, spec, renderer) -> Robot``; default a SimRobot. Tests use it to
        wrap the robot.
    yaw_step_deg : float
        Head-pose quantisation of the renderer's cached room responses (deg): 2° keeps the ITD
        error under 1° of azimuth and halves the responses a moving head needs.
    """

    def __init__(self, *, config: EnvConfig | None = None, camera: CameraConfig | None = None,
                 limits: HeadConfig | None = None, head: str = "icub", robot_factory=None,
                 yaw_step_deg: float = 2.0):
        self.config = config if config is not None else EnvConfig()
        self.camera = camera if camera is not None else CameraConfig()
        self.limits = limits if limits is not None else HeadConfig()
        self.head = head
        self.yaw_step_deg = float(yaw_step_deg)
        self.robot_factory = robot_factory
        self.robot = None
        self.perception: Perception | None = None
        self._cache_key = None
        self._cache = None

    def _scene(self, spec: EpisodeSpec):
        from ..world.acoustics import make_renderer

        key = (spec.seed, spec.duration_s, spec.people, spec.turns)
        if self._cache_key != key:
            scene = build_scene(spec)
            self._cache = (scene, make_renderer(scene, self.head, yaw_step_deg=self.yaw_step_deg))
            self._cache_key = key
        return self._cache

    def reset(self, spec: EpisodeSpec, *, seed: int | None = None):
        """Start an episode; returns the Percept after the first ``step_s`` of sensing."""
        from ..robot.sim import SimRobot

        if self.robot is not None:
            self.robot.close()
        scene, renderer = self._scene(spec)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if self.robot_factory is not None:
                self.robot = self.robot_factory(scene, spec, renderer)
            else:
                self.robot = SimRobot(scene, head=renderer, camera=self.camera, limits=self.limits,
                                      pan_deg=spec.pan0_deg, tilt_deg=spec.tilt0_deg)
        if self.perception is None:
            self.perception = Perception.for_body(scene.sr, robot=self.robot, env_config=self.config)
        else:
            self.perception.reset()
        return self.perception.update(self.robot.read(self.config.step_s))

    def step(self, d_pan: float, d_tilt: float):
        """Command a relative head move, sense for ``step_s``; returns the Percept."""
        with warnings.catch_warnings():
            # the policy may push against the neck limits: the clamp is the expected behaviour
            warnings.simplefilter("ignore")
            if d_pan or d_tilt:
                self.robot.step_head(d_pan, d_tilt)
            obs = self.robot.read(self.config.step_s)
        return self.perception.update(obs)

    def close(self):
        if self.robot is not None:
            self.robot.close()
