"""Checks of output paths done before a command's work starts (so that a finished run never
loses its output to an unwritable path)."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError


def check_writable(path, option: str, *, folder: bool = False) -> None:
    """Refuse an output ``path`` that cannot be written, before any work.

    Parameters
    ----------
    path : Path
        A file to write (``folder=False``) or a folder to create or fill (``folder=True``).
    option : str
        The option's name for the message (``"--out"``).

    Raises
    ------
    InputError
        The path is a folder where a file is expected (or the reverse), or its nearest
        existing parent is not a writable folder.
    """
    p = Path(path)
    if p.exists():
        if folder and not p.is_dir():
            raise InputError(f"{option} {p} exists and is not a folder")
        if not folder and p.is_dir():
            raise InputError(f"{option} {p} is a folder; expected a file name")
        target = p if folder else p.parent
    else:
        target = p.parent
    # the nearest existing ancestor must be a writable folder (missing ones are created)
    while not target.exists() and target != target.parent:
        target = target.parent
    if not target.is_dir():
        raise InputError(f"{option} {p}: {target} is not a folder")
    if not os.access(target, os.W_OK | os.X_OK):
        raise InputError(f"{option} {p}: folder {target} is not writable")
