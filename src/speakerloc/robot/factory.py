"""The bodies the loop drives, by name: the one factory of ``--robot``."""

from __future__ import annotations

import math
import warnings

from ..config import CameraConfig, HeadConfig
from ..errors import HeadLimitWarning, InputError
from ..vision.streaming import make_face_detector
from ..world.random_scene import make_scene
from .sim import SimRobot
from .yarp import YarpRobot

__all__ = ["ROBOTS", "make_robot"]

#: Bodies :func:`make_robot` builds.
ROBOTS = ("sim", "yarp")


def make_robot(kind: str, *, prefix: str = "/icub", seed: int = 0, scene=None, duration_s: float = 60.0,
               n_people: int = 2, rt60_s: float = 0.3, snr_db: float | None = 20.0, head="icub",
               render_audio: bool = True, pan_deg: float = 0.0, tilt_deg: float = 0.0,
               face_detector="dlib", transport="auto", host: str | None = None, port: int | None = None,
               timeout: float = 2.0, limits: HeadConfig | None = None, camera: CameraConfig | None = None,
               **yarp_options):
    """Build the body ``kind`` (``"sim"`` or ``"yarp"``): the one factory of ``--robot``.

    Parameters
    ----------
    kind : {"sim", "yarp"}
    prefix : str
        YARP: robot port prefix (``/icub``, ``/icubSim``).
    seed : int
        Sim: seed of the default scene (:func:`speakerloc.world.random_scene.make_scene`).
    scene : Scene, optional
        Sim: a ready scene (then ``duration_s``, ``n_people``, ``rt60_s``, ``snr_db`` are unused).
    duration_s : float
        Sim: length (s) of the default scene; the simulated robot cannot read past it.
    n_people, rt60_s, snr_db
        Sim: talking faces, reverberation time (s) and diffuse-noise SNR (dB) of the default scene.
    head : str
        Sim: acoustic head (``"icub"`` or a SOFA path, see :class:`~speakerloc.robot.sim.SimRobot`).
    render_audio : bool
        Sim: ``False`` for silence (the fast RL mode).
    pan_deg, tilt_deg : float
        Sim: initial head pose (the real head starts where it is).
    face_detector : {"dlib", "none"} or callable
        YARP: faces from the camera images (:func:`make_face_detector`); the simulator measures
        faces itself.
    transport, host, port, timeout, **yarp_options
        YARP: passed to :class:`~speakerloc.robot.yarp.YarpRobot`.
    limits, camera : optional
        Neck limits and camera (iCub defaults).

    Returns
    -------
    Robot

    Raises
    ------
    InputError
        Unknown ``kind`` or bad scene options.
    speakerloc.robot.yarp.YarpError
        (a RobotError) The YARP network or the robot's ports are not there.
    """
    if kind == "sim":
        if scene is None:
            if not (math.isfinite(duration_s) and duration_s > 0):
                raise InputError(f"duration_s must be a positive number of seconds, got {duration_s!r}")
            scene = make_scene(int(n_people), duration_s=float(duration_s), seed=int(seed),
                               rt60_s=float(rt60_s), snr_db=snr_db)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HeadLimitWarning)  # a start pose beyond the neck limits is clamped
            return SimRobot(scene, head=head, render_audio=render_audio, camera=camera, limits=limits,
                            pan_deg=pan_deg, tilt_deg=tilt_deg)
    if kind == "yarp":
        return YarpRobot(prefix, transport=transport, host=host, port=port, timeout=timeout, limits=limits,
                         camera=camera, face_detector=make_face_detector(face_detector), **yarp_options)
    raise InputError(f"robot {kind!r}: expected one of {ROBOTS}")
