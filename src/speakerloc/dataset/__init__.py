"""The on-disk dataset D = (x, Y) of binaural evidence and head-pose labels (storage, layer 1b).

Written by the collector (:mod:`speakerloc.selfsup`) and by :func:`render_dataset`, read by the
localiser (:mod:`speakerloc.localiser`): it sits below both. Modules: :mod:`~speakerloc.dataset.meta`
(the header), :mod:`~speakerloc.dataset.shards` (the HDF5 files), :mod:`~speakerloc.dataset.store`
(:class:`Dataset`), :mod:`~speakerloc.dataset.render` (ground-truth datasets).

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

from .meta import DatasetMetadata, Sample, read_metadata
from .render import render_dataset
from .store import Dataset

__all__ = ["Dataset", "DatasetMetadata", "Sample", "read_metadata", "render_dataset"]
