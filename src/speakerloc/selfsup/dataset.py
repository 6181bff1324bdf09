"""The on-disk dataset D = (x, Y) of binaural evidence and head-pose labels.

A dataset is a **folder** of HDF5 shards plus one JSON header::

    DATASET/
      meta.json                          file-level metadata (sr, head, mic distance, label source,
                                         collection config, format version), written atomically
      samples-000000000-000000256.h5     samples [0, 256): x, labels, per-sample columns, truth/
      samples-000000256-000000257.h5     one shard per commit while collecting
      .lock                              held (flock) by the one writer

Why shards and not one growing HDF5 file: HDF5 updates its B-trees and superblock in place, so a
SIGKILL or a power cut in the middle of an append can leave the whole file unreadable (SWMR avoids
inconsistency for readers but still marks the file as open-for-write and needs ``h5clear``). Here
every commit writes a *new* small file under a temporary name (:mod:`speakerloc.atomic`), closes (and optionally fsyncs) it and
renames it with :func:`os.replace`, which is atomic on POSIX: a shard either exists complete or not
at all. A reader lists the complete shards and ignores temporary leftovers; a writer re-opened with
``mode="a"`` deletes them and resumes after the last committed sample. On :meth:`Dataset.close` runs
of small shards are merged into one (again written atomically; shards made redundant
by a merge are skipped by readers and deleted by the next writer), so a finished collection session
leaves one file, not thousands.

Each sample holds

- ``x`` : float32 ``(2, n_samples)`` binaural chunk at the dataset's ``sr`` (channel 0 = left ear);
- ``azimuth_deg``, ``elevation_deg`` : the label Y, egocentric to the head pose at recording time
  (azimuth positive left, in (-180, 180]; elevation positive up);
- ``pan_deg``, ``tilt_deg``, ``t`` : head pose (deg) and time (s) at recording; ``label_source``;
- ``truth/`` (simulator only, never used for training): the TRUE ``azimuth_deg``/``elevation_deg``
  of the speaker, the true ``speaker_id`` and the ``labelled_id`` of the person the label points at
  (the face the policy fixated), for :meth:`Dataset.quality` (label MAE, wrong-person share).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import time
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import TMP_GLOB, atomic_path, storage_error, write_bytes, write_text
from ..audio.headmodel import wrap_deg
from ..audio.io import validate_audio, validate_sr
from ..errors import AudioInputError, CorruptFileError, InputError, ModelMismatchError, StorageError

FORMAT = "speakerloc-dataset"
FORMAT_VERSION = 1
LABEL_SOURCES = ("self-supervised", "ground-truth")
META_NAME = "meta.json"
_SHARD_RE = re.compile(r"^samples-(\d{9})-(\d{9})\.h5$")
#: Shards with fewer samples than this are merged on close.
MERGE_BELOW = 1024

#: Per-sample float columns (besides ``x``) and their meaning.
COLUMNS = ("azimuth_deg", "elevation_deg", "pan_deg", "tilt_deg", "t")
TRUTH_FLOAT = ("azimuth_deg", "elevation_deg")
TRUTH_INT = ("speaker_id", "labelled_id")


@dataclass(frozen=True)
class DatasetMetadata:
    """File-level metadata of a dataset.

    Attributes
    ----------
    sr : int
        Sample rate (Hz) of every ``x``.
    n_samples : int or None
        Samples per chunk (fixed for the whole dataset); None until the first append.
    head : str
        Head model or measured set the audio comes from (``"icub-free-field"``,
        ``"UniS_Anechoic_BRIR_48k.sofa"``, ``"icub"`` for the real robot...).
    mic_distance_m : float
        Distance between the two microphones (m).
    label_source : str
        ``"self-supervised"`` (labels from the policy's fixation) or ``"ground-truth"``.
    config : dict
        The collection configuration (stored as a JSON string).
    format_version : int
    created : str
        ISO time of creation.
    """

    sr: int
    n_samples: int | None
    head: str
    mic_distance_m: float
    label_source: str
    config: dict = field(default_factory=dict)
    format_version: int = FORMAT_VERSION
    created: str = ""

    @property
    def chunk_s(self) -> float | None:
        """Chunk duration (s), or None before the first append."""
        return None if self.n_samples is None else self.n_samples / self.sr

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Sample:
    """One sample, as yielded by iterating a :class:`Dataset`."""

    x: np.ndarray
    azimuth_deg: float
    elevation_deg: float
    pan_deg: float
    tilt_deg: float
    t: float
    label_source: str
    truth: dict | None = None


def _atomic_write_text(path: Path, text: str, *, fsync: bool) -> None:
    write_text(path, text, fsync=fsync)


def _fsync_dir(folder: Path) -> None:
    # The rename itself is durable only once the directory entry is on disk.
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _shard_name(start: int, stop: int) -> str:
    return f"samples-{start:09d}-{stop:09d}.h5"


def _scan_shards(folder: Path) -> tuple[list[tuple[int, int, Path]], list[Path]]:
    """Complete shards forming a gap-free cover of [0, n), and the redundant ones."""
    found = []
    for p in folder.iterdir():
        m = _SHARD_RE.match(p.name)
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


def _as_1d(name: str, v, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise InputError(f"{name} must be a number or an array of {n} values, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or inf; expected finite values")
    return a


class Dataset:
    """A crash-safe, append-only dataset of binaural chunks and direction labels.

    Use :meth:`create` for a new dataset and :meth:`open` for an existing one; both work as
    context managers (``with Dataset.create(...) as ds: ds.append(...)``).

    Parameters
    ----------
    commit_every : int
        Buffered appends are written to disk every ``commit_every`` samples (1 = every
        :meth:`append` is durable when it returns). :meth:`commit` and :meth:`close` flush the rest.
    fsync : bool
        Also ``fsync`` each shard (survives a power cut, not only a killed process).
    """

    def __init__(self, folder: Path, meta: DatasetMetadata, *, writable: bool, commit_every: int = 1,
                 fsync: bool = True, _lock_fd: int | None = None):
        self.path = Path(folder)
        self._meta = meta
        self.writable = writable
        if int(commit_every) < 1:
            raise InputError(f"commit_every must be >= 1, got {commit_every}")
        self.commit_every = int(commit_every)
        self.fsync = bool(fsync)
        self._pending: list[dict] = []
        self._lock_fd = _lock_fd
        self.refresh()

    # ----------------------------------------------------------------------------- open / create
    @classmethod
    def create(
        cls,
        path,
        *,
        sr: int,
        head: str,
        mic_distance_m: float,
        label_source: str,
        config: Mapping | str | None = None,
        n_samples: int | None = None,
        commit_every: int = 1,
        fsync: bool = True,
        overwrite: bool = False,
    ) -> Dataset:
        """Create a new, empty dataset folder at ``path`` and open it for appending.

        Parameters
        ----------
        sr : int
            Sample rate (Hz) of every chunk.
        head : str
            Head model / measured set name (e.g. ``"icub-free-field"``, a SOFA file name).
        mic_distance_m : float
            Microphone distance (m).
        label_source : {"self-supervised", "ground-truth"}
        config : dict or JSON str, optional
            The collection configuration, kept for provenance.
        n_samples : int, optional
            Samples per chunk; when omitted the first append fixes it.
        overwrite : bool
            Replace an existing dataset at ``path`` (refused by default).
        """
        sr = validate_sr(sr)
        if label_source not in LABEL_SOURCES:
            raise InputError(f"label_source must be one of {LABEL_SOURCES}, got {label_source!r}")
        if not isinstance(head, str) or not head:
            raise InputError(f"head must be a non-empty name, got {head!r}")
        if not (isinstance(mic_distance_m, (int, float)) and 0 < float(mic_distance_m) < 2):
            raise InputError(f"mic_distance_m must be in (0, 2) m, got {mic_distance_m!r}")
        if n_samples is not None and int(n_samples) < 1:
            raise InputError(f"n_samples must be >= 1, got {n_samples}")
        if isinstance(config, str):
            try:
                cfg = json.loads(config)
            except json.JSONDecodeError as exc:
                raise InputError(f"config is not valid JSON: {exc}") from exc
        else:
            cfg = dict(config or {})
        try:
            json.dumps(cfg)
        except TypeError as exc:
            raise InputError(f"config must be JSON-serialisable: {exc}") from exc
        folder = Path(path)
        if folder.exists():
            if not overwrite:
                raise InputError(f"{folder} already exists; open it with Dataset.open(path, 'a') or pass overwrite=True")
            if not folder.is_dir() or (not (folder / META_NAME).exists() and any(folder.iterdir())):
                raise InputError(f"{folder} exists and is not a speakerloc dataset; refusing to overwrite it")
        folder.mkdir(parents=True, exist_ok=True)
        lock_fd = _acquire_lock(folder)
        try:
            for p in folder.iterdir():
                # only the dataset's own files: a user's notes or figures in the folder stay
                if p.is_file() and _is_own_file(p.name):
                    p.unlink()
            meta = DatasetMetadata(
                sr=sr, n_samples=None if n_samples is None else int(n_samples), head=head,
                mic_distance_m=float(mic_distance_m), label_source=label_source, config=cfg,
                created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            )
            _write_meta(folder, meta, fsync=fsync)
        except BaseException:
            os.close(lock_fd)
            raise
        return cls(folder, meta, writable=True, commit_every=commit_every, fsync=fsync, _lock_fd=lock_fd)

    @classmethod
    def open(cls, path, mode: str = "r", *, commit_every: int = 1, fsync: bool = True) -> Dataset:
        """Open an existing dataset: ``mode="r"`` to read, ``"a"`` to append (resume a collection)."""
        if mode not in ("r", "a"):
            raise InputError(f"mode must be 'r' (read) or 'a' (append), got {mode!r}")
        folder = Path(path)
        meta = read_metadata(folder)
        return cls(folder, meta, writable=mode == "a", commit_every=commit_every, fsync=fsync)

    def refresh(self) -> None:
        """Re-list the committed shards (to see what a live writer committed since opening)."""
        if self.writable and self._lock_fd is None:
            self._lock_fd = _acquire_lock(self.path)
        cover, redundant = _scan_shards(self.path)
        _check_manifest(self.path, cover)
        if self.writable:
            # Leftovers of a killed writer or of an interrupted merge: never part of the data.
            for p in [*self.path.glob("*.part"), *self.path.glob(TMP_GLOB)]:
                p.unlink(missing_ok=True)
            for p in redundant:
                p.unlink(missing_ok=True)
        for _, _, p in cover:  # a truncated shard is named now, not half-way through a training
            _open_shard(p).close()
        self._shards = cover
        self._n_committed = cover[-1][1] if cover else 0
        if self._meta.n_samples is None and cover:
            with _open_shard(cover[0][2]) as f:
                self._meta = _replace(self._meta, n_samples=int(f["x"].shape[-1]))

    # ----------------------------------------------------------------------------- properties
    @property
    def metadata(self) -> DatasetMetadata:
        """File-level metadata (:class:`DatasetMetadata`)."""
        return self._meta

    @property
    def sr(self) -> int:
        return self._meta.sr

    @property
    def n_committed(self) -> int:
        """Samples safely on disk (what a reader, or a resumed writer, will see)."""
        return self._n_committed

    def __len__(self) -> int:
        return self._n_committed + len(self._pending)

    def __repr__(self) -> str:
        m = self._meta
        return (f"Dataset({str(self.path)!r}, n={len(self)}, sr={m.sr}, head={m.head!r}, "
                f"label_source={m.label_source!r})")

    def __enter__(self) -> Dataset:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ----------------------------------------------------------------------------- writing
    def append(
        self,
        x,
        azimuth_deg: float,
        elevation_deg: float,
        *,
        pan_deg: float,
        tilt_deg: float,
        t: float,
        truth: Mapping | None = None,
        sr: int | None = None,
        label_source: str | None = None,
    ) -> int:
        """Add one sample; returns its index.

        Parameters
        ----------
        x : ndarray, shape (2, n_samples)
            Binaural chunk at the dataset's rate, channel 0 = left ear.
        azimuth_deg, elevation_deg : float
            Label Y, egocentric (deg; azimuth positive left, wrapped to (-180, 180]).
        pan_deg, tilt_deg : float
            Head pose at recording time (deg).
        t : float
            Recording time (s) of the chunk's first sample.
        truth : dict, optional
            Simulator ground truth, never used for training: ``azimuth_deg``, ``elevation_deg``
            (true ego direction of the speaker), ``speaker_id`` (int), ``labelled_id`` (int, the
            person the label points at). Missing keys are stored as NaN / -1.
        sr : int, optional
            Rate of ``x``; when given it must equal the dataset's.
        label_source : str, optional
            Per-sample label source; defaults to the dataset's.
        """
        if np.ndim(x) != 2:
            raise AudioInputError(
                f"x must be one binaural chunk of shape (2, n_samples), got shape {np.shape(x)}"
            )
        truth_b = None if truth is None else {k: [v] for k, v in dict(truth).items()}
        self.extend(np.asarray(x)[None], [azimuth_deg], [elevation_deg],
                    pan_deg=[pan_deg], tilt_deg=[tilt_deg], t=[t], truth=truth_b, sr=sr,
                    label_source=label_source, _single=True)
        return len(self) - 1

    def extend(
        self,
        x,
        azimuth_deg,
        elevation_deg,
        *,
        pan_deg,
        tilt_deg,
        t,
        truth: Mapping | None = None,
        sr: int | None = None,
        label_source: str | None = None,
        _single: bool = False,
    ) -> None:
        """Add a batch of samples: ``x`` (batch, 2, n_samples) and per-sample arrays (batch,).

        Same meaning as :meth:`append`; ``truth`` is a dict of (batch,) arrays.
        """
        if not self.writable:
            raise InputError(f"dataset {self.path} is open read-only; open it with mode='a' to append")
        m = self._meta
        if sr is not None and validate_sr(sr) != m.sr:
            raise ModelMismatchError(
                f"audio at {sr} Hz cannot go into dataset {self.path.name} recorded at {m.sr} Hz; "
                "resample it first (speakerloc.audio.io.resample)"
            )
        xa = np.asarray(x)
        what = "x" if _single else "x[i]"
        if xa.ndim != 3:
            raise AudioInputError(f"x must be a batch of chunks (batch, 2, n_samples), got shape {xa.shape}")
        b = xa.shape[0]
        if b == 0:
            return
        n_expected = m.n_samples
        for i in range(b):
            xi = validate_audio(xa[i], channels=2, name=what)
            if n_expected is not None and xi.shape[1] != n_expected:
                raise InputError(
                    f"{what} has {xi.shape[1]} samples, but every chunk of this dataset has "
                    f"{n_expected} ({n_expected / m.sr:.3f} s at {m.sr} Hz)"
                )
            n_expected = xi.shape[1]
        az = wrap_deg(_as_1d("azimuth_deg", azimuth_deg, b))
        el = _as_1d("elevation_deg", elevation_deg, b)
        if np.any(np.abs(el) > 90):
            raise InputError(f"elevation_deg must be in [-90, 90], got {el[np.abs(el) > 90][0]}")
        cols = {"azimuth_deg": az, "elevation_deg": el,
                "pan_deg": _as_1d("pan_deg", pan_deg, b), "tilt_deg": _as_1d("tilt_deg", tilt_deg, b),
                "t": _as_1d("t", t, b)}
        src = label_source or m.label_source
        if src not in LABEL_SOURCES:
            raise InputError(f"label_source must be one of {LABEL_SOURCES}, got {src!r}")
        tr = _truth_block(truth, b)
        if m.n_samples is None:
            self._meta = _replace(m, n_samples=int(n_expected))
            _write_meta(self.path, self._meta, fsync=self.fsync)
        self._pending.append({"x": xa.astype(np.float32), **cols, "label_source": [src] * b,
                              "truth": tr})
        if sum(p["x"].shape[0] for p in self._pending) >= self.commit_every:
            self.commit()

    def commit(self) -> int:
        """Write buffered samples as one new shard (atomic). Returns the committed count."""
        if not self._pending:
            return self._n_committed
        blk = _concat(self._pending)
        start = self._n_committed
        stop = start + blk["x"].shape[0]
        path = self.path / _shard_name(start, stop)
        try:
            _write_shard(path, blk, start=start, meta=self._meta, fsync=self.fsync)
        except OSError as exc:
            self._pending = []  # not retried by close(): the disk is still full
            raise storage_error(exc, path, kept=self._kept()) from exc
        self._shards.append((start, stop, path))
        self._n_committed = stop
        self._pending = []
        _write_manifest(self.path, self._shards, fsync=self.fsync)
        return stop

    def _kept(self) -> str:
        return (f"the {len(self._shards)} committed shard(s) of {self.path} ({self._n_committed} samples) "
                "are intact and readable; free some space and continue with --resume")

    def compact(self, *, merge_below: int = MERGE_BELOW) -> None:
        """Merge each run of consecutive small shards (< ``merge_below`` samples) into one file."""
        if not self.writable:
            raise InputError("compact() needs the dataset open for writing (mode='a')")
        self.commit()
        runs, run = [], []
        for s in self._shards:
            if s[1] - s[0] < merge_below:
                run.append(s)
            else:
                if len(run) > 1:
                    runs.append(run)
                run = []
        if len(run) > 1:
            runs.append(run)
        for run in runs:
            try:
                _merge_shards(self.path, run, meta=self._meta, fsync=self.fsync)
            except OSError as exc:
                if isinstance(exc, StorageError):
                    exc = exc.__cause__ or exc
                raise storage_error(exc, self.path / _shard_name(run[0][0], run[-1][1]),
                                    kept=self._kept().replace("are intact", "are intact (not merged)")) from exc
            self._shards, _ = _scan_shards(self.path)
            _write_manifest(self.path, self._shards, fsync=self.fsync)
            for _, _, p in run:
                p.unlink(missing_ok=True)
        if runs:
            self._shards, _ = _scan_shards(self.path)

    def close(self) -> None:
        """Commit what is buffered, merge this session's small shards, release the writer lock."""
        if self.writable:
            try:
                self.commit()
                self.compact()
            finally:
                if self._lock_fd is not None:
                    os.close(self._lock_fd)
                    self._lock_fd = None
                self.writable = False

    # ----------------------------------------------------------------------------- reading
    def iter_batches(self, batch_size: int = 256, *, fields=None, start: int = 0,
                     stop: int | None = None) -> Iterator[dict]:
        """Yield dicts of arrays over committed samples ``[start, stop)`` in order.

        Keys: ``x`` (b, 2, n) float32, the :data:`COLUMNS` (b,) float64, ``label_source`` (b,)
        str, ``index`` (b,) int, and ``truth`` (dict of arrays, with ``present`` (b,) bool).
        ``fields`` limits what is read (e.g. ``("azimuth_deg", "truth")`` skips the audio).
        """

        if self.writable:
            self.commit()
        stop = self._n_committed if stop is None else min(int(stop), self._n_committed)
        want = None if fields is None else set(fields)
        for s0, s1, p in self._shards:
            lo, hi = max(start, s0), min(stop, s1)
            if lo >= hi:
                continue
            try:
                f = _open_shard(p)
            except FileNotFoundError as exc:
                raise InputError(
                    f"shard {p.name} of {self.path} is gone: a writer merged shards since this dataset "
                    "was opened; call refresh() (or open it again) and read again"
                ) from exc
            except OSError as exc:  # h5py: "Unable to synchronously open file (truncated file...)"
                raise InputError(f"shard {p.name} of {self.path} cannot be read ({exc}): the file is "
                                 "truncated or damaged; expected an HDF5 shard written by speakerloc") from exc
            with f:
                for a in range(lo, hi, batch_size):
                    z = min(a + batch_size, hi)
                    try:
                        out = _read_rows(f, a, z, s0, want)
                    except (OSError, KeyError, ValueError, TypeError, AttributeError) as exc:
                        raise _corrupt(p, exc) from exc
                    yield out

    def arrays(self, fields=None, *, start: int = 0, stop: int | None = None) -> dict:
        """All committed samples ``[start, stop)`` as one dict of arrays (see :meth:`iter_batches`)."""
        parts = list(self.iter_batches(1 << 30, fields=fields, start=start, stop=stop))
        if not parts:
            n = self._meta.n_samples or 0
            empty = {"index": np.zeros(0, int), "x": np.zeros((0, 2, n), np.float32),
                     **{k: np.zeros(0) for k in COLUMNS}, "label_source": np.zeros(0, object),
                     "truth": {"present": np.zeros(0, bool), **{k: np.zeros(0) for k in TRUTH_FLOAT},
                               **{k: np.zeros(0, np.int64) for k in TRUTH_INT}}}
            return empty if fields is None else {k: v for k, v in empty.items() if k in set(fields) | {"index"}}
        return _concat(parts)

    def __iter__(self) -> Iterator[Sample]:
        for blk in self.iter_batches(64):
            tr = blk["truth"]
            for i in range(blk["x"].shape[0]):
                truth = None
                if tr["present"][i]:
                    truth = {k: float(tr[k][i]) for k in TRUTH_FLOAT} | {k: int(tr[k][i]) for k in TRUTH_INT}
                yield Sample(blk["x"][i], float(blk["azimuth_deg"][i]), float(blk["elevation_deg"][i]),
                             float(blk["pan_deg"][i]), float(blk["tilt_deg"][i]), float(blk["t"][i]),
                             str(blk["label_source"][i]), truth)

    def content_hash(self, *, stop: int | None = None) -> str:
        """SHA-256 (hex, first 16 digits) of the header and the audio and labels of samples
        ``[0, stop)``: names exactly the data a model was trained on."""
        h = hashlib.sha256()
        h.update(json.dumps({k: v for k, v in self._meta.to_dict().items() if k != "created"},
                            sort_keys=True).encode())
        for blk in self.iter_batches(512, fields=("x", "azimuth_deg", "elevation_deg"), stop=stop):
            for k in ("x", "azimuth_deg", "elevation_deg"):
                h.update(np.ascontiguousarray(blk[k]).tobytes())
        return h.hexdigest()[:16]

    def quality(self) -> dict:
        """Label quality against the simulator's truth (samples that have it).

        Returns
        -------
        dict
            ``n``, ``n_with_truth``, ``label_mae_deg`` (mean wrapped |label − true azimuth|),
            ``label_median_deg``, ``label_within_10deg`` (share), ``elevation_mae_deg``,
            ``wrong_person_share`` (share of labels pointing at another person than the true
            speaker, over samples with both ids; None when no sample has them). Values are None
            when no sample has truth.
        """
        a = self.arrays(fields=("azimuth_deg", "elevation_deg", "truth"))
        tr = a["truth"]
        m = tr["present"] & np.isfinite(tr["azimuth_deg"])
        out = {"n": len(self), "n_with_truth": int(m.sum()), "label_mae_deg": None,
               "label_median_deg": None, "label_within_10deg": None, "elevation_mae_deg": None,
               "wrong_person_share": None}
        if m.any():
            err = np.abs(wrap_deg(a["azimuth_deg"][m] - tr["azimuth_deg"][m]))
            out["label_mae_deg"] = float(err.mean())
            out["label_median_deg"] = float(np.median(err))
            out["label_within_10deg"] = float(np.mean(err <= 10.0))
            me = m & np.isfinite(tr["elevation_deg"])
            if me.any():
                out["elevation_mae_deg"] = float(np.mean(np.abs(a["elevation_deg"][me] - tr["elevation_deg"][me])))
        ids = tr["present"] & (tr["speaker_id"] >= 0) & (tr["labelled_id"] >= 0)
        if ids.any():
            out["wrong_person_share"] = float(np.mean(tr["speaker_id"][ids] != tr["labelled_id"][ids]))
        return out


# --------------------------------------------------------------------------------- helpers
MANIFEST_NAME = "shards.json"
#: files a collection writes beside the shards (its log), also the dataset's own
OWN_EXTRA = ("collect.json",)


def _is_own_file(name: str) -> bool:
    """A file the dataset (or its collection) wrote: header, manifest, shards, their temporaries."""
    import fnmatch

    return (name in (META_NAME, MANIFEST_NAME, *OWN_EXTRA) or bool(_SHARD_RE.match(name))
            or (name.startswith("samples-") and name.endswith(".h5.part"))
            or (fnmatch.fnmatch(name, TMP_GLOB) and (name[1:].startswith("samples-")
                                                      or name[1:].startswith(META_NAME))))


def _corrupt(p: Path, exc: BaseException) -> CorruptFileError:
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return CorruptFileError(
        f"dataset shard {p} is damaged or truncated ({first}); expected a complete HDF5 shard. "
        "Delete it and collect again with --resume (the shards before it are intact)")


def _open_shard(p: Path):
    """``h5py.File(p, "r")``; a truncated or foreign file is a CorruptFileError naming it."""
    import h5py

    try:
        return h5py.File(p, "r")
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as exc:  # "Unable to synchronously open file (truncated file...)"
        raise _corrupt(p, exc) from exc


def _write_manifest(folder: Path, shards: list, *, fsync: bool) -> None:
    """Record the committed shards and their count (so a deleted shard is noticed, not skipped)."""
    write_text(folder / MANIFEST_NAME, json.dumps(
        {"n_committed": int(shards[-1][1]) if shards else 0,
         "shards": [p.name for _, _, p in shards]}, indent=1) + "\n", fsync=fsync)


def _check_manifest(folder: Path, cover: list) -> None:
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


def _acquire_lock(folder: Path) -> int:
    """Hold an exclusive flock on ``folder/.lock``; the kernel drops it when the process dies."""
    import fcntl

    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        raise InputError(f"dataset {folder} is already open for writing by another process") from exc
    return fd


def _replace(meta: DatasetMetadata, **kw) -> DatasetMetadata:
    from dataclasses import replace

    return replace(meta, **kw)


def _write_meta(folder: Path, meta: DatasetMetadata, *, fsync: bool) -> None:
    d = meta.to_dict()
    d["config"] = json.dumps(d["config"], sort_keys=True)  # the collection config as a JSON string
    d = {"format": FORMAT, **d}
    _atomic_write_text(folder / META_NAME, json.dumps(d, indent=2) + "\n", fsync=fsync)


def read_metadata(path) -> DatasetMetadata:
    """Read a dataset's :class:`DatasetMetadata` (raises InputError when it is not a dataset)."""
    folder = Path(path)
    meta_path = folder / META_NAME
    if not folder.is_dir() or not meta_path.exists():
        raise InputError(
            f"{folder} is not a speakerloc dataset: expected a folder with {META_NAME} "
            "(made by Dataset.create)"
        )
    try:
        d = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read {meta_path}: {exc}") from exc
    if d.get("format") != FORMAT:
        raise InputError(f"{meta_path} is not a {FORMAT} header (format={d.get('format')!r})")
    if int(d.get("format_version", -1)) > FORMAT_VERSION:
        raise ModelMismatchError(
            f"{folder} has dataset format version {d['format_version']}, this speakerloc reads up to "
            f"{FORMAT_VERSION}; upgrade speakerloc"
        )
    cfg = d.get("config") or "{}"
    return DatasetMetadata(
        sr=int(d["sr"]), n_samples=None if d.get("n_samples") is None else int(d["n_samples"]),
        head=str(d["head"]), mic_distance_m=float(d["mic_distance_m"]),
        label_source=str(d["label_source"]), config=json.loads(cfg) if isinstance(cfg, str) else cfg,
        format_version=int(d["format_version"]), created=str(d.get("created", "")),
    )


def _truth_block(truth: Mapping | None, b: int) -> dict:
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


def _concat(blocks: list[dict]) -> dict:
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
    import h5py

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


def _write_shard(path: Path, blk: dict, *, start: int, meta: DatasetMetadata, fsync: bool) -> None:
    """One commit's shard: built in memory by HDF5, then written by Python atomically.

    HDF5 never writes to the disk here, so a full disk or a file-size limit is one OSError from
    ``write`` (HDF5 failing mid-file used to print a traceback per object and then segfault).
    A commit is small (a scene's labels), so holding its image is cheap.
    """
    import io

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


def _merge_shards(folder: Path, run: list, *, meta: DatasetMetadata, fsync: bool) -> None:

    start, stop = run[0][0], run[-1][1]
    path = folder / _shard_name(start, stop)
    # the merged file is about the pieces' total; HDF5 writes it straight to disk (streamed, so
    # memory stays one shard), hence the space is reserved first with a margin
    need = int(sum(p.stat().st_size for _, _, p in run) * 1.05) + (1 << 20)
    with atomic_path(path, fsync=fsync) as part:
        _preflight(part, need)
        with _new_shard_file(part, stop - start, meta, start=start, n_samples=meta.n_samples) as f:
            for s0, _s1, p in run:  # stream shard by shard: a merge never holds all audio in memory
                with _open_shard(p) as g:
                    blk = {k: g[k][()] for k in ("x", *COLUMNS)}
                    blk["label_source"] = g["label_source"].asstr()[()]
                    blk["truth"] = {k: g["truth"][k][()] for k in g["truth"]}
                _fill(f, blk, s0 - start)


# --------------------------------------------------------------------------------- ground truth
def render_dataset(
    path,
    *,
    hrirs,
    speech,
    noise,
    mic_distance_m: float,
    snr_db: float = 10.0,
    chunk_s: float = 0.5,
    hop_s: float = 0.5,
    directions=None,
    active_db: float = -25.0,
    speaker_ids=None,
    rng=0,
    overwrite: bool = False,
    progress=None,
) -> Dataset:
    """A ground-truth-labelled dataset: real speech rendered at measured directions, in noise.

    Every utterance is rendered from every direction (full convolution with the measured
    impulse response), cut into chunks of ``chunk_s`` every ``hop_s``, and each chunk whose
    direct speech is active (chunk level within ``active_db`` of the utterance's loudest chunk)
    is mixed with a diffuse noise field (:func:`speakerloc.audio.render.diffuse_noise`) at
    ``snr_db`` (per chunk, both ears). Labels = the direction; the ``truth`` group holds the same
    direction and the voice index as ``speaker_id``/``labelled_id``.

    Parameters
    ----------
    path : str or Path
        Dataset folder to create.
    hrirs : HRIRSet
        Measured set; the dataset's rate is ``hrirs.sr`` and its head name ``hrirs.name``.
    speech : sequence of ndarray (samples,) at ``hrirs.sr``
        Mono voices.
    noise : sequence of ndarray (samples,) at ``hrirs.sr``
        Mono noise recordings for the diffuse field.
    mic_distance_m : float
        Ear distance of the head (m), recorded as metadata.
    directions : array_like of int, optional
        Indices into ``hrirs``; default all.
    speaker_ids : sequence of int, optional
        Id of each voice (default its position in ``speech``).
    progress : callable, optional
        Called with the number of (voice, direction) renders done, after each.
    """
    from scipy import signal

    from ..audio.render import diffuse_noise, mix_at_snr

    rng = np.random.default_rng(rng)
    sr = hrirs.sr
    n = int(round(chunk_s * sr))
    hop = int(round(hop_s * sr))
    dirs = np.arange(len(hrirs)) if directions is None else np.asarray(directions, int)
    ids = list(range(len(speech))) if speaker_ids is None else [int(i) for i in speaker_ids]
    if len(ids) != len(speech):
        raise InputError(f"speaker_ids has {len(ids)} entries for {len(speech)} voices")
    config = {"kind": "rendered", "hrirs": hrirs.name, "snr_db": snr_db, "chunk_s": chunk_s,
              "hop_s": hop_s, "active_db": active_db, "directions": dirs.tolist(),
              "speaker_ids": ids, "noise": "diffuse (speakerloc.audio.render.diffuse_noise)"}
    ds = Dataset.create(path, sr=sr, head=hrirs.name, mic_distance_m=mic_distance_m,
                        label_source="ground-truth", config=config, n_samples=n,
                        commit_every=1 << 30, fsync=False, overwrite=overwrite)
    # One long diffuse field, excerpted at random offsets: rendering a fresh field per
    # (voice, direction) costs 8 long convolutions each and buys no extra realism.
    longest = max(np.asarray(v).size for v in speech) if len(speech) else 0
    field_n = max(longest, int(10 * sr)) + n
    noise_field = diffuse_noise(noise, hrirs, field_n, rng=rng)
    t_offset = 0.0
    try:
        for sid, s in zip(ids, speech, strict=True):
            s = validate_audio(np.asarray(s)[None], sr, channels=1, name=f"voice {sid}")[0]
            starts = np.arange(0, s.size - n + 1, hop)
            if starts.size == 0:
                raise InputError(f"voice {sid} is shorter than one chunk ({s.size / sr:.2f} s < {chunk_s} s)")
            lv = np.array([np.mean(s[a : a + n] ** 2) for a in starts])
            starts = starts[lv > lv.max() * 10 ** (active_db / 10)]
            for d in dirs:
                y = signal.oaconvolve(s[None], hrirs.ir[d], axes=-1)[:, : s.size]
                off = int(rng.integers(0, field_n - s.size + 1))
                nz = noise_field[:, off : off + s.size]
                x = np.stack([mix_at_snr(y[:, a : a + n], nz[:, a : a + n], snr_db) for a in starts])
                peak = np.max(np.abs(x))
                x = x * (0.5 / peak) if peak > 0.5 else x
                az, el = float(hrirs.azimuth_deg[d]), float(hrirs.elevation_deg[d])
                k = starts.size
                ds.extend(x, np.full(k, az), np.full(k, el), pan_deg=np.zeros(k), tilt_deg=np.zeros(k),
                          t=t_offset + starts / sr,
                          truth={"azimuth_deg": np.full(k, az), "elevation_deg": np.full(k, el),
                                 "speaker_id": np.full(k, sid), "labelled_id": np.full(k, sid)})
                if progress is not None:
                    progress(1)
            ds.commit()  # one shard per voice: a crash loses at most the voice being rendered
            t_offset += s.size / sr + 1.0
    finally:
        ds.close()
    return Dataset.open(path, "r")


def _read_rows(f, a: int, z: int, s0: int, want) -> dict:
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
