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

Also here, because every command that runs on a body needs them:

- :func:`make_robot` (``"sim"`` or ``"yarp"``): the factory ``run``, ``collect`` and
  ``train-policy`` share for ``--robot``;
- :class:`StreamingFaceTracker`: dlib faces, 68 landmarks and mouth area frame by frame, with
  track ids that stay stable across frames (the streaming form of
  :func:`speakerloc.vision.tracks.track_faces`, which needs the whole video); it is the
  ``face_detector`` of a :class:`~speakerloc.robot.yarp.YarpRobot`;
- :class:`RobotWorld`: any Robot as the *world* of :class:`~speakerloc.rl.env.SpeakerEnv`, for
  continuing PPO training on the real body (the paper's domain adaptation);
- :class:`RunFolder`: ``runs/<name>/`` with ``config.json``, ``steps.jsonl`` (one line per
  step, flushed as it goes), ``summary.json``, ``trajectory.png``, ``map.png`` and ``map.npz``;
  every file but the streamed log is written atomically (:mod:`speakerloc.atomic`), and the run is
  finished with Ctrl-C masked, so an interrupt never leaves a half-written file.

References
----------
Gonzalez-Billandon et al. (2020), "Self-supervised reinforcement learning for speaker
localisation with the iCub humanoid robot", Sec. III (the loop), IV-C (the bypass), V (the
real robot).
"""

from __future__ import annotations

import contextlib
import json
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

from .atomic import atomic_path, write_text
from .config import ATTENTION, HeadConfig
from .errors import InputError, RobotError
from .perception import Perception
from .robot.base import Observation
from .robot.factory import ROBOTS, make_robot
from .vision.streaming import StreamingFaceTracker, make_face_detector

__all__ = [
    "ROBOTS", "make_robot", "make_controller", "make_perception", "attention_rate",
    "StreamingFaceTracker", "make_face_detector", "RobotWorld", "RunFolder", "run_live",
    "status_text",
]

# ---------------------------------------------------------------------------------------------
# bodies, perception, controllers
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
    from .rl.baselines import controllers
    from .rl.env import EnvConfig

    if localiser is not None:
        from .rl.bypass import BypassController

        cfg = EnvConfig()
        return BypassController(localiser, chunk_s=chunk_s, pan_step_deg=cfg.pan_step_deg, limits=limits), cfg
    name = str(policy) if policy is not None else "default"
    if name == "tracks":
        from .rl.tracks import TrackController

        cfg = EnvConfig()
        return TrackController(pan_step_deg=cfg.pan_step_deg, limits=limits, keep_history=True), cfg
    if name in controllers:
        return controllers[name](seed), EnvConfig()
    from .rl.policy import PolicyController

    if name not in ("default", "policy") and not Path(name).exists():
        raise InputError(f"policy {name!r}: expected 'default', 'scripted', 'random', 'tracks' or the path of a "
                         "trained policy (run folder or model.pt)")
    ctl = PolicyController(None if name in ("default", "policy") else name)
    return ctl, ctl.env_config


class RobotWorld:
    """Any :class:`~speakerloc.robot.base.Robot` as the *world* of :class:`~speakerloc.rl.env.SpeakerEnv`.

    ``SpeakerEnv(RobotWorld(make_robot("yarp")), config=cfg)`` is an environment on the real
    body: an episode's spec (drawn by the env from its scenario) only sets the episode length
    (``spec.duration_s``); where the people are is up to the room. ``reset`` forgets the
    perception (a new episode) and, with ``home``, sends the head to a pose first; ``step`` is
    :meth:`speakerloc.rl.full.FullWorld.step`. There is no ground truth: the reward is the
    env's own, from the percept (R_face + R_corr), which is what makes training on the robot
    possible at all.

    Parameters
    ----------
    robot : Robot
    config : EnvConfig, optional
    home : (pan, tilt) or None
        Pose (deg) the head is sent to at each reset; ``None`` starts where it is.
    settle_s : float
        Sensing (s) discarded after the home move, while the head travels.
    """

    def __init__(self, robot, *, config=None, home: tuple[float, float] | None = (0.0, 0.0),
                 settle_s: float = 1.0):
        from .rl.env import EnvConfig

        self.robot = robot
        self.config = config if config is not None else EnvConfig()
        self.camera = robot.camera
        self.limits = robot.limits
        self.home = home
        self.settle_s = float(settle_s)
        self.perception = None

    def _percept(self, obs: Observation):
        if self.perception is None or self.perception.sr != int(obs.audio.sr):
            self.perception = make_perception(int(obs.audio.sr), robot=self.robot, env_config=self.config)
        return self.perception.update(obs)

    def reset(self, spec=None, *, seed: int | None = None):
        """Start an episode; returns the Percept after the first ``step_s`` of sensing."""
        if self.home is not None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.robot.move(*self.home)
            if self.settle_s > 0:
                self.robot.read(self.settle_s)
        if self.perception is not None:
            self.perception.reset()
        return self._percept(self.robot.read(self.config.step_s))

    def step(self, d_pan: float, d_tilt: float):
        """Command a relative head move, sense for ``step_s``; returns the Percept."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pushing against the neck limits is expected
            if d_pan or d_tilt:
                self.robot.step_head(d_pan, d_tilt)
            obs = self.robot.read(self.config.step_s)
        return self._percept(obs)

    def close(self):
        self.robot.close()


