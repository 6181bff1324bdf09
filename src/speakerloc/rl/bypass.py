"""The bypass: the head turns straight to the deep localiser's estimate, no learned policy.

Once the robot has labelled enough of its own audio (:mod:`speakerloc.selfsup.collect`) and a
deep localiser has been trained on it (:mod:`speakerloc.localiser`), the RL policy's slow
search can be bypassed: at each speech onset the controller listens for ``chunk_s`` seconds with
the head still, asks the localiser for the talker's egocentric azimuth, and turns the head
straight to ``pan + azimuth`` at full neck speed (one ``pan_step_deg`` action per step, which
at the iCub's 30°/s and 0.2 s steps *is* full speed). Near the target it centres the face that
is nearest the image centre, like the scripted baseline. A new onset (a new talker) re-aims.

:class:`BypassController` follows the :class:`~speakerloc.rl.baselines.Controller` protocol
(``reset()``, ``act(obs, percept)``) and additionally needs the audio: it has an
``observe(observation)`` method fed with every robot :class:`~speakerloc.robot.base.Observation`.
:class:`~speakerloc.rl.full.AudioTap` does that for any robot (a transparent wrapper of its ``read``), and
:func:`evaluate_with_bypass` runs it next to other controllers on the same episodes as
:func:`speakerloc.rl.evaluate.evaluate` (same seeds, scenario, metrics: time to fixation,
success rate, refixation).

References
----------
Gonzalez-Billandon et al. (2020), Sec. IV-C (the trained localiser bypasses the policy).
"""

from __future__ import annotations

import math

import numpy as np

from ..config import HeadConfig
from ..errors import InputError
from ..localiser.infer import DeepLocaliser
from ..localiser.shipped import resolve_model
from .baselines import LEFT, NOTHING, RIGHT, _toward_nearest_face
from .env import EnvConfig
from .evaluate import evaluate
from .full import AudioTap, tap_factory

__all__ = ["BypassController", "AudioTap", "tap_factory", "evaluate_with_bypass"]


