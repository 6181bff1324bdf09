"""Every knob of a collection run (:class:`CollectConfig`), and the collection clock."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from ..errors import InputError

__all__ = ["CollectConfig", "SCENE_T_STRIDE", "LOG_NAME"]

#: Recording times on the collection clock: scene ``k`` starts at ``k * SCENE_T_STRIDE`` seconds,
#: so that ``t`` orders samples and names their scene (``--resume`` continues after the last one).
SCENE_T_STRIDE = 1000.0
#: Progress file kept beside the dataset's shards (counts and the next scene).
LOG_NAME = "collect.json"


@dataclass(frozen=True)
class CollectConfig:
    """Every knob of a collection run (stored in the dataset's metadata).

    Attributes
    ----------
    sr : int
        Rate (Hz) of the stored evidence (and of the simulator's rendering).
    chunk_s : float
        Length (s) of one evidence chunk.
    chunks_per_onset, chunk_hop_s : int, float
        Chunks kept per speech onset, and the hop (s) between their starts.
    step_s : float
        Sensing time per control step (s); the learned policy's own ``step_s`` wins.
    confirm_s : float
        A fixation must hold (same centred face, significant R_corr) this long (s).
    alpha : float
        Calibrated significance level of R_corr (``p_calibrated < alpha``, :mod:`speakerloc.sync`).
    corr_window_s : float
        R_corr window (s).
    seek_timeout_s, silence_drop_s : float
        Drop the evidence when no fixation confirms it within ``seek_timeout_s`` of the onset, or
        when speech stays inactive for ``silence_drop_s`` before one does.
    still_tol_deg : float
        A chunk is kept only if the head moved less than this (deg) while it was recorded.
    min_active_share, vad_db : float
        The evidence is dropped when less than this share of the capture's steps are louder
        than the background by ``vad_db`` dB (an onset on noise or on a reverberant tail, not a
        talker); the same gate says when the talk stopped (``silence_drop_s``).
    consistency_deg : float or None
        Quality gate: a chunk is labelled only when its own GCC-PHAT azimuth (with the robot's
        head model; front hemifield) is within this many degrees of the label folded onto the
        front. Wrong-person labels (another face ≥ ``min_separation_deg`` away) fail it; ``None``
        turns it off.
    consistency_mode : {"itd", "azimuth"}
        ``"azimuth"``: the gate compares angles; ``"itd"``: it compares their sines (the
        interaural delay a two-ear head measures), allowing ``sin(consistency_deg)`` everywhere,
        so that lateral labels, where a delay error is a large angle error, are not rejected
        more often than frontal ones.
    explore_mode : {"away", "random", "edges"}
        Glance poses: 30-100° away from the face just confirmed, uniform in the neck's range, or
        within the outer 30 % of the pan range on a random side (more onsets are heard from far
        off: labels beyond ±60° go from 7 to 18 % (Cortex) and 0 to 7 % (iCub) in
        ``benchmarks/selfsup.py``; most labels stay frontal, the near talker often speaks next).
    min_evidence_lead_s : float
        The confirming R_corr only uses mouth and audio samples from this long after the
        evidence's start on (0: from the onset itself). Samples from before the onset belong to
        whoever talked before: a face that was talking then would "confirm" the next talker's
        evidence at a turn change.
    explore : bool
        Send the head to a random pose after each label or drop.
    explore_tilt_deg : float
        Random tilt range (±deg) of the exploration poses.
    max_label_azimuth_deg : float or None
        Drop labels beyond ±this azimuth (deg): a measured set that only covers −90…90° renders
        farther sources at its edge, so such labels would teach the network a wrong cue.
    n_talkers : (int, int)
        Simulated scenes: inclusive range of talking faces.
    span_deg, min_separation_deg : float
        Simulated scenes: faces within ±span (world azimuth), at least this far apart.
    scene_s : float
        Simulated scenes: length (s).
    rt60_s, snr_db : float
        Simulated scenes: reverberation time (s) and diffuse-noise SNR (dB).
    turn_s, pause_s : (float, float)
        Simulated scenes: turn and pause lengths (s).
    p_overlap : float
        Simulated scenes: probability that the next talker starts before the current one ends.
    """

    sr: int = 16_000
    chunk_s: float = 0.5
    chunks_per_onset: int = 5
    chunk_hop_s: float = 0.25
    step_s: float = 0.2
    confirm_s: float = 0.6
    alpha: float = 0.1
    corr_window_s: float = 3.0
    seek_timeout_s: float = 8.0
    silence_drop_s: float = 1.0
    still_tol_deg: float = 0.5
    min_evidence_lead_s: float = 0.0
    min_active_share: float = 0.6
    vad_db: float = 4.0
    consistency_deg: float | None = 25.0
    consistency_mode: str = "itd"
    explore_mode: str = "away"
    explore: bool = True
    explore_tilt_deg: float = 5.0
    max_label_azimuth_deg: float | None = None
    n_talkers: tuple[int, int] = (2, 3)
    span_deg: float = 54.0
    min_separation_deg: float = 25.0
    scene_s: float = 40.0
    rt60_s: float = 0.3
    snr_db: float | None = 10.0
    turn_s: tuple[float, float] = (4.0, 9.0)
    pause_s: tuple[float, float] = (0.6, 1.5)
    p_overlap: float = 0.1

    def __post_init__(self):
        def pos(name, lo=0.0):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= lo:
                raise InputError(f"{name} must be a number > {lo}, got {v!r}")

        for k in ("chunk_s", "chunk_hop_s", "step_s", "confirm_s", "corr_window_s", "seek_timeout_s",
                  "silence_drop_s", "still_tol_deg", "scene_s"):
            pos(k)
        if self.snr_db is not None and not (isinstance(self.snr_db, (int, float)) and math.isfinite(self.snr_db)):
            raise InputError(f"snr_db must be a finite number of dB or None (no noise), got {self.snr_db!r}")
        if not (isinstance(self.rt60_s, (int, float)) and math.isfinite(self.rt60_s) and self.rt60_s >= 0):
            raise InputError(f"rt60_s must be a finite number >= 0 s, got {self.rt60_s!r}")
        if not (isinstance(self.chunks_per_onset, int) and self.chunks_per_onset >= 1):
            raise InputError(f"chunks_per_onset must be an integer >= 1, got {self.chunks_per_onset!r}")
        if not 0.0 < self.alpha < 1.0:
            raise InputError(f"alpha must be in (0, 1), got {self.alpha}")
        lo, hi = self.n_talkers
        if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi):
            raise InputError(f"n_talkers must be a range (lo, hi) with 1 <= lo <= hi, got {self.n_talkers}")
        if not 0 < self.span_deg <= 90:
            raise InputError(f"span_deg must be in (0, 90], got {self.span_deg}")
        if self.consistency_mode not in ("itd", "azimuth"):
            raise InputError(f"consistency_mode must be 'itd' or 'azimuth', got {self.consistency_mode!r}")
        if self.explore_mode not in ("away", "random", "edges"):
            raise InputError(f"explore_mode must be 'away', 'random' or 'edges', got {self.explore_mode!r}")
        if self.scene_s < 4 * self.capture_s:
            raise InputError(f"scene_s {self.scene_s} s is too short for captures of {self.capture_s} s")

    @property
    def capture_s(self) -> float:
        """Time (s) the head is held after an onset: the span of the kept chunks."""
        return self.chunk_s + (self.chunks_per_onset - 1) * self.chunk_hop_s

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> CollectConfig:
        d = {k: v for k, v in dict(d).items() if k in cls.__dataclass_fields__}
        for k in ("n_talkers", "turn_s", "pause_s"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)
