"""The policy file format: weights as tensors plus a JSON configuration, never a pickle.

A policy file (``model.pt``, and ``checkpoints/model_<steps>_steps.pt``) is written by
``torch.save`` and read with ``torch.load(..., weights_only=True)`` after the zip checks of
:func:`speakerloc.modelfile.load_weights`. It holds one dict::

    {"meta_json": str,   # JSON: format, version, algo, num_timesteps, spaces, the TrainConfig
     "params": {"policy": state_dict, "policy.optimizer": optimizer state_dict}}

The model is rebuilt from our own code (:func:`build_algo`, the same constructor
``train-policy`` uses) and the stored :class:`~speakerloc.rl.train.TrainConfig`, then the
weights are loaded into it (SB3's ``set_parameters``) after checking their keys, shapes and
finiteness. Stable-Baselines3's own zip (``model.save``) is not read: its ``data`` entry is
cloudpickled and SB3 would execute it.
"""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

from ..atomic import write_bytes
from ..errors import DataNotFoundError, InputError, ModelFileError, UnsafeModelFileError
from ..modelfile import check_state_dict, load_weights
from .config import TrainConfig

POLICY_FORMAT = "speakerloc-policy"
POLICY_VERSION = 1
MODEL_NAME = "model.pt"
WHAT = "speakerloc policy file"
MAX_BYTES = 64 << 20  # the shipped MLP 128-128 with its Adam state is ~1.5 MB


def default_model_dir() -> Path:
    """Folder of the shipped default policy."""
    return Path(__file__).resolve().parent.parent / "models" / "policy"


def resolve_policy(model) -> tuple[Path, Path]:
    """(model.pt, config.json) of a model path (a run folder or a policy file beside its config);
    ``None`` is the shipped policy.

    The config may be missing (the policy file holds its own configuration).

    Raises
    ------
    DataNotFoundError
        No policy file there.
    UnsafeModelFileError
        The folder holds only Stable-Baselines3's pickled ``model.zip``.
    """
    p = Path(model) if model is not None else default_model_dir()
    if p.is_dir():
        z, c = p / MODEL_NAME, p / "config.json"
        if not z.exists() and (p / "model.zip").exists():
            raise UnsafeModelFileError(
                f"{p} holds only model.zip, a Stable-Baselines3 pickle (loading it would run code from "
                "the file); refused. Retrain it with `speakerloc train-policy` (writes model.pt)")
    else:
        z, c = p, p.parent / "config.json"
    if not z.exists():
        hint = " (train one with `speakerloc train-policy`)" if model is None else ""
        raise DataNotFoundError(f"policy model {z} does not exist{hint}")
    return z, c


def save_policy(model, path, config) -> Path:
    """Write ``model`` (an SB3 PPO/DQN) and its TrainConfig ``config`` to ``path`` atomically."""
    import torch

    meta = {
        "format": POLICY_FORMAT, "version": POLICY_VERSION, "algo": config.algo,
        "num_timesteps": int(model.num_timesteps), "n_updates": int(getattr(model, "_n_updates", 0)),
        "observation_shape": [int(v) for v in model.observation_space.shape],
        "observation_low": float(model.observation_space.low.min()),
        "observation_high": float(model.observation_space.high.max()),
        "n_actions": int(model.action_space.n),
        "n_steps": int(getattr(model, "n_steps", 0) or 0), "batch_size": int(model.batch_size),
        "policy_kwargs": {"net_arch": list(config.net_arch)}, "train": config.to_dict(),
    }
    blob = {"meta_json": json.dumps(meta), "params": model.get_parameters()}
    # to memory first: torch names the zip's folder after the file, which would make two saves
    # of the same weights differ (and leak the temporary name)
    buf = io.BytesIO()
    torch.save(blob, buf)
    return write_bytes(path, buf.getvalue())


def read_policy(path):
    """(meta dict, TrainConfig, params dict) of a policy file, all checked; nothing executed.

    Raises
    ------
    ModelFileError
        Not a policy file, truncated, compressed, wrong keys, bad configuration.
    UnsafeModelFileError
        A pickled (Stable-Baselines3) zip.
    """
    path = Path(path)
    blob = load_weights(path, what=WHAT, max_bytes=MAX_BYTES)
    if not isinstance(blob, dict) or not isinstance(blob.get("meta_json"), str) \
            or not isinstance(blob.get("params"), dict):
        raise ModelFileError(f"{path} is not a {WHAT} (expected a dict with 'meta_json' and 'params')")
    try:
        meta = json.loads(blob["meta_json"])
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: its configuration is not JSON ({exc})") from exc
    if not isinstance(meta, dict) or meta.get("format") != POLICY_FORMAT:
        raise ModelFileError(f"{path} is not a {WHAT} (format={meta.get('format') if isinstance(meta, dict) else meta!r})")
    if not isinstance(meta.get("version"), int) or meta["version"] > POLICY_VERSION:
        raise ModelFileError(f"{path} has policy format version {meta.get('version')!r}; "
                             f"this speakerloc reads up to {POLICY_VERSION}")
    try:
        cfg = TrainConfig.from_dict(meta["train"])
        shape = tuple(int(v) for v in meta["observation_shape"])
        n_act = int(meta["n_actions"])
        steps = int(meta["num_timesteps"])
    except (KeyError, TypeError, ValueError, InputError) as exc:
        raise ModelFileError(f"{path}: its configuration is not a train-policy configuration ({exc})") from exc
    if len(shape) != 1 or shape[0] < 1 or n_act < 1 or steps < 0:
        raise ModelFileError(f"{path}: bad spaces in its configuration (observation {shape}, {n_act} actions)")
    if shape[0] != cfg.env.stack * cfg.env.obs_size:
        raise ModelFileError(f"{path}: observation shape {shape} does not match its EnvConfig "
                             f"({cfg.env.stack} x {cfg.env.obs_size})")
    if "policy" not in blob["params"]:
        raise ModelFileError(f"{path} has no 'policy' weights")
    return meta, cfg, blob["params"]