class BypassController:
    """Turn the head straight to the deep localiser's azimuth estimate at each speech onset.

    Parameters
    ----------
    model : str or Path
        ``"model:icub"``, ``"model:cortex"``, ``"icub"``, ``"cortex"`` or a model file
        (:func:`speakerloc.localiser.shipped.resolve_model`).
    chunk_s : float
        Audio (s) listened to, with the head still, before the estimate.
    pan_step_deg : float, optional
        Head step of one action (deg), the environment's ``pan_step_deg`` (default ``EnvConfig``'s).
    min_confidence : float
        Estimates with a lower localiser confidence are ignored (the controller keeps listening).

    Notes
    -----
    The localiser is full-circle; a target beyond the neck's range is clamped to the range
    (the camera then sees the side the talker is on, and the face-centring step finishes).
    """

    name = "bypass"

    def __init__(self, model="model:icub", *, chunk_s: float = 0.5, pan_step_deg: float | None = None,
                 min_confidence: float = 0.0, limits=None):
        if not (math.isfinite(chunk_s) and 0.05 <= chunk_s <= 5.0):
            raise InputError(f"chunk_s must be in [0.05, 5] s, got {chunk_s!r}")
        self.path = resolve_model(model)
        self.localiser = DeepLocaliser.load(self.path)
        self.chunk_s = float(chunk_s)
        self.pan_step_deg = float(pan_step_deg if pan_step_deg is not None else EnvConfig().pan_step_deg)
        self.min_confidence = float(min_confidence)
        self.limits = limits if limits is not None else HeadConfig()
        self.estimates: list[dict] = []
        self._y = np.zeros((2, 0))
        self._sr = None
        self._t_end = None
        self._track: list[tuple[float, float]] = []  # (t, pan)
        self.reset()

    def reset(self) -> None:
        # The audio buffer is kept: an episode's first read happens before its controller is
        # reset, and observe() starts afresh by itself when the stream's clock jumps.
        self._listen_from = None
        self._target = None

    # -- audio -------------------------------------------------------------------------------
    def observe(self, obs) -> None:
        """Take one robot Observation (its audio and head track)."""
        a = obs.audio
        y = np.asarray(a.samples, dtype=np.float64)
        if self._sr is not None and (int(a.sr) != self._sr or abs(float(a.t0) - self._t_end) > 2.0 / a.sr):
            self._y = np.zeros((2, 0))  # a gap (a new episode): start afresh
            self._track = []
        self._sr = int(a.sr)
        self._y = np.concatenate([self._y, y], axis=1)[:, -int(3.0 * self._sr):]
        self._t_end = float(a.t0) + y.shape[1] / self._sr
        for h in (obs.head_track or (obs.head,)):
            self._track.append((float(h.t), float(h.pan_deg)))
        self._track = [p for p in self._track if p[0] >= self._t_end - 3.0] or self._track[-1:]

    def _still_since(self, t0: float) -> bool:
        pans = [p for t, p in self._track if t >= t0 - 1e-9]
        return bool(pans) and (max(pans) - min(pans)) < 0.25

    def _estimate(self):
        n = int(round(self.chunk_s * self._sr))
        if self._y.shape[1] < n or not np.any(self._y[:, -n:]):
            return None
        est = self.localiser.locate(self._y[:, -n:], self._sr)
        if est.confidence < self.min_confidence:
            return None
        pan = float(np.mean([p for t, p in self._track if t >= self._t_end - self.chunk_s - 1e-9]))
        return est, pan

    # -- control -----------------------------------------------------------------------------
    def act(self, obs, percept) -> int:
        if self._sr is None:
            raise InputError("BypassController needs the audio: feed it with observe(observation) "
                             "(e.g. wrap the robot in speakerloc.rl.full.AudioTap)")
        if percept.speech_onset:
            self._listen_from = self._t_end - 0.2  # the onset step
            self._target = None
        if self._listen_from is not None and self._target is None:
            if self._t_end - self._listen_from + 1e-9 < self.chunk_s or not self._still_since(self._t_end - self.chunk_s):
                return NOTHING  # listen with the head still
            r = self._estimate()
            if r is None:
                return NOTHING
            est, pan = r
            target = float(np.clip(pan + est.azimuth_ego_deg, self.limits.yaw_min_deg, self.limits.yaw_max_deg))
            self._target = target
            self.estimates.append({"t": self._t_end, "azimuth_ego_deg": est.azimuth_ego_deg, "pan_deg": pan,
                                   "target_pan_deg": target, "confidence": est.confidence})
        if self._target is not None:
            d = self._target - float(percept.head[0])
            if abs(d) > self.pan_step_deg / 2:
                return LEFT if d > 0 else RIGHT
            self._target = None
            self._listen_from = None
        if percept.centred:
            return NOTHING
        return _toward_nearest_face(percept)


def evaluate_with_bypass(
    bypass: BypassController,
    controllers: dict | None = None,
    *,
    episodes: int = 20,
    seed: int = 0,
    scenario="eval",
    env_config=None,
    progress=None,
    keep_records: bool = False,
) -> dict:
    """Evaluate the bypass next to other controllers on the same full-fidelity episodes.

    :func:`speakerloc.rl.evaluate.evaluate` at full fidelity (episodes ``seed .. seed+episodes-1``),
    whose simulated robot is wrapped in an :class:`~speakerloc.rl.full.AudioTap` so that the bypass hears.

    Returns
    -------
    dict
        ``{name: metrics}``, the bypass under ``"bypass"``, plus ``wall_s`` per controller.
    """
    cfg = env_config if env_config is not None else EnvConfig()
    if abs(cfg.pan_step_deg - bypass.pan_step_deg) > 1e-9:
        raise InputError(f"the bypass steps {bypass.pan_step_deg}° but the environment {cfg.pan_step_deg}°")
    # evaluate() taps the episode's robot for every controller that listens (has `observe`)
    out = evaluate({"bypass": bypass, **(controllers or {})}, episodes=episodes, seed=seed, fidelity="full",
                   scenario=scenario, env_config=cfg, progress=progress, keep_records=keep_records)
    out["bypass"]["model"] = str(bypass.path)
    return out
