"""The virtual environment: a room of real voices and real faces around a simulated iCub head.

- :mod:`~speakerloc.world.scene`: room, people, turns (:class:`Scene`);
  :mod:`~speakerloc.world.random_scene`: a scene drawn from a seed (:func:`make_scene`);
  :mod:`~speakerloc.world.geometry`: the head's rotation, directions and unit vectors.
- :mod:`~speakerloc.world.voices`: real talkers (clip audio + measured mouth track), voices, noise.
- :mod:`~speakerloc.world.acoustics`: binaural rendering for a moving head (:func:`make_renderer`,
  the mixer :class:`SceneAudio`); the heads: :mod:`~speakerloc.world.renderer` (the base class),
  :mod:`~speakerloc.world.freefield` (the iCub's pair in a room), :mod:`~speakerloc.world.measured`
  (SOFA sets).
- :mod:`~speakerloc.world.head`: neck limits and speed (:class:`HeadKinematics`).
- :mod:`~speakerloc.world.camera`: pinhole projection of faces (:class:`Camera`).
- :mod:`~speakerloc.world.roomset`: the iCub's pair in a room as an HRIR set, for scoring localisers
  (:func:`~speakerloc.world.roomset.icub_room_set`).
- :mod:`~speakerloc.world.avtest`: the robot-ears evaluation set: real clips side by side heard
  binaurally (:func:`~speakerloc.world.avtest.render_composite`).

The robot body built on it is :class:`speakerloc.robot.sim.SimRobot`.
"""

from .acoustics import (
    FreeFieldRoomRenderer,
    HRIRRenderer,
    HybridRenderer,
    Renderer,
    SceneAudio,
    make_renderer,
    renderers,
)
from .camera import Camera
from .head import HeadKinematics, HeadLimitWarning, clamp_pose
from .random_scene import make_scene
from .scene import Person, Room, Scene, SceneState, Turn
from .voices import Talker, load_noise, load_talker, load_voice

__all__ = [
    "Camera", "FreeFieldRoomRenderer", "HRIRRenderer", "HeadKinematics", "HeadLimitWarning", "HybridRenderer",
    "Person", "Renderer", "Room", "Scene", "SceneAudio", "SceneState", "Talker", "Turn", "clamp_pose",
    "load_noise", "load_talker", "load_voice", "make_renderer", "make_scene", "renderers",
]
