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


class SpeakerlocWarning(UserWarning):
    """Base of every warning this package issues: filter by these categories, never blanket."""


class HeadLimitWarning(SpeakerlocWarning):
    """A head command outside the neck limits was clamped (every body warns with this one)."""


class SofaConventionWarning(SpeakerlocWarning):
    """A SOFA set's labels break the project's convention (e.g. clockwise azimuth) and were corrected."""


class ModelFileError(InputError):
    """A model file (policy or localiser) that is not in speakerloc's safe format: not a zip,
    truncated, compressed (possible deflate bomb), with wrong keys or shapes, or non-finite weights."""


class UnsafeModelFileError(ModelFileError):
    """A model file whose loading would execute code (a pickle, e.g. a Stable-Baselines3 zip's
    ``data`` entry); refused without reading it."""


class CorruptFileError(InputError):
    """A file of ours (dataset shard, checkpoint, cache) that is truncated or damaged."""


class StorageError(SpeakerlocError, OSError):
    """A file could not be written: disk full, file-size limit, permission; says what was kept."""


class TruncatedInputWarning(SpeakerlocWarning):
    """A file decoded to less than its header promises (e.g. an mp4 cut short): the part that
    decoded is used, and this says how much is missing."""
