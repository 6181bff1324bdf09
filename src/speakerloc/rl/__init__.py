"""The head policy: reinforcement learning that turns the robot toward whoever is talking.

- :mod:`~speakerloc.rl.env`: the Gymnasium environment (:class:`SpeakerEnv`, :class:`EnvConfig`),
  state S_t, actions, reward R = R_face + R_corr (continuing task, time limit = truncation);
- :mod:`~speakerloc.rl.scenario`: episodes (hard cases: out of view, behind, silent faces,
  turn-taking, a radio) shared by both fidelities;
- :mod:`~speakerloc.rl.fast`: the audio-free training world, its attention drawn from
- :mod:`~speakerloc.rl.errormodel`: the error model measured on the full pipeline (``measure``);
- :mod:`~speakerloc.rl.full`: the full-fidelity world (binaural rendering -> real perception);
- :mod:`~speakerloc.rl.train`: Stable-Baselines3 training (:class:`TrainConfig`, :func:`train`);
- :mod:`~speakerloc.rl.baselines`, :mod:`~speakerloc.rl.policy`: controllers (scripted, random,
  the learned policy) behind one ``reset()`` / ``act(obs, percept)`` protocol;
- :mod:`~speakerloc.rl.evaluate`: the same episodes for every controller, metrics from the
  ground truth only.

Heavy dependencies (torch, Stable-Baselines3) are imported only by training and the policy.
"""

from .baselines import Controller, RandomController, ScriptedController, controllers
from .env import ACTIONS, LABELS, EnvConfig, SpeakerEnv, encode, reward
from .errormodel import ErrorModel, load_default
from .fast import FastWorld
from .full import FullWorld
from .scenario import PRESETS, EpisodeSpec, PersonSpec, ScenarioConfig, draw_episode

__all__ = [
    "ACTIONS", "LABELS", "PRESETS", "Controller", "EnvConfig", "EpisodeSpec", "ErrorModel", "FastWorld",
    "FullWorld", "PersonSpec", "RandomController", "ScenarioConfig", "ScriptedController", "SpeakerEnv",
    "controllers", "draw_episode", "encode", "load_default", "reward",
]
