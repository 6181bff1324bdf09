"""The live loop: one code path that drives any body (simulator or the iCub over YARP).

Every step of :func:`run_live` is

1. ``obs = robot.read(step_s)``                    (the senses, :class:`~speakerloc.robot.base.Observation`)
2. ``percept = perception.update(obs)``            (:class:`~speakerloc.perception.Perception`)
3. ``action = controller.act(state, percept)``     (policy, scripted rule or the localiser bypass)
4. ``robot.step_head(d_pan, d_tilt)``              (only for a move: "nothing" sends no command)

using nothing but the :class:`~speakerloc.robot.base.Robot` protocol (``read``, ``step_head``,
``move``, ``head``, ``close``, ``camera``, ``limits``). The step is the one of the environment
the controller was trained in (:class:`~speakerloc.rl.env.FullWorld` runs the same four lines),
so a policy cannot tell the simulator from the robot; ``tests/test_live.py`` records every
call the loop makes to either body, and ``tests/yarp/test_live_yarp.py`` replays a simulated
run through a real YARP peer and gets the same actions and percepts back.

Also here: :func:`make_controller`, the controller of a run by name (``--policy``,
``--localiser``). What the loop uses lives where its kind does, and is re-exported here for the
commands that drive a body:

- :func:`~speakerloc.robot.factory.make_robot` (``"sim"`` or ``"yarp"``, ``--robot``);
- :class:`~speakerloc.vision.streaming.StreamingFaceTracker`, the ``face_detector`` of a
  :class:`~speakerloc.robot.yarp.YarpRobot`;
- :class:`~speakerloc.rl.robot_world.RobotWorld`: any Robot as the *world* of
  :class:`~speakerloc.rl.env.SpeakerEnv` (PPO continued on the real body);
- :class:`~speakerloc.runfolder.RunFolder`: ``runs/<name>/`` with ``config.json``, ``steps.jsonl``
  (one line per step, flushed as it goes) and ``summary.json``, written atomically; the figures
  (``trajectory.png``, ``map.png`` and ``map.npz``, ``tracks.png``) are
  :mod:`speakerloc.report.live`'s and the status line :mod:`speakerloc.report.status`'s. The run
  is finished with Ctrl-C masked, so an interrupt never leaves a half-written file.

References
----------
Gonzalez-Billandon et al. (2020), "Self-supervised reinforcement learning for speaker
localisation with the iCub humanoid robot", Sec. III (the loop), IV-C (the bypass), V (the
real robot).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .config import ATTENTION, HeadConfig
from .errors import HeadLimitWarning, InputError, RobotError
from .perception import Perception
from .report.live import tracks_figure, write_run_figures
from .report.status import StatusLine, status_text
from .rl.baselines import controllers
from .rl.bypass import BypassController
from .rl.env import ACTIONS, EnvConfig, StateStack, action_delta, centred_corr
from .rl.policy import PolicyController
from .rl.robot_world import RobotWorld
from .rl.tracks import TrackController
from .robot.factory import ROBOTS, make_robot
from .runfolder import RunFolder
from .vision.streaming import StreamingFaceTracker, make_face_detector

__all__ = [
    "ROBOTS", "make_robot", "make_controller", "make_perception", "attention_rate",
    "StreamingFaceTracker", "make_face_detector", "RobotWorld", "RunFolder", "run_live",
    "status_text",
]


def attention_rate(sr: int) -> int:
    """Rate (Hz) the loop's attention runs at for audio at ``sr`` (:meth:`AttentionConfig.rate_for`)."""
    return ATTENTION.rate_for(sr)


def make_perception(sr: int, *, robot=None, env_config=None):
    """The :class:`~speakerloc.perception.Perception` of a body at ``sr`` Hz (:meth:`Perception.for_body`)."""
    return Perception.for_body(sr, robot=robot, env_config=env_config)


def make_controller(policy: str | os.PathLike | None = "default", *, localiser=None, seed: int = 0,
                    limits: HeadConfig | None = None, chunk_s: float = 0.5):
    """The controller of a run and the environment config it acts in.

    Parameters
    ----------
    policy : str or path
        ``"default"`` (the shipped policy), ``"scripted"``, ``"random"``, ``"tracks"`` (turn to the
        talker track heard most now, :class:`~speakerloc.rl.tracks.TrackController`), or a trained
        policy's run folder / ``model.pt``.
    localiser : str, optional
        A deep localiser (``"model:icub"``, ``"model:cortex"`` or a model file): the head then
        turns straight to its estimates (:class:`~speakerloc.rl.bypass.BypassController`) instead
        of following ``policy``.

    Returns
    -------
    (controller, EnvConfig)
    """
    if localiser is not None:
        cfg = EnvConfig()
        return BypassController(localiser, chunk_s=chunk_s, pan_step_deg=cfg.pan_step_deg, limits=limits), cfg
    name = str(policy) if policy is not None else "default"
    if name == "tracks":
        cfg = EnvConfig()
        return TrackController(pan_step_deg=cfg.pan_step_deg, limits=limits, keep_history=True), cfg
    if name in controllers:
        return controllers[name](seed), EnvConfig()
    if name not in ("default", "policy") and not Path(name).exists():
        raise InputError(f"policy {name!r}: expected 'default', 'scripted', 'random', 'tracks' or the path of a "
                         "trained policy (run folder or model.pt)")
    ctl = PolicyController(None if name in ("default", "policy") else name)
    return ctl, ctl.env_config


