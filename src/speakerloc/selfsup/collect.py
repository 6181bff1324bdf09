"""Self-supervised collection: the robot labels its own audio by looking at who talks.

:func:`collect` is the whole run, with one loop for both kinds of source: simulated scenes
(:mod:`speakerloc.selfsup.scenes`, each with its truth for label quality) or a body (segments of
robot time, no truth). Each unit's labels are committed to the dataset
(:mod:`speakerloc.dataset`) as one shard and the counts to the log ``collect.json`` beside it, so
a crash loses at most the unit under way and ``resume`` continues after the last committed one,
with the configuration (and the attention) stored in the dataset.

The package, by job: :mod:`~speakerloc.selfsup.voices` (the voice split),
:mod:`~speakerloc.selfsup.config` (:class:`CollectConfig`), :mod:`~speakerloc.selfsup.geometry`
(face box to label direction), :mod:`~speakerloc.selfsup.buffers` (audio ring, energy gate,
R_corr), :mod:`~speakerloc.selfsup.controllers`, :mod:`~speakerloc.selfsup.collector` (the state
machine, :class:`Collector`), :mod:`~speakerloc.selfsup.scenes` (simulated scenes),
:mod:`~speakerloc.selfsup.quality` (label quality from the simulator's truth). The names callers
use are re-exported here.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..atomic import write_json
from ..config import MIC_DISTANCE_M, AttentionConfig
from ..dataset import Dataset, read_metadata
from ..errors import InputError
from ..rl.env import with_sync
from ..robot.factory import make_robot
from .collector import (
    DROP_REASONS,
    DROPPED_AFTER_KEEP,
    Collector,
    CollectorState,
    Evidence,
    SceneResult,
    collect_scene,
)
from .config import LOG_NAME, SCENE_T_STRIDE, CollectConfig
from .controllers import make_collection_controller
from .geometry import box_direction, relative_direction
from .quality import label_quality
from .scenes import (
    check_scene_settings,
    collection_scene,
    head_name,
    run_scene,
    scene_rng,
    scene_task,
)
from .voices import (
    TEST_CLIPS,
    TEST_SPEECH,
    TRAIN_CLIPS,
    check_training_voices,
    test_clips,
    test_speech_files,
    training_clips,
)

__all__ = [
    "TRAIN_CLIPS", "TEST_CLIPS", "TEST_SPEECH", "training_clips", "test_clips", "test_speech_files",
    "check_training_voices", "CollectConfig", "Collector", "CollectorState", "Evidence", "SceneResult",
    "box_direction", "relative_direction", "collection_scene", "collect_scene", "collect", "make_collection_controller",
    "run_scene", "scene_task", "head_name", "read_log", "SCENE_T_STRIDE", "LOG_NAME", "DROP_REASONS",
    "DROPPED_AFTER_KEEP", "NO_TRUTH_REASON", "KIND", "body_head_name",
]

#: What the label-quality fields say on a body without ground truth.
NO_TRUTH_REASON = ("no ground truth on a real robot: the labels are self-supervised only "
                   "(label quality needs a simulated run)")
#: The ``kind`` of a collection's dataset config (what ``resume`` continues).
KIND = "self-supervised collection"


def body_head_name(body, prefix: str = "/icub") -> str:
    """Dataset head name of a body: ``"icub-yarp:<prefix>"``, or ``"body:<class name>"``."""
    if isinstance(body, str):
        if body != "yarp":
            raise InputError(f"robot {body!r}: expected 'sim', 'yarp' or a Robot object")
        return f"icub-yarp:{prefix}"
    return f"body:{type(body).__name__}"


def read_log(folder) -> dict:
    """The collection log (counts, next scene, attention) beside a dataset; {} when absent or damaged."""
    p = Path(folder) / LOG_NAME
    if p.exists():
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError:
            pass
    return {}


def _voices() -> dict:
    return {"train_clips": list(TRAIN_CLIPS), "test_clips": list(TEST_CLIPS), "test_speech": list(TEST_SPEECH)}


# ---------------------------------------------------------------------------------------------
# the two sources: what differs between simulated scenes and a body


class _Scenes:
    """Simulated scenes ``k, k+1, ...`` of a seed, each run to its end (truth attached)."""

    unit, fsync, catches_interrupt = "scenes", False, False
    #: what the result says of the body (nothing: the simulator), and why quality may be null
    ident: dict = {}
    quality_reason = None

    def __init__(self, *, head, max_scenes, robot_factory, scene_map, progress):
        self.head, self.max_scenes = head, max_scenes
        self.robot_factory, self.scene_map, self.progress = robot_factory, scene_map, progress
        self.name = head_name(head)
        self.mic_distance_m = MIC_DISTANCE_M if self.name == "icub-free-field" else 0.15

    def check(self, *, policy: str) -> None:
        if self.scene_map is not None:
            if policy == "random":
                raise InputError("the random policy's generator runs across scenes, so its scenes cannot run "
                                 "apart; collect with it serially (one worker)")
            if self.robot_factory is not None:
                raise InputError("a robot_factory runs in this process only; collect with it serially")

    def connect(self) -> None:
        pass

    def open(self, config: CollectConfig, seed: int, env_config):
        check_scene_settings(seed, config)  # bad scene settings fail before an empty dataset is left
        return config, {"head": str(self.head)}

    def first(self, ds: Dataset, log: dict) -> int:
        t = ds.arrays(fields=("t",))["t"]
        k = int(t.max() // SCENE_T_STRIDE) + 1 if t.size else 0
        return max(k, int(log.get("next_scene", 0)))

    def results(self, k: int, *, controller, env_config, config, seed: int, policy: str):
        stop = None if self.max_scenes is None else k + int(self.max_scenes)
        ks = range(k, stop if stop is not None else 1 << 62)
        if self.scene_map is not None:
            # Scenes run ahead wherever scene_map sends them and come back in scene order; each
            # is committed as one shard, so the dataset is the serial one and a lost worker loses
            # only its uncommitted scene.
            spec = {"seed": int(seed), "config": config.to_dict(), "policy": str(policy), "head": str(self.head),
                    "attention": env_config.attention.to_dict(), "sync": env_config.sync}
            return self.scene_map(scene_task, ((j, spec) for j in ks))
        return (run_scene(j, seed=seed, config=config, head=self.head, controller=controller,
                          env_config=env_config, robot_factory=self.robot_factory, progress=self.progress)
                for j in ks)

    def log(self, k: int) -> dict:
        return {"next_scene": k}

    def summary(self, seconds: dict, error, interrupted: bool) -> dict:
        return {"simulated_seconds": round(seconds["total"], 1)}  # a scene error never ends a run early

    def close(self) -> None:
        pass


class _Body:
    """A body (``"yarp"`` or a Robot object): segments of ``segment_s`` robot seconds, no truth."""

    unit, fsync, catches_interrupt = "segments", True, True
    quality_reason = NO_TRUTH_REASON

    def __init__(self, body, *, prefix, host, port, transport, timeout, face_detector, yarp_options, seconds,
                 segment_s, progress):
        self.body, self.prefix = body, prefix
        self.make = dict(prefix=prefix, host=host, port=port, transport=transport, timeout=timeout,
                         face_detector=face_detector, **(yarp_options or {}))
        self.seconds, self.segment_s, self.progress = seconds, segment_s, progress
        self.name = body_head_name(body, prefix)
        self.mic_distance_m = MIC_DISTANCE_M
        self.robot = None

    @property
    def robot_name(self) -> str:
        return "yarp" if isinstance(self.body, str) else self.name

    @property
    def ident(self) -> dict:
        return {"robot": self.robot_name}

    def check(self, *, policy: str) -> None:
        s = self.seconds
        if s is not None and not (isinstance(s, (int, float)) and math.isfinite(s) and s > 0):
            raise InputError(f"seconds must be a positive number of robot seconds, got {s!r}")
        g = self.segment_s
        if not (isinstance(g, (int, float)) and math.isfinite(g) and g > 0):
            raise InputError(f"segment_s must be a positive number of seconds, got {g!r}")

    def connect(self) -> None:
        self.robot = make_robot("yarp", **self.make) if isinstance(self.body, str) else self.body

    def open(self, config: CollectConfig, seed: int, env_config):
        # the stream's rate: the evidence is stored at it (one step read before the collection)
        probe = self.robot.read(float(env_config.step_s))
        sr = int(probe.audio.sr)
        return replace(config, sr=sr), {
            "head": self.name, "robot": self.robot_name, "prefix": self.prefix if isinstance(self.body, str) else None,
            "stream_sr": sr, "quality": None, "quality_reason": NO_TRUTH_REASON}

    def first(self, ds: Dataset, log: dict) -> int:
        return int(log.get("segments", 0))

    def results(self, k: int, *, controller, env_config, config, seed: int, policy: str):
        self.done = 0.0  # robot seconds in this session
        step_s = float(env_config.step_s)
        perception = None
        while True:
            seg = self.segment_s if self.seconds is None else min(self.segment_s, self.seconds - self.done)
            if seg < step_s - 1e-9:
                return
            # one stream: the perception (the faces' lags, the decision) goes on across segments
            col = Collector(self.robot, controller, config=config, env_config=env_config, perception=perception,
                            rng=scene_rng(seed, k), keep_perception=True)
            r = col.run(max_seconds=seg,
                        progress=(lambda s: self.progress({"seconds": s})) if self.progress else None)
            perception = col.perception
            self.done += r.seconds
            k += 1
            yield r, None
            if r.error is not None:
                return

    def log(self, k: int) -> dict:
        return {}

    def summary(self, seconds: dict, error, interrupted: bool) -> dict:
        return {"robot_seconds": round(seconds["session"], 1),
                "total_robot_seconds": round(seconds["total"], 1), "interrupted": interrupted, "error": error}

    def close(self) -> None:
        if self.robot is not None:
            self.robot.close()  # stops the head


# ---------------------------------------------------------------------------------------------
# the run


def _stored(out: Path, name: str) -> dict:
    """The stored collection config of the dataset ``out`` that ``resume`` continues."""
    if not (out / "meta.json").exists():
        raise InputError(f"--resume: {out} is not a dataset folder (no meta.json); start without --resume")
    meta = read_metadata(out)
    stored = dict(meta.config)
    if stored.get("kind") != KIND:
        raise InputError(f"--resume: {out} was not written by `speakerloc collect`")
    if meta.head != name:
        raise InputError(f"--resume: {out} was collected with head {meta.head!r}, not {name!r}")
    return stored


def _check_attention(out: Path, stored: dict, attention: AttentionConfig, policy: str) -> None:
    """A resumed collection must run the attention its dataset was collected with."""
    have = stored.get("attention")
    if have is None:
        raise InputError(
            f"--resume: {out} does not record its attention (collected before speakerloc recorded it, with "
            f"a 16-band attention); this run's attention (policy {policy!r}) is {attention.to_dict()}: "
            "collect into a new folder")
    if AttentionConfig.from_dict(have) != attention:
        raise InputError(
            f"--resume: {out} was collected with the attention {have}, but this run's (policy {policy!r}) is "
            f"{attention.to_dict()}: the labels' evidence would mix two perceptions; collect into a new folder")


def collect(
    out,
    *,
    samples: int,
    head="icub",
    config: CollectConfig = CollectConfig(),
    policy: str = "scripted",
    seed: int = 0,
    resume: bool = False,
    overwrite: bool = False,
    max_scenes: int | None = None,
    progress=None,
    robot_factory=None,
    robot="sim",
    prefix: str = "/icub",
    host: str | None = None,
    port: int | None = None,
    transport: str = "auto",
    timeout: float = 2.0,
    face_detector="dlib",
    seconds: float | None = None,
    segment_s: float = 30.0,
    scene_map=None,
    yarp_options: dict | None = None,
    attention: AttentionConfig | None = None,
    sync: str | None = None,
) -> dict:
    """Collect ``samples`` self-labelled samples into the dataset ``out`` (simulated scenes or a body).

    Simulated (``robot="sim"``): scene ``k`` is drawn from ``(seed, k)``
    (:func:`~speakerloc.selfsup.scenes.collection_scene`); each is run to its end by the
    :class:`~speakerloc.selfsup.collector.Collector`, its labels get the simulator's truth
    attached for quality only (:func:`speakerloc.selfsup.quality.attach_truth`).

    A body (``robot="yarp"`` or a ready Robot object): the collector runs in segments of
    ``segment_s`` seconds of robot time (an onset still waiting for its fixation at a segment's
    end is counted ``end_of_run``). The evidence is stored at the rate of the body's sound
    stream (read once before the dataset is created). No truth is attached: the quality fields
    are null, with ``reason``. The body is closed at the end whatever happens (Ctrl-C, errors):
    closing a YarpRobot stops the neck. Ctrl-C ends the run cleanly (``interrupted``), keeping
    every committed segment.

    Either way each scene's (segment's) samples are committed as one shard (a crash loses at
    most the one under way), and ``resume`` continues the dataset after its last committed one,
    with the configuration stored in it; a resume whose attention (the controller's
    :class:`~speakerloc.config.AttentionConfig`) differs from the stored one is refused. The
    attention is recorded in the dataset's config, in ``collect.json`` and in the result.

    Parameters
    ----------
    out : path
        Dataset folder (:class:`speakerloc.dataset.Dataset`).
    samples : int
        Stop once the dataset holds at least this many labelled samples (a body: checked after
        each segment).
    head : "icub" or SOFA path
        Simulated ears: the free-field pair in the room, or a measured set plus image-source
        reflections (:func:`speakerloc.world.acoustics.make_renderer`).
    policy : str
        ``"scripted"``, ``"random"``, ``"default"`` (the shipped policy) or a trained policy's path.
    robot_factory : callable(scene, head, pan0, tilt0, config) -> Robot, optional
        Simulated scenes: default a :class:`~speakerloc.robot.sim.SimRobot` (tests wrap it).
    progress : callable(event: dict), optional
        Called after every step (``{"seconds": s}``) and every scene or segment (``{"scene": k, "n": len}``).
    robot : {"sim", "yarp"} or Robot
        ``"yarp"``: the iCub over YARP, built by :func:`speakerloc.robot.factory.make_robot` from
        ``prefix``, ``host``, ``port``, ``transport``, ``timeout``, ``face_detector`` and
        ``yarp_options``. A Robot object: that body (only its Robot protocol is used; it is
        closed at the end, like the YARP one).
    seconds : float, optional
        Body only: stop after this much robot time (default: at ``samples`` or Ctrl-C).
    segment_s : float
        Body only: labels are committed every ``segment_s`` seconds of robot time.
    max_scenes : int, optional
        Simulated scenes only: stop after this many scenes in this session.
    scene_map : callable(fn, items) -> iterator, optional
        Simulated scenes only: runs ``fn`` (:func:`~speakerloc.selfsup.scenes.scene_task`) over
        the scenes' items elsewhere and yields the results in the items' order
        (:func:`speakerloc.parallel.ray_map` spreads them over Ray workers); the dataset is then
        the serial one for the same seed. Not with ``policy="random"`` (its generator runs
        across scenes). Default: serial, in this process.

    sync : {"lagged", "cca", "paper"}, optional
        The perception's who-is-talking measure, hence the fixation gate (``"cca"``: the
        sequential decision names the centred face; otherwise the calibrated R_corr test of
        :class:`~speakerloc.selfsup.collector.Collector`); default the controller's own
        (:class:`~speakerloc.rl.env.EnvConfig` ``sync``). Recorded like the attention; a resume
        with another is refused.

    Returns
    -------
    dict
        Counts (onsets, kept, labelled, dropped by reason, scenes or segments), the attention, ``sync``,
        label quality (:func:`speakerloc.selfsup.quality.label_quality`; null with its reason on a
        body) and where the dataset is.
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise InputError(f"samples must be a positive integer, got {samples!r}")
    out = Path(out)
    if isinstance(robot, str) and robot == "sim":
        src = _Scenes(head=head, max_scenes=max_scenes, robot_factory=robot_factory, scene_map=scene_map,
                      progress=progress)
    else:
        src = _Body(robot, prefix=prefix, host=host, port=port, transport=transport, timeout=timeout,
                    face_detector=face_detector, yarp_options=yarp_options, seconds=seconds, segment_s=segment_s,
                    progress=progress)
    src.check(policy=policy)
    stored = None
    if resume:
        if overwrite:
            raise InputError("resume and overwrite exclude each other")
        stored = _stored(out, src.name)
        config = CollectConfig.from_dict(stored["collect"])
        seed, policy = int(stored["seed"]), str(stored["policy"])
        if sync is None:
            sync = str(stored.get("sync", "lagged"))
        src.check(policy=policy)
    elif out.exists() and not overwrite:
        raise InputError(f"{out} already exists; pass --resume to continue it or --overwrite to replace it")
    controller, ecfg = make_collection_controller(policy, seed=seed)  # a bad policy fails before anything moves
    if attention is not None:
        ecfg = replace(ecfg, attention=attention)
    if sync is not None:
        ecfg = with_sync(ecfg, sync)
    attention = ecfg.attention
    if stored is not None:
        _check_attention(out, stored, attention, policy)
        # datasets collected before the measure was recorded ran the paper's lagged R_corr gate
        if stored.get("sync", "lagged") != ecfg.sync:
            raise InputError(f"--resume: {out} was collected with --sync {stored.get('sync', 'lagged')}, "
                             f"not {ecfg.sync}: the labels would mix two teachers; collect into a new folder")
    src.connect()  # the body, once the settings are known to be good
    ds = None
    interrupted, error = False, None
    seconds_done = {"session": 0.0, "total": 0.0}
    try:
        ds, log, config = _open_dataset(out, src, resume=resume, overwrite=overwrite, config=config, seed=seed,
                                        policy=policy, env_config=ecfg)
        counts = {k: int(log.get(k, 0)) for k in ("onsets", "kept", "labelled", src.unit)}
        dropped = dict.fromkeys(DROP_REASONS, 0)
        dropped.update({k: int(v) for k, v in log.get("dropped", {}).items()})
        seconds_done["total"] = float(log.get("seconds", 0.0))
        k = src.first(ds, log)
        results = src.results(k, controller=controller, env_config=ecfg, config=config, seed=seed, policy=policy)
        try:
            while len(ds) < samples:
                r, truth = next(results, (None, None))
                if r is None:
                    break
                _commit(ds, r.labelled, truth)
                counts["onsets"] += r.onsets
                counts["kept"] += r.kept
                counts["labelled"] += len(r.labelled)
                counts[src.unit] += 1
                seconds_done["session"] += r.seconds
                seconds_done["total"] += r.seconds
                for key, v in r.dropped.items():
                    dropped[key] += v
                k += 1
                write_json(out / LOG_NAME, {**counts, "dropped": dropped, "seconds": seconds_done["total"],
                                            **src.log(k), "attention": attention.to_dict(), "sync": ecfg.sync})
                if progress is not None:
                    progress({"scene": k, "n": len(ds)})
                if r.error is not None:
                    error = r.error
        except KeyboardInterrupt:
            if not src.catches_interrupt:
                raise
            interrupted = True  # the committed units stay; the one under way is lost
        finally:
            if hasattr(results, "close"):
                results.close()
    finally:
        try:
            src.close()
        finally:
            if ds is not None:
                ds.close()
    q = label_quality(out)
    if src.quality_reason is not None:
        q = {**q, "reason": src.quality_reason}
    return {"dataset": str(out), **src.ident, "head": src.name,
            "sr": config.sr, "samples": len(Dataset.open(out, "r")), **counts,
            "dropped": int(sum(dropped.values())), "dropped_by_reason": dropped,
            **src.summary(seconds_done, error, interrupted), "attention": attention.to_dict(), "sync": ecfg.sync,
            "quality": q}


