"""Localisation evaluation on measured heads: real speech, measured HRIR/BRIR, real diffuse noise.

Each speech recording is rendered from each measured direction of a SOFA set, cut into segments,
mixed with a diffuse noise field built from real noise recordings at a given SNR, and localised by
every method of :mod:`speakerloc.audio.doa`. Silent segments (speech pauses) are skipped by an
energy gate on the dry source, so the same segments are used at every direction and by every method.

Metrics (per method)
--------------------
``mae_deg``         mean absolute front-hemifield error (deg): both the estimate and the truth are
                    folded onto [-90, 90] first, because two ears cannot tell front from back.
``within_5``        percent of segments with that error <= 5°.
``within_10``       percent of segments with that error <= 10°.
``front_back``      percent of segments with a front/back confusion: the estimate is nearer the
                    truth's mirror image across the interaural axis (``180° - θ``) than the truth
                    itself. Front-only methods score 0 while the truth is in front, and 100 % for
                    sources behind (off the interaural axis). This is stricter than "more than 90°
                    from the truth", which would count a left/right error (-80° for 80°) and miss
                    the mirror image of a source at 120° (60°).
``ms_per_segment``  mean wall-clock time of one ``locate`` call (ms).
``n``               number of segments scored.

References
----------
The protocol follows the static evaluation of binaural localisers with measured HRTFs, e.g.
T. May, S. van de Par, A. Kohlrausch, "A probabilistic model for robust localization based on a
binaural auditory front-end", IEEE TASLP 19(1), 2011.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import signal

from . import data
from .angles import mirror_to_front, wrap_deg
from .atomic import write_text
from .audio.doa import Localiser, make_localiser
from .audio.headmodel import HeadModel, MeasuredHead, make_head_model
from .audio.hrir import HRIRSet, load_sofa
from .audio.io import load_audio, validate_sr
from .audio.render import diffuse_noise, mix_at_snr
from .config import SR
from .errors import DataNotFoundError, InputError

__all__ = [
    "Segment",
    "MethodScores",
    "EvaluationResult",
    "AUDIO_SUFFIXES",
    "audio_files_in",
    "parse_azimuths",
    "select_directions",
    "active_segment_starts",
    "iter_segments",
    "score_localisers",
    "evaluate_localisation",
    "front_back_confusion",
    "SUMMARY_KEYS",
    "DEFAULT_METHODS",
]

#: The keys of one method's summary, in order (the ``--json`` contract).
SUMMARY_KEYS = ("mae_deg", "within_5", "within_10", "front_back", "ms_per_segment", "n")

#: File suffixes read as audio from a folder.
AUDIO_SUFFIXES = (".wav", ".flac", ".ogg")

DEFAULT_METHODS = ("bayes", "gcc-phat", "srp-phat", "music")


# --------------------------------------------------------------------------------------------
# inputs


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


# --------------------------------------------------------------------------------------------
# segments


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


# --------------------------------------------------------------------------------------------
# scores


@dataclass(frozen=True, eq=False)
class MethodScores:
    """Per-segment results of one method, and their summary.

    Attributes
    ----------
    name : str
    true_azimuth_deg, estimate_deg : ndarray, shape (n,)
        Truth and estimate (deg, ego, positive left).
    error_deg : ndarray, shape (n,)
        Absolute front-hemifield error (deg).
    front_back : ndarray of bool, shape (n,)
        Front/back confusion per segment.
    ms : ndarray, shape (n,)
        Time of each ``locate`` call (ms).
    files : tuple of str; start_s : ndarray, shape (n,)
        Where each segment came from.
    """

    name: str
    true_azimuth_deg: np.ndarray
    estimate_deg: np.ndarray
    error_deg: np.ndarray
    front_back: np.ndarray
    ms: np.ndarray
    files: tuple[str, ...] = ()
    start_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n(self) -> int:
        return int(self.error_deg.size)

    def summary(self) -> dict:
        """The six summary numbers (keys :data:`SUMMARY_KEYS`)."""
        if self.n == 0:
            raise InputError(f"method {self.name!r} scored no segment; nothing to summarise")
        e = self.error_deg
        return {
            "mae_deg": round(float(np.mean(e)), 3),
            "within_5": round(100.0 * float(np.mean(e <= 5.0)), 2),
            "within_10": round(100.0 * float(np.mean(e <= 10.0)), 2),
            "front_back": round(100.0 * float(np.mean(self.front_back)), 2),
            "ms_per_segment": round(float(np.mean(self.ms)), 3),
            "n": self.n,
        }

    def records(self) -> list[dict]:
        """Per-segment rows: truth, estimate, error, confusion, time, file, start."""
        return [
            {
                "true_azimuth_deg": float(t), "estimate_deg": round(float(est), 3),
                "error_deg": round(float(err), 3), "front_back": bool(fb), "ms": round(float(m), 3),
                "file": f, "start_s": round(float(s), 3),
            }
            for t, est, err, fb, m, f, s in zip(
                self.true_azimuth_deg, self.estimate_deg, self.error_deg, self.front_back, self.ms,
                self.files, self.start_s, strict=True,
            )
        ]


@dataclass(frozen=True, eq=False)
class EvaluationResult:
    """Scores of every method on the same segments, and the evaluation's configuration."""

    methods: dict[str, MethodScores]
    config: dict

    def to_dict(self, *, per_segment: bool = False) -> dict:
        """``{"methods": {NAME: summary}, "config": {...}}``; with ``per_segment``, also
        ``"segments": {NAME: [rows]}``."""
        out = {"methods": {k: m.summary() for k, m in self.methods.items()}, "config": self.config}
        if per_segment:
            out["segments"] = {k: m.records() for k, m in self.methods.items()}
        return out

    def save_json(self, path, *, per_segment: bool = True) -> Path:
        """Write :meth:`to_dict` as JSON, atomically (:mod:`speakerloc.atomic`)."""
        path = Path(path)
        write_text(path, json.dumps(self.to_dict(per_segment=per_segment), indent=2) + "\n")
        return path


