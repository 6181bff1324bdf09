"""Any body as the world of the environment: PPO training continued on the real robot.

:class:`RobotWorld` is the third world of :class:`~speakerloc.rl.env.SpeakerEnv`, beside the
fast world (:mod:`speakerloc.rl.fast`) and the full-fidelity simulator
(:class:`~speakerloc.rl.full.FullWorld`): it runs the same step on whatever
:class:`~speakerloc.robot.base.Robot` it is given (``speakerloc train-policy --robot yarp``, the
paper's domain adaptation).
"""

from __future__ import annotations

import warnings

from ..errors import HeadLimitWarning
from ..perception import Perception
from ..robot.base import Observation
from .env import EnvConfig

__all__ = ["RobotWorld"]


class RobotWorld:
    """Any :class:`~speakerloc.robot.base.Robot` as the *world* of :class:`~speakerloc.rl.env.SpeakerEnv`.

    ``SpeakerEnv(RobotWorld(make_robot("yarp")), config=cfg)`` is an environment on the real
    body: an episode's spec (drawn by the env from its scenario) only sets the episode length
    (``spec.duration_s``); where the people are is up to the room. ``reset`` forgets the
    perception (a new episode) and, with ``home``, sends the head to a pose first; ``step`` is
    :meth:`speakerloc.rl.full.FullWorld.step`. There is no ground truth: the reward is the
    env's own, from the percept (R_face + R_corr), which is what makes training on the robot
    possible at all.

    Parameters
    ----------
    robot : Robot
    config : EnvConfig, optional
    home : (pan, tilt) or None
        Pose (deg) the head is sent to at each reset; ``None`` starts where it is.
    settle_s : float
        Sensing (s) discarded after the home move, while the head travels.
    """

    def __init__(self, robot, *, config=None, home: tuple[float, float] | None = (0.0, 0.0),
                 settle_s: float = 1.0):
        self.robot = robot
        self.config = config if config is not None else EnvConfig()
        self.camera = robot.camera
        self.limits = robot.limits
        self.home = home
        self.settle_s = float(settle_s)
        self.perception = None

    def _percept(self, obs: Observation):
        if self.perception is None or self.perception.sr != int(obs.audio.sr):
            self.perception = Perception.for_body(int(obs.audio.sr), robot=self.robot, env_config=self.config)
        return self.perception.update(obs)

    def reset(self, spec=None, *, seed: int | None = None):
        """Start an episode; returns the Percept after the first ``step_s`` of sensing."""
        if self.home is not None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", HeadLimitWarning)  # a home pose beyond the limits is clamped
                self.robot.move(*self.home)
            if self.settle_s > 0:
                self.robot.read(self.settle_s)
        if self.perception is not None:
            self.perception.reset()
        return self._percept(self.robot.read(self.config.step_s))

    def step(self, d_pan: float, d_tilt: float):
        """Command a relative head move, sense for ``step_s``; returns the Percept."""
        if d_pan or d_tilt:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", HeadLimitWarning)  # pushing against the neck limits is expected
                self.robot.step_head(d_pan, d_tilt)
        return self._percept(self.robot.read(self.config.step_s))

    def close(self):
        self.robot.close()
