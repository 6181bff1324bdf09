"""Checks every reader runs on a path before opening it.

A FIFO (named pipe), a character device or a socket given as an input would make ``open`` block
forever or read an endless stream; a directory would give an ``IsADirectoryError`` traceback deep
inside a library. :func:`input_file` refuses them up front with one sentence, before any library
opens the path.
"""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path

from .errors import InputError


def input_file(path, *, what: str, expected: str, error: type[InputError] = InputError) -> Path:
    """Return ``path`` as a :class:`Path` when it names an existing regular file.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is for, for the message (``"audio file"``, ``"SOFA file"``).
    expected : str
        What a good file is (``"a WAV or FLAC file"``), for the message.
    error : type
        The :class:`InputError` subclass to raise.

    Raises
    ------
    InputError (or ``error``)
        The path does not exist, is a directory, a FIFO, a device or a socket.
    """
    p = Path(path)
    try:
        st = os.stat(p)  # stat never opens the file: a FIFO does not block here
    except FileNotFoundError:
        raise error(f"{what} {p} does not exist; expected {expected}") from None
    except OSError as exc:
        raise error(f"{what} {p} cannot be read ({exc.strerror}); expected {expected}") from None
    mode = st.st_mode
    if stat.S_ISREG(mode):
        return p
    kind = ("a directory" if stat.S_ISDIR(mode) else "a FIFO (named pipe)" if stat.S_ISFIFO(mode)
            else "a socket" if stat.S_ISSOCK(mode) else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "not a regular file")
    raise error(f"{what} {p} is {kind}; expected {expected} (a regular file)")


def finite_number(value, name: str, *, unit: str = "degrees") -> float:
    """``value`` as a finite float; an :class:`InputError` naming ``name`` (and ``unit``) otherwise."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a number of {unit}, got {value!r}") from exc
    if not math.isfinite(v):
        raise InputError(f"{name} must be finite, got {v}")
    return v
