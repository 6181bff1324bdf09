"""The iCub body over YARP: :class:`YarpRobot`, an implementation of :class:`~speakerloc.robot.Robot`.

Ports used (``<prefix>`` is ``/icub`` on the robot, ``/icubSim`` in the simulator):

========================================  ===============================  =====================
robot port                                content                          we read/write it as
========================================  ===============================  =====================
``<prefix>/head/state:o``                 ``yarp::sig::Vector``, 6 joints  ``/speakerloc/head/state:i``
``<prefix>/head/rpc:i`` (3.x) or          control-board RPC (vocab, or     ``/speakerloc/head/rpc:o``
``<prefix>/head/nws/rpc:i`` (4.x)         thrift ControlBoardMsgs)
``<prefix>/cam/left``                     ``ImageOf<PixelRgb>``            ``/speakerloc/cam/left:i``
``<prefix>/microphone/audio:o``           ``yarp::sig::Sound``             ``/speakerloc/audio:i``
========================================  ===============================  =====================

Head joints (the iCub head control board): 0 neck pitch (+ up), 1 neck roll, 2 neck yaw
(+ left), 3 eyes tilt, 4 eyes version, 5 eyes vergence, all in degrees. ``pan`` is joint 2
and ``tilt`` joint 0. Only the neck pitch and yaw are commanded; the eyes are stopped once at
start and never commanded, so they stay still.

Control-board commands: the board's protocol is detected from what it answers
(:func:`.controlboard.detect_board`): YARP 3.x boards (``controlboardwrapper2``, the 3.x
``controlBoard_nws_yarp``) speak vocab RPC on ``<prefix>/head/rpc:i`` (reference speeds
``[set] [velg] n (joints) (speeds)``, moves ``[set] [posg] ...``, stops ``[set] [stog] ...``,
control mode ``[set] [icmd] [cmod] j [pos]``); the YARP 4.x ``controlBoard_nws_yarp`` speaks
the thrift ``ControlBoardMsgs`` service on ``<prefix>/head/nws/rpc:i``
(``setTrajSpeedGroupRPC``, ``positionMoveGroupRPC``, ``stopGroupRPC``,
``setControlModeGroupRPC``). Both get the same clamping, reference speed, watchdog and stop.
The camera port is ``/<prefix>/cam/<side>`` from ``frameGrabber_nws_yarp``
(icub-tech-iit/documentation ``docs/robot_sensors/yarp_nws_convention.md``).

Audio, video and head poses are aligned by their envelope timestamps (the sender's clock),
not by arrival; a stream without envelopes falls back to arrival time with a warning.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ...config import FMAX_HZ, CameraConfig, HeadConfig
from ...errors import HeadLimitWarning, InputError, SpeakerlocWarning
from ..base import AudioChunk, CameraFrame, Face, HeadPose, Observation
from .bottle import Vocab
from .controlboard import ControlBoard, detect_board, rpc_port_candidates
from .errors import (
    PortNotFoundError,
    YarpCommandError,
    YarpConnectionError,
    YarpProtocolError,
    YarpRateError,
)
from .messages import sound_start_time
from .transport import StreamItem, Transport, make_transport

log = logging.getLogger("speakerloc.yarp")

PITCH, ROLL, YAW = 0, 1, 2
NECK = (PITCH, ROLL, YAW)
EYES = (3, 4, 5)
#: Lowest sample rate the perception can take: the gammatone bank reaches FMAX_HZ.
MIN_SR = int(math.ceil(2 * FMAX_HZ / 1000.0)) * 1000


def _check_port_name(what: str, name: str | None) -> None:
    if name is not None and (not isinstance(name, str) or not name.startswith("/")):
        raise InputError(f"{what} must be a YARP port name starting with '/', got {name!r}")


@dataclass(frozen=True)
class YarpPorts:
    """Names of the robot's ports.

    ``head_rpc`` is the control-board RPC port: the one named with ``rpc=``, else the first
    of :attr:`rpc_candidates` (``<prefix>/head/nws/rpc:i`` for 4.x, ``<prefix>/head/rpc:i``
    for 3.x) until :class:`YarpRobot` has found which one answers. ``head_command`` is the
    board's streaming command port (``<prefix>/head/command:i``); it is reported, never
    written: every command goes over RPC, where the board answers it.
    """

    head_state: str
    head_rpc: str
    camera: str
    audio: str
    head_command: str = ""
    rpc_candidates: tuple[str, ...] = ()

    @classmethod
    def for_prefix(cls, prefix: str = "/icub", *, audio: str | None = None,
                   camera: str | None = None, part: str = "head", rpc: str | None = None,
                   command: str | None = None) -> YarpPorts:
        if not prefix.startswith("/") or prefix.endswith("/"):
            raise InputError(f"prefix must look like '/icub' or '/icubSim', got {prefix!r}")
        for what, name in (("audio_port", audio), ("camera_port", camera),
                           ("rpc_port", rpc), ("command_port", command)):
            _check_port_name(what, name)
        cands = (rpc,) if rpc else tuple(rpc_port_candidates(prefix, part))
        return cls(head_state=f"{prefix}/{part}/state:o", head_rpc=cands[0],
                   camera=camera or f"{prefix}/cam/left",
                   audio=audio or f"{prefix}/microphone/audio:o",
                   head_command=command or f"{prefix}/{part}/command:i", rpc_candidates=cands)


def clamp_head(pan_deg: float, tilt_deg: float, limits: HeadConfig) -> tuple[float, float, bool]:
    """Clamp a head pose to the neck limits; returns ``(pan, tilt, was_clamped)``."""
    for name, v in (("pan_deg", pan_deg), ("tilt_deg", tilt_deg)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise InputError(f"{name} must be a number of degrees, got {type(v).__name__}")
        if not math.isfinite(float(v)):
            raise InputError(f"{name} must be finite, got {v}")
    pan = min(max(float(pan_deg), limits.yaw_min_deg), limits.yaw_max_deg)
    tilt = min(max(float(tilt_deg), limits.pitch_min_deg), limits.pitch_max_deg)
    return pan, tilt, (pan != float(pan_deg) or tilt != float(tilt_deg))


def clamp_speed(speed_dps: float | None, limits: HeadConfig) -> float:
    """Reference speed (deg/s) in ``(0, limits.speed_dps]``; ``None`` = the limit."""
    if speed_dps is None:
        return float(limits.speed_dps)
    if not math.isfinite(float(speed_dps)) or speed_dps <= 0:
        raise InputError(f"speed_dps must be a positive number of deg/s, got {speed_dps}")
    return min(float(speed_dps), float(limits.speed_dps))


def head_move_bottles(pan_deg: float, tilt_deg: float, speed_dps: float) -> list[list]:
    """The control-board commands for one neck move (already clamped values)."""
    joints = [PITCH, YAW]
    return [
        [Vocab("set"), Vocab("velg"), 2, joints, [float(speed_dps), float(speed_dps)]],
        [Vocab("set"), Vocab("posg"), 2, joints, [float(tilt_deg), float(pan_deg)]],
    ]


def stop_bottle(joints=NECK) -> list:
    """Stop the given joints (``[set] [stog] n (joints)``)."""
    return [Vocab("set"), Vocab("stog"), len(joints), list(joints)]


def position_mode_bottle(joint: int) -> list:
    """Put one joint in position control (``[set] [icmd] [cmod] j [pos]``)."""
    return [Vocab("set"), Vocab("icmd"), Vocab("cmod"), int(joint), Vocab("pos")]


def _failed(reply: list) -> bool:
    return bool(reply) and isinstance(reply[0], Vocab) and str(reply[0]) == "fail"


class YarpRobot:
    """The iCub (or the iCub simulator) as a :class:`~speakerloc.robot.Robot`.

    Parameters
    ----------
    prefix : str
        Robot port prefix: ``"/icub"`` or ``"/icubSim"``.
    transport : {"auto", "bindings", "pure"} or Transport
        ``"auto"`` uses the official ``yarp`` bindings when they import, else the pure-Python
        client; a :class:`~.transport.Transport` instance is used as given.
    local_prefix : str
        Prefix of the names we connect as (``/speakerloc/...``).
    host, port : str, int, optional
        Name server address (default: ``$SPEAKERLOC_YARP_SERVER``, the YARP config, 127.0.0.1:10000).
    timeout : float
        Seconds for every network operation, and the longest wait for data.
    version : int, optional
        Force the YARP wire version (3 or 4) of the pure client; default: ask the name server.
    limits : HeadConfig
        Neck limits and maximum speed; every command is clamped to them before it is sent.
    camera : CameraConfig
        Field of view; width and height are updated from the first image.
    face_detector : callable, optional
        ``face_detector(image) -> tuple[Face, ...]`` run on each frame; without it, frames carry
        the image and no faces.
    audio_port, camera_port : str, optional
        Override the sound and image port names (see :class:`YarpPorts`).
    rpc_port : str, optional
        The control board's RPC port; default: whichever of ``<prefix>/head/nws/rpc:i``
        (YARP 4.x) and ``<prefix>/head/rpc:i`` (3.x) answers.
    command_port : str, optional
        The board's streaming command port (reported by :meth:`describe`, not written).
    board_protocol : {"vocab", "thrift"}, optional
        Force the control-board protocol instead of detecting it.
    speed_dps : float, optional
        Reference speed of head moves (deg/s), clamped to ``limits.speed_dps``.
    watchdog_s : float
        Stop the neck when no ``move``/``step_head`` arrived for this long while it may be
        moving (0 disables).
    min_sr : int
        Lowest sample rate accepted (default 16 kHz: the gammatone bank reaches 7.8 kHz).
    keep_images : bool
        Keep ``CameraFrame.image`` (``False`` drops images once faces were detected).
    wait_first : bool
        Wait (up to ``timeout``) for the first head state before returning.
    """

    def __init__(self, prefix: str = "/icub", *, transport: str | Transport = "auto",
                 local_prefix: str = "/speakerloc", host: str | None = None,
                 port: int | None = None, timeout: float = 2.0, version: int | None = None,
                 limits: HeadConfig | None = None, camera: CameraConfig | None = None,
                 face_detector: Callable[[np.ndarray], tuple[Face, ...]] | None = None,
                 audio_port: str | None = None, camera_port: str | None = None,
                 rpc_port: str | None = None, command_port: str | None = None,
                 board_protocol: str | None = None,
                 speed_dps: float | None = None, watchdog_s: float = 1.0,
                 min_sr: int = MIN_SR, keep_images: bool = True, wait_first: bool = True):
        if timeout <= 0 or not math.isfinite(timeout):
            raise InputError(f"timeout must be a positive number of seconds, got {timeout}")
        if face_detector is not None and not callable(face_detector):
            raise InputError("face_detector must be a callable image -> tuple[Face, ...]")
        self.prefix = prefix
        self.ports = YarpPorts.for_prefix(prefix, audio=audio_port, camera=camera_port,
                                          rpc=rpc_port, command=command_port)
        self.board_protocol = board_protocol
        self.board: ControlBoard | None = None
        self.local_prefix = local_prefix.rstrip("/")
        self.limits = limits or HeadConfig()
        self.camera = camera or CameraConfig()
        self.face_detector = face_detector
        self.speed_dps = clamp_speed(speed_dps, self.limits)
        self.watchdog_s = float(watchdog_s)
        self.min_sr = int(min_sr)
        self.keep_images = keep_images
        self.timeout = float(timeout)
        self._lock = threading.RLock()
        self._closed = False
        self._moving = False
        self._last_cmd = time.monotonic()
        self._pose: HeadPose | None = None
        self._poses: collections.deque[HeadPose] = collections.deque(maxlen=4096)
        self._audio_left: tuple[np.ndarray, int, float] | None = None
        self._frames_left: list[CameraFrame] = []
        self._prev_t0: float | None = None  # start (s) of the last chunk read
        self._last_frame_t = -math.inf      # stamp (s) of the last frame delivered
        self._warned_no_stamp: set[str] = set()
        self._zero_stamps: dict[str, set[int]] = {}
        self._own_transport = not isinstance(transport, Transport)
        self.transport = (make_transport(transport, host=host, port=port, timeout=timeout,
                                         version=version)
                          if self._own_transport else transport)
        try:
            self._open(wait_first)
        except BaseException:
            self.close()
            raise

    # -- set-up ----------------------------------------------------------------------------
    def _open(self, wait_first: bool) -> None:
        t, p = self.transport, self.ports
        missing = [n for n in (p.head_state, p.audio, p.camera) if not t.exists(n)]
        if not any(t.exists(n) for n in p.rpc_candidates):
            missing.append(" or ".join(p.rpc_candidates))
        if missing:
            raise PortNotFoundError(
                "missing YARP port(s): " + ", ".join(missing) + f" (prefix {self.prefix}; is the "
                "robot/simulator running and are the microphone and camera devices started? "
                "override with audio_port=/camera_port=/rpc_port=)")
        lp = self.local_prefix
        self._state = t.open_stream(p.head_state, "vector", local=f"{lp}/head/state:i")
        self._audio = t.open_stream(p.audio, "sound", local=f"{lp}/audio:i")
        self._video = t.open_stream(p.camera, "image", local=f"{lp}/cam/left:i")
        if wait_first:
            item = self._state.get(self.timeout)
            if item is None:
                raise YarpConnectionError(
                    f"no head state from {p.head_state} within {self.timeout:g} s")
            self._pose = self._to_pose(item)
            self._poses.append(self._pose)
        self.board = detect_board(t, p.rpc_candidates, local=f"{lp}/head/rpc:o",
                                  protocol=self.board_protocol)
        self.ports = dataclasses.replace(p, head_rpc=self.board.port)
        if self.board.n_axes is not None and self.board.n_axes < 3:
            raise YarpProtocolError(
                f"control board {self.board.port} has {self.board.n_axes} axes: a head with "
                "at least neck pitch, roll and yaw (3) is needed")
        log.info("YarpRobot %s: %s; head board: %s", self.prefix, t.describe(),
                 self.board.describe())
        joints = [j for j in NECK + EYES if j < (self.board.n_axes or 6)]
        try:
            self.board.set_position_mode(joints)
        except YarpCommandError as exc:
            log.warning("control board refused position mode: %s", exc)
        eyes = [j for j in EYES if j in joints]
        if eyes:
            self.board.halt(eyes)  # the eyes stay where they are, never commanded again
        self._watchdog = threading.Thread(target=self._watch, name="yarp-head-watchdog",
                                          daemon=True)
        self._watchdog.start()

    # -- Robot protocol -------------------------------------------------------------------
    def read(self, seconds: float) -> Observation:
        """Sense for ``seconds``: binaural audio, the camera frames and head poses of that span.

        The frames are those stamped in ``[t0, t_end)``, plus any frame of the previous chunk's
        span that arrived after that chunk was read (camera and audio travel on separate
        connections); frames are never delivered twice, and stay in time order.

        Raises
        ------
        YarpRateError
            The sound stream's rate is below ``min_sr`` or changes, or it is not stereo.
        YarpConnectionError, PeerGoneError
            No audio within ``seconds + timeout``, or the peer went away and did not return.
        """
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not (
                math.isfinite(seconds) and seconds > 0):
            raise InputError(f"seconds must be a positive number, got {seconds!r}")
        self._check_open()
        try:
            return self._read(float(seconds))
        except BaseException:
            self._safe_stop("read failed")
            raise

    def move(self, pan_deg: float, tilt_deg: float) -> None:
        """Command an absolute neck pose (deg), clamped to ``limits`` with a :class:`HeadLimitWarning`."""
        self._check_open()
        pan, tilt, clamped = clamp_head(pan_deg, tilt_deg, self.limits)
        if clamped:
            warnings.warn(
                f"head command (pan {pan_deg:g}, tilt {tilt_deg:g}) clamped to (pan {pan:g}, "
                f"tilt {tilt:g}): limits yaw [{self.limits.yaw_min_deg:g}, "
                f"{self.limits.yaw_max_deg:g}], pitch [{self.limits.pitch_min_deg:g}, "
                f"{self.limits.pitch_max_deg:g}] deg", HeadLimitWarning, stacklevel=2)
        with self._lock:
            self._last_cmd = time.monotonic()
            self._moving = True
            try:
                self.board.set_ref_speeds([PITCH, YAW], [self.speed_dps, self.speed_dps])
                self.board.position_move([PITCH, YAW], [tilt, pan])
            except BaseException:
                self._safe_stop("head command failed")
                raise

    def step_head(self, d_pan_deg: float, d_tilt_deg: float) -> None:
        """Command a pose relative to the current one (deg)."""
        pose = self.head()
        self.move(pose.pan_deg + float(d_pan_deg), pose.tilt_deg + float(d_tilt_deg))

    def head(self) -> HeadPose:
        """The latest head pose from ``<prefix>/head/state:o``."""
        self._check_open()
        self._pull_poses()
        if self._pose is None:
            item = self._state.get(self.timeout)
            if item is None:
                raise YarpConnectionError(
                    f"no head state from {self.ports.head_state} within {self.timeout:g} s")
            self._pose = self._to_pose(item)
            self._poses.append(self._pose)
        return self._pose

    def _pull_poses(self) -> None:
        for item in self._state.drain():
            self._pose = self._to_pose(item)
            self._poses.append(self._pose)

    def stop(self) -> None:
        """Stop the neck now (a board that refuses the stop is told to hold the measured pose)."""
        with self._lock:
            self._moving = False
            if self.board is None:
                raise YarpConnectionError("no control board: the robot did not finish opening")
            self.board.halt(list(NECK))

    def close(self) -> None:
        """Stop the head and release every connection (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        if self.board is not None:
            self._safe_stop("closing")
        if self._own_transport and getattr(self, "transport", None) is not None:
            self.transport.close()
        elif getattr(self, "transport", None) is not None:
            for name in ("_state", "_audio", "_video"):
                if hasattr(self, name):
                    getattr(self, name).close()

    def __enter__(self) -> YarpRobot:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"YarpRobot({self.prefix!r}, {self.transport.describe()})"

    # -- internals ------------------------------------------------------------------------
    @property
    def sent(self) -> list[list]:
        """The last commands sent to the control board (Python Bottles), newest last."""
        return self.board.sent if self.board is not None else []

    def describe(self) -> str:
        """Transport, wire format, control-board protocol and ports, in one line."""
        board = self.board.describe() if self.board is not None else "no board yet"
        layout = getattr(self.transport, "sound_layout", None) or "not seen yet"
        return f"{self.transport.describe()}; head board: {board}; sound layout: {layout}"

    def _check_open(self) -> None:
        if self._closed:
            raise YarpConnectionError("this YarpRobot is closed")

    def _safe_stop(self, why: str) -> None:
        try:
            self.stop()
        except Exception as exc:  # noqa: BLE001 - best effort on an error path
            log.error("could not stop the head (%s): %s", why, exc)

    def _watch(self) -> None:
        while not self._closed:
            time.sleep(0.05)
            if self.watchdog_s <= 0:
                continue
            with self._lock:
                idle = time.monotonic() - self._last_cmd
                if self._moving and idle > self.watchdog_s and not self._closed:
                    log.warning("no head command for %.2f s: watchdog stops the head", idle)
                    self._safe_stop("watchdog")

    def _time_of(self, item: StreamItem, what: str) -> float:
        # A stream whose count advances while its time stays 0 carries no times: YARP 3.5's
        # controlboardwrapper2 + fakeMotionControl sends state:o envelopes (34, 0.0),
        # (35, 0.0), ... (its encoder stamps are never set; seen on a real 3.5.1 peer), which
        # would put every head pose at the epoch. A time of 0 under one count is a clock that
        # starts at 0 (a simulator's) and is kept.
        if item.stamp is not None:
            if item.stamp.t != 0.0:
                return item.stamp.t
            counts = self._zero_stamps.setdefault(what, set())
            if len(counts) < 2:
                counts.add(item.stamp.seq)
            if len(counts) < 2:
                return item.stamp.t
        if what not in self._warned_no_stamp:
            self._warned_no_stamp.add(what)
            why = "no envelope timestamp" if item.stamp is None else "envelope times of 0"
            warnings.warn(f"{what} messages carry {why}: aligning by arrival time instead",
                          SpeakerlocWarning, stacklevel=3)
        return item.arrival

    def _to_pose(self, item: StreamItem) -> HeadPose:
        v = np.asarray(item.value)
        if v.ndim != 1 or v.size < 3 or not np.all(np.isfinite(v[:3])):
            raise YarpProtocolError(
                f"head state from {self.ports.head_state} must hold at least 3 finite joint "
                f"angles (pitch, roll, yaw), got {v!r}")
        return HeadPose(pan_deg=float(v[YAW]), tilt_deg=float(v[PITCH]),
                        t=self._time_of(item, "head state"))

    def _check_sound(self, samples: np.ndarray, sr: int) -> None:
        if sr < self.min_sr or sr > 192_000:
            raise YarpRateError(
                f"sound from {self.ports.audio} is at {sr} Hz: the pipeline needs "
                f"{self.min_sr}..192000 Hz (the iCub runs at 48000, YARP's default is 44100)")
        if samples.shape[0] != 2:
            raise YarpRateError(
                f"sound from {self.ports.audio} has {samples.shape[0]} channel(s): binaural "
                "(2 channels, 0 = left) expected")

    def _read(self, seconds: float) -> Observation:
        parts: list[np.ndarray] = []
        sr: int | None = None
        t0: float | None = None
        have = 0
        if self._audio_left is not None:
            x, sr, t0 = self._audio_left
            parts, have = [x], x.shape[1]
            self._audio_left = None
        need = None if sr is None else int(round(seconds * sr))
        deadline = time.monotonic() + seconds + self.timeout
        while need is None or have < need:
            left = deadline - time.monotonic()
            if left <= 0:
                raise YarpConnectionError(
                    f"no audio from {self.ports.audio} for {seconds + self.timeout:g} s "
                    f"(got {have} samples)")
            item = self._audio.get(min(left, self.timeout))
            if item is None:
                continue
            x, rate = item.value
            self._check_sound(x, rate)
            if sr is not None and rate != sr:
                raise YarpRateError(
                    f"sound from {self.ports.audio} changed rate from {sr} to {rate} Hz")
            start = sound_start_time(self._time_of(item, "sound"), x.shape[1], rate)
            if t0 is not None and abs(start - (t0 + have / rate)) > 0.05:
                log.warning("audio discontinuity of %.3f s on %s: restarting the chunk",
                            start - (t0 + have / rate), self.ports.audio)
                parts, have = [], 0
            if not parts:
                t0 = start
            sr = rate
            need = int(round(seconds * sr))
            parts.append(x)
            have += x.shape[1]
        block = np.concatenate(parts, axis=1)
        if block.shape[1] > need:
            rest = block[:, need:]
            self._audio_left = (rest, sr, t0 + need / sr)
            block = block[:, :need]
        samples = (block.astype(np.float32) / 32768.0)
        t_end = t0 + need / sr
        audio = AudioChunk(samples=samples, sr=sr, t0=t0)
        frames = self._collect_frames(t0, t_end)
        track = self._collect_track(t0, t_end)
        head = track[-1] if track else self.head()
        if not track:
            track = (head,)
        return Observation(audio=audio, frames=frames, head=head, head_track=track,
                           camera=self.camera)

    def _collect_frames(self, t0: float, t_end: float) -> tuple[CameraFrame, ...]:
        pending = self._frames_left
        for item in self._video.drain():
            img = item.value
            h, w = img.shape[:2]
            if (w, h) != (self.camera.width, self.camera.height):
                self.camera = dataclasses.replace(self.camera, width=w, height=h)
            pending.append(CameraFrame(t=self._time_of(item, "image"), faces=(), image=img))
        pending.sort(key=lambda f: f.t)
        # half-open [t0, t_end) like SimRobot, with a tolerance: t0 and t_end come from
        # "stamp - n/sr" and may be an ulp off the frame clock (a frame stamped exactly at a
        # chunk start was dropped in about 1 step in 5 at 0.2 s / 25 fps)
        tol = 1e-6
        # A frame travels on its own connection and may land after the audio block that closes
        # its chunk: it then comes with the next read (stamped with its own time, before that
        # chunk's t0) instead of being lost. Only frames of the previous chunk's span qualify,
        # and never one already delivered.
        lo = (t0 if self._prev_t0 is None else min(self._prev_t0, t0)) - tol
        inside = [f for f in pending if lo <= f.t < t_end - tol and f.t > self._last_frame_t]
        self._frames_left = [f for f in pending if f.t >= t_end - tol][-64:]
        self._prev_t0 = t0
        if inside:
            self._last_frame_t = inside[-1].t
        out = []
        for f in inside:
            faces: tuple[Face, ...] = ()
            if self.face_detector is not None:
                faces = tuple(self.face_detector(f.image))
                if not all(isinstance(x, Face) for x in faces):
                    raise InputError("face_detector must return a tuple of speakerloc Face objects")
            out.append(CameraFrame(t=f.t, faces=faces, image=f.image if self.keep_images else None))
        return tuple(out)

    def _collect_track(self, t0: float, t_end: float) -> tuple[HeadPose, ...]:
        self._pull_poses()
        poses = sorted(self._poses, key=lambda p: p.t)
        tol = 1e-6  # t0 and t_end may be an ulp off the encoders' stamps (see _collect_frames)
        inside = [p for p in poses if t0 - tol <= p.t <= t_end + tol]
        before = [p for p in poses if p.t < t0 - tol]
        if before:
            inside.insert(0, before[-1])
        return tuple(inside)
