"""Evidence over time: who is talking, per step, as a hidden Markov model over {nobody, face_1..face_n}.

Each step brings, per visible face, the synchrony of its mouth with the sound over the last
window as a z-score, ``z = atanh(r) * sqrt(n_eff - 3)`` (about N(0, 1) when the face does not go
with the sound: :func:`~speakerloc.sync.model.sync_window` computes ``n_eff`` for autocorrelated
signals). Under "face k talks", its z is about N(``mu``, 1); the others' stay N(0, 1). The
per-face log-likelihood ratio against "nobody" is therefore ``mu z - mu²/2``. Successive windows
overlap (a 2 s window moved by 0.2 s shares 90 % of its samples), so each step's ratio is
tempered by ``hop / window`` (the fraction of new samples) rather than counted as new evidence.

The hidden state changes at turn changes: with a mean turn of ``turn_s`` seconds the state is
kept with probability ``exp(-hop / turn_s)`` per step and otherwise moves to any other state. The
forward recursion gives a posterior over the states after every step: its maximum is the
answer and its value the confidence. "Nobody" wins when no face's z stands out (silence, or a
voice no visible face goes with).

Faces come and go (track ids): a new face enters with the probability a switch would give it,
a face that leaves hands its probability to "nobody".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .paper import LagTracker

#: Mean z of a talking face in a window, the mean turn length (s), the confidence to name a
#: face, the evidence gain (tempering ``gain * hop / window``) and the synchrony window the
#: evidence is computed over (s). Tuned on the training family only (``benchmarks/mouth.py
#: --teacher``): GRID's clips in two halves, 2- and 3-face composites of one half scored with a
#: model fitted on the other, the setting naming the most right faces among those naming no wrong
#: one and naming a face for a voice none of the visible faces makes in at most 2.5 % of the reads
#: (the same search picks each fold's setting in the benchmark; with the face-kept lags of
#: :data:`SYNC_LAG_TAU_S` and :func:`talk_weights` it still picks these values, 2.2 % on GRID,
#: while without that budget it took a gain of 8 that fired on 11-17 % of unseen-voice reads).
#: Held out (LRS2, retalking,
#: VoxCeleb2 composites, GRID-fitted model) the 1 s evidence names the right face in 0.42 / 0.14 of
#: the 2 s windows (2 / 3 faces) against 0.28 / 0.11 with the same decision over 2 s windows, at 0
#: wrong, and the delay after a turn change drops from 4.1 / 5.1 to 3.0 / 4.5 s: a 1 s window is
#: less smeared across a turn change, and the forward filter integrates the rest. Settings tuned
#: in-sample (the model fitted on the same clips) named more on the training family but 4.5 % wrong
#: faces on held-out 3-face composites.
MU = 1.5
TURN_S = 4.0
CONFIDENCE = 0.9
GAIN = 2.0
EVIDENCE_WINDOW_S = 1.0
#: The lag search of the decision's trackers (s, each side of the prior lag) and the window (s)
#: each step's r-vs-lag curve is computed over (held out one evidence window, so no sample of the
#: window a lag is read on went into its estimate). Real clips sit up to ~0.3 s out of sync
#: (LRS2 00024 +0.28 s, retalking face4 -0.5 s); a ±0.3 s search leaves the true peak at its
#: edge, where the tracker settled on the syllable-rhythm side peak 0.4 s away (the perception
#: scene of lrs2/00024: -0.12 s). Over 1 s windows the curve repeats with the syllable rhythm
#: and the 0.4 s of the window's end that the widest lag cannot be compared on leaves 0.6 s;
#: over 1.6 s the true peak stands out (the same scene: +0.28 s, found 2.6 s after the talk began).
SYNC_MAX_LAG_S = 0.4
LAG_WINDOW_S = 1.6
#: The decision's lag trackers move to another peak of a face's r-vs-lag curve only when it
#: beats the followed one by this much mean Fisher z (:class:`~speakerloc.sync.LagTracker`
#: ``switch_z``): the side peaks of the syllable rhythm otherwise take the lag away now and then.
LAG_SWITCH_Z = 0.05
#: The decision's lag trackers forget with this time constant (s): an audio-video offset belongs
#: to the camera/microphone path and the recording, not to a window, so a face's lag, once
#: found, is kept for the track (the paper's tracker forgets in 20 s, and a face silent for a
#: few turns had its talk evidence diluted by the curves of windows where it was silent).
SYNC_LAG_TAU_S = 600.0
#: Each window's lag curve joins a face's tracker weighted by how likely that face was the one
#: talking in it (:func:`talk_weights`): a softmax with inverse temperature ``TALK_BETA`` over
#: the faces' peak z of their curves and a "nobody" level ``TALK_NOBODY_Z`` (the sound is made
#: by at most one visible face at a time). Chosen on GRID composites with each clip's audio
#: shifted by a random offset within ±0.3 s (GRID's own clips are all within 0.04 s of sync):
#: 2 / 3 faces, 3 scenes each, named right 0.67 / 0.64 with the 20 s unweighted tracker, 0.74 /
#: 0.70 without forgetting, 0.79 / 0.77 weighted, at 0 wrong (beta 1 or 4, nobody level 2, a
#: prior on small lags, a 2.4 s curve window: no better).
TALK_BETA = 2.0
TALK_NOBODY_Z = 1.0


@dataclass(frozen=True)
class Decision:
    """The answer after one step.

    Attributes
    ----------
    who : int or None
        Track id of the face talking (posterior >= ``confidence``), or None (nobody, or not sure).
    best : int or None
        The face with the largest posterior, whatever its value (None when no face is visible).
    confidence : float
        Posterior of ``who`` (or of "nobody" / the best state when ``who`` is None).
    nobody : float
        Posterior of "nobody is talking".
    posterior : dict
        ``track_id -> posterior`` of every visible face.
    """

    who: int | None
    best: int | None
    confidence: float
    nobody: float
    posterior: dict


class SpeakerHMM:
    """Streaming forward filter over {nobody, faces}; :meth:`update` once per step.

    Parameters
    ----------
    hop_s, window_s : float
        Step and synchrony window (s); their ratio tempers the overlapping windows' evidence.
    mu : float
        Mean z of a talking face.
    turn_s : float
        Mean length of a turn (s): the switching prior.
    confidence : float
        Posterior needed to name a face.
    gain : float
        Multiplies the tempering ``hop / window`` (1 = count each window's samples once).
    """

    def __init__(self, *, hop_s: float = 0.2, window_s: float = EVIDENCE_WINDOW_S, mu: float = MU, turn_s: float = TURN_S,
                 confidence: float = CONFIDENCE, gain: float = GAIN):
        for k, v in (("hop_s", hop_s), ("window_s", window_s), ("mu", mu), ("turn_s", turn_s)):
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{k} must be a positive number, got {v!r}")
        if not 0.5 <= confidence < 1.0:
            raise InputError(f"confidence must be in [0.5, 1), got {confidence!r}")
        self.hop_s, self.window_s, self.mu, self.turn_s = float(hop_s), float(window_s), float(mu), float(turn_s)
        self.confidence = float(confidence)
        self.gain = float(gain)
        self.reset()

    def reset(self) -> None:
        self._p: dict = {None: 1.0}  # None = nobody

    def update(self, z: dict, *, dt: float | None = None) -> Decision:
        """Advance one step with each visible face's z-score.

        Parameters
        ----------
        z : dict
            ``track_id -> z`` (float; NaN or None = no evidence this step, e.g. undefined).
        dt : float, optional
            Time since the last update (s); default ``hop_s``.
        """
        dt = self.hop_s if dt is None else float(dt)
        ids = [k for k in z]
        states = [None, *ids]
        # faces gone: their mass to nobody; new faces: the mass a switch would give them
        p_old = dict(self._p)
        gone = sum(v for k, v in p_old.items() if k is not None and k not in z)
        prior = {None: p_old.get(None, 0.0) + gone}
        for k in ids:
            prior[k] = p_old.get(k, 0.0)
        s = len(states)
        stay = math.exp(-dt / self.turn_s)
        tot = sum(prior.values())
        prior = {k: v / tot for k, v in prior.items()} if tot > 0 else {k: 1.0 / s for k in states}
        if s > 1:
            pred = {k: stay * v + (1 - stay) * (1 - v) / (s - 1) for k, v in prior.items()}
        else:
            pred = prior
        kappa = min(1.0, self.gain * dt / self.window_s)
        loglik = {None: 0.0}
        for k in ids:
            zk = z[k]
            if zk is None or not math.isfinite(float(zk)):
                # undefined (still mouth, silent audio): no sign of synchrony, as z = 0
                zk = 0.0
            zk = float(np.clip(zk, -8.0, 8.0))
            loglik[k] = kappa * (self.mu * zk - 0.5 * self.mu * self.mu)
        m = max(loglik.values())
        post = {k: pred[k] * math.exp(loglik[k] - m) for k in states}
        tot = sum(post.values())
        post = {k: v / tot for k, v in post.items()}
        # a floor keeps every state reachable (no state's probability underflows to 0)
        post = {k: max(v, 1e-6) for k, v in post.items()}
        tot = sum(post.values())
        self._p = {k: v / tot for k, v in post.items()}
        faces = {k: v for k, v in self._p.items() if k is not None}
        best = max(faces, key=faces.get) if faces else None
        if best is not None and faces[best] >= self.confidence:
            return Decision(best, best, faces[best], self._p[None], faces)
        top = max(self._p.values())
        return Decision(None, best, top if best is None or self._p[None] >= top else faces[best],
                        self._p[None], faces)


def peak_z(r, n: int) -> float:
    """A lag curve's peak as a rough z: ``atanh(max r) * sqrt(n - 3) / 2`` (-inf when undefined).

    The halving stands for the effective sample size of 25 Hz mouth tracks against 8 Hz
    envelopes (about a quarter of the frames); it only sets the scale of :func:`talk_weights`.
    """
    r = np.asarray(r, dtype=np.float64)
    if n <= 3 or r.size == 0 or not np.any(np.isfinite(r)):
        return -math.inf
    return float(np.arctanh(np.clip(np.nanmax(r), -0.999, 0.999)) * math.sqrt(n - 3.0) / 2.0)


def talk_weights(peaks, *, beta: float = TALK_BETA, nobody_z: float = TALK_NOBODY_Z) -> list:
    """How likely each face is the one talking in a window, from its lag curve's :func:`peak_z`.

    A softmax over {nobody, faces} of ``beta * peak`` with "nobody" at ``nobody_z``: at most one
    visible face makes the sound, so a face whose curve peaks well above the others' (and above
    what chance gives a silent face) takes most of the weight. Used to weigh each window's lag
    curve in a face's :class:`~speakerloc.sync.LagTracker` (``update(..., weight=)``).

    Parameters
    ----------
    peaks : sequence of float
        Per face; -inf (or NaN) = undefined this window (weight 0).

    Returns
    -------
    list of float
        Weights in [0, 1], one per face.
    """
    p = np.array([nobody_z, *[(-math.inf if not np.isfinite(v) else float(v)) for v in peaks]], dtype=np.float64)
    m = float(np.max(p))
    ex = np.exp(beta * (p - m))
    return [float(v) for v in ex[1:] / ex.sum()]


def sync_lag_tracker(*, max_lag_s: float = SYNC_MAX_LAG_S, prior_lag_s: float = 0.0,
                     holdout_s: float = EVIDENCE_WINDOW_S):
    """The :class:`~speakerloc.sync.LagTracker` of the decision's faces (one per face track).

    ``±max_lag_s`` search, the followed peak left only for one :data:`LAG_SWITCH_Z` higher,
    :data:`SYNC_LAG_TAU_S` forgetting, each curve held out ``holdout_s`` (the evidence window).
    """
    return LagTracker(max_lag_s=max_lag_s, prior_lag_s=prior_lag_s, holdout_s=holdout_s, switch_z=LAG_SWITCH_Z,
                      tau_s=SYNC_LAG_TAU_S)


def update_lags(trackers, t: float, curves) -> list[float]:
    """Each face's tracked lag (s) after one window: its lag curve ``(r, n)`` joins its tracker
    (:func:`sync_lag_tracker`) weighted by how likely it is that window's talker
    (:func:`talk_weights` over every face's :func:`peak_z`, the faces competing).

    Parameters
    ----------
    trackers : sequence of LagTracker
        One per visible face.
    t : float
        The window's end (s).
    curves : sequence of (ndarray, int)
        Each face's curve over its tracker's lags and its sample count, in the trackers' order.
    """
    ws = talk_weights([peak_z(*c) for c in curves])
    return [tr.update(t, *c, weight=w) for tr, c, w in zip(trackers, curves, ws, strict=True)]


def z_score(r: float, n_eff: float) -> float:
    """Fisher z of ``r`` scaled to N(0, 1) under no correlation: ``atanh(r) * sqrt(n_eff - 3)``."""
    return float(np.arctanh(np.clip(r, -0.999, 0.999)) * math.sqrt(max(n_eff - 3.0, 1.0)))
