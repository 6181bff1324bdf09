"""Several sources in the map: a mixture map over the gammatone ITD beams and its peaks.

The Bayesian map of :mod:`.attention` multiplies the frames' and bands' likelihoods: the product
of a mixture's evidence collapses onto its strongest source, which is what a single-maximum
read-out wants and what several talkers do not. Here the same gammatone bands and ITD beams
(:class:`~.attention.BayesianAzimuthMap`'s own filterbank and beam bank, state kept across frames)
are read as a *mixture*: speech is sparse in time and frequency, so each short frame of each band
is dominated by one talker (W-disjoint orthogonality), and the map is the **mean** over the
band-frames of a window of each one's normalised salience ``(P(θ) / max P) ** exponent``, rather
than their product. Every talker then keeps a peak whose height follows the share of
time-frequency units it dominates.

As in :mod:`.attention`, a two-ear head cannot tell a front direction from its mirror behind: each
frame's front curve is mirrored to the back and turned into the room's frame by the head pan at
that frame, so that over a window with a turning head the true source stays put while its mirror
moves and fades. :func:`find_sources` keeps, of a front/back pair of peaks, the stronger (the
front one when they nearly tie, as a still head hears them: the camera can check the front).

Detections: the peaks of the window's map whose *relative height*
``(peak - median) / (max - median)`` reaches a threshold, at least ``min_separation_deg`` apart
(the streaming map's ``readout="map"``; its ``readout="explain"``, which the tracker uses, reads
the window's band-frames as the segment read-out below does, on world azimuths with the
front/back rule). The still-head segment read-out :func:`localise_sources` leaves each band's
quieter band-frames and its decaying ones out (:data:`BAND_GATE`, :data:`ONSET_DB`: the
reverberant tail), and by default finds the sources one at a time, *explaining away* each one's
band-frames before looking for the next (:func:`explain_away`, :data:`SEGMENT_READOUT`): a
talker's reflections, ITD aliases and phantoms are made of its own band-frames and go with it;
each direction is chosen on the bands from :data:`PICK_FMIN_HZ` up, whose beams are narrow enough
not to pull a source between two talkers. Its score is a source's count of band-frames continued in time over the first one's band-frames
(:data:`EXPLAIN_SCORE`); the ``"map"`` read-out
scores the one map's peaks by their *prominence* instead (:data:`SEGMENT_SCORE`).
The threshold is calibrated on held-out data to a false-alarm rate (:func:`calibrate_threshold`;
``benchmarks/multi.py`` does it on one-talker frames of one head and reports on the others); the
count of sources is never fixed.

References
----------
O. Yilmaz, S. Rickard, "Blind separation of speech mixtures via time-frequency masking", IEEE
Trans. Signal Processing 52(7), 2004 (W-disjoint orthogonality of speech). A. Kothig et al., "A
Bayesian system for noise-robust binaural sound localisation for humanoid robots", ROSE 2019.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..config import FMAX_HZ, FMIN_HZ, FRAME_MS, N_BANDS, SR
from ..errors import AudioInputError, InputError
from .attention import (
    ACTIVITY_THRESHOLD_DB,
    FLOOR_RISE_DB,
    MAP_AZIMUTH_DEG,
    BayesianAzimuthMap,
    _pan_per_frame,
    speech_activity,
)
from .headmodel import HeadModel, mirror_to_front, wrap_deg
from .io import validate_audio

__all__ = [
    "Peak", "SourceFrame", "MultiSourceMap", "find_sources", "calibrate_threshold", "DEFAULT_THRESHOLD",
    "TRACKING_THRESHOLD", "BAND_GATE", "SEGMENT_SCORE", "SEGMENT_READOUT", "EXPLAIN_SALIENCE", "ONSET_DB",
    "EXPLAIN_THRESHOLD", "EXPLAIN_SCORE", "EXPLAIN_SHARE_THRESHOLD", "TRACKING_EXPLAIN_THRESHOLD",
    "TRACKING_EXPLAIN_PICK_THRESHOLD", "explain_away", "localise_sources",
    "EXPLAIN_COUNT", "EXPLAIN_GAP_FLOOR", "EXPLAIN_GAP_EPS", "count_by_gap", "PICK_FMIN_HZ",
]

#: Relative-height threshold of a detection: the best F1 of a sweep on MIT KEMAR mixtures of 1-3
#: talkers (0.5 s, 10 dB; the map before :data:`BAND_GATE`). ``benchmarks/multi.py`` also
#: calibrates one to a false-alarm rate (:func:`calibrate_threshold`, 10 % of one-talker NH898
#: segments with a false peak: 0.61 on 60 segments with the band gate, 0.65 without; fewer false
#: peaks, lower recall) and reports both on held-out heads and rooms.
DEFAULT_THRESHOLD = 0.45
#: The threshold the tracker takes: ``benchmarks/multi.py --quick``'s calibration to a 10 %
#: false-alarm rate on 16 one-talker NH898 segments (0.5 s, 10 dB); a false detection costs the
#: tracker a false track, a missed frame only a coasting step, so it sits above the F1 optimum.
TRACKING_THRESHOLD = 0.79
#: The threshold the tracker takes with the ``"explain"`` streaming read-out (a source's share of
#: the window's band-frames over the first one's): chosen on the first two ±80° scenes of each head
#: of ``benchmarks/multi.py --parts track`` (KEMAR / NH898 mean OSPA and identity switches per
#: minute; the height read-out at :data:`TRACKING_THRESHOLD`: 11.0° 4.5 / 11.0° 4.5): 0.3 9.7°
#: 7.5 / 10.1° 4.5, 0.4 8.3° 4.5 / 9.1° 4.5, **0.5 8.0° 4.5 / 8.6° 3.0**, 0.6 8.0° 6.0 / 8.2° 4.5,
#: 0.7 7.4° 6.0 / 7.7° 4.5; the ±120° scenes and the other three scenes were not looked at.
TRACKING_EXPLAIN_THRESHOLD = 0.5
#: The tracker's threshold of the ``"explain"`` streaming read-out choosing directions from
#: :data:`PICK_FMIN_HZ` up (``MultiSourceMap(pick_fmin_hz=...)``): swept as
#: :data:`TRACKING_EXPLAIN_THRESHOLD` on the same scenes (``benchmarks/multi.py --parts track
#: --track-pick-threshold T``; KEMAR / NH898 mean OSPA and identity switches per minute; all bands
#: at 0.5: 8.0° 4.5 / 8.6° 3.0): 0.3 8.6° 4.5 / 10.2° 9.0, 0.4 8.2° 6.0 / 9.0° 4.5, 0.5 8.2° 7.5 /
#: 8.6° 4.5, 0.6 7.6° 6.0 / 7.9° 4.5, **0.7 7.1° 6.0 / 7.0° 4.5**, 0.8 7.1° 6.0 / 7.4° 4.5, 0.9
#: 7.1° 6.0 / 7.5° 4.5 (the fewest switches summed over the two heads, then the lowest OSPA; one
#: switch is 1.5 a minute on these 40 s a head). Held out (the other 16 scenes, 5.3 min, both heads,
#: ±80° and ±120°: mean / median OSPA, switches a minute) all bands at 0.5 8.6° / 3.3° / 5.1, from
#: 850 Hz at 0.7 8.5° / 2.8° / 6.0 (all bands at 0.7, which the tuning sweep had turned down: 8.2° /
#: 2.9° / 5.5): no better, so the tracker keeps choosing on all bands.
TRACKING_EXPLAIN_PICK_THRESHOLD = 0.7
#: Analysis frame (ms): short, so that one talker dominates a band-frame.
MULTI_FRAME_MS = 20.0
#: Default exponent of the normalised salience.
EXPONENT = 3.0
#: Segment read-out (:func:`localise_sources`): of each band, only the band-frames whose beam power
#: reaches this quantile of that band's over the segment are averaged. A band-frame in a gap of
#: the speech reads the diffuse noise and the reverberant tail, which lifts the map's floor and
#: the false peaks' relative height. Chosen on the tuning head (NH898 mixtures of 1-3 talkers,
#: threshold re-calibrated to the same 10 % false-peak rate): 0 (all band-frames) F1 0.87 / 0.68
#: for 2 / 3 talkers, 0.3 0.87 / 0.72, **0.5 0.88 / 0.73**, 0.7 0.84 / 0.67.
BAND_GATE = 0.5
#: Score of a peak in the segment read-out (:func:`localise_sources`): ``"prominence"``, its height
#: above the higher of the two saddles that separate it from a higher peak, over ``max - median``
#: (clipped to 1), rather than ``"height"``, its own height over the same span. A one-talker map's
#: false peaks are mostly shoulders of the true one, high but barely separated from it; a third
#: talker's peak is low but stands free. Chosen on NH898 alone (gated map, threshold re-calibrated
#: to 10 % false peaks): F1 2 / 3 talkers 0.88 / 0.73 by height, 0.86 / **0.84** by prominence.
SEGMENT_SCORE = "prominence"
#: Segment read-out (:func:`localise_sources`): ``"explain"``, the peaks found one at a time, each
#: one's band-frames taken out of the map before the next is looked for (:func:`explain_away`),
#: or ``"map"``, the peaks of the one map of all band-frames (:func:`find_sources` with
#: :data:`SEGMENT_SCORE`). In a room a talker's band-frames also vote for its reflections and, in
#: the bands above the pair's spatial-aliasing limit, for its ITD's aliases, and two talkers in one
#: band-frame for a phantom between them; these false peaks are made of the *same* band-frames as
#: the talker's own peak, so explaining that peak away removes them, while a second talker's
#: band-frames remain. Chosen on the tuning conditions (NH898 and an image-source room that is not
#: the benchmark's: 4.5 x 5.5 x 2.7 m, head off-centre, talkers at 1.2 m, RT60 0.3 and 0.5 s;
#: threshold calibrated on NH898 as the benchmark does): F1 for 2 / 3 talkers, tuning room RT60
#: 0.3 s, 0.73 / 0.78 ("map") -> **0.89 / 0.81** ("explain", with :data:`ONSET_DB`); RT60 0.5 s
#: 0.68 / 0.64 -> 0.74 / 0.66; NH898 0.86 / 0.83 -> 0.95 / 0.86.
SEGMENT_READOUT = "explain"
#: A band-frame is explained by a source when its normalised salience there reaches this
#: (``(P(θ) / max P) ** exponent >= 0.7``: its beam power within ~11 % of its maximum). Tuning
#: room RT60 0.3 s, 2 / 3 talkers: 0.6 0.88 / 0.80, **0.7 0.89 / 0.81**, 0.8 0.84 / 0.80.
EXPLAIN_SALIENCE = 0.7
#: Onset gate: only band-frames whose energy (both ears) is not below the previous frame's by more
#: than this (dB) vote; a band's decaying frames hear the reverberant tail, its rising ones the
#: direct sound first (precedence). Tuning room RT60 0.3 s, 2 / 3 talkers, "explain": no gate 0.83
#: / 0.85 (but 0.71 with one talker: reflections pass as talkers), -1 dB 0.84 / 0.80, **0 dB 0.89
#: / 0.81**, +1 dB 0.89 / 0.79.
ONSET_DB = 0.0
#: Score of a source after the first in the ``"explain"`` segment read-out (:func:`explain_away`):
#: ``"continued"``, the count of its band-frames *continued in time* (the same band's previous or
#: next frame is also its own) over the first source's count of band-frames, or ``"share"``, the
#: count of all its band-frames over the first's. A talker's harmonics hold a band for several
#: 20 ms frames at one ITD; a reflection's, an alias's or the diffuse noise's band-frames are
#: scattered (the ITD of a sum of reflections wanders from frame to frame), so they rarely come in
#: runs. The score's threshold also transfers from an anechoic head to a room: calibrated to 10 %
#: false-peak segments it is 0.078 on NH898 and 0.070 on one-talker segments of the tuning room
#: (RT60 0.3 and 0.5 s), where the share's is 0.26 and 0.41. Tuning conditions (NH898 / tuning room
#: RT60 0.3 s / 0.5 s, F1 for 1 / 2 / 3 talkers, thresholds calibrated on NH898): ``"share"`` 0.94
#: 0.93 0.86 / 0.83 0.93 0.78 / 0.67 0.73 0.65; **``"continued"``** 0.98 0.94 0.83 / 0.98 0.94 0.74
#: / 0.87 0.76 0.65 (a runs-of-2 variant, a time-and-band neighbourhood and the share times the
#: continued fraction squared were no better). The streaming read-out keeps ``"share"``.
EXPLAIN_SCORE = "continued"
#: Detection threshold of the ``"explain"`` read-out's score (:data:`EXPLAIN_SCORE`):
#: ``benchmarks/multi.py``'s calibration to 10 % of one-talker NH898 segments with a false peak
#: (60 segments), directions chosen from :data:`PICK_FMIN_HZ` up (0.078 choosing on all bands).
#: The ``"share"`` score's was 0.285 (:data:`EXPLAIN_SHARE_THRESHOLD`, all bands).
EXPLAIN_THRESHOLD = 0.070
#: The ``"share"`` score's threshold, calibrated as :data:`EXPLAIN_THRESHOLD`.
EXPLAIN_SHARE_THRESHOLD = 0.285
#: The ``"explain"`` segment read-out chooses each next source's direction on the band-frames of
#: the bands centred at or above this (Hz) only; the lower bands' band-frames are still explained
#: away and counted (:func:`explain_away`'s ``pick``). Below ~850 Hz the pair's ITD beams are wide
#: (a band-frame's salience reaches :data:`EXPLAIN_SALIENCE` over 60-70° of the grid) and in a room
#: their maxima crowd towards the midline: summed with the other bands they pull a source between
#: two talkers, or a lateral talker inwards, by more than 10°, which costs a false source and a
#: missed talker at once (tuning room RT60 0.3 s: of the false sources at the threshold, 4 of 6 with
#: two talkers and 3 of 8 with three were the *first* source, found between or inside the talkers).
#: Chosen on 100 fresh mixtures a cell of the tuning conditions (F1 for 2 / 3 talkers, NH898 / tuning
#: room RT60 0.3 s / 0.5 s, threshold re-calibrated on NH898): all bands 0.94 0.85 / 0.83 0.75 / 0.75
#: 0.62; from 616 Hz 0.96 0.87 / 0.85 0.76 / 0.81 0.62; 688 Hz 0.96 0.86 / 0.86 0.76 / 0.81 0.64;
#: 766 Hz 0.95 0.88 / 0.88 0.78 / 0.80 0.66; **851 Hz 0.94 0.88 / 0.88 0.79 / 0.79 0.68**; 943 Hz
#: 0.95 0.88 / 0.88 0.79 / 0.81 0.67 (one talker 0.97 / 0.92 / 0.84 from 766 to 943 Hz, 0.98 / 0.92
#: / 0.84 with all bands); from 1043 Hz on the NH898 calibration falls to 0.050 and one-talker
#: precision in the room with it (0.76). Held out (``benchmarks/multi.py --parts loc --mixtures
#: 100``, F1 for 1 / 2 / 3 talkers, all bands -> from 850 Hz): room RT60 0.3 s 0.89 0.87 0.79 ->
#: 0.89 0.89 0.83 (three talkers P / R 0.90 / 0.71 -> 0.94 / 0.75), RT60 0.6 s 0.72 0.70 0.59 ->
#: 0.73 0.73 0.63, KEMAR 1.00 1.00 0.93 -> 1.00 1.00 0.94, Surrey 0.98 0.98 0.90 -> 0.98 0.98 0.93.
PICK_FMIN_HZ = 850.0
#: How the ``"explain"`` segment read-out decides how many sources there are
#: (:func:`localise_sources`, :func:`explain_away`): ``"threshold"``, every source whose score reaches
#: the calibrated threshold (:data:`EXPLAIN_THRESHOLD`), or ``"gap"``, of the sources whose score
#: reaches a lower floor (:data:`EXPLAIN_GAP_FLOOR`) the ``k`` highest, ``k`` at the largest ratio
#: between consecutive sorted scores (:func:`count_by_gap`, regularised by :data:`EXPLAIN_GAP_EPS`).
#: With three talkers the weakest one's band-frames are mostly taken by the other two and by the
#: reflections found before it (tuning room RT60 0.3 s: of 33 missed talkers, 24 had a source within
#: 10° scoring 0.00-0.076, under the threshold 0.078; the missed one is the talker dominating the
#: fewest band-frames, recall 0.30 / 0.67 / 0.93 by dominance rank, while the separation, 30-40 /
#: 40-60 / > 60°, hardly matters: 0.65 / 0.65 / 0.59); given the true count the same sources score
#: F1 0.82 instead of 0.74 (choosing on all bands). Held out (``benchmarks/multi.py``, P / R / F1,
#: room RT60 0.3 s, directions from :data:`PICK_FMIN_HZ` up) ``"gap"`` takes three talkers from
#: 0.92 / 0.72 / 0.81 to 0.90 / 0.77 / 0.83, but two from 0.91 / 0.87 / 0.89 to 0.86 / 0.85 / 0.86
#: and one from 0.86 / 1.00 / 0.92 to 0.83 / 1.00 / 0.91 (RT60 0.6 s, 2 / 3 talkers 0.74 / 0.65 ->
#: 0.71 / 0.67; KEMAR 1.00 / 0.96 -> 0.98 / 0.94): the recall rises at a cost in precision, so the
#: default stays ``"threshold"``.
EXPLAIN_COUNT = "threshold"
#: The ``"gap"`` count's floor on the score: chosen on the tuning conditions (three-talker F1 on
#: NH898 / tuning room RT60 0.3 s / 0.5 s, 30 mixtures a cell, directions chosen on all bands,
#: :data:`EXPLAIN_GAP_EPS` calibrated as the benchmark does; the threshold count 0.87 / 0.74 / 0.56):
#: floor 0.03 0.90 / 0.74 / 0.58, **0.04 0.91 / 0.75 / 0.61**, 0.05 0.91 / 0.75 / 0.60, 0.06 0.90 /
#: 0.75 / 0.57, 0.07 0.87 / 0.74 / 0.57 (two talkers 0.92 / 0.83 / 0.73 at 0.04, the threshold count
#: 0.95 / 0.85 / 0.71).
EXPLAIN_GAP_FLOOR = 0.04
#: The ``"gap"`` count's regulariser ``eps`` of the score ratio ``(s_k + eps) / (s_k+1 + eps)``:
#: ``benchmarks/multi.py``'s calibration to 10 % of one-talker NH898 segments with a false source
#: (60 segments, every source above :data:`EXPLAIN_GAP_FLOOR` tried at 401 values of ``eps``;
#: 0.00708 choosing directions on all bands).
EXPLAIN_GAP_EPS = 0.00562
#: Front/back peaks within this angle (deg) of each other's mirror image are one pair.
MIRROR_TOL_DEG = 6.0
#: A back peak beats its front mirror only when it is this much higher (relative).
MIRROR_REL_TOL = 0.05


@dataclass(frozen=True)
class Peak:
    """One source hypothesis of a map.

    Attributes
    ----------
    azimuth_world, azimuth_ego : float
        Direction (deg, positive left) in the room and relative to the head (``world - pan``).
    score : float
        Relative height ``(peak - median) / (max - median)`` in [0, 1]; the strongest peak has 1.
    height : float
        The map's value at the peak (mean normalised salience, in [0, 1]).
    """

    azimuth_world: float
    azimuth_ego: float
    score: float
    height: float


@dataclass(frozen=True)
class SourceFrame:
    """The mixture map after one frame.

    Attributes
    ----------
    t : float
        Frame centre time (s).
    pan_deg : float
    map : ndarray, shape (360,)
        Mean normalised salience over the window, on :data:`~.attention.MAP_AZIMUTH_DEG` (world).
    peaks : tuple of Peak
        Detections (score >= threshold), strongest first.
    active : bool
        Speech activity in the window (some frame's energy above the running noise floor).
    energy_db : float
        In-band energy of this frame (dB re full scale).
    """

    t: float
    pan_deg: float
    map: np.ndarray
    peaks: tuple
    active: bool
    energy_db: float


def _refine(values: np.ndarray, i: int) -> float:
    n = values.size
    a, b, c = values[(i - 1) % n], values[i], values[(i + 1) % n]
    den = a - 2.0 * b + c
    if not np.isfinite(den) or den >= 0:
        return 0.0
    return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))


def find_sources(
    world_map,
    pan_deg: float = 0.0,
    *,
    threshold: float = DEFAULT_THRESHOLD,
    min_separation_deg: float = 15.0,
    max_sources: int = 6,
    front_only: bool = False,
    score: str = "height",
) -> list[Peak]:
    """Source hypotheses of a world-frame azimuth map: its peaks above a relative-height threshold.

    Parameters
    ----------
    world_map : array_like, shape (360,)
        Non-negative map over world azimuths -180..179 (1° bins): a :class:`MultiSourceMap`'s, or
        the Bayesian map's posterior.
    pan_deg : float
        Head pan (deg) of the map's last frame, for the ego azimuths and the front/back rule.
    threshold : float
        Minimum relative height ``(peak - median) / (max - median)``, in [0, 1].
    min_separation_deg : float
        Of two peaks closer than this (deg), only the higher is kept.
    max_sources : int
        At most this many peaks, strongest first.
    front_only : bool
        Fold every peak onto the front hemifield (a still head, scored against front truths).
    score : {"height", "prominence"}
        What the threshold is applied to: ``(peak - median) / (max - median)``, or the peak's
        prominence (height above the higher saddle towards a higher peak, on the circle) over the
        same span, clipped to 1 (:data:`SEGMENT_SCORE`).

    Returns
    -------
    list of Peak, strongest first (by height); ``Peak.score`` is the chosen score.
    """
    m = np.asarray(world_map, dtype=np.float64)
    if m.shape != (MAP_AZIMUTH_DEG.size,):
        raise InputError(f"world_map must have shape ({MAP_AZIMUTH_DEG.size},), got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise InputError("world_map contains NaN or inf")
    if not (np.isfinite(threshold) and 0.0 <= threshold <= 1.0):
        raise InputError(f"threshold must be in [0, 1], got {threshold!r}")
    if not (np.isfinite(min_separation_deg) and min_separation_deg >= 0):
        raise InputError(f"min_separation_deg must be >= 0, got {min_separation_deg!r}")
    if score not in ("height", "prominence"):
        raise InputError(f"score must be 'height' or 'prominence', got {score!r}")
    pan = float(pan_deg)
    floor, top = float(np.median(m)), float(np.max(m))
    if top - floor <= 1e-12 * max(top, 1e-300):
        return []
    left, right = np.roll(m, 1), np.roll(m, -1)
    idx = np.flatnonzero((m >= left) & (m > right))
    idx = idx[np.argsort(-m[idx], kind="stable")]
    span = top - floor
    if score == "prominence":
        rel = dict(zip(idx.tolist(), np.minimum(1.0, _circular_prominence(m, idx) / span).tolist(), strict=True))
    else:
        rel = {int(i): (float(m[i]) - floor) / span for i in idx}
    kept: list[tuple[float, float, float, float]] = []  # (world, ego, height, score)
    for i in idx:
        h = float(m[i])
        sc = rel[int(i)]
        if sc < threshold:
            if score == "height":
                break  # heights are sorted: no later peak reaches it
            continue
        world = float(wrap_deg(MAP_AZIMUTH_DEG[i] + _refine(m, int(i))))
        ego = float(wrap_deg(world - pan))
        if front_only and abs(ego) > 90.0:
            ego = float(mirror_to_front(ego))
            world = float(wrap_deg(ego + pan))
        if any(abs(float(wrap_deg(world - w))) < min_separation_deg for w, _, _, _ in kept):
            continue
        # the mirror image of a peak already kept (front/back pair): keep one of the two
        mirror = float(wrap_deg(float(mirror_to_front(ego)) + pan)) if abs(ego) > 90.0 else \
            float(wrap_deg((180.0 - ego if ego >= 0 else -180.0 - ego) + pan))
        pair = [k for k, (w, _, _, _) in enumerate(kept) if abs(float(wrap_deg(w - mirror))) <= MIRROR_TOL_DEG]
        if pair:
            k = pair[0]
            w_k, e_k, h_k, _ = kept[k]
            # a front peak nearly tied with a stronger back one takes its place
            if abs(ego) <= 90.0 < abs(e_k) and h >= h_k * (1.0 - MIRROR_REL_TOL):
                kept[k] = (world, ego, h, sc)
            continue
        kept.append((world, ego, h, sc))
        if len(kept) >= max_sources:
            break
    return [Peak(w, e, sc, h) for w, e, h, sc in kept]


def _circular_prominence(m: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Topographic prominence of the peaks ``idx`` of a circular map ``m``."""
    from scipy.signal import peak_prominences

    if idx.size == 0:
        return np.zeros(0)
    n = m.size
    r = int(np.argmin(m))
    x = np.append(np.roll(m, -r), m[r])  # cut the circle at its minimum: no saddle is lost
    return peak_prominences(x, (idx - r) % n)[0]


def calibrate_threshold(false_scores, *, false_alarm_rate: float = 0.1) -> float:
    """The detection threshold that gives a target false-alarm rate on held-out frames.

    Parameters
    ----------
    false_scores : array_like, shape (frames,)
        Per calibration frame (noise-only or one-talker, true directions known), the score of its
        strongest *false* peak (a peak further than the tolerance from every true source; 0 when
        there is none).
    false_alarm_rate : float
        Target fraction of frames with at least one false detection, in (0, 1).

    Returns
    -------
    float
        The smallest threshold whose false-alarm rate on those frames is at most the target.
    """
    s = np.asarray(false_scores, dtype=np.float64).ravel()
    if s.size == 0:
        raise InputError("no calibration frames given")
    if not np.all(np.isfinite(s)):
        raise InputError("false_scores must be finite")
    if not (0.0 < false_alarm_rate < 1.0):
        raise InputError(f"false_alarm_rate must be in (0, 1), got {false_alarm_rate!r}")
    return float(min(1.0, np.quantile(s, 1.0 - false_alarm_rate, method="higher") + 1e-6))


def _check_pick_fmin(pick_fmin_hz) -> None:
    if pick_fmin_hz is not None and (isinstance(pick_fmin_hz, bool) or not isinstance(pick_fmin_hz, (int, float))
                                     or not math.isfinite(pick_fmin_hz) or pick_fmin_hz < 0):
        raise InputError(f"pick_fmin_hz must be a non-negative frequency (Hz) or None, got {pick_fmin_hz!r}")


class MultiSourceMap:
    """Streaming mixture map over the gammatone ITD beams, and its peaks per frame.

    Parameters
    ----------
    sr : int
        Sample rate (Hz).
    head_model : HeadModel, optional
        Default the iCub free-field pair.
    n_bands, fmin, fmax
        Gammatone filterbank.
    frame_ms : float
        Analysis frame (ms), 20 by default.
    window_s : float
        The map is the mean over the frames of the last ``window_s`` seconds.
    exponent : float
        Exponent of the normalised per-band salience (higher: sharper, fewer band-frames share).
    threshold, min_separation_deg, max_sources
        Peak detection (:func:`find_sources`).
    activity_threshold_db : float
        A frame is active when its energy exceeds the running noise floor by this much (dB).
    readout : {"map", "explain"}
        Detections from the window's map peaks by relative height (:func:`find_sources`), or the
        sources of the window's band-frames explained away one at a time, on world azimuths, with
        the band and onset gates of :func:`localise_sources` (``band_gate``, ``onset_db``,
        ``explained``; the score is a source's share of band-frames over the first one's).
    band_gate, onset_db, explained
        The ``"explain"`` read-out's gates and salience (:data:`BAND_GATE` over the window's
        frames of each band, :data:`ONSET_DB`, :data:`EXPLAIN_SALIENCE`); unused by ``"map"``.
    pick_fmin_hz : float or None
        The ``"explain"`` read-out chooses each source's direction on the bands centred at or above
        this (Hz) only, as :func:`localise_sources` does (:data:`PICK_FMIN_HZ`); ``None`` (default):
        on all bands (tracking held out no better from 850 Hz: :data:`TRACKING_EXPLAIN_PICK_THRESHOLD`).
        Every band's band-frames are explained away and counted all the same.

    Examples
    --------
    >>> ms = MultiSourceMap(48000)
    >>> for frame, pan in zip(frames, pans):            # frame: (2, ms.frame_length)
    ...     sf = ms.update(frame, pan)
    ...     [p.azimuth_world for p in sf.peaks]
    """

    def __init__(
        self,
        sr: int = SR,
        *,
        head_model: HeadModel | None = None,
        n_bands: int = N_BANDS,
        fmin: float = FMIN_HZ,
        fmax: float = FMAX_HZ,
        frame_ms: float = MULTI_FRAME_MS,
        window_s: float = 0.5,
        exponent: float = EXPONENT,
        threshold: float = DEFAULT_THRESHOLD,
        min_separation_deg: float = 15.0,
        max_sources: int = 6,
        activity_threshold_db: float = ACTIVITY_THRESHOLD_DB,
        readout: str = "map",
        band_gate: float = BAND_GATE,
        onset_db: float | None = ONSET_DB,
        explained: float = EXPLAIN_SALIENCE,
        pick_fmin_hz: float | None = None,
    ):
        if readout not in ("map", "explain"):
            raise InputError(f"readout must be 'map' or 'explain', got {readout!r}")
        if not (isinstance(band_gate, (int, float)) and math.isfinite(band_gate) and 0.0 <= band_gate < 1.0):
            raise InputError(f"band_gate must be in [0, 1), got {band_gate!r}")
        if onset_db is not None and not (isinstance(onset_db, (int, float)) and math.isfinite(onset_db)):
            raise InputError(f"onset_db must be a finite number (dB) or None, got {onset_db!r}")
        if not (isinstance(explained, (int, float)) and math.isfinite(explained) and 0.0 < explained <= 1.0):
            raise InputError(f"explained must be in (0, 1], got {explained!r}")
        self.readout = readout
        self.band_gate = float(band_gate)
        self.onset_db = None if onset_db is None else float(onset_db)
        self.explained = float(explained)
        _check_pick_fmin(pick_fmin_hz)
        self.pick_fmin_hz = None if pick_fmin_hz is None else float(pick_fmin_hz)
        # The Bayesian map's own front end (gammatone + beams, their state kept across frames).
        self._att = BayesianAzimuthMap(sr, head_model=head_model, n_bands=n_bands, fmin=fmin, fmax=fmax,
                                       frame_ms=frame_ms)
        # per band: does it choose directions (the "explain" read-out; None: every band does)
        self._pick_band = None if self.pick_fmin_hz is None else self._att.filterbank.centre_hz >= self.pick_fmin_hz
        self.sr = self._att.sr
        self.head_model = self._att.head_model
        self.frame_length = self._att.frame_length
        self.frame_s = self.frame_length / self.sr
        if not (math.isfinite(window_s) and window_s >= self.frame_s):
            raise InputError(f"window_s must be at least one frame ({self.frame_s:.3f} s), got {window_s!r}")
        if not (math.isfinite(exponent) and exponent > 0):
            raise InputError(f"exponent must be a positive number, got {exponent!r}")
        if isinstance(max_sources, bool) or not isinstance(max_sources, (int, np.integer)) or max_sources < 1:
            raise InputError(f"max_sources must be a positive integer, got {max_sources!r}")
        self.window_frames = max(1, int(round(window_s / self.frame_s)))
        self.exponent = float(exponent)
        self.threshold = float(threshold)
        self.min_separation_deg = float(min_separation_deg)
        self.max_sources = int(max_sources)
        self.activity_threshold_db = float(activity_threshold_db)
        self.front_grid_deg = self._att.front_grid_deg
        self.reset()

    def reset(self) -> None:
        """Start a new stream."""
        self._att.reset()
        self._ring: deque = deque(maxlen=self.window_frames)
        self._act: deque = deque(maxlen=self.window_frames)
        self._sum = np.zeros(MAP_AZIMUTH_DEG.size)
        self._floor_db: float | None = None
        self._n = 0
        self._pan_key = None
        self._units: deque = deque(maxlen=self.window_frames)  # "explain": per frame (sal, top, voted)
        self._prev_e = None

    def frame_curve(self, power: np.ndarray) -> np.ndarray:
        """Mean over bands of the normalised salience ``(P / max P) ** exponent`` on the front grid.

        Parameters
        ----------
        power : ndarray, shape (bands, lags)
            One frame's beam power (the attention's ``_frame_power``).

        Returns
        -------
        ndarray, shape (G,)
        """
        p = self._att.beams.on_grid(power)
        mx = p.max(axis=-1, keepdims=True)
        p = p / np.where(mx > 0, mx, 1.0)
        return (p**self.exponent).mean(axis=0)

    def _to_world(self, curve: np.ndarray, pan: float) -> np.ndarray:
        if self._pan_key != pan:
            self._pan_key = pan
            self._ego_front = mirror_to_front(wrap_deg(MAP_AZIMUTH_DEG - pan))
        return np.interp(self._ego_front, self.front_grid_deg, curve)

    def update(self, frame, pan_deg: float = 0.0, *, t: float | None = None, detect: bool = True) -> SourceFrame:
        """Add one frame (2, frame_length) heard with the head at ``pan_deg`` (deg).

        ``detect=False`` skips the ``"explain"`` read-out's detections for this frame (its
        ``peaks`` are empty; the stream is the same): a caller that reads them every few frames
        only (the tracker) saves their cost.
        """
        frame = validate_audio(frame, self.sr, channels=2, name="frame")
        if frame.shape[1] != self.frame_length:
            raise AudioInputError(f"frame has {frame.shape[1]} samples, expected exactly {self.frame_length}")
        pan = float(pan_deg)
        if not math.isfinite(pan):
            raise InputError(f"pan_deg must be finite, got {pan_deg!r}")
        power, e_bands = self._att._frame_power_bands(np.ascontiguousarray(frame))
        if t is None:
            t = (self._n + 0.5) * self.frame_s
        if self.readout == "explain":
            return self._step_explain(power, e_bands, pan, float(t), detect=bool(detect))
        return self._step(power, 0.5 * float(e_bands.sum()), pan, float(t))

    def _world_units(self, power: np.ndarray, pan: float) -> tuple[np.ndarray, np.ndarray]:
        """Each band's normalised salience on world azimuths (bands, 360) and its beam power (bands,)."""
        p = self._att.beams.on_grid(power)
        top = p.max(axis=-1)
        sal = (p / np.where(top > 0, top, 1.0)[:, None]) ** self.exponent
        if self._pan_key != pan:
            self._to_world(np.zeros(self.front_grid_deg.size), pan)  # refreshes the ego front angles
        g = self.front_grid_deg
        pos = (self._ego_front - g[0]) / (g[1] - g[0])
        i0 = np.clip(np.floor(pos).astype(np.int64), 0, g.size - 2)
        frac = pos - i0
        return sal[:, i0] * (1.0 - frac) + sal[:, i0 + 1] * frac, top

    def _step_explain(self, power, e_bands: np.ndarray, pan: float, t: float, *, detect: bool = True) -> SourceFrame:
        sal, top = self._world_units(power, pan)
        voted = np.ones(top.size, bool)
        if self.onset_db is not None and self._prev_e is not None:
            voted = 10.0 * np.log10((e_bands + 1e-30) / (self._prev_e + 1e-30)) >= self.onset_db
        self._prev_e = e_bands.copy()
        self._units.append((sal, top, voted))
        sals = np.stack([u[0] for u in self._units])  # (frames, bands, 360)
        tops = np.stack([u[1] for u in self._units])
        keep = np.stack([u[2] for u in self._units])
        if self.band_gate > 0:
            keep = keep & (tops >= np.quantile(tops, self.band_gate, axis=0, keepdims=True))
        units = sals[keep]
        m = units.mean(axis=0) if units.shape[0] else np.zeros(MAP_AZIMUTH_DEG.size)
        pick = None if self._pick_band is None else self._pick_band[np.nonzero(keep)[1]]  # each unit's band
        energy = 0.5 * float(e_bands.sum())
        e_db = float(10.0 * np.log10(energy + 1e-30))
        active, self._floor_db = speech_activity(e_db, self._floor_db, threshold_db=self.activity_threshold_db,
                                                 rise_db=FLOOR_RISE_DB * self.frame_s / (FRAME_MS / 1000.0))
        self._act.append(active)
        self._n += 1
        peaks = _explain_world(units, pan, explained=self.explained, threshold=self.threshold,
                               min_separation_deg=self.min_separation_deg,
                               max_sources=self.max_sources, pick=pick) if units.shape[0] and detect else []
        return SourceFrame(t=t, pan_deg=pan, map=m, peaks=tuple(peaks), active=any(self._act), energy_db=e_db)

    def _step(self, power, energy: float, pan: float, t: float) -> SourceFrame:
        w = self._to_world(self.frame_curve(power), pan)
        if len(self._ring) == self._ring.maxlen:
            self._sum -= self._ring[0]
        self._ring.append(w)
        self._sum += w
        e_db = float(10.0 * np.log10(energy + 1e-30))
        # the map's floor rise is per 85 ms frame: the same rate per second at this frame length
        active, self._floor_db = speech_activity(e_db, self._floor_db, threshold_db=self.activity_threshold_db,
                                                 rise_db=FLOOR_RISE_DB * self.frame_s / (FRAME_MS / 1000.0))
        self._act.append(active)
        self._n += 1
        m = self._sum / len(self._ring)
        peaks = find_sources(m, pan, threshold=self.threshold, min_separation_deg=self.min_separation_deg,
                             max_sources=self.max_sources)
        return SourceFrame(t=t, pan_deg=pan, map=m, peaks=tuple(peaks), active=any(self._act), energy_db=e_db)

    def run(self, y, pan_deg=0.0, *, every: int = 1) -> list[SourceFrame]:
        """A whole signal from a fresh stream (the same numbers as :meth:`update` frame by frame).

        Parameters
        ----------
        y : array_like, shape (2, samples)
        pan_deg : float or array_like, shape (frames,)
        every : int
            Return every ``every``-th frame only (all frames are processed).
        """
        y = validate_audio(y, self.sr, channels=2, name="audio")
        n = self.frame_length
        n_frames = y.shape[1] // n
        if n_frames < 1:
            raise AudioInputError(f"audio has {y.shape[1]} samples, shorter than one frame of {n}")
        pans = _pan_per_frame(pan_deg, n_frames)
        self.reset()
        y = np.ascontiguousarray(y[:, : n_frames * n])
        out = []
        for j in range(n_frames):
            sf = self.update(y[:, j * n : (j + 1) * n], float(pans[j]), t=(j + 0.5) * n / self.sr)
            if (j + 1) % every == 0 or j + 1 == n_frames:
                out.append(sf)
        return out


def count_by_gap(scores, *, eps: float = EXPLAIN_GAP_EPS) -> int:
    """How many sources a list of scores holds: the count at the largest ratio between consecutive
    sorted scores.

    Parameters
    ----------
    scores : array_like, shape (n,)
        The candidates' scores (non-negative; any order).
    eps : float
        Positive regulariser of the ratio ``(s_k + eps) / (s_(k+1) + eps)``, ``s_(n+1) = 0``: the larger,
        the more a weak last source needs to stand above nothing (:data:`EXPLAIN_GAP_EPS`).

    Returns
    -------
    int
        ``k`` in 0..n: the ``k`` highest scores are sources (0 only when ``scores`` is empty).
    """
    s = np.asarray(scores, dtype=np.float64).ravel()
    if not np.all(np.isfinite(s)) or (s.size and s.min() < 0):
        raise InputError("scores must be finite and non-negative")
    if not (isinstance(eps, (int, float)) and math.isfinite(eps) and eps > 0):
        raise InputError(f"eps must be a positive number, got {eps!r}")
    if s.size == 0:
        return 0
    s = np.append(np.sort(s)[::-1], 0.0) + eps
    return int(np.argmax(s[:-1] / s[1:])) + 1


def explain_away(salience, grid_deg, *, explained: float = EXPLAIN_SALIENCE, threshold: float = 0.0,
                 min_separation_deg: float = 15.0, max_sources: int = 6, units=None,
                 score: str = "share", count: str = "threshold", gap_eps: float = EXPLAIN_GAP_EPS,
                 pick=None) -> list[Peak]:
    """Sources of a set of band-frames found one at a time, each one's band-frames removed.

    The map of the band-frames still unexplained (the sum of their normalised saliences) is read
    for its maximum, at least ``min_separation_deg`` from the sources already found; the
    band-frames whose salience there reaches ``explained`` are that source's, and leave the map
    before the next maximum is looked for. A source's score is its count of band-frames over the
    first source's (``score="share"``), or only of those continued in time (``"continued"``,
    :data:`EXPLAIN_SCORE`): the first has 1; a reflection, an ITD alias or a phantom of a talker is
    left with few band-frames once the talker's are gone, and they rarely hold a band for two frames;
    another talker keeps its own.

    Parameters
    ----------
    salience : array_like, shape (units, G)
        Normalised salience ``(P / max P) ** exponent`` (each row's maximum 1) of each band-frame
        on the front grid ``grid_deg``.
    grid_deg : array_like, shape (G,)
        Ego azimuths (deg) of the grid, increasing.
    explained : float
        In (0, 1]: a band-frame is a source's when its salience there reaches this.
    threshold : float
        In [0, 1]: the sources whose score reaches it are returned.
    min_separation_deg, max_sources
        As in :func:`find_sources`.
    units : array_like of int, shape (units, 2), optional
        Each band-frame's (frame, band) index; needed by ``score="continued"``.
    score : {"share", "continued"}
        A source's band-frames counted: all of them, or those whose band's previous or next frame
        is also the source's.
    count : {"threshold", "gap"}
        Every source whose score reaches ``threshold``, or of those only the ``k`` highest, ``k`` at
        the largest ratio between consecutive scores (:func:`count_by_gap` with ``gap_eps``;
        :data:`EXPLAIN_COUNT`).
    gap_eps : float
        The ``"gap"`` count's regulariser (:data:`EXPLAIN_GAP_EPS`).
    pick : array_like of bool, shape (units,), optional
        The band-frames whose saliences choose each next direction (default all; none true: all);
        every band-frame is explained and counted all the same (:data:`PICK_FMIN_HZ`).

    Returns
    -------
    list of Peak
        In the order found (the first has score 1); ``azimuth_world = azimuth_ego`` (a
        still head, front hemifield); ``height`` is the unexplained map's value at the source
        over the band-frames' count.
    """
    sal = np.asarray(salience, dtype=np.float64)
    grid = np.asarray(grid_deg, dtype=np.float64)
    if sal.ndim != 2 or grid.ndim != 1 or sal.shape[1] != grid.size:
        raise InputError(f"salience must have shape (units, {grid.size}), got {sal.shape}")
    if not np.all(np.isfinite(sal)):
        raise InputError("salience contains NaN or inf")
    if not (np.isfinite(explained) and 0.0 < explained <= 1.0):
        raise InputError(f"explained must be in (0, 1], got {explained!r}")
    if not (np.isfinite(threshold) and 0.0 <= threshold <= 1.0):
        raise InputError(f"threshold must be in [0, 1], got {threshold!r}")
    if not (np.isfinite(min_separation_deg) and min_separation_deg >= 0):
        raise InputError(f"min_separation_deg must be >= 0, got {min_separation_deg!r}")
    if isinstance(max_sources, bool) or not isinstance(max_sources, (int, np.integer)) or max_sources < 1:
        raise InputError(f"max_sources must be a positive integer, got {max_sources!r}")
    if score not in ("share", "continued"):
        raise InputError(f"score must be 'share' or 'continued', got {score!r}")
    if count not in ("threshold", "gap"):
        raise InputError(f"count must be 'threshold' or 'gap', got {count!r}")
    if score == "continued":
        if units is None:
            raise InputError("score='continued' needs units, each band-frame's (frame, band) index")
        idx = np.asarray(units)
        if idx.shape != (sal.shape[0], 2) or not np.issubdtype(idx.dtype, np.integer) or (idx.size and idx.min() < 0):
            raise InputError(f"units must be non-negative integers of shape ({sal.shape[0]}, 2), got {idx.shape}")
        nb_prev, nb_next = _time_neighbours(idx)
    if pick is not None:
        pick = np.asarray(pick)
        if pick.shape != (sal.shape[0],) or pick.dtype != bool:
            raise InputError(f"pick must be a boolean array of shape ({sal.shape[0]},), got {pick.shape} {pick.dtype}")
    def place(m: np.ndarray, i: int, sc: float, h: float) -> Peak:
        az = float(grid[i])
        if 0 < i < grid.size - 1:  # sub-grid position: a parabola through the neighbours
            az += _refine(m, i) * float(grid[i + 1] - grid[i])
        return Peak(az, az, sc, h)

    counted = (lambda took: _continued(took, nb_prev, nb_next)) if score == "continued" else None
    out = _explain_loop(sal, pick, explained=explained, threshold=threshold, max_sources=max_sources,
                        place=place, block=lambda m, i: np.abs(grid - grid[i]) < min_separation_deg,
                        counted=counted)
    if count == "gap" and out:
        k = count_by_gap([p.score for p in out], eps=gap_eps)
        cut = sorted((p.score for p in out), reverse=True)[k - 1]
        out = [p for p in out if p.score >= cut][:k]
    return out


def _time_neighbours(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each band-frame's neighbours in time among ``idx`` ((frame, band) rows): the row of the same
    band's previous and next frame, -1 where that band-frame is not among them."""
    idx = np.asarray(idx, dtype=np.int64).reshape(-1, 2)
    if idx.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    t, b = idx[:, 0], idx[:, 1]
    pos = np.full((int(t.max()) + 3, int(b.max()) + 1), -1, dtype=np.int64)  # a free row each side
    pos[t + 1, b] = np.arange(idx.shape[0])
    return pos[t, b], pos[t + 2, b]


def _continued(took: np.ndarray, nb_prev: np.ndarray, nb_next: np.ndarray) -> int:
    """How many of the band-frames ``took`` have a neighbour in time also in ``took``."""
    own = np.zeros(took.size + 1, bool)  # the last slot stands for "no neighbour" (index -1)
    own[:-1] = took
    return int((took & (own[nb_prev] | own[nb_next])).sum())


def _explain_loop(sal: np.ndarray, pick: np.ndarray | None, *, explained: float, threshold: float,
                  max_sources: int, place, block, choose=None, counted=None) -> list[Peak]:
    """The explain-away loop of :func:`explain_away` and of the streaming read-out (:func:`_explain_world`).

    ``sal``: (units, G) normalised saliences; ``pick``: (units,) bool or None, the band-frames whose
    map chooses each next direction (when none of them is left unexplained, or none is true, the
    rest's map does). ``choose(m, i, blocked) -> i``: a second look at the map's maximum ``i``
    (default: keep it); ``place(m, i, score, height) -> Peak``; ``block(m, i) -> (G,) bool``: the
    grid points no later source may take; ``counted(took) -> int``: a source's band-frames counted
    for its score after the first (default all of them, the ``"share"`` score).
    """
    alive = np.ones(sal.shape[0], bool)
    if pick is not None and not pick.any():
        pick = None
    blocked = np.zeros(sal.shape[1], bool)
    first = None
    out: list[Peak] = []
    while len(out) < max_sources and alive.any():
        sel = alive if pick is None else alive & pick
        m = sal[sel].sum(axis=0) if sel.any() else sal[alive].sum(axis=0)
        i = int(np.argmax(np.where(blocked, -1.0, m)))
        if blocked[i] or m[i] <= 0.0:
            break
        if choose is not None:
            i = choose(m, i, blocked)
        took = alive & (sal[:, i] >= explained)
        n = int(took.sum())
        if n == 0:
            break
        if first is None:
            first, sc = n, 1.0
        else:
            sc = (n if counted is None else counted(took)) / first
        if sc >= threshold:
            out.append(place(m, i, float(sc), float(m[i] / sal.shape[0])))
        alive &= ~took
        blocked |= block(m, i)
    return out


def _explain_world(sal: np.ndarray, pan: float, *, explained: float, threshold: float, min_separation_deg: float,
                   max_sources: int, pick: np.ndarray | None = None) -> list[Peak]:
    """:func:`explain_away` on world azimuths (:data:`~.attention.MAP_AZIMUTH_DEG`, circular) with the
    front/back rule of :func:`find_sources`: of a maximum behind the head nearly tied with its front
    mirror image (a still head hears both alike), the front one is taken; both images of a source
    are then blocked. ``sal``: (units, 360) world-frame normalised saliences (each band-frame's
    front curve and its mirror image); ``pick``: as :func:`explain_away`'s."""
    n_bins = MAP_AZIMUTH_DEG.size

    def ego_of(i: int) -> float:
        return float(wrap_deg(MAP_AZIMUTH_DEG[i] - pan))

    def choose(m: np.ndarray, i: int, blocked: np.ndarray) -> int:
        ego = ego_of(i)
        if abs(ego) > 90.0:
            c = int(round(float(wrap_deg(float(mirror_to_front(ego)) + pan)))) + 180
            near = np.arange(c - 2, c + 3) % n_bins
            j = int(near[np.argmax(np.where(blocked[near], -1.0, m[near]))])
            if not blocked[j] and m[j] >= m[i] * (1.0 - MIRROR_REL_TOL):
                return j
        return i

    def place(m: np.ndarray, i: int, sc: float, h: float) -> Peak:
        world = float(wrap_deg(MAP_AZIMUTH_DEG[i] + _refine(m, i)))
        return Peak(world, float(wrap_deg(world - pan)), sc, h)

    def block(m: np.ndarray, i: int) -> np.ndarray:
        ego = ego_of(i)
        mirror = float(wrap_deg((180.0 - ego if ego >= 0 else -180.0 - ego) + pan))
        out = np.zeros(n_bins, bool)
        for a in (float(MAP_AZIMUTH_DEG[i]), mirror):
            out |= np.abs(wrap_deg(MAP_AZIMUTH_DEG - a)) < max(min_separation_deg, 0.5)
        return out

    return _explain_loop(sal, pick, explained=explained, threshold=threshold, max_sources=max_sources,
                         place=place, block=block, choose=choose)


def localise_sources(y, sr: int, *, head_model: HeadModel | None = None, threshold: float | None = None,
                     n_bands: int = N_BANDS, exponent: float = EXPONENT, min_separation_deg: float = 15.0,
                     max_sources: int = 6, front_only: bool = True,
                     band_gate: float = BAND_GATE, score: str = SEGMENT_SCORE, readout: str = SEGMENT_READOUT,
                     onset_db: float | None = ONSET_DB, explained: float = EXPLAIN_SALIENCE,
                     explain_score: str = EXPLAIN_SCORE, count: str = EXPLAIN_COUNT,
                     gap_eps: float = EXPLAIN_GAP_EPS,
                     pick_fmin_hz: float | None = PICK_FMIN_HZ) -> tuple[list[Peak], np.ndarray]:
    """Source hypotheses of a still-head segment (e.g. 0.5 s): the mixture map over all its frames.

    Parameters
    ----------
    y : array_like, shape (2, samples)
    sr : int
    threshold : float, optional
        Detection threshold in [0, 1] on the read-out's score; default :data:`EXPLAIN_THRESHOLD`
        (``"explain"``; :data:`EXPLAIN_SHARE_THRESHOLD` with ``explain_score="share"``,
        :data:`EXPLAIN_GAP_FLOOR` with ``count="gap"``) or :data:`DEFAULT_THRESHOLD` (``"map"``).
    front_only : bool
        Fold onto the front hemifield (a still head cannot tell front from back). The
        ``"explain"`` read-out works on the front grid: its sources are always front ones.
    band_gate : float
        In [0, 1): of each band, only the band-frames whose beam power reaches this quantile of the
        band's over the segment enter the map (:data:`BAND_GATE`; 0: every band-frame, the
        streaming :class:`MultiSourceMap`'s mean).
    score : {"prominence", "height"}
        The ``"map"`` read-out's peak score (:func:`find_sources`, :data:`SEGMENT_SCORE`).
    readout : {"explain", "map"}
        Sources one at a time with their band-frames explained away (:func:`explain_away`), or
        the peaks of the one map (:data:`SEGMENT_READOUT`).
    onset_db : float or None
        Only band-frames whose energy is not below the band's previous frame's by more than this
        (dB) vote (:data:`ONSET_DB`; the first frame always does); ``None``: no onset gate.
    explained : float
        The ``"explain"`` read-out's :func:`explain_away` salience (:data:`EXPLAIN_SALIENCE`).
    explain_score : {"continued", "share"}
        The ``"explain"`` read-out's score of a source (:data:`EXPLAIN_SCORE`).
    count, gap_eps
        The ``"explain"`` read-out's count of sources (:func:`explain_away`, :data:`EXPLAIN_COUNT`,
        :data:`EXPLAIN_GAP_EPS`).
    pick_fmin_hz : float or None
        The ``"explain"`` read-out chooses directions on the bands centred at or above this (Hz;
        :data:`PICK_FMIN_HZ`); ``None``: on all bands.

    Returns
    -------
    peaks : list of Peak
        Strongest first (ego = world: pan 0).
    map : ndarray, shape (360,)
        The mean normalised salience of the band-frames that voted, on world azimuths.
    """
    y = validate_audio(y, sr, channels=2, name="audio")
    if not (isinstance(band_gate, (int, float)) and math.isfinite(band_gate) and 0.0 <= band_gate < 1.0):
        raise InputError(f"band_gate must be in [0, 1), got {band_gate!r}")
    if readout not in ("explain", "map"):
        raise InputError(f"readout must be 'explain' or 'map', got {readout!r}")
    if onset_db is not None and not (isinstance(onset_db, (int, float)) and math.isfinite(onset_db)):
        raise InputError(f"onset_db must be a finite number (dB) or None, got {onset_db!r}")
    if explain_score not in ("continued", "share"):
        raise InputError(f"explain_score must be 'continued' or 'share', got {explain_score!r}")
    if count not in ("threshold", "gap"):
        raise InputError(f"count must be 'threshold' or 'gap', got {count!r}")
    _check_pick_fmin(pick_fmin_hz)
    if threshold is None:
        if readout != "explain":
            threshold = DEFAULT_THRESHOLD
        elif count == "gap":
            threshold = EXPLAIN_GAP_FLOOR
        else:
            threshold = EXPLAIN_THRESHOLD if explain_score == "continued" else EXPLAIN_SHARE_THRESHOLD
    ms = MultiSourceMap(sr, head_model=head_model, n_bands=n_bands, exponent=exponent,
                        window_s=max(y.shape[1] / sr, MULTI_FRAME_MS / 1000.0), threshold=threshold,
                        min_separation_deg=min_separation_deg, max_sources=max_sources)
    n = ms.frame_length
    n_frames = y.shape[1] // n
    if n_frames < 1:
        raise AudioInputError(f"audio has {y.shape[1]} samples, shorter than one frame of {n}")
    ms.reset()
    y = np.ascontiguousarray(y[:, : n_frames * n])
    # per band-frame normalised salience on the front grid: (frames, bands, G), and band energies
    frames = [ms._att._frame_power_bands(y[:, j * n : (j + 1) * n]) for j in range(n_frames)]
    p = np.stack([ms._att.beams.on_grid(pw) for pw, _ in frames])
    top = p.max(axis=-1)  # (frames, bands): the band-frame's beam power
    sal = (p / np.where(top > 0, top, 1.0)[..., None]) ** ms.exponent
    keep = top >= np.quantile(top, band_gate, axis=0, keepdims=True) if band_gate > 0 else np.ones_like(top, bool)
    if onset_db is not None and n_frames > 1:
        e = np.stack([eb for _, eb in frames])  # (frames, bands)
        # decaying band-frames (the reverberant tail) do not vote; where both are 0 nothing decays
        rise = 10.0 * np.log10((e[1:] + 1e-30) / (e[:-1] + 1e-30))
        keep[1:] &= rise >= onset_db
    curve = (sal * keep[..., None]).sum(axis=(0, 1)) / max(int(keep.sum()), 1)
    world = ms._to_world(curve, 0.0)
    if readout == "explain":
        units = np.argwhere(keep)
        pick = None if pick_fmin_hz is None else ms._att.filterbank.centre_hz[units[:, 1]] >= pick_fmin_hz
        peaks = explain_away(sal[keep], ms.front_grid_deg, explained=explained, threshold=threshold,
                             min_separation_deg=min_separation_deg, max_sources=max_sources,
                             units=units, score=explain_score, count=count, gap_eps=gap_eps, pick=pick)
    else:
        peaks = find_sources(world, 0.0, threshold=threshold, min_separation_deg=min_separation_deg,
                             max_sources=max_sources, front_only=front_only, score=score)
    return peaks, world
