"""The policy's training configuration: every hyper-parameter of a run in one dataclass.

It lives apart from :mod:`speakerloc.rl.train` because the policy file format
(:mod:`speakerloc.rl.policyfile`) stores it and training writes that format: both import it
from here (no circle). :mod:`speakerloc.rl.train` re-exports it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ..errors import InputError, ModelMismatchError
from .env import EnvConfig
from .scenario import ScenarioConfig, preset

__all__ = ["TrainConfig"]


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of a training run (all of them).

    Attributes
    ----------
    algo : str
        ``"ppo"`` or ``"dqn"``.
    total_steps : int
        Environment steps (summed over the parallel environments).
    n_envs : int
        Parallel fast environments (one process; they share the policy's forward pass).
    seed : int
    learning_rate, gamma, gae_lambda, ent_coef, clip_range : float
    n_steps, batch_size, n_epochs : int
        PPO rollout length per environment, minibatch size, epochs per update.
    net_arch : tuple of int
        Hidden layers of the policy and value networks.
    buffer_size, learning_starts, exploration_fraction : int, int, float
        DQN only.
    checkpoint_every : int
        Steps between checkpoints.
    bc_steps, bc_epochs : int
        Warm start (PPO only): before reinforcement learning, clone the scripted controller's
        actions on ``bc_steps`` fast-world steps for ``bc_epochs`` epochs (cross-entropy on the
        policy's action distribution). 0 = start from scratch. The fuzzy location measured on
        the real attention is noisy enough (right in ~28% of talking steps) that PPO alone was
        slow to learn to follow it; cloning the rule "turn toward L" first, then improving on it
        by RL, reached the rule's success rate with a shorter time to fixation.
    env : EnvConfig
    scenario : ScenarioConfig
    """

    algo: str = "ppo"
    total_steps: int = 300_000
    n_envs: int = 8
    seed: int = 0
    learning_rate: float = 3e-4
    gamma: float = 0.97
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    clip_range: float = 0.2
    n_steps: int = 256
    batch_size: int = 256
    n_epochs: int = 5
    net_arch: tuple[int, ...] = (128, 128)
    buffer_size: int = 100_000
    learning_starts: int = 5_000
    exploration_fraction: float = 0.2
    checkpoint_every: int = 50_000
    bc_steps: int = 60_000
    bc_epochs: int = 5
    env: EnvConfig = field(default_factory=EnvConfig)
    scenario: ScenarioConfig = field(default_factory=lambda: preset("train"))

    def __post_init__(self):
        if self.algo not in ("ppo", "dqn"):
            raise InputError(f"algo must be 'ppo' or 'dqn', got {self.algo!r}")
        for k in ("total_steps", "n_envs", "n_steps", "batch_size", "n_epochs", "checkpoint_every"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"{k} must be a positive integer, got {v!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        d = dict(d)
        d["env"] = EnvConfig.from_dict(d.get("env", {}))
        d["scenario"] = ScenarioConfig.from_dict(d.get("scenario", {}))
        if "net_arch" in d:
            d["net_arch"] = tuple(d["net_arch"])
        known = set(cls.__dataclass_fields__)
        extra = set(d) - known
        if extra:
            raise ModelMismatchError(f"unknown training options {sorted(extra)}")
        return cls(**d)