def _record(k: int, percept, action: int, wall_s: float) -> dict:
    centred, rc = centred_corr(percept)
    rec = {
        "step": k, "t": round(float(percept.t), 6), "wall_s": round(wall_s, 4),
        "pan": round(float(percept.head[0]), 4), "tilt": round(float(percept.head[1]), 4),
        "label": percept.label if percept.speech_active else None,
        "azimuth_world": None if percept.azimuth_world is None else round(float(percept.azimuth_world), 3),
        "azimuth_ego": None if percept.azimuth_ego is None else round(float(percept.azimuth_ego), 3),
        "speech_active": bool(percept.speech_active), "speech_onset": bool(percept.speech_onset),
        "faces": [[int(tid), [round(float(v), 2) for v in box]] for tid, box in percept.faces],
        "centre_face": percept.centre_face, "centred": bool(centred),
        "r_corr": {str(k2): [round(float(r), 4), bool(d)] for k2, (r, d) in sorted(percept.r_corr.items())},
        "centred_r_corr": round(float(rc), 4) if centred else None,
        "action": int(action), "action_name": ACTIONS[int(action)],
    }
    d = getattr(percept, "speaker", None)
    if d is not None:  # the "cca" perception's decision: who talks (None: nobody or not sure)
        rec["speaker"] = {"who": d.who, "confidence": round(float(d.confidence), 4),
                          "nobody": round(float(d.nobody), 4)}
    return rec