# ---------------------------------------------------------------------------------------------
# the run folder
def _atomic_write_text(path: Path, text: str) -> Path:
    return write_text(path, text)


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    return repr(o)


class RunFolder:
    """``runs/<name>/`` of a live run: config, a JSON-lines log of every step, figures.

    ``config.json`` is written when the folder opens (atomically) and again at the end with the
    summary folded in; ``steps.jsonl`` gets one line per step, each written and flushed whole,
    so the log is always a sequence of complete lines.

    Parameters
    ----------
    path : path
        The run folder (created; must not hold another run unless ``overwrite``).
    config : dict
        What the run was started with (JSON-able).
    """

    def __init__(self, path, config: dict, *, overwrite: bool = False):
        self.path = Path(path)
        if (self.path / "config.json").exists() and not overwrite:
            raise InputError(f"run folder {self.path} already holds a run; choose another --name or --overwrite")
        self.path.mkdir(parents=True, exist_ok=True)
        self.config = dict(config)
        _atomic_write_text(self.path / "config.json", json.dumps(self.config, indent=1, default=_json_default))
        self._log = open(self.path / "steps.jsonl", "w")
        self.closed = False

    def log(self, record: dict) -> None:
        self._log.write(json.dumps(record, default=_json_default) + "\n")
        self._log.flush()

    def close(self, summary: dict, *, records: list[dict], maps: list, truth=None) -> dict:
        """Flush the log, write summary, config and figures. Returns the paths written."""
        if self.closed:
            return {}
        self.closed = True
        self._log.flush()
        os.fsync(self._log.fileno())
        self._log.close()
        files = {"config": str(self.path / "config.json"), "log": str(self.path / "steps.jsonl")}
        _atomic_write_text(self.path / "summary.json", json.dumps(summary, indent=1, default=_json_default))
        files["summary"] = str(self.path / "summary.json")
        if records:
            files.update(_write_figures(self.path, records, maps, truth=truth, title=self.config.get("name", "")))
        self.config["summary"] = summary
        _atomic_write_text(self.path / "config.json", json.dumps(self.config, indent=1, default=_json_default))
        return files


def _write_figures(folder: Path, records: list[dict], maps: list, *, truth=None, title: str = "") -> dict:
    from types import SimpleNamespace

    from .audio.attention import MAP_AZIMUTH_DEG
    from .report.attention import plot_map
    from .report.policy import plot_trajectory

    t = np.array([r["t"] for r in records], dtype=np.float64)
    pan = np.array([r["pan"] for r in records], dtype=np.float64)
    out = {}
    people, speaking = [], np.zeros((t.size, 0), dtype=bool)
    if truth is not None:
        people = list(truth.people())
        speaking = np.asarray(truth.speaking(t), dtype=bool).reshape(t.size, -1)
    trace = {"t": t, "pan": pan, "people": people, "speaking": speaking,
             "centred": np.array([bool(r["centred"]) for r in records])}
    out["trajectory"] = str(plot_trajectory(
        trace, folder / "trajectory.png",
        title=f"{title}: head pan (dots: a face centred, as perceived)"))
    post = np.full((t.size, MAP_AZIMUTH_DEG.size), np.nan, dtype=np.float32)
    for i, m in enumerate(maps):
        if m is not None:
            post[i] = m
    az = np.array([np.nan if r["azimuth_world"] is None else r["azimuth_world"] for r in records])
    res = SimpleNamespace(t=t, posterior=post, azimuth_grid_deg=MAP_AZIMUTH_DEG, azimuth_world=az, pan_deg=pan,
                          frame_length=1, sr=1)
    true_az = None
    if people:
        true_az = [p["azimuth_world"] for p in people if abs(p["azimuth_world"]) <= 180]
    out["map"] = str(plot_map(res, folder / "map.png", true_azimuth_world=true_az,
                              title=f"{title}: attention map over time (one column per step)"))
    with atomic_path(folder / "map.npz") as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, t=t, posterior=post, azimuth_grid_deg=MAP_AZIMUTH_DEG, pan_deg=pan)
    out["map_data"] = str(folder / "map.npz")
    return out


