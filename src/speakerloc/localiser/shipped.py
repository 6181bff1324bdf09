"""The deep-localiser models shipped with the package, by name (``model:cortex``, ``model:icub``).

They are built by ``speakerloc make-models localiser NAME`` (the recipes are in
:mod:`speakerloc.selfsup.defaults`, the commands that reproduce them in
``speakerloc/models/localiser/REPRODUCE.md``).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import DataNotFoundError, InputError

#: Names of the shipped models.
MODEL_NAMES = ("cortex", "icub")


def default_model_dir() -> Path:
    """Folder of the shipped localiser models (package data)."""
    return Path(__file__).resolve().parent.parent / "models" / "localiser"


def default_model_path(name: str) -> Path:
    """The file of a shipped model (``"cortex"`` or ``"icub"``).

    Raises
    ------
    InputError
        Unknown name.
    DataNotFoundError
        The model file is missing from the installation.
    """
    if name not in MODEL_NAMES:
        raise InputError(f"unknown shipped localiser {name!r}; expected one of {MODEL_NAMES} or a model path")
    p = default_model_dir() / f"{name}.pt"
    if not p.is_file():
        raise DataNotFoundError(f"shipped localiser {p} is missing; rebuild it: "
                                f"speakerloc make-models localiser {name}")
    return p


def resolve_model(spec) -> Path:
    """Model file of ``"model:cortex"`` / ``"cortex"`` / ``"model:PATH"`` / ``PATH``."""
    s = str(spec)
    if s.startswith("model:"):
        s = s[len("model:"):]
    if s in MODEL_NAMES:
        return default_model_path(s)
    p = Path(s)
    if not p.is_file():
        raise InputError(f"localiser model {spec!r}: no such file; expected 'model:cortex', 'model:icub' "
                         "or the path of a model written by train-localiser")
    return p
