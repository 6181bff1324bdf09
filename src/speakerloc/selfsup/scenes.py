"""Simulated collection scenes: scene ``k`` of a seed, run to its end, with its truth for quality.

:func:`run_scene` is the one code path of serial and parallel collection (:func:`scene_task` is
what a worker runs); the truth it returns is metadata only (label quality), never a label.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..config import AttentionConfig
from ..errors import HeadLimitWarning
from ..robot.sim import SimRobot
from ..world.random_scene import make_scene
from ..world.renderer import room_absorption
from .collector import SceneResult, collect_scene
from .config import SCENE_T_STRIDE, CollectConfig
from .controllers import make_collection_controller
from .quality import attach_truth
from .voices import check_training_voices, training_clips

__all__ = ["collection_scene", "check_scene_settings", "head_name", "run_scene", "scene_task", "scene_rng"]


def collection_scene(seed: int, config: CollectConfig = CollectConfig()):
    """A simulated collection scene (training voices only) and the head's start pose.

    Returns
    -------
    (Scene, pan0_deg, tilt0_deg)
    """
    cfg = config
    rng = np.random.default_rng([int(seed), 0xC011EC7])
    pool = training_clips()
    n = int(rng.integers(cfg.n_talkers[0], cfg.n_talkers[1] + 1))
    clips = [pool[k] for k in rng.permutation(len(pool))[:n]]
    check_training_voices(clips)
    scene = make_scene(
        n, duration_s=cfg.scene_s, seed=int(rng.integers(2**31 - 1)), rt60_s=cfg.rt60_s, snr_db=cfg.snr_db,
        clips=clips, span_deg=cfg.span_deg, min_separation_deg=cfg.min_separation_deg, turn_s=cfg.turn_s,
        pause_s=cfg.pause_s, p_overlap=cfg.p_overlap, sr=cfg.sr,
    )
    return scene, float(rng.uniform(-45.0, 45.0)), 0.0


def check_scene_settings(seed: int, config: CollectConfig) -> None:
    """Raise InputError when the scenes of ``config`` cannot be built (e.g. an unreachable RT60),
    before a collection leaves an empty dataset on disk."""
    room = collection_scene(int(seed) * 100_003, config)[0].room
    if room.rt60_s > 0:
        room_absorption(room)


def head_name(head) -> str:
    """Dataset head name: ``"icub-free-field"`` or the SOFA file's name."""
    return "icub-free-field" if str(head) == "icub" else Path(str(head)).name


def scene_rng(seed: int, k: int) -> np.random.Generator:
    """The exploration generator of scene (or body segment) ``k`` of a collection."""
    return np.random.default_rng([int(seed), int(k), 7])


def run_scene(k: int, *, seed: int, config: CollectConfig, head, controller, env_config, robot_factory=None,
              progress=None) -> tuple[SceneResult, dict | None]:
    """Run collection scene ``k`` of ``seed`` to its end: ``(SceneResult, truth)``.

    The one code path of serial and parallel collection (:func:`speakerloc.selfsup.collect.collect`,
    :func:`scene_task`). ``truth`` is the simulator's truth for the labels (quality metadata only).
    """
    scene, pan0, tilt0 = collection_scene(int(seed) * 100_003 + k, config)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeadLimitWarning)  # a start pose at a neck limit
        robot = (robot_factory(scene, str(head), pan0, tilt0, config) if robot_factory
                 else SimRobot(scene, head=str(head), pan_deg=pan0, tilt_deg=tilt0))
    try:
        r = collect_scene(robot, controller, config=config, env_config=env_config, rng=scene_rng(seed, k),
                          t_offset=k * SCENE_T_STRIDE,
                          progress=(lambda s: progress({"seconds": s})) if progress else None)
        truth = attach_truth(robot, r.labelled, sr=config.sr, t_offset=k * SCENE_T_STRIDE)
    finally:
        robot.close()
    return r, truth


_WORKER_CONTROLLERS: dict = {}


def scene_task(item) -> tuple:
    """``run_scene`` on a worker from ``(k, spec)``; spec = seed, config dict, policy, head, attention dict.

    The controller is built once per worker process and reset at every scene (as in the
    serial run, whose controllers do not carry state across scenes).
    """
    k, spec = item
    key = (spec["policy"], spec["seed"])
    if key not in _WORKER_CONTROLLERS:
        _WORKER_CONTROLLERS.clear()
        _WORKER_CONTROLLERS[key] = make_collection_controller(spec["policy"], seed=spec["seed"])
    controller, ecfg = _WORKER_CONTROLLERS[key]
    if spec.get("attention") is not None:
        ecfg = replace(ecfg, attention=AttentionConfig.from_dict(spec["attention"]))
    if spec.get("sync") is not None:
        ecfg = replace(ecfg, sync=str(spec["sync"]))
    return run_scene(int(k), seed=spec["seed"], config=CollectConfig.from_dict(spec["config"]), head=spec["head"],
                     controller=controller, env_config=ecfg)
