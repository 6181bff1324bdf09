"""The learned controller: a Stable-Baselines3 model behind the :class:`~speakerloc.rl.baselines.Controller` protocol.

The default policy ships with the package in ``speakerloc/models/policy/``: ``model.pt`` (the SB3
model's weights and configuration, :mod:`speakerloc.rl.policyfile`; never a pickle), ``config.json`` (the :class:`~speakerloc.rl.config.TrainConfig` that reproduces it with
``speakerloc train-policy``), ``errormodel.json`` (the measured attention error model it was
trained on), ``learning_curve.png`` and ``train.json`` (wall-clock time and final numbers).
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelMismatchError
from .config import TrainConfig
from .env import EnvConfig
from .policyfile import default_model_dir, load_algo, read_policy
from .policyfile import resolve_policy as _resolve

__all__ = ["PolicyController", "default_model_dir", "load_config"]


def load_config(model=None) -> TrainConfig:
    """The training configuration stored in a policy file (default: the shipped policy).

    Raises
    ------
    ModelFileError, UnsafeModelFileError
        The file is not a speakerloc policy file (nothing from it is executed).
    """
    z, _ = _resolve(model)
    return read_policy(z)[1]


class PolicyController:
    """Acts with a trained SB3 model on the environment's stacked state (deterministic by default).

    Parameters
    ----------
    model : str or Path, optional
        A run folder (``model.pt`` + ``config.json``) or a policy file; default the shipped policy.
    deterministic : bool
    env_config : EnvConfig, optional
        Checked against the model's own; the environment must be built with the model's
        :attr:`env_config` (the state's layout depends on it).
    """

    name = "policy"

    def __init__(self, model=None, *, deterministic: bool = True, env_config: EnvConfig | None = None):
        import torch

        torch.set_num_threads(1)
        z, _ = _resolve(model)
        _, self.train_config, _ = read_policy(z)
        self.env_config = self.train_config.env
        if env_config is not None and env_config != self.env_config:
            raise ModelMismatchError(
                f"policy {z} was trained with {self.env_config}, the environment uses {env_config}")
        self.model, _ = load_algo(z)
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
