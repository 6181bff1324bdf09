"""The HDF5 shard files of a dataset: names, the cover of [0, n), the manifest, the writer lock,
and reading, writing and merging shards.

Every shard is written whole under a temporary name and renamed (:mod:`speakerloc.atomic`), so a
shard on disk is complete or absent; :func:`scan_shards` finds the gap-free cover and the shards
a merge made redundant, :func:`check_manifest` notices a deleted one.

h5py (about 0.2 s to import) is imported where a shard is opened or written, not at module
level: importing the dataset package (the collector's voice lists, ``--help``) does not pay for it.
"""

from __future__ import annotations

import fcntl
import fnmatch
import io
import json
import os
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..angles import wrap_deg
from ..atomic import TMP_GLOB, atomic_path, write_bytes, write_text
from ..errors import CorruptFileError, InputError
from .meta import (
    COLUMNS,
    FORMAT,
    FORMAT_VERSION,
    META_NAME,
    TRUTH_FLOAT,
    TRUTH_INT,
    DatasetMetadata,
)

__all__ = ["SHARD_RE", "MERGE_BELOW", "MANIFEST_NAME", "OWN_EXTRA", "shard_name", "scan_shards", "is_own_file",
           "corrupt", "open_shard", "write_manifest", "check_manifest", "acquire_lock", "as_1d", "truth_block",
           "concat", "write_shard", "merge_shards", "read_rows"]

SHARD_RE = re.compile(r"^samples-(\d{9})-(\d{9})\.h5$")
#: Shards with fewer samples than this are merged on close.
MERGE_BELOW = 1024
MANIFEST_NAME = "shards.json"
#: files a collection writes beside the shards (its log), also the dataset's own
OWN_EXTRA = ("collect.json",)


def shard_name(start: int, stop: int) -> str:
    return f"samples-{start:09d}-{stop:09d}.h5"


def scan_shards(folder: Path) -> tuple[list[tuple[int, int, Path]], list[Path]]:
    """Complete shards forming a gap-free cover of [0, n), and the redundant ones."""
    found = []
    for p in folder.iterdir():
        m = SHARD_RE.match(p.name)
        if m:
            start, stop = int(m.group(1)), int(m.group(2))
            if stop > start:
                found.append((start, stop, p))
    # Longest shard first at each start: a merged shard wins over the pieces it replaced.
    found.sort(key=lambda s: (s[0], -s[1]))
    cover, redundant, cursor = [], [], 0
    for start, stop, p in found:
        if stop <= cursor:
            redundant.append(p)
        elif start == cursor:
            cover.append((start, stop, p))
            cursor = stop
        elif start < cursor:
            raise InputError(
                f"dataset {folder} has overlapping shards ({p.name} overlaps samples before {cursor}); "
                "it was edited by hand?"
            )
        else:
            raise InputError(
                f"dataset {folder} is missing samples {cursor}..{start} (no shard covers them); "
                "expected contiguous samples-*.h5 files"
            )
    return cover, redundant