def _open_dataset(out: Path, src, *, resume: bool, overwrite: bool, config: CollectConfig, seed: int, policy: str,
                  env_config) -> tuple[Dataset, dict, CollectConfig]:
    """The dataset to write, its log, and the config the run goes on with (a body's: at its stream's rate)."""
    if resume:
        return Dataset.open(out, "a", commit_every=1 << 30, fsync=src.fsync), read_log(out), config
    config, extra = src.open(config, seed, env_config)
    cfg_json = {"kind": KIND, "collect": config.to_dict(), "seed": int(seed), "policy": str(policy), **extra,
                "attention": env_config.attention.to_dict(), "sync": env_config.sync, "voices": _voices()}
    ds = Dataset.create(out, sr=config.sr, head=src.name, mic_distance_m=src.mic_distance_m,
                        label_source="self-supervised", config=cfg_json,
                        n_samples=int(round(config.chunk_s * config.sr)), commit_every=1 << 30, fsync=src.fsync,
                        overwrite=overwrite)
    return ds, {}, config


def _commit(ds: Dataset, labelled: list[Evidence], truth: dict | None) -> None:
    """One unit's labels as one shard."""
    if not labelled:
        return
    ds.extend(np.stack([e.x for e in labelled]), [e.azimuth_deg for e in labelled],
              [e.elevation_deg for e in labelled], pan_deg=[e.pan_deg for e in labelled],
              tilt_deg=[e.tilt_deg for e in labelled], t=[e.t for e in labelled], truth=truth)
    ds.commit()
