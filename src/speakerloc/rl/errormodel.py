"""The attention error model of the fast RL mode, and the code that measures it in full mode.

The fast world (:mod:`speakerloc.rl.fast`) renders no audio. What the policy would have heard is
drawn from an :class:`ErrorModel` measured on full-fidelity runs (binaural rendering of real
voices in a reverberant noisy room -> the real attention pipeline -> the real mouth tracks):

1. **Fuzzy location L** (or "nothing heard"): a table of outcome counts
   ``counts[cond, phase, bin, outcome]`` where

   - ``bin`` is the *true* ego azimuth of the current talker in 10° bins over the full circle
     (36 bins; plus bin 36 = "nobody has spoken yet"), so front/back confusions, the map's
     resolution and the fuzzy boundaries are all in the table;
   - ``phase`` is ``onset`` (the talker started less than :data:`ONSET_S` ago: the map still
     remembers the previous talker), ``steady``, or ``silence`` (nobody talks; the bin is then
     the *last* talker's, since the map keeps its memory);
   - ``cond`` is 1 when a faceless source talks all the time (the radio case), else 0;
   - ``outcome`` is the label index (far_left, left, center, right, far_right) or 5 = no speech
     detected during the step (V_t = 0).

   The current talker is the turn-taker who has been talking without interruption (on overlap,
   the one who started first keeps the floor); the radio is the talker only when nobody else talks.
   Sparse rows are smoothed toward the same row pooled over ``cond`` and then toward an ideal
   row (the fuzzy label of the bin's centre), with pseudo-counts :data:`PRIOR_COUNT`.

2. **R_corr of a face**: per class of how much of the R_corr window the face talked
   (``0``: not at all, ``1``: less than half, ``2``: half or more), the probability that R_corr
   is defined and 51 quantiles of r when it is. With the ``"cca"`` perception
   (``EnvConfig.sync``) the policy's R_corr is the sequential decision's posterior that the face
   talks, so a model measured with it holds the quantiles of that posterior instead (always
   defined), and the fast world names the face when the drawn posterior reaches the decision's
   confidence, as :class:`~speakerloc.sync.decision.SpeakerHMM` does. Which measure a model was
   measured with is :attr:`ErrorModel.sync`; one is shipped per measure
   (:func:`default_path`).

:func:`measure` runs the full-mode scenes and records both; the result is saved as JSON beside
the shipped policy (``models/policy/errormodel.json``) and loaded by the fast mode.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import fuzzy
from ..angles import wrap_deg
from ..atomic import write_json
from ..errors import DataNotFoundError, InputError, ModelMismatchError, SpeakerlocWarning
from ..sync.decision import CONFIDENCE
from .baselines import ScriptedController
from .env import N_ACTIONS, EnvConfig, action_delta
from .full import FullWorld
from .scenario import draw_episode, preset

PHASES = ("onset", "steady", "silence")
#: Ego azimuth bin width (deg).
BIN_DEG = 10.0
N_BINS = int(360 / BIN_DEG)
#: Bin index meaning "nobody has spoken yet".
NEVER = N_BINS
#: Outcomes: the five labels, then "no speech detected".
N_OUT = 6
NONE = 5
#: A talker counts as starting (phase "onset") for this long (s).
ONSET_S = 0.6
#: Pseudo-counts of the smoothing priors.
PRIOR_COUNT = 3.0
CORR_CLASSES = ("silent", "partly", "talking")
N_QUANTILES = 51
VERSION = 1


def ego_bin(azimuth_ego: float) -> int:
    """Bin index (0..35) of an ego azimuth (deg): bin k covers ``[-180 + 10k, -170 + 10k)``."""
    a = float(wrap_deg(azimuth_ego))
    return int(min(N_BINS - 1, max(0, math.floor((a + 180.0) / BIN_DEG))))


def bin_centre(k: int) -> float:
    return -180.0 + BIN_DEG * (k + 0.5)


def corr_class(frac_talking: float) -> int:
    """R_corr class of a face that talked ``frac_talking`` of the window."""
    if frac_talking <= 1e-9:
        return 0
    return 1 if frac_talking < 0.5 else 2


def talk_fraction(turns, t: float, window_s: float) -> float:
    """Fraction of ``[t - window_s, t]`` covered by ``turns`` ((start, end) pairs, s)."""
    a0 = t - window_s
    s = 0.0
    for a, b in turns:
        s += max(0.0, min(b, t) - max(a, a0))
    return min(1.0, s / window_s)


#: The cca models' R_corr key: how much of the last SEEN_WINDOW_S (s) a face was both in view and
#: talking; the decision gathers evidence only while it sees a face, over turns of about 4 s
#: (:data:`speakerloc.sync.decision.TURN_S`).
SEEN_WINDOW_S = 4.0


class SeenTalk:
    """How much of the last ``window_s`` each face was both in view and talking.

    The key of a model measured with the ``"cca"`` decision (``meta["corr_key"] == "seen"``):
    its posterior grows with the evidence seen, so a face that just came into view is not yet
    named however long it has talked. Used alike when measuring and in the fast world.

    Parameters
    ----------
    by_person : dict
        ``face -> [(start, end), ...]`` talking turns (s).
    continuous : sequence of bool
        Faces that talk all the time.
    window_s, step_s : float
        The key's window and the step (s).
    """

    def __init__(self, by_person: dict, continuous, *, window_s: float = SEEN_WINDOW_S, step_s: float):
        self.by_person, self.continuous = by_person, list(continuous)
        self.window_s, self.step_s = float(window_s), float(step_s)
        self.seen: dict[int, list[tuple[float, float]]] = {}  # face -> [(step end, talked share)]

    def update(self, t: float, in_view) -> None:
        """Record the step ending at ``t`` for the faces ``in_view`` (track ids)."""
        for tid in in_view:
            share = 1.0 if self.continuous[tid] else talk_fraction(self.by_person.get(tid, ()), t, self.step_s)
            rows = self.seen.setdefault(tid, [])
            rows.append((t, share))
            while rows and rows[0][0] <= t - self.window_s + 1e-9:
                rows.pop(0)

    def fraction(self, tid: int, t: float) -> float:
        """Share of ``[t - window_s, t]`` in which ``tid`` was in view and talking."""
        rows = self.seen.get(tid, ())
        return min(1.0, sum(sh for te, sh in rows if te > t - self.window_s + 1e-9) * self.step_s / self.window_s)


class TalkerKey:
    """Tracks the current talker from the truth and gives the error model's key ``(phase, bin)``.

    Used both when measuring (from :class:`~speakerloc.robot.sim.GroundTruth`) and in the fast
    world (from the episode spec), so the two agree on what "the current talker" is.
    """

    def __init__(self):
        self.current: int | None = None
        self.onset_t = -math.inf
        self.last: int | None = None

    def update(self, t: float, speaking, turn_taker, ego_az) -> tuple[int, int]:
        """Key at time ``t``.

        Parameters
        ----------
        speaking, turn_taker : sequence of bool, shape (people,)
            Who makes sound now; who takes turns (False for a radio).
        ego_az : sequence of float, shape (people,)
            Everyone's ego azimuth (deg) now.
        """
        talk = [i for i, s in enumerate(speaking) if s and turn_taker[i]]
        other = [i for i, s in enumerate(speaking) if s and not turn_taker[i]]
        if self.current is not None and self.current in talk:
            pass
        elif talk:
            self.current, self.onset_t = talk[0], t
        elif other:
            if self.current not in other:
                self.current, self.onset_t = other[0], t
        else:
            self.current = None
        if self.current is not None:
            self.last = self.current
            ph = 0 if t - self.onset_t < ONSET_S else 1
            return ph, ego_bin(ego_az[self.current])
        if self.last is None:
            return 2, NEVER
        return 2, ego_bin(ego_az[self.last])


def _ideal_row(phase: int, k: int) -> np.ndarray:
    row = np.full(N_OUT, 0.2 / N_OUT)
    if k == NEVER:
        row[NONE] += 0.8
        return row
    lab = int(np.argmax(np.asarray(fuzzy.one_hot(bin_centre(k)))))
    if phase == 2:
        row[NONE] += 0.5
        row[lab] += 0.3
    else:
        row[lab] += 0.8
    return row


@dataclass
class ErrorModel:
    """Measured attention and R_corr statistics (see the module docstring).

    Attributes
    ----------
    counts : ndarray, shape (2, 3, 37, 6)
        Outcome counts per (cond, phase, bin).
    corr_p_defined : ndarray, shape (3,)
        P(R_corr defined) per R_corr class.
    corr_quantiles : ndarray, shape (3, 51)
        Quantiles 0, 0.02, ..., 1 of r (defined windows) per class.
    meta : dict
        How it was measured (scenes, seeds, window, command).
    """

    counts: np.ndarray
    corr_p_defined: np.ndarray
    corr_quantiles: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.counts = np.asarray(self.counts, dtype=np.float64)
        if self.counts.shape != (2, len(PHASES), N_BINS + 1, N_OUT):
            raise ModelMismatchError(
                f"error-model counts have shape {self.counts.shape}, expected {(2, len(PHASES), N_BINS + 1, N_OUT)}")
        self.corr_p_defined = np.asarray(self.corr_p_defined, dtype=np.float64).reshape(3)
        self.corr_quantiles = np.asarray(self.corr_quantiles, dtype=np.float64).reshape(3, N_QUANTILES)
        self._cdf = None

    # ---- probabilities -----------------------------------------------------------------------
    def label_probs(self) -> np.ndarray:
        """Smoothed P(outcome | cond, phase, bin), shape (2, 3, 37, 6)."""
        out = np.empty_like(self.counts)
        for ph in range(len(PHASES)):
            for k in range(N_BINS + 1):
                ideal = _ideal_row(ph, k)
                pooled_c = self.counts[:, ph, k].sum(axis=0)
                pooled = (pooled_c + PRIOR_COUNT * ideal) / (pooled_c.sum() + PRIOR_COUNT)
                for c in range(2):
                    row = self.counts[c, ph, k]
                    out[c, ph, k] = (row + PRIOR_COUNT * pooled) / (row.sum() + PRIOR_COUNT)
        return out

    def _tables(self):
        if self._cdf is None:
            self._cdf = np.cumsum(self.label_probs(), axis=-1)
            self._cdf[..., -1] = 1.0
        return self._cdf

    def sample_outcome(self, rng: np.random.Generator, cond: int, phase: int, k: int) -> int:
        """One outcome (0..4 label, 5 none) for a key."""
        cdf = self._tables()[cond, phase, k]
        return int(np.searchsorted(cdf, rng.random(), side="right"))

    def sample_corr(self, rng: np.random.Generator, frac_talking: float, u: float | None = None) -> tuple[float, bool]:
        """One R_corr ``(r, defined)`` for a face that talked ``frac_talking`` of the window.

        ``u`` in (0, 1) picks the quantile (default: uniform at random); the fast world passes a
        temporally correlated one, since consecutive R_corr windows overlap.
        """
        c = corr_class(frac_talking)
        if rng.random() >= self.corr_p_defined[c]:
            return 0.0, False
        q = self.corr_quantiles[c]
        u = (rng.random() if u is None else float(u)) * (N_QUANTILES - 1)
        i = int(u)
        if i >= N_QUANTILES - 1:
            return float(q[-1]), True
        return float(q[i] + (u - i) * (q[i + 1] - q[i])), True

    @property
    def sync(self) -> str:
        """The who-is-talking measure the R_corr statistics are of (``EnvConfig.sync``); models
        measured before it was recorded used ``"lagged"``, as old policies do."""
        return str(self.meta.get("sync") or (self.meta.get("env_config") or {}).get("sync") or "lagged")

    # ---- persistence -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"version": VERSION, "phases": list(PHASES), "bin_deg": BIN_DEG, "onset_s": ONSET_S,
                "corr_classes": list(CORR_CLASSES), "counts": self.counts.tolist(),
                "corr_p_defined": self.corr_p_defined.tolist(),
                "corr_quantiles": self.corr_quantiles.tolist(), "meta": self.meta}

    def save(self, path) -> Path:
        """Write JSON atomically (:mod:`speakerloc.atomic`)."""
        path = Path(path)
        write_json(path, self.to_dict())
        return path

    @classmethod
    def load(cls, path) -> ErrorModel:
        """Read a JSON written by :meth:`save`.

        Raises
        ------
        DataNotFoundError, ModelMismatchError
        """
        path = Path(path)
        if not path.exists():
            raise DataNotFoundError(f"error model {path} does not exist; measure one with "
                                    "speakerloc.rl.errormodel.measure(...)")
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ModelMismatchError(f"error model {path} is not valid JSON: {exc}") from exc
        if d.get("version") != VERSION or d.get("bin_deg") != BIN_DEG or tuple(d.get("phases", ())) != PHASES:
            raise ModelMismatchError(
                f"error model {path} has version {d.get('version')}, bins {d.get('bin_deg')}°, "
                f"expected version {VERSION} with {BIN_DEG}° bins")
        return cls(np.asarray(d["counts"]), np.asarray(d["corr_p_defined"]),
                   np.asarray(d["corr_quantiles"]), d.get("meta", {}))

    @classmethod
    def prior(cls) -> ErrorModel:
        """An unmeasured model (ideal attention with some noise, a plausible R_corr): for tests
        and bootstrapping only; train the shipped policy on a measured one."""
        qs = np.linspace(0, 1, N_QUANTILES)
        from scipy import stats

        quant = np.stack([stats.norm.ppf(np.clip(qs, 0.01, 0.99), loc=m, scale=0.15)
                          for m in (0.0, 0.15, 0.4)])
        return cls(np.zeros((2, len(PHASES), N_BINS + 1, N_OUT)), np.array([0.9, 0.95, 0.97]), quant,
                   {"measured": False})


def default_path(sync: str = "lagged") -> Path:
    """The shipped measured error model for the who-is-talking measure ``sync`` (beside the
    default policy): ``errormodel.json`` (``"lagged"``, the shipped policy's), or
    ``errormodel-<sync>.json``."""
    name = "errormodel.json" if sync == "lagged" else f"errormodel-{sync}.json"
    return Path(__file__).resolve().parent.parent / "models" / "policy" / name


def load_default(sync: str = "lagged") -> ErrorModel:
    """The shipped error model measured with ``sync``; the ``"lagged"`` one (with a
    :class:`~speakerloc.errors.SpeakerlocWarning`) when none was shipped for ``sync``; or
    :meth:`ErrorModel.prior` if none has been measured yet."""
    p = default_path(sync)
    if not p.exists() and sync != "lagged":
        warnings.warn(f"no error model measured with sync={sync!r} is shipped; the fast world draws "
                      "R_corr from the 'lagged' one (speakerloc measure-error-model --sync "
                      f"{sync} measures one)", SpeakerlocWarning, stacklevel=2)
        p = default_path("lagged")
    return ErrorModel.load(p) if p.exists() else ErrorModel.prior()


# ---- measurement --------------------------------------------------------------------------------
def measure(
    n_scenes: int = 24,
    *,
    seed: int = 1000,
    scenario="train",
    env_config=None,
    epsilon: float = 0.3,
    progress=None,
) -> ErrorModel:
    """Measure the error model on full-fidelity runs.

    Each scene (drawn from ``scenario`` with seeds ``seed, seed+1, ...``) is rendered binaurally
    and run through the real :class:`~speakerloc.perception.Perception`, the head driven by the
    scripted controller with probability ``1 - epsilon`` and by random actions otherwise (so
    that talkers are seen at every ego direction, centred or not). At every step the ground
    truth (the simulator's, used here and only here) gives the key; the perceived location is
    counted; and every face in view gets its R_corr recorded with the class of how much it
    talked over the window.

    Parameters
    ----------
    n_scenes : int
    seed : int
    scenario : ScenarioConfig or str
    env_config : EnvConfig, optional
    epsilon : float
        Probability of a random action.
    progress : callable, optional
        Called as ``progress(done, total)`` after each scene.
    """
    if not (isinstance(n_scenes, int) and n_scenes >= 1):
        raise InputError(f"n_scenes must be a positive integer, got {n_scenes!r}")
    cfg = env_config if env_config is not None else EnvConfig()
    sc = preset(scenario)
    counts = np.zeros((2, len(PHASES), N_BINS + 1, N_OUT))
    rs: list[list[float]] = [[], [], []]
    n_def = np.zeros(3)
    n_all = np.zeros(3)
    rng = np.random.default_rng(seed)
    world = FullWorld(config=cfg)
    ctl = ScriptedController()
    n_steps = 0
    trails: dict[tuple[int, int], list[tuple[int, int, float]]] = {}  # (scene, face) -> (step, class, value)
    for j in range(n_scenes):
        spec = draw_episode(seed + j, sc)
        percept = world.reset(spec)
        ctl.reset()
        truth = world.robot.ground_truth
        turn_taker = [p.mode == "turns" for p in spec.people]
        cond = int(any(p.mode == "continuous" for p in spec.people))
        by_person = {i: [(a, b) for w, a, b in spec.turns if w == i] for i in range(len(spec.people))}
        key = TalkerKey()
        seen_talk = SeenTalk(by_person, [p.mode == "continuous" for p in spec.people], step_s=cfg.step_s)
        steps = int(math.floor(spec.duration_s / cfg.step_s + 1e-6)) - 1
        for _ in range(steps):
            a = int(rng.integers(N_ACTIONS)) if rng.random() < epsilon else ctl.act(None, percept)
            percept = world.step(*action_delta(a, cfg))
            st = truth.at(percept.t)
            ph, k = key.update(percept.t, [p.speaking for p in st.people], turn_taker,
                               [p.azimuth_ego for p in st.people])
            out = NONE if not percept.speech_active else int(np.argmax(percept.location))
            counts[cond, ph, k, out] += 1
            if percept.speaker is not None:
                # "cca": the decision's posterior of the face nearest the centre, the one the fast
                # world draws for (a face aside is seen smaller and beamed less well)
                seen_talk.update(percept.t, [tid for tid, _ in percept.faces])
                c0 = percept.centre_face
                seen = {} if c0 is None else {c0: (float(percept.speaker.posterior.get(c0, 0.0)), True)}
            else:
                seen = percept.r_corr
            for tid, (r, defined) in seen.items():
                p = spec.people[tid]
                if percept.speaker is not None:
                    frac = seen_talk.fraction(tid, percept.t)
                elif p.mode == "continuous":
                    frac = 1.0
                else:
                    frac = talk_fraction(by_person[tid], percept.t, cfg.corr_window_s)
                c = corr_class(frac)
                n_all[c] += 1
                if defined:
                    n_def[c] += 1
                    rs[c].append(r)
                    trails.setdefault((j, tid), []).append((n_steps, c, r))
            n_steps += 1
        if progress is not None:
            progress(j + 1, n_scenes)
    world.close()
    qs = np.linspace(0, 1, N_QUANTILES)
    prior = ErrorModel.prior()
    quant = np.stack([np.quantile(rs[c], qs) if len(rs[c]) >= 20 else prior.corr_quantiles[c] for c in range(3)])
    p_def = np.where(n_all > 0, (n_def + 1) / (n_all + 2), prior.corr_p_defined)
    rho, face_share = step_persistence(trails, quant)
    meta = {"measured": True, "n_scenes": n_scenes, "seeds": [seed, seed + n_scenes - 1],
            "scenario": sc.to_dict(), "env_config": cfg.to_dict(), "epsilon": epsilon, "steps": n_steps,
            "sync": cfg.sync, "corr_kind": "posterior" if cfg.sync == "cca" else "r",
            "confidence": CONFIDENCE,
            # the class of a face's value: its talked share of the R_corr window, or (cca) of the
            # last SEEN_WINDOW_S in view
            "corr_key": "seen" if cfg.sync == "cca" else "window",
            "corr_key_window_s": SEEN_WINDOW_S if cfg.sync == "cca" else cfg.corr_window_s,
            "corr_samples": [len(x) for x in rs], "corr_median": [float(np.median(x)) if x else None for x in rs],
            "corr_rho": rho, "corr_face_share": face_share,
            "how": "speakerloc.rl.errormodel.measure(): full-mode scenes (binaural rendering, real "
                   "attention, real mouth tracks), head driven by the scripted controller with "
                   "epsilon-random actions; keys from SimRobot.ground_truth"}
    return ErrorModel(counts, p_def, quant, meta)


def step_persistence(trails: dict, quantiles: np.ndarray) -> tuple[float | None, float | None]:
    """How a face's R_corr value persists: a share that stays with the face for the whole scene
    (some voices and faces are in better sync than others) and an AR(1) remainder between steps.

    On the normal score ``z`` of each value within its class's distribution: the face's share
    is the intraclass correlation of ``z`` over the faces' trails (method of moments, allowing
    for the remainder's own correlation within a trail), and the remainder's lag-one
    correlation between consecutive steps is ``(ρ − share) / (1 − share)`` for the measured
    lag-one correlation ``ρ`` of ``z``. The fast world draws with both.

    Parameters
    ----------
    trails : dict
        ``(scene, face) -> [(step, class, value), ...]`` in step order.
    quantiles : ndarray, shape (3, 51)
        The classes' quantiles of the value.

    Returns
    -------
    (float or None, float or None)
        The remainder's lag-one correlation and the face's share; None with fewer than 20
        consecutive pairs or 5 trails of 5 steps.
    """
    from scipy.special import ndtri

    qs = np.linspace(0, 1, N_QUANTILES)
    a, b, means, within, sizes = [], [], [], [], []
    for trail in trails.values():
        z = np.array([float(ndtri(np.clip(np.interp(v, quantiles[c], qs), 0.01, 0.99))) for _, c, v in trail])
        for i in range(1, len(trail)):
            if trail[i][0] == trail[i - 1][0] + 1:
                a.append(z[i - 1])
                b.append(z[i])
        if z.size >= 5:
            means.append(z.mean())
            within.append(z.var(ddof=1))
            sizes.append(z.size)
    if len(a) < 20 or len(means) < 5:
        return None, None
    rho = float(np.corrcoef(a, b)[0, 1])
    n = float(np.mean(sizes))
    var_means, mean_within = float(np.var(means, ddof=1)), float(np.mean(within))
    # an AR(1) remainder inflates the variance of a trail's mean by g = (1 + r) / (1 - r) and
    # shrinks its variance about that mean by (1 - g / n): solve for the share and r together
    share, r = 0.0, rho
    for _ in range(50):
        g = (1.0 + r) / max(1e-6, 1.0 - r)
        var_e = mean_within / max(0.05, 1.0 - g / n)
        var_f = max(0.0, var_means - var_e * g / n)
        share = float(np.clip(var_f / (var_f + var_e), 0.0, 0.95))
        r = float(np.clip((rho - share) / (1.0 - share), 0.0, 0.99))
    return r, share
