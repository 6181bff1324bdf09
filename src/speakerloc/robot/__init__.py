"""Robot bodies behind one interface: :class:`Robot` (see :mod:`speakerloc.robot.base`)."""

from .base import AudioChunk, CameraFrame, Face, HeadPose, Observation, ProtocolOnly, Robot

__all__ = ["AudioChunk", "CameraFrame", "Face", "HeadPose", "Observation", "ProtocolOnly", "Robot"]