def front_back_confusion(estimate_deg, truth_deg) -> np.ndarray:
    """True where an estimate is nearer the truth's front/back mirror image (``180° - θ``) than
    the truth. Angles in degrees; any shapes that broadcast."""
    est, tru = np.asarray(estimate_deg, float), np.asarray(truth_deg, float)
    d = np.abs(wrap_deg(est - tru))
    d_mirror = np.abs(wrap_deg(est - (180.0 - tru)))
    # On the interaural axis (±90°) the mirror is the truth itself: the margin absorbs rounding.
    return d_mirror < d - 1e-6


def score_localisers(
    segments: Iterable[Segment],
    localisers: dict[str, Localiser],
    *,
    total: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, MethodScores]:
    """Run every localiser on every segment.

    Parameters
    ----------
    segments : iterable of Segment
    localisers : dict name -> Localiser
    total : int, optional
        Number of segments, for ``progress``.
    progress : callable(done, total), optional
        Called after each segment.

    Returns
    -------
    dict name -> MethodScores
    """
    if not localisers:
        raise InputError("no localisation method to evaluate; expected at least one")
    rows: dict[str, list] = {k: [] for k in localisers}
    meta: list[tuple[float, str, float]] = []
    done = 0
    for seg in segments:
        for name, loc in localisers.items():
            t0 = time.perf_counter()
            est = loc.locate(seg.y, seg.sr)
            rows[name].append((est.azimuth_ego_deg, 1e3 * (time.perf_counter() - t0)))
        meta.append((seg.azimuth_deg, seg.file, seg.start_s))
        done += 1
        if progress is not None:
            progress(done, total if total is not None else done)
    truth = np.array([m[0] for m in meta], dtype=np.float64)
    files = tuple(m[1] for m in meta)
    starts = np.array([m[2] for m in meta], dtype=np.float64)
    out = {}
    for name, r in rows.items():
        est = np.array([v[0] for v in r], dtype=np.float64)
        ms = np.array([v[1] for v in r], dtype=np.float64)
        err = np.abs(mirror_to_front(est) - mirror_to_front(truth))
        out[name] = MethodScores(
            name, truth, est, err, front_back_confusion(est, truth), ms, files, starts
        )
    return out


def _head_model(head_model, hrirs: HRIRSet) -> HeadModel:
    if isinstance(head_model, HeadModel):
        return head_model
    if head_model == "measured":
        return MeasuredHead.from_hrir(hrirs)
    return make_head_model(head_model)


