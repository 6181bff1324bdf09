"""The whole evaluation: :func:`evaluate_localisation` (a SOFA set, speech, noise, methods -> scores)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .. import data
from ..audio.doa import make_localiser
from ..audio.headmodel import HeadModel, MeasuredHead, make_head_model
from ..audio.hrir import HRIRSet, load_sofa
from ..audio.io import load_audio, validate_sr
from ..config import SR
from ..errors import InputError
from .inputs import select_directions
from .scores import EvaluationResult, score_localisers
from .segments import iter_segments

__all__ = ["DEFAULT_METHODS", "evaluate_localisation"]


DEFAULT_METHODS = ("bayes", "gcc-phat", "srp-phat", "music")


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
