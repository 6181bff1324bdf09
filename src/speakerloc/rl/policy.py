"""The learned controller: a Stable-Baselines3 model behind the :class:`~speakerloc.rl.baselines.Controller` protocol.

The default policy ships with the package in ``speakerloc/models/policy/``: ``model.zip`` (the SB3
model), ``config.json`` (the :class:`~speakerloc.rl.train.TrainConfig` that reproduces it with
``speakerloc train-policy``), ``errormodel.json`` (the measured attention error model it was
trained on), ``learning_curve.png`` and ``train.json`` (wall-clock time and final numbers).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import DataNotFoundError, ModelMismatchError
from .env import EnvConfig
from .train import TrainConfig


def default_model_dir() -> Path:
    """Folder of the shipped default policy."""
    return Path(__file__).resolve().parent.parent / "models" / "policy"


def _resolve(model) -> tuple[Path, Path]:
    """(model.zip, config.json) of a model path (a run folder or a .zip beside its config)."""
    p = Path(model) if model is not None else default_model_dir()
    if p.is_dir():
        z, c = p / "model.zip", p / "config.json"
    else:
        z, c = p, p.parent / "config.json"
    if not z.exists():
        hint = " (train one with `speakerloc train-policy`)" if model is None else ""
        raise DataNotFoundError(f"policy model {z} does not exist{hint}")
    if not c.exists():
        raise DataNotFoundError(f"policy config {c} (written by train-policy beside the model) does not exist")
    return z, c


def load_config(model=None) -> TrainConfig:
    """The training configuration stored beside a model (default: the shipped policy)."""
    _, c = _resolve(model)
    try:
        return TrainConfig.from_dict(json.loads(c.read_text())["train"])
    except (KeyError, json.JSONDecodeError, TypeError) as exc:
        raise ModelMismatchError(f"{c} is not a train-policy configuration: {exc}") from exc


class PolicyController:
    """Acts with a trained SB3 model on the environment's stacked state (deterministic by default).

    Parameters
    ----------
    model : str or Path, optional
        A run folder (``model.zip`` + ``config.json``) or a ``.zip``; default the shipped policy.
    deterministic : bool
    env_config : EnvConfig, optional
        Checked against the model's own; the environment must be built with the model's
        :attr:`env_config` (the state's layout depends on it).
    """

    name = "policy"

    def __init__(self, model=None, *, deterministic: bool = True, env_config: EnvConfig | None = None):
        import torch
        from stable_baselines3 import DQN, PPO

        torch.set_num_threads(1)
        z, _ = _resolve(model)
        self.train_config = load_config(model)
        self.env_config = self.train_config.env
        if env_config is not None and env_config != self.env_config:
            raise ModelMismatchError(
                f"policy {z} was trained with {self.env_config}, the environment uses {env_config}")
        algo = PPO if self.train_config.algo == "ppo" else DQN
        self.model = algo.load(str(z), device="cpu")
        n = self.env_config.stack * self.env_config.obs_size
        shape = tuple(self.model.observation_space.shape)
        if shape != (n,):
            raise ModelMismatchError(f"policy {z} expects observations of shape {shape}, its config gives ({n},)")
        self.path = z
        self.deterministic = bool(deterministic)

    def reset(self) -> None:
        pass

    def act(self, obs, percept) -> int:
        a, _ = self.model.predict(np.asarray(obs, dtype=np.float32), deterministic=self.deterministic)
        return int(a)
