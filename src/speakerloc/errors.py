"""Typed errors. Every bad input raises one of these with what was wrong and what was expected."""

from __future__ import annotations


class SpeakerlocError(Exception):
    """Base of every error this package raises on purpose."""


class InputError(SpeakerlocError, ValueError):
    """An argument or a file's content is not what the function can take."""


class AudioInputError(InputError):
    """Audio that is empty, non-finite, of the wrong shape, dtype or sample rate."""


class VideoInputError(InputError):
    """A video that cannot be decoded, has no audio track where one is needed, or no frames."""


class HeadModelError(InputError):
    """A SOFA set or an ITD table that cannot be turned into a lag-to-azimuth mapping."""


class ModelMismatchError(InputError):
    """A model or dataset made for another sample rate, head or version than the one given."""


class DataNotFoundError(SpeakerlocError, FileNotFoundError):
    """The shared real data (../shared/data) or a named file in it cannot be found."""


class RobotError(SpeakerlocError):
    """A robot body failed: connection, port, protocol or motion fault."""


class TruncatedInputWarning(UserWarning):
    """A file decoded to less than its header promises (e.g. an mp4 cut short): the part that
    decoded is used, and this says how much is missing."""