class _SpacesEnv:
    """A stand-in environment with only the spaces, to build a model for inference."""

    def __new__(cls, shape, n_actions, low, high):
        import gymnasium as gym
        import numpy as np

        class _Env(gym.Env):
            observation_space = gym.spaces.Box(low, high, shape=shape, dtype=np.float32)
            action_space = gym.spaces.Discrete(n_actions)

            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                return np.zeros(shape, np.float32), {}

            def step(self, action):
                return np.zeros(shape, np.float32), 0.0, True, False, {}

        return _Env()


def build_algo(cfg, env, *, seed=None, verbose: int = 0, n_steps: int | None = None,
               batch_size: int | None = None, buffer_size: int | None = None):
    """A fresh SB3 model of ``cfg`` (PPO or DQN, MLP ``cfg.net_arch``) on ``env``."""
    from stable_baselines3 import DQN, PPO

    model = _build_algo(DQN, PPO, cfg, env, seed=seed, verbose=verbose, n_steps=n_steps,
                        batch_size=batch_size, buffer_size=buffer_size)
    # SB3's default logger makes an empty SB3-<date> folder in the temp dir at every learn(); log to stdout only
    from stable_baselines3.common.logger import HumanOutputFormat, Logger

    model.set_logger(Logger(None, [HumanOutputFormat(sys.stdout)] if verbose else []))
    return model


def _build_algo(DQN, PPO, cfg, env, *, seed, verbose, n_steps, batch_size, buffer_size):
    policy_kwargs = {"net_arch": list(cfg.net_arch)}
    if cfg.algo == "ppo":
        return PPO("MlpPolicy", env, learning_rate=cfg.learning_rate,
                   n_steps=cfg.n_steps if n_steps is None else int(n_steps),
                   batch_size=cfg.batch_size if batch_size is None else int(batch_size),
                   n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
                   ent_coef=cfg.ent_coef, clip_range=cfg.clip_range, policy_kwargs=policy_kwargs,
                   seed=seed, device="cpu", verbose=verbose)
    return DQN("MlpPolicy", env, learning_rate=cfg.learning_rate, gamma=cfg.gamma,
               buffer_size=cfg.buffer_size if buffer_size is None else int(buffer_size),
               learning_starts=cfg.learning_starts, exploration_fraction=cfg.exploration_fraction,
               batch_size=cfg.batch_size, policy_kwargs=policy_kwargs, seed=seed, device="cpu",
               verbose=verbose)


def load_algo(path, env=None, *, seed=None, n_steps: int | None = None, batch_size: int | None = None):
    """Rebuild the model stored in ``path`` and load its weights; returns ``(model, meta)``.

    Parameters
    ----------
    path : Path
        A policy file (``model.pt``).
    env : gym.Env or VecEnv, optional
        To continue training on; default a stand-in with the stored spaces (inference only).
    seed : int, optional
    n_steps, batch_size : int, optional
        PPO rollout length and minibatch instead of the stored model's.
    """
    meta, cfg, params = read_policy(path)
    # the model's own rollout length and minibatch (an adapted policy may use shorter ones)
    if n_steps is None and cfg.algo == "ppo" and int(meta.get("n_steps") or 0) >= 2:
        n_steps = int(meta["n_steps"])
    if batch_size is None and int(meta.get("batch_size") or 0) >= 1:
        batch_size = int(meta["batch_size"])
    buffer = None
    if env is None:
        from stable_baselines3.common.vec_env import DummyVecEnv

        shape, n_act = tuple(meta["observation_shape"]), int(meta["n_actions"])
        lo, hi = float(meta.get("observation_low", -1.0)), float(meta.get("observation_high", 1.0))
        env = DummyVecEnv([lambda: _SpacesEnv(shape, n_act, lo, hi)])
        buffer = min(cfg.buffer_size, 64)  # DQN's replay buffer is not needed to act
    model = build_algo(cfg, env, seed=seed, n_steps=n_steps, batch_size=batch_size, buffer_size=buffer)
    if tuple(model.observation_space.shape) != tuple(meta["observation_shape"]) \
            or int(model.action_space.n) != int(meta["n_actions"]):
        raise ModelFileError(f"{path} was trained on observations {tuple(meta['observation_shape'])} and "
                             f"{meta['n_actions']} actions; the environment has "
                             f"{tuple(model.observation_space.shape)} and {model.action_space.n}")
    check_state_dict(params["policy"], model.policy.state_dict(), path=path, what="policy")
    load = {"policy": params["policy"]}
    if "policy.optimizer" in params:
        load["policy.optimizer"] = params["policy.optimizer"]
    try:
        model.set_parameters(load, exact_match=False, device="cpu")
    except Exception as exc:  # a malformed optimizer state (torch raises KeyError/ValueError/...)
        raise ModelFileError(f"{path}: its weights do not load into the policy ({exc})") from exc
    model.num_timesteps = int(meta["num_timesteps"])
    model._n_updates = int(meta.get("n_updates", 0))
    return model, meta
