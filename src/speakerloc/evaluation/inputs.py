"""What an evaluation reads: audio folders, azimuth lists, the directions of a set, the speech segments that pass the energy gate."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..angles import wrap_deg
from ..audio.hrir import HRIRSet
from ..errors import DataNotFoundError, InputError

__all__ = ["AUDIO_SUFFIXES", "audio_files_in", "parse_azimuths", "select_directions", "active_segment_starts"]


#: File suffixes read as audio from a folder.
AUDIO_SUFFIXES = (".wav", ".flac", ".ogg")


def audio_files_in(folder, *, what: str = "audio") -> list[Path]:
    """The audio files (``.wav``, ``.flac``, ``.ogg``) directly inside ``folder``, sorted.

    Raises
    ------
    DataNotFoundError
        The folder does not exist.
    InputError
        It is not a folder, or holds no audio file.
    """
    p = Path(folder)
    if not p.exists():
        raise DataNotFoundError(f"{what} folder {p} does not exist")
    if not p.is_dir():
        raise InputError(f"{what} path {p} is not a folder; expected a folder of audio files")
    files = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in AUDIO_SUFFIXES)
    if not files:
        raise InputError(f"no {what} files in {p}: expected files ending in {', '.join(AUDIO_SUFFIXES)}")
    return files


def parse_azimuths(text: str) -> np.ndarray:
    """Parse an azimuth list: ``"START:STOP:STEP"`` (inclusive) or ``"A,B,C"`` (degrees).

    Examples
    --------
    >>> parse_azimuths("-90:90:45")
    array([-90., -45.,   0.,  45.,  90.])
    >>> parse_azimuths("0,30,-30")
    array([  0.,  30., -30.])
    """
    expect = "expected START:STOP:STEP (e.g. -90:90:5) or a comma list (e.g. -30,0,30) in degrees"
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"empty azimuth list; {expect}")
    s = text.strip()
    parts = s.split(":") if ":" in s else s.split(",")
    if ":" in s and len(parts) != 3:
        raise InputError(f"bad azimuth list {text!r}; {expect}")
    try:
        values = np.array([float(v) for v in parts])
    except ValueError:
        raise InputError(f"bad azimuth list {text!r}; {expect}") from None
    if not np.all(np.isfinite(values)):
        raise InputError(f"bad azimuth list {text!r}: values must be finite; {expect}")
    if ":" not in s:
        return values
    start, stop, step = values
    if not step > 0 or stop < start:
        raise InputError(f"bad azimuth range {text!r}: STEP must be > 0 and STOP >= START; {expect}")
    n = int(np.floor((stop - start) / step + 1e-9)) + 1
    return start + step * np.arange(n)


def select_directions(hrirs: HRIRSet, azimuths=None, *, tol_deg: float = 0.5) -> np.ndarray:
    """Indices of the measured directions to test, on the elevation nearest 0°.

    Parameters
    ----------
    hrirs : HRIRSet
    azimuths : array_like or None
        Wanted azimuths (deg, positive left). ``None``: every measured azimuth in [-90, 90].
    tol_deg : float
        Largest distance (deg) between a wanted azimuth and the measured one used for it.

    Returns
    -------
    ndarray of int, sorted by azimuth, without duplicates.

    Raises
    ------
    InputError
        A wanted azimuth is not measured in the set.
    """
    el = hrirs.elevation_deg
    el0 = el[np.argmin(np.abs(el))]
    plane = np.flatnonzero(np.abs(el - el0) <= 1e-6)
    az = wrap_deg(hrirs.azimuth_deg[plane])
    if azimuths is None:
        keep = plane[np.abs(az) <= 90.0 + 1e-6]
    else:
        want = wrap_deg(np.atleast_1d(np.asarray(azimuths, dtype=np.float64)))
        d = np.abs(wrap_deg(az[None, :] - want[:, None]))
        best = np.argmin(d, axis=1)
        bad = d[np.arange(want.size), best] > tol_deg
        if np.any(bad):
            avail = np.unique(np.round(az, 2))
            raise InputError(
                f"azimuth(s) {np.round(want[bad], 2).tolist()} are not measured in {hrirs.name} at "
                f"elevation {el0:g}°; measured azimuths there: {_compact(avail)}"
            )
        keep = np.unique(plane[best])
    if keep.size == 0:
        raise InputError(f"{hrirs.name} has no measured direction at elevation {el0:g}° within ±90°")
    return keep[np.argsort(hrirs.azimuth_deg[keep], kind="stable")]


def _compact(values: np.ndarray) -> str:
    v = [f"{x:g}" for x in values]
    return ", ".join(v) if len(v) <= 12 else ", ".join(v[:6] + ["..."] + v[-3:])


def active_segment_starts(
    x,
    sr: int,
    segment_s: float,
    *,
    gate_db: float = -30.0,
    min_active: float = 0.5,
    frame_s: float = 0.02,
) -> np.ndarray:
    """Starts (samples) of the non-overlapping segments that hold speech.

    A 20 ms frame is active when its energy is within ``-gate_db`` dB of the recording's loud
    frames (95th percentile); a segment is kept when at least ``min_active`` of its frames are.

    Parameters
    ----------
    x : ndarray, shape (samples,)
        Dry mono source.
    sr : int
    segment_s : float
        Segment length (s).

    Returns
    -------
    ndarray of int
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    n_seg = int(round(segment_s * sr))
    n_fr = max(1, int(round(frame_s * sr)))
    n_frames = x.size // n_fr
    if n_seg > x.size or n_frames == 0:
        return np.zeros(0, dtype=int)
    e = np.mean(x[: n_frames * n_fr].reshape(n_frames, n_fr) ** 2, axis=1)
    ref = np.percentile(e, 95)
    if ref <= 0:
        return np.zeros(0, dtype=int)
    active = e > ref * 10 ** (gate_db / 10)
    starts = np.arange(0, x.size - n_seg + 1, n_seg)
    keep = []
    for s in starts:
        a, b = s // n_fr, (s + n_seg) // n_fr
        if b > a and np.mean(active[a:b]) >= min_active:
            keep.append(s)
    return np.asarray(keep, dtype=int)
