"""The one interface every body implements (simulator, iCub over YARP).

What crosses it is small frozen dataclasses of arrays. A policy, the perception and the data
collector see only :class:`Observation` and the head commands; ground truth (who speaks, where)
is not part of this interface: the simulator exposes it separately, for evaluation only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ..config import CameraConfig, HeadConfig
from ..vision.frames import CameraFrame, Face  # noqa: F401  (part of the interface; defined with the vision)


@dataclass(frozen=True)
class HeadPose:
    """Neck angles (degrees) at time ``t`` (s). +pan (yaw) = left, +tilt (pitch) = up."""

    pan_deg: float
    tilt_deg: float
    t: float = 0.0


@dataclass(frozen=True, eq=False)
class AudioChunk:
    """Binaural audio ``samples`` (2, n) float in [-1, 1], channel 0 = left, first sample at ``t0`` (s)."""

    samples: np.ndarray
    sr: int
    t0: float

    @property
    def duration(self) -> float:
        return self.samples.shape[-1] / self.sr

    @property
    def times(self) -> np.ndarray:
        """Time (s) of every sample."""
        return self.t0 + np.arange(self.samples.shape[-1]) / self.sr


@dataclass(frozen=True, eq=False)
class Observation:
    """What a body sensed over one ``read(seconds)`` call.

    Attributes
    ----------
    audio : AudioChunk
    frames : tuple of CameraFrame
        Camera frames in the chunk, in time order (camera rate, e.g. 25 Hz).
    head : HeadPose
        Head pose at the end of the chunk.
    head_track : tuple of HeadPose
        Head poses sampled during the chunk (at least the start and end), for ego→world mapping.
    camera : CameraConfig
        Image size and field of view, so a face box can be placed on the face grid.
    """

    audio: AudioChunk
    frames: tuple[CameraFrame, ...]
    head: HeadPose
    head_track: tuple[HeadPose, ...] = ()
    camera: CameraConfig = field(default_factory=CameraConfig)


@runtime_checkable
class Robot(Protocol):
    """A body: ears, one camera, a pan/tilt head.

    Implementations: :class:`speakerloc.robot.sim.SimRobot`, :class:`speakerloc.robot.yarp.YarpRobot`.
    """

    camera: CameraConfig
    limits: HeadConfig

    def read(self, seconds: float) -> Observation:
        """Sense for ``seconds`` (the head keeps executing its last command meanwhile)."""
        ...

    def move(self, pan_deg: float, tilt_deg: float) -> None:
        """Command an absolute head pose (clamped to the limits, with a warning)."""
        ...

    def step_head(self, d_pan_deg: float, d_tilt_deg: float) -> None:
        """Command a pose relative to the current one."""
        ...

    def head(self) -> HeadPose:
        """The current head pose."""
        ...

    def close(self) -> None:
        """Stop the head and release the body's resources."""
        ...


class ProtocolOnly:
    """A body seen through the :class:`Robot` protocol alone.

    Wraps any body and forwards exactly the protocol (``camera``, ``limits``, ``read``,
    ``move``, ``step_head``, ``head``, ``close``); anything else (a simulator's ground truth,
    its scene, its sample rate) raises ``AttributeError``. Hand it to a policy, a collector or
    the live loop to show they need nothing more. ``calls`` lists the protocol calls in order,
    ``probes`` the other names asked for.
    """

    def __init__(self, robot):
        self._robot = robot
        self.calls: list[str] = []
        self.probes: list[str] = []

    @property
    def camera(self) -> CameraConfig:
        self.calls.append("camera")
        return self._robot.camera

    @property
    def limits(self) -> HeadConfig:
        self.calls.append("limits")
        return self._robot.limits

    def read(self, seconds: float) -> Observation:
        self.calls.append("read")
        return self._robot.read(seconds)

    def move(self, pan_deg: float, tilt_deg: float) -> None:
        self.calls.append("move")
        return self._robot.move(pan_deg, tilt_deg)

    def step_head(self, d_pan_deg: float, d_tilt_deg: float) -> None:
        self.calls.append("step_head")
        return self._robot.step_head(d_pan_deg, d_tilt_deg)

    def head(self) -> HeadPose:
        self.calls.append("head")
        return self._robot.head()

    def close(self) -> None:
        self.calls.append("close")
        return self._robot.close()

    def __getattr__(self, name):
        # only reached for names that are not the protocol's
        self.__dict__.setdefault("probes", []).append(name)
        raise AttributeError(name)
