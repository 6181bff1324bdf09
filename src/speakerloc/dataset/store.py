"""The :class:`Dataset`: a crash-safe, append-only folder of binaural chunks and their labels.

See :mod:`speakerloc.dataset` for the layout on disk and the per-sample record.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Iterator, Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..angles import wrap_deg
from ..atomic import TMP_GLOB, storage_error
from ..audio.io import validate_audio, validate_sr
from ..errors import AudioInputError, InputError, ModelMismatchError, StorageError
from .meta import (
    COLUMNS,
    LABEL_SOURCES,
    META_NAME,
    TRUTH_FLOAT,
    TRUTH_INT,
    DatasetMetadata,
    Sample,
    read_metadata,
    write_meta,
)
from .shards import (
    MERGE_BELOW,
    acquire_lock,
    as_1d,
    check_manifest,
    concat,
    corrupt,
    is_own_file,
    merge_shards,
    open_shard,
    read_rows,
    scan_shards,
    shard_name,
    truth_block,
    write_manifest,
    write_shard,
)

__all__ = ["Dataset"]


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
    def create(cls, path, *, sr: int, head: str, mic_distance_m: float, label_source: str,
               config: Mapping | str | None = None, n_samples: int | None = None, commit_every: int = 1,
               fsync: bool = True, overwrite: bool = False) -> Dataset:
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
        lock_fd = acquire_lock(folder)
        try:
            for p in folder.iterdir():
                # only the dataset's own files: a user's notes or figures in the folder stay
                if p.is_file() and is_own_file(p.name):
                    p.unlink()
            meta = DatasetMetadata(
                sr=sr, n_samples=None if n_samples is None else int(n_samples), head=head,
                mic_distance_m=float(mic_distance_m), label_source=label_source, config=cfg,
                created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            )
            write_meta(folder, meta, fsync=fsync)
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
            self._lock_fd = acquire_lock(self.path)
        cover, redundant = scan_shards(self.path)
        check_manifest(self.path, cover)
        if self.writable:
            # Leftovers of a killed writer or of an interrupted merge: never part of the data.
            for p in [*self.path.glob("*.part"), *self.path.glob(TMP_GLOB)]:
                p.unlink(missing_ok=True)
            for p in redundant:
                p.unlink(missing_ok=True)
        for _, _, p in cover:  # a truncated shard is named now, not half-way through a training
            open_shard(p).close()
        self._shards = cover
        self._n_committed = cover[-1][1] if cover else 0
        if self._meta.n_samples is None and cover:
            with open_shard(cover[0][2]) as f:
                self._meta = replace(self._meta, n_samples=int(f["x"].shape[-1]))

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
        az = wrap_deg(as_1d("azimuth_deg", azimuth_deg, b))
        el = as_1d("elevation_deg", elevation_deg, b)
        if np.any(np.abs(el) > 90):
            raise InputError(f"elevation_deg must be in [-90, 90], got {el[np.abs(el) > 90][0]}")
        cols = {"azimuth_deg": az, "elevation_deg": el,
                "pan_deg": as_1d("pan_deg", pan_deg, b), "tilt_deg": as_1d("tilt_deg", tilt_deg, b),
                "t": as_1d("t", t, b)}
        src = label_source or m.label_source
        if src not in LABEL_SOURCES:
            raise InputError(f"label_source must be one of {LABEL_SOURCES}, got {src!r}")
        tr = truth_block(truth, b)
        if m.n_samples is None:
            self._meta = replace(m, n_samples=int(n_expected))
            write_meta(self.path, self._meta, fsync=self.fsync)
        self._pending.append({"x": xa.astype(np.float32), **cols, "label_source": [src] * b,
                              "truth": tr})
        if sum(p["x"].shape[0] for p in self._pending) >= self.commit_every:
            self.commit()

    def commit(self) -> int:
        """Write buffered samples as one new shard (atomic). Returns the committed count."""
        if not self._pending:
            return self._n_committed
        blk = concat(self._pending)
        start = self._n_committed
        stop = start + blk["x"].shape[0]
        path = self.path / shard_name(start, stop)
        try:
            write_shard(path, blk, start=start, meta=self._meta, fsync=self.fsync)
        except OSError as exc:
            self._pending = []  # not retried by close(): the disk is still full
            raise storage_error(exc, path, kept=self._kept()) from exc
        self._shards.append((start, stop, path))
        self._n_committed = stop
        self._pending = []
        write_manifest(self.path, self._shards, fsync=self.fsync)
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
                merge_shards(self.path, run, meta=self._meta, fsync=self.fsync)
            except OSError as exc:
                if isinstance(exc, StorageError):
                    exc = exc.__cause__ or exc
                raise storage_error(exc, self.path / shard_name(run[0][0], run[-1][1]),
                                    kept=self._kept().replace("are intact", "are intact (not merged)")) from exc
            self._shards, _ = scan_shards(self.path)
            write_manifest(self.path, self._shards, fsync=self.fsync)
            for _, _, p in run:
                p.unlink(missing_ok=True)
        if runs:
            self._shards, _ = scan_shards(self.path)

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
                f = open_shard(p)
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
                        out = read_rows(f, a, z, s0, want)
                    except (OSError, KeyError, ValueError, TypeError, AttributeError) as exc:
                        raise corrupt(p, exc) from exc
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
        return concat(parts)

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
