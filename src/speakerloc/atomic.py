"""Atomic file writes: the one helper every module uses to save a file (layer 0).

A file is written to a temporary name in the same folder (``.<name>.<random>.tmp``), flushed and
fsynced, renamed over the target with :func:`os.replace` (atomic on POSIX when both names are on
one file system, hence the same folder), and the folder is fsynced so that the rename itself
survives a power cut. Whatever happens before the rename (an exception, Ctrl-C, a full disk, a
kill), the previous file at ``path`` is untouched and the temporary file is removed (a SIGKILL
leaves the temporary, which every reader ignores: it never has the target's name).

Use :func:`write_bytes`, :func:`write_text`, :func:`write_json`, or :func:`atomic_path` for
libraries that write by path (h5py, ``torch.save``, matplotlib, soundfile, ``np.savez``)::

    with atomic_path(out / "model.pt") as tmp:
        torch.save(blob, tmp)
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

from .errors import StorageError

__all__ = ["atomic_path", "write_bytes", "write_json", "write_text", "storage_error", "TMP_GLOB"]

#: glob of the temporary names this module uses (what a cleaner may delete)
TMP_GLOB = ".*.tmp"

_FULL = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)


def storage_error(exc: BaseException, path, *, kept: str = "the previous file is unchanged") -> StorageError:
    """A one-sentence :class:`~speakerloc.errors.StorageError` for an OSError while writing ``path``.

    ``kept`` says what survived (e.g. "the 12 committed shards are intact").
    """
    # h5py and others wrap the errno in their own message; look for it in the chain
    e: BaseException | None = exc
    code = None
    while e is not None and code is None:
        code = getattr(e, "errno", None) if getattr(e, "errno", None) in _FULL else None
        if code is None and any(s in str(e) for s in ("No space left", "File too large", "file size limit",
                                                      "errno = 27", "errno = 28", "Disk quota")):
            code = errno.ENOSPC
        e = e.__cause__ or e.__context__
    if code is not None:
        why = "disk full / file-size limit reached"
    elif isinstance(exc, PermissionError):
        why = "permission denied"
    else:
        why = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
    return StorageError(f"could not write {path}: {why}; {kept}")


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # some file systems do not open folders; the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path, *, fsync: bool = True, mkdir: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on a clean exit it replaces ``path`` atomically.

    Parameters
    ----------
    path : str or Path
        The target file.
    fsync : bool
        fsync the written file and its folder (default). Off only for scratch files.
    mkdir : bool
        Create the parent folder when it is missing.

    Raises
    ------
    StorageError
        The disk is full, a file-size limit was reached, or the folder is not writable (the
        previous file at ``path`` is unchanged). Other exceptions from the body propagate
        unchanged; the temporary file is removed in every case.
    """
    path = Path(path)
    if mkdir:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise storage_error(exc, path) from exc
    tmp = _tmp_name(path)
    try:
        yield tmp
        if fsync:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        if isinstance(exc, StorageError):
            raise
        raise storage_error(exc, path) from exc
    finally:
        # BaseException too: Ctrl-C mid-write must not leave the temporary behind
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
    if fsync:
        _fsync_dir(path.parent)


def write_bytes(path, data: bytes, *, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``path``."""
    with atomic_path(path, fsync=fsync) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_text(path, text: str, *, fsync: bool = True, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns ``path``."""
    return write_bytes(path, text.encode(encoding), fsync=fsync)


def write_json(path, obj, *, indent: int | None = 1, fsync: bool = True, **kw) -> Path:
    """Write ``obj`` as JSON (``json.dumps(obj, indent=indent, **kw)``) to ``path`` atomically.

    Pass ``allow_nan=False`` for strict JSON (a non-finite float then raises ValueError and
    nothing is written).
    """
    return write_text(path, json.dumps(obj, indent=indent, **kw), fsync=fsync)