def as_1d(name: str, v, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise InputError(f"{name} must be a number or an array of {n} values, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or inf; expected finite values")
    return a


def is_own_file(name: str) -> bool:
    """A file the dataset (or its collection) wrote: header, manifest, shards, their temporaries."""
    return (name in (META_NAME, MANIFEST_NAME, *OWN_EXTRA) or bool(SHARD_RE.match(name))
            or (name.startswith("samples-") and name.endswith(".h5.part"))
            or (fnmatch.fnmatch(name, TMP_GLOB) and (name[1:].startswith("samples-")
                                                      or name[1:].startswith(META_NAME))))


def corrupt(p: Path, exc: BaseException) -> CorruptFileError:
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return CorruptFileError(
        f"dataset shard {p} is damaged or truncated ({first}); expected a complete HDF5 shard. "
        "Delete it and collect again with --resume (the shards before it are intact)")


def open_shard(p: Path):
    """``h5py.File(p, "r")``; a truncated or foreign file is a CorruptFileError naming it."""
    import h5py  # lazy: see the module docstring

    try:
        return h5py.File(p, "r")
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as exc:  # "Unable to synchronously open file (truncated file...)"
        raise corrupt(p, exc) from exc


def write_manifest(folder: Path, shards: list, *, fsync: bool) -> None:
    """Record the committed shards and their count (so a deleted shard is noticed, not skipped)."""
    write_text(folder / MANIFEST_NAME, json.dumps(
        {"n_committed": int(shards[-1][1]) if shards else 0,
         "shards": [p.name for _, _, p in shards]}, indent=1) + "\n", fsync=fsync)


def check_manifest(folder: Path, cover: list) -> None:
    """A dataset must hold at least the samples its manifest recorded (older datasets have none).

    Raises
    ------
    CorruptFileError
        Naming the missing shard file(s).
    """
    p = folder / MANIFEST_NAME
    if not p.exists():
        return
    try:
        man = json.loads(p.read_text(encoding="utf-8"))
        n_rec = int(man["n_committed"])
        names = [str(n) for n in man["shards"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CorruptFileError(f"{p} is damaged ({exc}); expected the JSON list of committed shards") from exc
    have = cover[-1][1] if cover else 0
    if have < n_rec:
        missing = [n for n in names if not (folder / n).exists()]
        raise CorruptFileError(
            f"dataset {folder} is missing shard file(s) {', '.join(missing) or '?'}: it holds {have} of "
            f"the {n_rec} committed samples ({MANIFEST_NAME}); restore the file(s) or collect again")


def acquire_lock(folder: Path) -> int:
    """Hold an exclusive flock on ``folder/.lock``; the kernel drops it when the process dies."""

    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        raise InputError(f"dataset {folder} is already open for writing by another process") from exc
    return fd


def truth_block(truth: Mapping | None, b: int) -> dict:
    out = {"present": np.zeros(b, bool), **{k: np.full(b, np.nan) for k in TRUTH_FLOAT},
           **{k: np.full(b, -1, np.int64) for k in TRUTH_INT}}
    if truth is None:
        return out
    unknown = set(truth) - set(TRUTH_FLOAT) - set(TRUTH_INT)
    if unknown:
        raise InputError(f"unknown truth key(s) {sorted(unknown)}; expected {list(TRUTH_FLOAT + TRUTH_INT)}")
    out["present"][:] = True
    for k in TRUTH_FLOAT:
        if k in truth:
            v = np.asarray(truth[k], dtype=np.float64).reshape(-1)
            if v.size != b:
                raise InputError(f"truth[{k!r}] has {v.size} values, expected {b}")
            out[k] = wrap_deg(v) if k == "azimuth_deg" else v
    for k in TRUTH_INT:
        if k in truth:
            v = np.asarray(truth[k]).reshape(-1)
            if v.size != b or not np.issubdtype(v.dtype, np.integer):
                raise InputError(f"truth[{k!r}] must be {b} integer id(s), got {v.dtype} of size {v.size}")
            out[k] = v.astype(np.int64)
    return out


def concat(blocks: list[dict]) -> dict:
    if len(blocks) == 1:
        return blocks[0]
    out = {}
    for k, v in blocks[0].items():
        if isinstance(v, dict):
            out[k] = {kk: np.concatenate([b[k][kk] for b in blocks]) for kk in v}
        else:
            out[k] = np.concatenate([np.asarray(b[k]) for b in blocks])
    return out


def _new_shard_file(path_part: Path, n: int, meta: DatasetMetadata, *, start: int, n_samples: int):
    import h5py  # lazy: see the module docstring

    f = h5py.File(path_part, "w")
    f.attrs.update({"format": FORMAT, "format_version": FORMAT_VERSION, "start": start,
                    "stop": start + n, "sr": meta.sr, "head": meta.head})
    f.create_dataset("x", shape=(n, 2, n_samples), dtype=np.float32,
                     chunks=(1, 2, n_samples) if n > 1 else None)
    for k in COLUMNS:
        f.create_dataset(k, shape=(n,), dtype=np.float64)
    f.create_dataset("label_source", shape=(n,), dtype=h5py.string_dtype())
    g = f.create_group("truth")
    g.create_dataset("present", shape=(n,), dtype=bool)
    for k in TRUTH_FLOAT:
        g.create_dataset(k, shape=(n,), dtype=np.float64)
    for k in TRUTH_INT:
        g.create_dataset(k, shape=(n,), dtype=np.int64)
    return f


def _fill(f, blk: dict, at: int) -> None:
    n = blk["x"].shape[0]
    sl = slice(at, at + n)
    f["x"][sl] = blk["x"]
    for k in COLUMNS:
        f[k][sl] = blk[k]
    f["label_source"][sl] = np.asarray(blk["label_source"], dtype=object)
    for k, v in blk["truth"].items():
        f["truth"][k][sl] = v


def write_shard(path: Path, blk: dict, *, start: int, meta: DatasetMetadata, fsync: bool) -> None:
    """One commit's shard: built in memory by HDF5, then written by Python atomically.

    HDF5 never writes to the disk here, so a full disk or a file-size limit is one OSError from
    ``write`` (HDF5 failing mid-file used to print a traceback per object and then segfault).
    A commit is small (a scene's labels), so holding its image is cheap.
    """
    n = blk["x"].shape[0]
    buf = io.BytesIO()
    with _new_shard_file(buf, n, meta, start=start, n_samples=blk["x"].shape[-1]) as f:
        _fill(f, blk, 0)
    write_bytes(path, buf.getvalue(), fsync=fsync)


def _preflight(tmp: Path, nbytes: int) -> None:
    """Reserve ``nbytes`` for ``tmp`` before HDF5 writes it (which it cannot survive failing).

    Raises the OSError (ENOSPC, EFBIG) that the write would have met; the reservation is
    dropped again (HDF5 truncates the file on create), it only proves the space is there.
    """
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        if hasattr(os, "posix_fallocate"):
            os.posix_fallocate(fd, 0, int(nbytes))
        else:  # pragma: no cover - macOS: write the last byte
            os.pwrite(fd, b"\0", int(nbytes) - 1)
    finally:
        os.close(fd)


def merge_shards(folder: Path, run: list, *, meta: DatasetMetadata, fsync: bool) -> None:
    """Merge a run of consecutive shards into one file (written atomically, streamed shard by shard)."""
    start, stop = run[0][0], run[-1][1]
    path = folder / shard_name(start, stop)
    # the merged file is about the pieces' total; HDF5 writes it straight to disk (streamed, so
    # memory stays one shard), hence the space is reserved first with a margin
    need = int(sum(p.stat().st_size for _, _, p in run) * 1.05) + (1 << 20)
    with atomic_path(path, fsync=fsync) as part:
        _preflight(part, need)
        with _new_shard_file(part, stop - start, meta, start=start, n_samples=meta.n_samples) as f:
            for s0, _s1, p in run:  # stream shard by shard: a merge never holds all audio in memory
                with open_shard(p) as g:
                    blk = {k: g[k][()] for k in ("x", *COLUMNS)}
                    blk["label_source"] = g["label_source"].asstr()[()]
                    blk["truth"] = {k: g["truth"][k][()] for k in g["truth"]}
                _fill(f, blk, s0 - start)


def read_rows(f, a: int, z: int, s0: int, want) -> dict:
    """Rows ``[a, z)`` (dataset indices) of an open shard starting at index ``s0``."""
    sl = slice(a - s0, z - s0)
    out = {"index": np.arange(a, z)}
    for k in ("x", *COLUMNS):
        if want is None or k in want:
            out[k] = f[k][sl]
    if want is None or "label_source" in want:
        out["label_source"] = f["label_source"].asstr()[sl]
    if want is None or "truth" in want:
        g = f["truth"]
        out["truth"] = {k: g[k][sl] for k in ("present", *TRUTH_FLOAT, *TRUTH_INT)}
    n = z - a
    for k, v in out.items():  # a damaged shard can hold short or reshaped columns
        if k != "truth" and len(v) != n:
            raise ValueError(f"column {k} has {len(v)} rows, expected {n}")
    return out