# ---------------------------------------------------------------------------------------------
# the loop
def _record(k: int, percept, action: int, wall_s: float) -> dict:
    from .rl.env import ACTIONS, centred_corr

    centred, rc = centred_corr(percept)
    return {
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


def status_text(rec: dict, *, rate_hz: float | None = None, rtf: float | None = None) -> str:
    """The one-line status of a step record: t, head, L, faces, centred face's R_corr, action."""
    rc = rec.get("centred_r_corr")
    parts = [
        f"t {rec['t']:7.2f} s", f"head pan {rec['pan']:+6.1f}° tilt {rec['tilt']:+5.1f}°",
        f"L {rec['label'] or '-':>9s}", f"faces {len(rec['faces'])}",
        f"centred R_corr {'-' if rc is None else f'{rc:+.2f}':>5s}", f"action {rec['action_name']:>7s}",
    ]
    if rate_hz is not None:
        parts.append(f"{rate_hz:4.1f} steps/s")
    if rtf is not None:
        parts.append(f"RTF {rtf:4.2f}")
    return " | ".join(parts)


class _Status:
    """A rich Live line on a terminal; elsewhere a plain line every ``every_s`` of robot time."""

    def __init__(self, mode: str, every_s: float = 1.0, stream=None):
        self.mode, self.every_s = mode, float(every_s)
        self.stream = stream if stream is not None else sys.stderr
        self._live = None
        self._next = 0.0
        if mode == "live":
            from rich.console import Console
            from rich.live import Live

            self._live = Live("", console=Console(file=self.stream), refresh_per_second=8, transient=False)
            self._live.start()

    def update(self, rec: dict, **kw) -> None:
        if self.mode == "none":
            return
        text = status_text(rec, **kw)
        if self._live is not None:
            self._live.update(text)
        elif rec["t"] >= self._next:
            self._next = rec["t"] + self.every_s
            print(text, file=self.stream, flush=True)

    def stop(self) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None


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
            warnings.simplefilter("ignore")
            robot.move(h.pan_deg, h.tilt_deg)
    except Exception:  # noqa: BLE001 - best effort on the way out; close() stops it too
        pass


def _tracks_figure(path: Path, controller, truth) -> str | None:
    """``tracks.png`` of a track-driven controller's history (None for other controllers)."""
    hist = getattr(controller, "history", None)
    if not hist:
        return None
    from .report.tracks import plot_tracks

    t = np.array([h[0] for h in hist])
    maps = getattr(controller, "maps", None)
    true_az = speaking = None
    if truth is not None:
        try:
            true_az = [p["azimuth_world"] for p in truth.people()]
            speaking = np.asarray(truth.speaking(t), dtype=bool).reshape(t.size, -1)
        except (AttributeError, TypeError, KeyError):
            true_az = speaking = None
    p = plot_tracks(Path(path) / "tracks.png", t, np.asarray(maps) if maps and len(maps) == t.size else None, hist,
                    pan_deg=[h[1] for h in hist], true_azimuth_world=true_az, speaking=speaking)
    return p.name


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
    from .rl.env import ACTIONS, EnvConfig, StateStack, action_delta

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
    st = _Status(status)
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
                perception = make_perception(int(obs.audio.sr), robot=robot, env_config=cfg)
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
                    warnings.simplefilter("ignore")  # the clamp at the neck limits is expected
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
                summary["files"] = folder.close(summary, records=records, maps=maps, truth=truth)
                summary["run_dir"] = str(folder.path)
                fig = _tracks_figure(folder.path, controller, truth)
                if fig is not None:
                    summary["files"]["tracks"] = str(folder.path / fig)
    summary["records"] = records
    return summary