@contextlib.contextmanager
def _no_interrupt():
    """Defer Ctrl-C while a run is being closed (only possible in the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got = []
    old = signal.signal(signal.SIGINT, lambda *a: got.append(a))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _stop_head(robot) -> None:
    """Hold the head where it is (the Robot protocol has no stop: an absolute move to 'now')."""
    try:
        h = robot.head()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HeadLimitWarning)  # holding a clamped pose is not news
            robot.move(h.pan_deg, h.tilt_deg)
    except Exception:  # noqa: BLE001 - best effort on the way out; close() stops it too
        pass


def run_live(robot, controller, *, env_config=None, perception=None, seconds: float | None = None,
             steps: int | None = None, run_dir=None, config: dict | None = None, overwrite: bool = False,
             status: str = "none", realtime: bool = False, close_robot: bool = True, truth=None,
             on_step: Callable[[dict, object], None] | None = None, attended=None) -> dict:
    """Drive ``robot`` with ``controller`` until ``seconds`` of robot time or ``steps`` steps (or Ctrl-C).

    Parameters
    ----------
    robot : Robot
        Any body (:func:`make_robot`); only the Robot protocol is used.
    controller : Controller
        ``reset()``, ``act(state, percept) -> action``; one with an ``observe(obs)`` method (the
        localiser bypass) also gets every Observation.
    env_config : EnvConfig, optional
        Step length, head steps, state layout (the controller's; default :class:`EnvConfig`).
    perception : Perception, optional
        Built at the first Observation from its sample rate when omitted (a YARP body's rate is
        known only then).
    seconds, steps : optional
        When to stop (at least one, or run until Ctrl-C / the body ends).
    run_dir : path, optional
        Write the run folder there (:class:`RunFolder`).
    config : dict, optional
        Stored in ``config.json`` (the command line, the body, the controller...).
    status : {"none", "live", "lines"}
        The status line: rich Live, plain lines once per robot second, or nothing.
    realtime : bool
        Pace the loop so robot time never runs ahead of wall-clock time (a simulator then
        behaves like a robot; a real body paces itself).
    close_robot : bool
        Close the robot at the end (it stops the head); otherwise the head is only held.
    truth : object, optional
        ``people()`` and ``speaking(t)`` of a simulated scene, for the trajectory figure only (it
        is read after the run, never by the loop).
    on_step : callable(record, percept), optional
    attended : AttendedVoice, optional
        Gets every chunk of the ears with its percept and writes the attended talker's enhanced
        voice (:class:`speakerloc.enhance.attended.AttendedVoice`, e.g. ``run_dir/attended.wav``);
        closed with the run.

    Returns
    -------
    dict
        Summary: steps, robot and wall seconds, step rate, real-time factor, actions histogram,
        share of steps with a face centred, ``interrupted``, ``stopped_by`` and the files written.
    """
    cfg = env_config if env_config is not None else EnvConfig()
    if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
        raise InputError(f"seconds must be a positive number, got {seconds!r}")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1):
        raise InputError(f"steps must be a positive integer, got {steps!r}")
    if status not in ("none", "live", "lines"):
        raise InputError(f"status must be 'none', 'live' or 'lines', got {status!r}")
    max_steps = steps if steps is not None else None
    if seconds is not None:
        n = int(math.floor(seconds / cfg.step_s + 1e-9))
        if n < 1:
            raise InputError(f"seconds={seconds} is shorter than one step ({cfg.step_s} s)")
        max_steps = n if max_steps is None else min(max_steps, n)
    folder = RunFolder(run_dir, {**(config or {}), "env": cfg.to_dict()}, overwrite=overwrite) if run_dir else None
    stack = StateStack(cfg, robot.limits)
    observe = getattr(controller, "observe", None)
    records: list[dict] = []
    maps: list = []
    counts = dict.fromkeys(ACTIONS, 0)
    interrupted, stopped_by, error = False, "steps", None
    st = StatusLine(status)
    controller.reset()
    t_wall0 = time.monotonic()
    t_robot0 = None
    k = 0
    try:
        while max_steps is None or k < max_steps:
            try:
                obs = robot.read(cfg.step_s)
            except RobotError as exc:
                # a simulated scene that ends (or a body that went away) ends the run, cleanly
                stopped_by, error = "robot", str(exc)
                break
            if t_robot0 is None:
                t_robot0 = float(obs.audio.t0)
            if perception is None:
                perception = Perception.for_body(int(obs.audio.sr), robot=robot, env_config=cfg)
            percept = perception.update(obs)
            if observe is not None:
                observe(obs)
            if attended is not None:
                attended.feed(obs.audio.samples, int(obs.audio.sr), percept)
            state = stack.push(percept)
            action = int(controller.act(state, percept))
            d_pan, d_tilt = action_delta(action, cfg)
            if d_pan or d_tilt:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", HeadLimitWarning)  # the clamp at the neck limits is expected
                    robot.step_head(d_pan, d_tilt)
            wall = time.monotonic() - t_wall0
            rec = _record(k, percept, action, wall)
            tracker = getattr(controller, "tracker", None)
            if tracker is not None:  # a track-driven controller: its talker tracks, in the log
                rec["tracks"] = [tr.to_dict() for tr in tracker.tracks]
            records.append(rec)
            maps.append(None if percept.map is None else np.asarray(percept.map, dtype=np.float32))
            counts[ACTIONS[action]] += 1
            if folder is not None:
                folder.log(rec)
            if on_step is not None:
                on_step(rec, percept)
            k += 1
            robot_s = float(percept.t) - t_robot0
            if realtime and robot_s > wall:
                time.sleep(robot_s - wall)
                wall = time.monotonic() - t_wall0
            st.update(rec, rate_hz=k / max(wall, 1e-9), rtf=wall / max(robot_s, 1e-9))
    except KeyboardInterrupt:
        interrupted, stopped_by = True, "interrupt"
    finally:
        with _no_interrupt():
            st.stop()
            if close_robot:
                try:
                    robot.close()
                except Exception as exc:  # noqa: BLE001 - report, keep closing the folder
                    error = f"{error + '; ' if error else ''}close failed: {exc}"
            else:
                _stop_head(robot)
            wall = time.monotonic() - t_wall0
            robot_s = (records[-1]["t"] - t_robot0) if records else 0.0
            summary = {
                "steps": len(records), "robot_seconds": round(robot_s, 3), "wall_seconds": round(wall, 3),
                "steps_per_s": round(len(records) / wall, 3) if wall > 0 else None,
                "real_time_factor": round(wall / robot_s, 4) if robot_s > 0 else None,
                "actions": counts,
                "frac_centred": round(float(np.mean([r["centred"] for r in records])), 4) if records else None,
                "frac_speech": round(float(np.mean([r["speech_active"] for r in records])), 4) if records else None,
                "interrupted": interrupted, "stopped_by": stopped_by, "error": error,
            }
            if attended is not None:
                # a run that crashed leaves no half-written attended.wav (interrupted is clean)
                try:
                    summary["attended"] = attended.close(ok=sys.exc_info()[0] in (None, KeyboardInterrupt))
                except Exception as exc:  # noqa: BLE001 - report, keep closing the folder
                    summary["error"] = f"{error + '; ' if error else ''}attended voice failed: {exc}"
            if folder is not None:
                files = folder.close(summary)
                if records:
                    files.update(write_run_figures(folder.path, records, maps, truth=truth,
                                                   title=folder.config.get("name", "")))
                fig = tracks_figure(folder.path, controller, truth)
                if fig is not None:
                    files["tracks"] = str(fig)
                summary["files"] = files
                summary["run_dir"] = str(folder.path)
    summary["records"] = records
    return summary
