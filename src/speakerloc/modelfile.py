"""Reading model weights without running code from the file (policy and localiser files).

A model file is what ``torch.save`` writes: an uncompressed zip holding a restricted pickle of
plain containers and tensors. :func:`load_weights` checks the zip's directory *before* torch
reads anything, then loads with ``torch.load(..., weights_only=True)`` (torch's restricted
unpickler: tensors, dicts, lists, numbers and strings only; no class is imported, no code runs):

* not a zip (or truncated: the central directory is at the end) -> :class:`ModelFileError`;
* a Stable-Baselines3 zip (``data`` + ``policy.pth``: its ``data`` holds cloudpickles, which SB3
  would execute) -> :class:`UnsafeModelFileError`;
* a compressed member (``torch.save`` never compresses, so this is a foreign or deflate-bomb
  file), a member larger than the file, or more than ``max_bytes`` declared -> refused, so the
  memory a load can take is bounded by the file's own size;
* anything torch then refuses (bad pickle opcode, CRC error, foreign class) -> ModelFileError.
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

from .errors import ModelFileError, UnsafeModelFileError


def check_zip(path, *, what: str, max_bytes: int) -> None:
    """Refuse a file that is not a plain ``torch.save`` zip (see the module docstring).

    Parameters
    ----------
    path : Path
    what : str
        What the file should be, for the message ("speakerloc policy file").
    max_bytes : int
        Largest sum of the members' uncompressed sizes accepted.
    """
    path = Path(path)
    size = path.stat().st_size
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise ModelFileError(
            f"{path} is not a {what} (expected a zip written by torch.save; the file is not a zip "
            f"or is truncated: {exc})") from exc
    with zf:
        infos = zf.infolist()
        names = {i.filename for i in infos}
        if "data" in names and ("policy.pth" in names or "_stable_baselines3_version" in names):
            raise UnsafeModelFileError(
                f"{path} is a Stable-Baselines3 zip whose 'data' entry is a pickle (loading it would "
                f"run code from the file); refused. Expected a {what}: retrain with "
                "`speakerloc train-policy` (it writes model.pt + config.json)")
        if not any(n.endswith("data.pkl") for n in names):
            raise ModelFileError(f"{path} is not a {what} (a zip without torch's data.pkl)")
        total = 0
        for i in infos:
            if i.compress_type != zipfile.ZIP_STORED:
                raise ModelFileError(
                    f"{path} has a compressed member {i.filename!r} ({i.file_size} bytes unpacked "
                    f"from {i.compress_size}); a {what} written by torch.save is never compressed")
            if i.file_size > size:
                raise ModelFileError(f"{path}: member {i.filename!r} claims {i.file_size} bytes, "
                                     f"more than the file's {size} (damaged or hostile file)")
            total += i.file_size
        if total > max_bytes:
            raise ModelFileError(f"{path} holds {total} bytes of weights; a {what} is at most {max_bytes}")


def load_weights(path, *, what: str, max_bytes: int = 256 << 20):
    """``torch.load(path, weights_only=True)`` after :func:`check_zip`; every failure is typed.

    Returns
    -------
    object
        What the file holds (dicts, lists, tensors, numbers, strings).

    Raises
    ------
    ModelFileError, UnsafeModelFileError
    """
    import torch  # lazy: about 1 s to import; this base module is imported by parts that never read a model

    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{what} {path} does not exist (or is not a file)")
    check_zip(path, what=what, max_bytes=max_bytes)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # pickle, zip, CRC, "unsupported global": all mean a foreign file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelFileError(f"{path} is not a readable {what}: {first}") from exc


def load_info_and_state(path, *, what: str, max_bytes: int) -> tuple[dict, object]:
    """:func:`load_weights` of a ``{"info_json": str, "state_dict": {...}}`` file (the localisers'
    layout), the JSON parsed.

    Returns
    -------
    info : dict
        The parsed ``info_json``.
    state : object
        The ``state_dict`` as stored (check it with :func:`check_state_dict`).

    Raises
    ------
    ModelFileError, UnsafeModelFileError
    """
    import json

    blob = load_weights(path, what=what, max_bytes=max_bytes)
    try:
        info = json.loads(blob["info_json"])
        state = blob["state_dict"]
        if not isinstance(info, dict):
            raise TypeError(f"info is a {type(info).__name__}")
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{path} is not a {what} (expected 'info_json' and 'state_dict': {exc})") from exc
    return info, state


def check_state_dict(state, expected: dict, *, path, what: str) -> None:
    """Same keys, shapes and finite values as ``expected`` (a module's ``state_dict()``).

    Raises
    ------
    ModelFileError
        Naming the first missing/extra key, wrong shape or non-finite tensor.
    """
    import torch  # lazy: about 1 s to import; this base module is imported by parts that never read a model

    if not isinstance(state, dict):
        raise ModelFileError(f"{path}: the {what}'s weights are a {type(state).__name__}, expected a dict")
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        raise ModelFileError(f"{path}: the {what}'s weights do not fit the network "
                             f"(missing {missing[:4]}, unexpected {extra[:4]})")
    for k, ref in expected.items():
        v = state[k]
        if not isinstance(v, torch.Tensor):
            raise ModelFileError(f"{path}: weight {k!r} is a {type(v).__name__}, expected a tensor")
        if tuple(v.shape) != tuple(ref.shape):
            raise ModelFileError(f"{path}: weight {k!r} has shape {tuple(v.shape)}, "
                                 f"the network needs {tuple(ref.shape)}")
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise ModelFileError(f"{path}: weight {k!r} holds NaN or infinite values")


def finite_number(v, name: str, *, path) -> float:
    """``float(v)`` when ``v`` is a finite real number, else ModelFileError."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ModelFileError(f"{path}: {name} is {v!r}, expected a finite number")
    return float(v)
