"""Ground-truth datasets: real speech rendered at a measured set's directions, in diffuse noise."""

from __future__ import annotations

import numpy as np
from scipy import signal

from ..audio.io import validate_audio
from ..audio.render import diffuse_noise, mix_at_snr
from ..errors import InputError
from .store import Dataset

__all__ = ["render_dataset"]


def render_dataset(path, *, hrirs, speech, noise, mic_distance_m: float, snr_db: float = 10.0, chunk_s: float = 0.5,
                   hop_s: float = 0.5, directions=None, active_db: float = -25.0, speaker_ids=None, rng=0,
                   overwrite: bool = False, progress=None) -> Dataset:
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
