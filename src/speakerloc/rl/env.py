"""The Gymnasium environment of the head policy: state S, actions A, reward R = R_face + R_corr.

Observation O_t (one step, the paper's notation) is the concatenation of

- ``V_t`` (5,): one-hot of the fuzzy location of the loudest source (Bayesian map peak, ego
  frame); all zeros when the robot hears no speech during the step;
- ``M_t`` (rows·cols,): the face grid, 1 where a face is;
- ``Θ_t`` (2,): pan and tilt scaled to [-1, 1] over the neck's range;
- ``C_t`` (1,), with ``observe_corr`` (default): R_corr of the centred face (0 when no face is
  centred or R_corr is undefined). This is an addition to the paper's state. Measured on the
  full pipeline (real attention, RT60 0.3 s, SNR 10 dB; ``models/policy/errormodel.json``), the
  fuzzy location is right in only about 28% of the steps while someone talks and absent in 43%,
  so V alone cannot tell a talking face from a silent one once it is centred; R_corr, which the
  robot computes anyway for the reward, can.

The state S_t stacks the last ``stack`` observations (oldest first), flattened.

Actions (``Discrete(5)``): 0 nothing, 1 left (+pan), 2 up (+tilt), 3 down, 4 right (-pan), each a
relative head command of ``pan_step_deg`` / ``tilt_step_deg`` at the head's own speed; the step
lasts ``step_s`` seconds of sensing.

Reward (computed from the :class:`~speakerloc.perception.Percept` only, i.e. from what the robot
senses): when a face is centred, ``r_face`` plus ``corr_weight * R_corr`` of that face (Pearson
r over the last ``corr_window_s`` seconds, from :mod:`speakerloc.sync`; 0 when undefined);
otherwise ``-step_cost``; every move costs ``move_cost`` more. R_corr is *not* clipped at 0: a
silent face's r is noise around 0, and clipping would turn that noise into a positive reward for
staring at the wrong face. With the ``"cca"`` perception (``EnvConfig.sync``), whose Percept
carries the sequential decision of who is talking (:mod:`speakerloc.sync.decision`), R_corr of
the centred face is the decision's posterior that this face talks (0..1: it integrates the
calibrated synchrony of the windows and says "nobody" when no face goes with the sound), and the
centred face counts as a perceived talker when the decision names it (:func:`centred_talks`).

Shaping: an earlier version paid R on every step of an episode that *ended* on fixation, and the
agent learned to avoid ending it. Here the task is *continuing*: fixation never terminates the
episode, holding the talker centred keeps paying, and the time limit ends it as ``truncated``
(``terminated`` is always False). Speaker changes then matter: the old talker's face stops paying
R_corr and the agent must move to the new one. ``info["is_success"]`` is True once the robot has
*perceived* a fixation of a talking face (a centred face with R_corr >= ``success_r``), so
Stable-Baselines3's success-rate logging works; the ground-truth metrics live in
:mod:`speakerloc.rl.evaluate`.

Two fidelities behind one interface (a *world*: ``reset(spec) -> Percept``,
``step(d_pan, d_tilt) -> Percept``): :class:`~speakerloc.rl.fast.FastWorld` (no audio, the
attention and R_corr drawn from a measured error model: training) and
:class:`~speakerloc.rl.full.FullWorld` (binaural rendering, the real attention pipeline, real
mouth tracks: evaluation).

References
----------
Gonzalez-Billandon et al. (2020), Sec. III-C (state, actions, R = R_face + R_corr).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

from ..config import ATTENTION, AttentionConfig, CameraConfig, HeadConfig
from ..errors import InputError
from ..fuzzy import LOCATIONS
from ..perception import CORR_WINDOW_S, SYNC_METHODS
from ..vision.grid import GRID
from .scenario import EpisodeSpec, ScenarioConfig, draw_episode, preset

#: The five fuzzy locations, in one-hot order (azimuth positive = left).
LABELS = LOCATIONS
#: Action names, in index order.
ACTIONS = ("nothing", "left", "up", "down", "right")
N_ACTIONS = len(ACTIONS)


@dataclass(frozen=True)
class EnvConfig:
    """Everything that shapes the environment (besides the episodes' distribution).

    Attributes
    ----------
    step_s : float
        Sensing time per step (s).
    pan_step_deg, tilt_step_deg : float
        Head command per left/right and up/down action (deg). 6° in 0.2 s is the iCub's 30°/s.
    stack : int
        Observations stacked into the state (the paper's window t).
    grid : (int, int)
        Face grid (columns, rows).
    r_face : float
        Reward for a centred face.
    corr_weight : float
        Weight of R_corr (Pearson r of the centred face's mouth with the speech envelope).
    step_cost : float
        Penalty per step without a centred face.
    move_cost : float
        Penalty per head move.
    corr_window_s : float
        Window (s) of R_corr.
    success_r : float
        R_corr from which a centred face counts as a perceived talker (``info["is_success"]``).
    observe_corr : bool
        Append the centred face's R_corr to O_t (see the module docstring).
    sync : str
        Who-is-talking measure of the perception (:class:`~speakerloc.perception.Perception`'s
        ``sync``: ``"cca"``, the default, ``"lagged"`` or ``"paper"``). ``"cca"`` became the
        default when it proved the better teacher downstream (``benchmarks/teacher_downstream.py``:
        the collection's wrong-person labels 14.7 -> 3.9 %, labels per simulated minute 8.2 ->
        12.8, the shipped policy's success and re-fixation unchanged); policies saved before keep
        the measure they were trained with unless a command's ``--sync`` says otherwise.
    attention : AttentionConfig
        The audio attention of the perception (:class:`speakerloc.config.AttentionConfig`), saved
        with every policy and written to every run's ``config.json``.
    """

    step_s: float = 0.2
    pan_step_deg: float = 6.0
    tilt_step_deg: float = 6.0
    stack: int = 6
    grid: tuple[int, int] = GRID
    r_face: float = 0.05
    corr_weight: float = 2.0
    step_cost: float = 0.05
    move_cost: float = 0.01
    corr_window_s: float = CORR_WINDOW_S
    success_r: float = 0.2
    observe_corr: bool = True
    sync: str = "cca"
    attention: AttentionConfig = ATTENTION

    def __post_init__(self):
        if not (math.isfinite(self.step_s) and 0.04 <= self.step_s <= 2.0):
            raise InputError(f"step_s must be in [0.04, 2] s, got {self.step_s}")
        if not (self.pan_step_deg > 0 and self.tilt_step_deg > 0):
            raise InputError(f"head steps must be > 0 deg, got {self.pan_step_deg}, {self.tilt_step_deg}")
        if not (isinstance(self.stack, int) and self.stack >= 1):
            raise InputError(f"stack must be an integer >= 1, got {self.stack!r}")

    @property
    def obs_size(self) -> int:
        """Size of one step's observation O_t."""
        return len(LABELS) + self.grid[0] * self.grid[1] + 2 + int(self.observe_corr)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EnvConfig:
        d = dict(d)
        if "grid" in d:
            d["grid"] = tuple(d["grid"])
        # policies saved before the attention was recorded ran the loop's default one
        d["attention"] = AttentionConfig.from_dict(d.get("attention"))
        # and those saved before the measure was recorded were trained with the paper's R_corr
        d.setdefault("sync", "lagged")
        return cls(**d)


def with_sync(cfg: EnvConfig, sync: str) -> EnvConfig:
    """``cfg`` with the perception's who-is-talking measure ``sync`` (see :class:`EnvConfig`).

    Raises
    ------
    InputError
        ``sync`` is not one of :data:`speakerloc.perception.SYNC_METHODS`.
    """
    from dataclasses import replace

    if sync not in SYNC_METHODS:
        raise InputError(f"--sync {sync!r}: expected one of {', '.join(SYNC_METHODS)}")
    return replace(cfg, sync=sync)


def action_delta(action: int, cfg: EnvConfig) -> tuple[float, float]:
    """Head command (d_pan, d_tilt) in degrees of an action index."""
    a = int(action)
    if not 0 <= a < N_ACTIONS:
        raise InputError(f"action must be an integer in 0..{N_ACTIONS - 1} {ACTIONS}, got {action!r}")
    return ((0.0, 0.0), (cfg.pan_step_deg, 0.0), (0.0, cfg.tilt_step_deg),
            (0.0, -cfg.tilt_step_deg), (-cfg.pan_step_deg, 0.0))[a]


def encode(percept, cfg: EnvConfig, limits: HeadConfig) -> np.ndarray:
    """One step's observation O_t = (V_t, M_t, Θ_t[, C_t]), float32 in [-1, 1], shape (obs_size,)."""
    out = np.zeros(cfg.obs_size, dtype=np.float32)
    nl = len(LABELS)
    if percept.speech_active:
        out[:nl] = percept.location
    m = np.asarray(percept.face_grid)
    cols, rows = cfg.grid
    if m.shape != (rows, cols):
        raise InputError(f"face grid has shape {m.shape}, expected (rows, cols) = {(rows, cols)}")
    k = nl + rows * cols
    out[nl:k] = m.ravel()
    pan, tilt = percept.head
    out[k] = _scale(pan, limits.yaw_min_deg, limits.yaw_max_deg)
    out[k + 1] = _scale(tilt, limits.pitch_min_deg, limits.pitch_max_deg)
    if cfg.observe_corr:
        out[k + 2] = centred_corr(percept)[1]
    return out


class StateStack:
    """The stacked state S_t of :class:`SpeakerEnv` (oldest observation first), built outside the
    env from Percepts: what a controller driving a real or simulated body sees."""

    def __init__(self, env_config: EnvConfig, limits: HeadConfig):
        self.cfg, self.limits = env_config, limits
        self.frames: list[np.ndarray] = []

    def push(self, percept) -> np.ndarray:
        o = encode(percept, self.cfg, self.limits)
        if not self.frames:
            self.frames = [np.zeros_like(o) for _ in range(self.cfg.stack - 1)]
        self.frames = (self.frames + [o])[-self.cfg.stack:]
        return np.concatenate(self.frames).astype(np.float32, copy=False)


def _scale(v: float, lo: float, hi: float) -> float:
    return float(np.clip(2.0 * (v - lo) / (hi - lo) - 1.0, -1.0, 1.0))


def centred_corr(percept) -> tuple[bool, float]:
    """(a face is centred, R_corr of that face — 0.0 when undefined).

    With a decision in the Percept (``Percept.speaker``, the ``"cca"`` perception), R_corr is
    the decision's posterior that the centred face talks.
    """
    if not percept.centred or percept.centre_face is None:
        return False, 0.0
    d = getattr(percept, "speaker", None)
    if d is not None:
        return True, float(np.clip(d.posterior.get(percept.centre_face, 0.0), 0.0, 1.0))
    r, defined = percept.r_corr.get(percept.centre_face, (0.0, False))
    return True, (float(np.clip(r, -1.0, 1.0)) if defined else 0.0)


def centred_talks(percept, cfg: EnvConfig) -> bool:
    """Is a centred face perceived as the talker? The decision names it (``"cca"``), or its
    R_corr is at least ``cfg.success_r`` (the paper's measures)."""
    centred, r = centred_corr(percept)
    if not centred:
        return False
    d = getattr(percept, "speaker", None)
    if d is not None:
        return d.who == percept.centre_face
    return r >= cfg.success_r


def reward(percept, moved: bool, cfg: EnvConfig) -> float:
    """R = R_face + R_corr of the step (see the module docstring), minus the move cost."""
    centred, r = centred_corr(percept)
    out = cfg.r_face + cfg.corr_weight * r if centred else -cfg.step_cost
    return float(out - (cfg.move_cost if moved else 0.0))


class SpeakerEnv(gym.Env):
    """Turn the head toward whoever is talking.

    Parameters
    ----------
    world : object
        ``FastWorld`` or ``FullWorld`` (anything with ``reset(spec) -> Percept``,
        ``step(d_pan, d_tilt) -> Percept``, ``limits`` and ``camera``).
    scenario : ScenarioConfig or str
        Distribution of episodes (a preset name: "train", "eval", "hard").
    config : EnvConfig, optional
    episodes : sequence of int, optional
        Fixed episode seeds, cycled through in order (evaluation); default: drawn from the
        ``reset(seed=...)`` generator.
    """

    metadata = {"render_modes": []}

    def __init__(self, world, *, scenario: ScenarioConfig | str = "train", config: EnvConfig | None = None,
                 episodes=None):
        super().__init__()
        self.world = world
        self.scenario = preset(scenario)
        self.config = config if config is not None else EnvConfig()
        self.limits: HeadConfig = world.limits
        self.camera: CameraConfig = world.camera
        n = self.config.stack * self.config.obs_size
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(N_ACTIONS)
        self._episodes = None if episodes is None else [int(s) for s in episodes]
        self._k = 0
        self._frames: list[np.ndarray] = []
        self.percept = None
        self.episode: EpisodeSpec | None = None
        self._steps = 0
        self._max_steps = 0
        self._success = False

    # ---------------------------------------------------------------------------------------
    def _state(self) -> np.ndarray:
        return np.concatenate(self._frames).astype(np.float32, copy=False)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "spec" in options:
            spec = options["spec"]
        elif "episode" in options:
            spec = draw_episode(int(options["episode"]), self.scenario,
                                pan_limits=(self.limits.yaw_min_deg, self.limits.yaw_max_deg))
        elif self._episodes is not None:
            spec = draw_episode(self._episodes[self._k % len(self._episodes)], self.scenario,
                                pan_limits=(self.limits.yaw_min_deg, self.limits.yaw_max_deg))
            self._k += 1
        else:
            s = int(self.np_random.integers(2**31 - 1))
            spec = draw_episode(s, self.scenario, pan_limits=(self.limits.yaw_min_deg, self.limits.yaw_max_deg))
        self.episode = spec
        self.percept = self.world.reset(spec, seed=int(self.np_random.integers(2**31 - 1)))
        o = encode(self.percept, self.config, self.limits)
        self._frames = [np.zeros_like(o) for _ in range(self.config.stack - 1)] + [o]
        self._steps = 0
        # the first read consumed one step; the scene must still hold each later step entirely
        self._max_steps = int(math.floor(spec.duration_s / self.config.step_s + 1e-6)) - 1
        self._success = False
        return self._state(), {"t": self.percept.t, "is_success": False}

    def step(self, action):
        if self.percept is None:
            raise InputError("call reset() before step()")
        a = int(action)
        d_pan, d_tilt = action_delta(a, self.config)
        self.percept = self.world.step(d_pan, d_tilt)
        o = encode(self.percept, self.config, self.limits)
        self._frames = self._frames[1:] + [o]
        self._steps += 1
        r = reward(self.percept, a != 0, self.config)
        centred, rc = centred_corr(self.percept)
        if centred_talks(self.percept, self.config):
            self._success = True
        truncated = self._steps >= self._max_steps
        info = {"t": self.percept.t, "is_success": self._success, "centred": centred, "r_corr": rc}
        return self._state(), r, False, truncated, info

    def close(self):
        close = getattr(self.world, "close", None)
        if close is not None:
            close()