def evaluate_localisation(
    *,
    sofa,
    speech_files: Sequence | None = None,
    noise_files: Sequence | None = None,
    snr_db: float | None = None,
    segment_s: float = 0.5,
    azimuths=None,
    methods: Sequence[str] = DEFAULT_METHODS,
    head_model: str | HeadModel = "measured",
    seed: int = 0,
    max_segments_per_file: int | None = None,
    sr: int = SR,
    gate_db: float = -30.0,
    method_options: dict[str, dict] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> EvaluationResult:
    """Evaluate localisation methods on speech rendered with a measured HRIR/BRIR set.

    Parameters
    ----------
    sofa : str, Path or HRIRSet
        The SOFA set (any sample rate; resampled to ``sr``). Its azimuth sign is checked on
        loading (see :func:`speakerloc.audio.hrir.load_sofa`).
    speech_files : sequence of paths, optional
        Speech recordings (any rate, mono or downmixed). Default: the shared data's speech.
    noise_files : sequence of paths, optional
        Noise recordings for the diffuse field. Default: the shared data's noise when ``snr_db``
        is given.
    snr_db : float or None
        SNR (dB) of each segment; ``None`` = clean speech.
    segment_s : float
        Segment length (s).
    azimuths : array_like or None
        Azimuths (deg) to test, each one measured in the set; default every measured azimuth of
        the horizontal plane within ±90°.
    methods : sequence of str
        Registry names (:func:`speakerloc.audio.doa.make_localiser`).
    head_model : {"measured", "spherical", "free-field"} or HeadModel
        ITD ↔ azimuth mapping given to every method. ``"measured"`` is built from the same set.
    seed : int
    max_segments_per_file : int or None
    sr : int
        Rate (Hz) of the rendering and of the methods (pipeline rate 48 kHz).
    gate_db : float
        Energy gate for speech pauses (see :func:`active_segment_starts`).
    method_options : dict name -> dict, optional
        Extra options per method.
    progress : callable(done, total), optional

    Returns
    -------
    EvaluationResult

    Raises
    ------
    HeadModelError
        SOFA file missing or unreadable; unknown head model.
    InputError
        Unknown method, bad segment length or SNR, azimuths not in the set, no usable speech.
    """
    sr = validate_sr(sr)
    if isinstance(segment_s, bool) or not isinstance(segment_s, (int, float, np.number)) or not (
        np.isfinite(segment_s) and segment_s >= 0.025
    ):
        raise InputError(f"segment length must be a number of seconds >= 0.025, got {segment_s!r}")
    if snr_db is not None and not np.isfinite(snr_db):
        raise InputError(f"snr_db must be a finite number of dB (or None for clean speech), got {snr_db}")
    if max_segments_per_file is not None and (
        isinstance(max_segments_per_file, bool) or int(max_segments_per_file) != max_segments_per_file
        or max_segments_per_file < 1
    ):
        raise InputError(f"max_segments_per_file must be a positive integer, got {max_segments_per_file!r}")
    methods = list(methods)
    if not methods:
        raise InputError("no localisation method given; expected e.g. gcc-phat,srp-phat")
    if len(set(methods)) != len(methods):
        raise InputError(f"methods are listed twice: {methods}")

    hr = sofa if isinstance(sofa, HRIRSet) else load_sofa(sofa)
    hr = hr.resampled(sr)
    head = _head_model(head_model, hr)
    opts = method_options or {}
    localisers = {m: make_localiser(m, head_model=head, sr=sr, **opts.get(m, {})) for m in methods}
    directions = select_directions(hr, azimuths)

    speech_paths = [Path(p) for p in (speech_files if speech_files is not None else _shared("speech"))]
    if not speech_paths:
        raise InputError("no speech files given; expected at least one recording")
    speech = [(p.name, load_audio(p, sr=sr, channels=1)[0][0]) for p in speech_paths]
    noise = None
    noise_paths: list[Path] = []
    if snr_db is not None:
        noise_paths = [Path(p) for p in (noise_files if noise_files is not None else _shared("noise"))]
        if not noise_paths:
            raise InputError("snr_db is given but the noise file list is empty")
        noise = [load_audio(p, sr=sr, channels=1)[0][0] for p in noise_paths]
    elif noise_files:
        raise InputError("noise files are given without snr_db; expected an SNR in dB to mix them at")

    total, segs = iter_segments(
        hr, speech, directions=directions, segment_s=float(segment_s), noise=noise, snr_db=snr_db,
        seed=seed, max_segments_per_file=max_segments_per_file, gate_db=gate_db,
    )
    scores = score_localisers(segs, localisers, total=total, progress=progress)
    config = {
        "sofa": hr.name,
        "sofa_sign_corrected": bool(hr.sign_corrected),
        "sr": sr,
        "segment_s": float(segment_s),
        "snr_db": None if snr_db is None else float(snr_db),
        "noise": "diffuse (8 directions)" if snr_db is not None else None,
        "noise_files": [p.name for p in noise_paths],
        "speech_files": [p.name for p in speech_paths],
        "azimuths_deg": [float(a) for a in hr.azimuth_deg[directions]],
        "elevation_deg": float(hr.elevation_deg[directions[0]]),
        "head_model": head.name,
        "head_model_max_itd_us": round(head.max_itd * 1e6, 1),
        "methods": methods,
        "seed": int(seed),
        "max_segments_per_file": max_segments_per_file,
        "gate_db": float(gate_db),
        "segments_per_direction": total // len(directions),
        "units": {
            "mae_deg": "deg, front-hemifield absolute error",
            "within_5": "percent of segments", "within_10": "percent of segments",
            "front_back": "percent of segments", "ms_per_segment": "ms per locate call",
            "n": "segments",
        },
    }
    return EvaluationResult(scores, config)


def _shared(what: str) -> list[Path]:
    return data.speech_files() if what == "speech" else data.noise_files()
