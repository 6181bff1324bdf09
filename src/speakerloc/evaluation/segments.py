"""The evaluation's segments: each speech recording rendered from each direction, cut and mixed with diffuse noise."""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..audio.hrir import HRIRSet
from ..audio.render import diffuse_noise, mix_at_snr
from ..errors import InputError
from .inputs import active_segment_starts

__all__ = ["Segment", "iter_segments"]


@dataclass(frozen=True, eq=False)
class Segment:
    """One test item: a rendered binaural segment and its true direction.

    Attributes
    ----------
    y : ndarray, shape (2, samples)
        Binaural audio (channel 0 left), speech plus noise.
    sr : int
    azimuth_deg, elevation_deg : float
        True ego direction (deg) of the measured impulse response used.
    file : str
        Name of the speech recording.
    start_s : float
        Start of the segment in the recording (s).
    """

    y: np.ndarray
    sr: int
    azimuth_deg: float
    elevation_deg: float
    file: str
    start_s: float


def _render_excerpt(x: np.ndarray, ir: np.ndarray, start: int, n: int) -> np.ndarray:
    """Samples ``start .. start+n`` of ``x`` convolved with ``ir`` (2, taps), with the IR's
    history: the source before ``start`` is included so the segment is not a cold start."""
    a = max(0, start - ir.shape[-1] + 1)
    y = signal.fftconvolve(x[None, a : start + n], ir, axes=-1)
    return y[:, start - a : start - a + n]


def iter_segments(
    hrirs: HRIRSet,
    speech: Sequence[tuple[str, np.ndarray]],
    *,
    directions: np.ndarray,
    segment_s: float = 0.5,
    noise: Sequence[np.ndarray] | None = None,
    snr_db: float | None = None,
    seed: int = 0,
    max_segments_per_file: int | None = None,
    gate_db: float = -30.0,
) -> tuple[int, Iterator[Segment]]:
    """Plan the test segments and return ``(count, generator)``; rendering happens lazily.

    Parameters
    ----------
    hrirs : HRIRSet
        Impulse responses, at the same rate as ``speech`` and ``noise``.
    speech : sequence of (name, ndarray shape (samples,))
        Dry mono recordings.
    directions : ndarray of int
        Indices into ``hrirs`` (see :func:`select_directions`).
    segment_s : float
    noise : sequence of ndarray, optional
        Mono noise recordings; required when ``snr_db`` is given.
    snr_db : float or None
        Speech-to-noise ratio (dB, per segment, both ears); ``None`` = no noise.
    seed : int
        Seeds the noise excerpts and their directions.
    max_segments_per_file : int or None
        Keep at most this many active segments per recording, spread evenly over it.
    gate_db : float
        Energy gate (see :func:`active_segment_starts`).

    Raises
    ------
    InputError
        Segment longer than every recording, or no recording with speech in it.
    """
    sr = hrirs.sr
    n = int(round(segment_s * sr))
    plan: list[tuple[str, np.ndarray, np.ndarray]] = []
    too_short: list[str] = []
    for name, x in speech:
        if x.size < n:
            too_short.append(name)
            continue
        starts = active_segment_starts(x, sr, segment_s, gate_db=gate_db)
        if max_segments_per_file is not None and starts.size > max_segments_per_file:
            pick = np.unique(np.round(np.linspace(0, starts.size - 1, max_segments_per_file)).astype(int))
            starts = starts[pick]
        if starts.size:
            plan.append((name, x, starts))
    if too_short:
        if len(too_short) == len(speech):
            longest = max(x.size for _, x in speech) / sr
            raise InputError(
                f"segment of {segment_s:g} s is longer than the audio: the longest speech file "
                f"lasts {longest:.2f} s; expected a shorter --segment"
            )
        warnings.warn(
            f"skipping {len(too_short)} speech file(s) shorter than the {segment_s:g} s segment: "
            + ", ".join(too_short),
            stacklevel=2,
        )
    if not plan:
        raise InputError(
            "no speech segment passes the energy gate: the recordings are silent or too quiet "
            f"(gate {gate_db:g} dB); expected speech recordings"
        )
    if snr_db is not None and not noise:
        raise InputError("snr_db is given but there is no noise recording to mix in")
    count = len(directions) * sum(s.size for _, _, s in plan)

    def gen() -> Iterator[Segment]:
        rng = np.random.default_rng(seed)
        for d in directions:
            ir = hrirs.ir[d]
            az, el = float(hrirs.azimuth_deg[d]), float(hrirs.elevation_deg[d])
            for name, x, starts in plan:
                for s in starts:
                    y = _render_excerpt(x, ir, int(s), n)
                    if snr_db is not None:
                        nz = diffuse_noise(noise, hrirs, n, rng=rng)
                        y = mix_at_snr(y, nz, snr_db)
                    # Real recordings can exceed full scale once summed; keep the [-1, 1] contract.
                    peak = float(np.max(np.abs(y)))
                    if peak > 1.0:
                        y = y / peak
                    yield Segment(y, sr, az, el, name, float(s) / sr)

    return count, gen()
