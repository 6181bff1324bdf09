"""File-level metadata of a dataset: its header ``meta.json`` and the sample record.

The format, its version and the columns every shard holds are named here, once; the shards
(:mod:`speakerloc.dataset.shards`) and the :class:`~speakerloc.dataset.store.Dataset` read them.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import write_text
from ..errors import InputError, ModelMismatchError

__all__ = ["FORMAT", "FORMAT_VERSION", "LABEL_SOURCES", "META_NAME", "COLUMNS", "TRUTH_FLOAT", "TRUTH_INT",
           "DatasetMetadata", "Sample", "read_metadata", "write_meta"]

FORMAT = "speakerloc-dataset"
FORMAT_VERSION = 1
LABEL_SOURCES = ("self-supervised", "ground-truth")
META_NAME = "meta.json"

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



def write_meta(folder: Path, meta: DatasetMetadata, *, fsync: bool) -> None:
    """Write ``meta.json`` atomically (the collection config as a JSON string)."""
    d = meta.to_dict()
    d["config"] = json.dumps(d["config"], sort_keys=True)  # the collection config as a JSON string
    d = {"format": FORMAT, **d}
    write_text(folder / META_NAME, json.dumps(d, indent=2) + "\n", fsync=fsync)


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
