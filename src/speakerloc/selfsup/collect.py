"""Self-supervised collection: the robot labels its own audio by looking at who talks.

A controller (the learned policy, or the scripted baseline) drives the head of any
:class:`~speakerloc.robot.base.Robot`; a :class:`~speakerloc.perception.Perception` turns each
step's Observation into a Percept. The collector runs a small state machine on top:

``idle``     waiting for the attention to report a speech onset.
``capture``  speech onset: the head is held still for ``capture_s`` and the binaural evidence x
             (``chunks_per_onset`` chunks of ``chunk_s`` seconds from the onset, ``chunk_hop_s``
             apart) is kept with the head pose at its recording time.
``seek``     the controller turns the head. When it *fixates* a face (a face centred in the
             image, the same one for ``confirm_s`` seconds, whose speech–mouth correlation is
             significant at the calibrated level ``alpha`` of :mod:`speakerloc.sync` on every one
             of those steps), the kept evidence is labelled with the direction of that face
             relative to the head pose at recording time. Evidence that no fixation confirms
             within ``seek_timeout_s``, or whose talker falls silent for ``silence_drop_s``
             before a fixation, is dropped (and counted, per reason).
``explore``  after a label (or a drop) the head is sent to a random pose within its limits, so
             that the next onset is heard from another direction and the labels cover the
             egocentric range densely.

The label comes only from what the robot senses: the fixated face's box centre in the image is
turned into a direction through the pinhole camera model (:class:`~speakerloc.config.CameraConfig`),
rotated into the room by the head pose *now* (at fixation), and rotated back into the head frame
of the pose *at recording time*: ``Y = R(pose_rec)^T R(pose_fix) d(box)``, as azimuth (positive
left) and elevation (positive up). Ground truth is never read here: :func:`collect_scene` uses the
Robot protocol only, and the truth of a simulated run is attached afterwards by
:func:`speakerloc.selfsup.quality.attach_truth`, for label-quality metadata only.

Voices are split once, here (:data:`TRAIN_CLIPS`, :data:`TEST_CLIPS`, :data:`TEST_SPEECH`):
collection scenes use training voices only; ``evaluate-localisation`` on held-out voices uses
the shared speech recordings (all of them test voices) or the test clips.

References
----------
Gonzalez-Billandon, Grasse, Tata, Sciutti, Rea (2020), "Self-supervised reinforcement learning
for speaker localisation with the iCub humanoid robot", Sec. IV (self-supervised labelling of
the binaural evidence by the fixated face).
"""

from __future__ import annotations

import json
import math
import warnings
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import write_json
from ..audio.headmodel import mirror_to_front, wrap_deg
from ..config import MIC_DISTANCE_M, CameraConfig
from ..errors import DataNotFoundError, InputError, RobotError

__all__ = [
    "TRAIN_CLIPS", "TEST_CLIPS", "TEST_SPEECH", "training_clips", "test_clips", "test_speech_files",
    "check_training_voices", "CollectConfig", "Evidence", "SceneResult", "box_direction",
    "relative_direction", "collection_scene", "collect_scene", "collect", "make_controller",
    "SCENE_T_STRIDE", "LOG_NAME", "DROP_REASONS", "DROPPED_AFTER_KEEP", "NO_TRUTH_REASON",
    "body_head_name",
]

# ---------------------------------------------------------------------------------------------
# the voice split (the one place it is decided)

#: Talking-face clips (paths under ``shared/data/av``) whose voices may appear in collection
#: scenes, i.e. in training data: the GRID studio recordings (about ten speakers). Their mouth
#: tracks follow their audio closely (own-audio R_corr about 0.5 over 2 s windows), which the
#: confirmation by R_corr needs; the news clips' tracks correlate weakly with their audio
#: (-0.1 to 0.3), so they would mostly time out.
TRAIN_CLIPS: tuple[str, ...] = (
    "grid/bbaf2n.mpg", "grid/brbk7n.mpg", "grid/id2_vcd_swwp2s.mpg", "grid/lbax4n.mpg",
    "grid/lbbc2a.mpg", "grid/lrwp9a.mpg", "grid/lwbsza.mpg", "grid/pwij3p.mpg", "grid/sbia1a.mpg",
    "grid/sbwe5n.mpg", "grid/swiz3n.mpg",
)
#: Talking-face clips held out of training (other people: BBC television and news speech).
TEST_CLIPS: tuple[str, ...] = (
    "lrs2/00001.mp4", "lrs2/00004.mp4", "lrs2/00016.mp4", "lrs2/00019.mp4", "lrs2/00024.mp4",
    "retalking/face1.mp4", "retalking/face2.mp4", "retalking/face3.mp4", "retalking/face4.mp4",
    "retalking/face5.mp4",
)
#: Speech recordings (``shared/data/speech``): none is ever used for training; they are the
#: held-out voices of ``evaluate-localisation`` (its default ``--speech`` folder).
TEST_SPEECH: tuple[str, ...] = (
    "cmu_arctic_us_aew_a0001.wav", "cmu_arctic_us_aew_a0002.wav", "cmu_arctic_us_aew_a0003.wav",
    "cmu_arctic_us_axb_a0004.wav", "cmu_arctic_us_axb_a0005.wav", "cmu_arctic_us_axb_a0006.wav",
    "picovoice_test_de.wav", "picovoice_test_es.wav",
    "sisec2011_dev1_female4_src_1.wav", "sisec2011_dev1_female4_src_2.wav",
    "sisec2011_dev1_female4_src_3.wav", "sisec2011_dev1_female4_src_4.wav",
    "sisec2011_dev1_male4_src_1.wav", "sisec2011_dev1_male4_src_2.wav",
    "sisec2011_dev1_male4_src_3.wav", "sisec2011_dev1_male4_src_4.wav",
    "vctk_p286_011.wav",
)


def _av_key(path) -> str:
    p = Path(path)
    return f"{p.parent.name}/{p.name}"


def training_clips() -> list[Path]:
    """The training clips that exist in the shared data (raises when none does)."""
    from ..data import av_clips

    found = {_av_key(p): p for p in av_clips()}
    out = [found[k] for k in TRAIN_CLIPS if k in found]
    if not out:
        raise DataNotFoundError("none of the training clips (speakerloc.selfsup.collect.TRAIN_CLIPS) "
                                "is in the shared data's av/ folder")
    return out


def test_clips() -> list[Path]:
    """The held-out talking-face clips present in the shared data."""
    from ..data import av_clips

    return [p for p in av_clips() if _av_key(p) in TEST_CLIPS]


def test_speech_files() -> list[Path]:
    """The held-out speech recordings present in the shared data."""
    from ..data import speech_files

    return [p for p in speech_files() if p.name in TEST_SPEECH]


def check_training_voices(paths) -> None:
    """Raise InputError when a held-out voice is among ``paths`` (collection scenes call this)."""
    bad = [str(p) for p in paths
           if _av_key(p) in TEST_CLIPS or Path(p).name in TEST_SPEECH or _av_key(p) not in TRAIN_CLIPS]
    if bad:
        raise InputError(f"held-out (or unknown) voices in a collection scene: {bad}; "
                         "expected only speakerloc.selfsup.collect.TRAIN_CLIPS")


# ---------------------------------------------------------------------------------------------
# configuration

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


# ---------------------------------------------------------------------------------------------
# geometry: from a face box to a direction relative to a past head pose


def box_direction(box, camera: CameraConfig) -> tuple[float, float]:
    """Ego direction (azimuth, elevation) in degrees of a face box's centre, by the pinhole model.

    Parameters
    ----------
    box : (x, y, w, h)
        Pixels, origin top-left (a face on the robot's left is on the left of the image).
    camera : CameraConfig
        Image size (px) and field of view (deg); focal lengths ``(W/2)/tan(hfov/2)``, ``(H/2)/tan(vfov/2)``.
    """
    x, y, w, h = (float(v) for v in box)
    W, H = float(camera.width), float(camera.height)
    fx = (W / 2) / math.tan(math.radians(camera.hfov_deg) / 2)
    fy = (H / 2) / math.tan(math.radians(camera.vfov_deg) / 2)
    u, v = x + w / 2, y + h / 2
    dy, dz = (W / 2 - u) / fx, (H / 2 - v) / fy  # per unit depth along the optical axis
    return math.degrees(math.atan2(dy, 1.0)), math.degrees(math.atan2(dz, math.hypot(1.0, dy)))


def relative_direction(azimuth_ego: float, elevation_ego: float, pose_now: tuple[float, float],
                       pose_then: tuple[float, float]) -> tuple[float, float]:
    """A direction seen at head pose ``pose_now`` (pan, tilt), expressed in the head frame of
    ``pose_then``: (azimuth, elevation) in degrees, azimuth wrapped to (-180, 180]."""
    from ..world.scene import direction_vector, head_rotation, vector_direction

    v = head_rotation(*pose_now) @ direction_vector(azimuth_ego, elevation_ego)
    az, el, _ = vector_direction(head_rotation(*pose_then).T @ v)
    return float(wrap_deg(az)), float(el)


# ---------------------------------------------------------------------------------------------
# streaming buffers


class _AudioRing:
    """The last ``keep_s`` seconds of audio (at the evidence rate) and of the head track."""

    def __init__(self, sr: int, keep_s: float):
        self.sr, self.keep = int(sr), int(math.ceil(keep_s * sr))
        self.y = np.zeros((2, 0))
        self.t0 = 0.0
        self.track: deque = deque()

    def push(self, samples: np.ndarray, t0: float, track) -> None:
        end = self.t0 + self.y.shape[1] / self.sr
        if self.y.shape[1] == 0 or abs(t0 - end) > 1.5 / self.sr:
            self.y, self.t0 = np.zeros((2, 0)), float(t0)
        self.y = np.concatenate([self.y, samples], axis=1)
        drop = self.y.shape[1] - self.keep
        if drop > 0:
            self.y = self.y[:, drop:]
            self.t0 += drop / self.sr
        for hp in track:
            if not self.track or hp.t > self.track[-1][0]:
                self.track.append((float(hp.t), float(hp.pan_deg), float(hp.tilt_deg)))
        while len(self.track) > 2 and self.track[1][0] < self.t0:
            self.track.popleft()

    def chunk(self, t0: float, n: int) -> np.ndarray | None:
        a = int(round((t0 - self.t0) * self.sr))
        if a < 0 or a + n > self.y.shape[1]:
            return None
        return self.y[:, a : a + n].copy()

    def poses(self, t0: float, t1: float) -> np.ndarray:
        """Head poses (k, 2) sampled over [t0, t1] (the track's breakpoints, plus both ends)."""
        tr = np.asarray(self.track, dtype=np.float64)
        ts = np.r_[t0, tr[(tr[:, 0] > t0) & (tr[:, 0] < t1), 0], t1]
        return np.stack([np.interp(ts, tr[:, 0], tr[:, 1]), np.interp(ts, tr[:, 0], tr[:, 2])], axis=1)


class _EnergyGate:
    """Is this step louder than the background? Step energy against a running noise floor.

    The floor is a low percentile (10th) of the step energies heard so far (speech in turns
    leaves pauses, so the quietest steps are the background); a step is *loud* when it is more
    than ``threshold_db`` above it. The attention's own activity flag flickers inside words at
    low SNR in a reverberant room; this gate only has to say whether a talker is there at all.
    """

    def __init__(self, threshold_db: float, *, history: int = 300):
        self.threshold = 10 ** (float(threshold_db) / 10)
        self.e: deque = deque(maxlen=int(history))

    def update(self, y: np.ndarray) -> bool:
        e = float(np.mean(np.square(y)))
        self.e.append(e)
        if len(self.e) < 5:
            return True  # no floor yet: trust the attention's onset
        floor = float(np.percentile(np.asarray(self.e), 10))
        return e > floor * self.threshold


class _Significance:
    """Calibrated R_corr (:func:`speakerloc.sync.r_corr_env`) of a face over the last window.

    The Percept carries r only; the collector needs the calibrated p-value, so it keeps its own
    mouth-area buffers from the Observation's frames and reads the envelope off its audio ring.
    """

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self.mouth: dict[int, deque] = {}

    def push(self, frames) -> None:
        for fr in frames:
            for f in fr.faces:
                q = self.mouth.setdefault(int(f.track_id), deque())
                if not q or fr.t > q[-1][0]:
                    q.append((float(fr.t), float(f.mouth_area)))
        if frames:
            t_min = frames[-1].t - self.window_s
            for tid in list(self.mouth):
                q = self.mouth[tid]
                while q and q[0][0] < t_min:
                    q.popleft()
                if not q:
                    del self.mouth[tid]

    def test(self, track_id: int, ring: _AudioRing, t_end: float, *, since: float = -math.inf):
        """CorrResult of face ``track_id`` over the last window, using only samples after ``since``
        (s); None when fewer than 10 mouth samples or too little audio are available."""
        from ..audio.envelope import CUTOFF_HZ, ENV_RATE, hilbert_envelope
        from ..sync import r_corr_env

        q = self.mouth.get(int(track_id))
        arr = np.asarray([m for m in q if m[0] >= since], dtype=np.float64) if q else np.zeros((0, 2))
        if arr.shape[0] < 10:
            return None
        span = min(self.window_s, t_end - max(since, t_end - self.window_s))
        n = int(round((span + 0.2) * ring.sr))
        y = ring.y[:, -n:]
        if y.shape[1] < int(0.25 * ring.sr) or not np.any(y):
            return None
        t0 = t_end - y.shape[1] / ring.sr
        env, rate, off = hilbert_envelope(y, ring.sr, cutoff_hz=CUTOFF_HZ, rate=ENV_RATE)
        return r_corr_env(arr[:, 0], arr[:, 1], env, rate, t0 + off)


# ---------------------------------------------------------------------------------------------
# the collector


@dataclass(frozen=True, eq=False)
class Evidence:
    """One kept chunk and, once confirmed, its self-supervised label.

    Attributes
    ----------
    x : ndarray, shape (2, n)
        Binaural chunk at the evidence rate (channel 0 = left).
    t : float
        Time (s) of its first sample, on the robot's clock.
    pan_deg, tilt_deg : float
        Head pose while it was recorded.
    azimuth_deg, elevation_deg : float
        Label: direction of the fixated face relative to that pose (deg).
    labelled_id : int
        Track id of the fixated face (the person the label points at, as the robot tracks it).
    onset : int
        Index of the onset within the scene (chunks of one onset share it).
    """

    x: np.ndarray
    t: float
    pan_deg: float
    tilt_deg: float
    azimuth_deg: float = math.nan
    elevation_deg: float = math.nan
    labelled_id: int = -1
    onset: int = -1


#: Why evidence is dropped. Before it is kept: ``no_speech`` (the attention reported speech on
#: too few capture steps; counted per chunk the onset would have given), ``head_moved`` (the
#: head moved while a chunk was recorded). After it was kept (``kept == labelled + these``):
#: ``timeout`` (no fixation confirmed it in time), ``silence`` (the talk stopped before a
#: fixation), ``out_of_range`` (label beyond ``max_label_azimuth_deg``), ``inconsistent`` (the
#: chunk's own GCC-PHAT azimuth disagrees with the label, see ``consistency_deg``), ``end_of_run``.
DROP_REASONS = ("no_speech", "head_moved", "timeout", "silence", "out_of_range", "inconsistent",
                "end_of_run")
#: The reasons that apply to kept evidence.
DROPPED_AFTER_KEEP = ("timeout", "silence", "out_of_range", "inconsistent", "end_of_run")


@dataclass
class SceneResult:
    """What one run on a robot produced: labelled evidence and the counts.

    ``kept == len(labelled) + sum(dropped[r] for r in DROPPED_AFTER_KEEP)``.
    """

    labelled: list[Evidence] = field(default_factory=list)
    onsets: int = 0
    kept: int = 0
    dropped: dict = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    steps: int = 0
    seconds: float = 0.0
    #: Why the run ended early (the body's RobotError), None when it ran its course.
    error: str | None = None

    @property
    def n_dropped(self) -> int:
        return int(sum(self.dropped.values()))


def make_controller(spec: str = "scripted", *, seed: int = 0):
    """A controller from a name (``"scripted"``, ``"random"``) or a trained policy's path.

    Returns
    -------
    (controller, EnvConfig) : the env config fixes the step length, head steps and the state.
    """
    from ..rl.baselines import controllers
    from ..rl.env import EnvConfig

    if spec in controllers:
        return controllers[spec](seed), EnvConfig()
    from ..rl.policy import PolicyController

    p = None if spec in ("policy", "default") else spec
    if p is not None and not Path(p).exists():
        raise InputError(f"--policy {spec!r}: expected 'scripted', 'random', 'default' or the path of a "
                         "trained policy (run folder or model.pt)")
    ctl = PolicyController(p)
    return ctl, ctl.env_config


def collect_scene(robot, controller, *, config: CollectConfig = CollectConfig(), env_config=None,
                  perception=None, rng=None, t_offset: float = 0.0, max_seconds: float | None = None,
                  progress=None) -> SceneResult:
    """Run ``controller`` on ``robot`` and label the evidence of every speech onset.

    Only the Robot protocol is used (``read``, ``step_head``, ``move``, ``head``, ``camera``,
    ``limits``): no ground truth.

    Parameters
    ----------
    robot : Robot
    controller : Controller
        ``reset()``, ``act(state, percept) -> action`` (:mod:`speakerloc.rl.baselines`).
    config : CollectConfig
    env_config : EnvConfig, optional
        The controller's environment config (step length, head steps, state layout).
    perception : Perception, optional
        Built when omitted, from ``robot.sr`` when the body has one (the simulator), else from
        the first Observation's rate (a real body's rate is known only from its stream), with
        ``robot.head_model()`` when it has one.
    rng : numpy Generator or int, optional
        Exploration poses.
    t_offset : float
        Added to every recording time (the collection clock, see :data:`SCENE_T_STRIDE`).
    max_seconds : float, optional
        Stop after this much robot time (default: until a simulated robot's scene ends).
    progress : callable(seconds_done), optional

    Returns
    -------
    SceneResult
        ``error`` holds the RobotError of a body that stopped answering after the first step
        (the run then ends with what it labelled; a failure on the first read is raised).
    """
    from ..audio.io import resample
    from ..perception import Perception
    from ..rl.env import EnvConfig, StateStack, action_delta

    cfg = config
    ecfg = env_config if env_config is not None else EnvConfig()
    step_s = float(ecfg.step_s)
    rng = np.random.default_rng(rng)
    camera = robot.camera
    limits = robot.limits

    def build_perception(sr0: int):
        # The collector needs the attention (onsets, L) and the face boxes; the Percept's own R_corr is
        # not used (the calibrated test is done here), so its window is kept minimal.
        return Perception.for_body(int(sr0), robot=robot, env_config=ecfg, window_s=0.4)

    if perception is None and getattr(robot, "sr", None):
        perception = build_perception(int(robot.sr))
    # else: a real body's rate is known only from its stream; built at the first Observation
    if perception is not None:
        perception.reset()
    controller.reset()
    stack = StateStack(ecfg, limits)
    ring = _AudioRing(cfg.sr, keep_s=max(cfg.corr_window_s + 0.5, cfg.capture_s + step_s + 0.5))
    sig = _Significance(cfg.corr_window_s)
    n_chunk = int(round(cfg.chunk_s * cfg.sr))
    confirm_steps = max(1, int(math.ceil(cfg.confirm_s / step_s - 1e-9)))
    res = SceneResult()

    state = "idle"
    pending: list[Evidence] = []
    capture_t0 = capture_end = onset_t = 0.0
    capture_steps = capture_active = 0
    last_active_t = -math.inf
    vad = _EnergyGate(cfg.vad_db)
    gate = None
    if cfg.consistency_deg is not None:
        from ..audio.doa import make_localiser

        # the robot's own ear model (a calibration of the body, not ground truth)
        gate = make_localiser("gcc-phat", head_model=robot.head_model() if hasattr(robot, "head_model") else None,
                              sr=cfg.sr)
    fix_tid, fix_dirs = None, []
    explore_target, explore_stalls, prev_now = None, 0, None

    def budget() -> float:
        if max_seconds is not None:
            return max_seconds - res.seconds
        return float(getattr(robot, "remaining", math.inf))

    def drop(reason: str, n: int) -> None:
        res.dropped[reason] += n

    def start_explore(face_world: float | None = None) -> None:
        nonlocal explore_target, explore_stalls, state
        state = "idle"
        if cfg.explore:
            lo, hi = limits.yaw_min_deg, limits.yaw_max_deg
            pan = float(rng.uniform(lo, hi))
            if cfg.explore_mode == "edges":
                edge = hi if rng.random() < 0.5 else lo
                pan = float(edge - np.sign(edge) * rng.uniform(0.0, 0.3) * (hi - lo) / 2)
            if cfg.explore_mode == "away" and face_world is not None:
                # glance away from the face just confirmed (it often keeps talking): the next
                # onset is heard from 30-100 degrees off, where labels are rarest
                off = float(rng.uniform(30.0, 100.0))
                sides = [face_world - off, face_world + off]
                if rng.random() < 0.5:
                    sides.reverse()
                best = max(sides, key=lambda p: -abs(p - np.clip(p, lo, hi)))
                pan = float(np.clip(best, lo, hi))
            tilt = float(np.clip(rng.uniform(-cfg.explore_tilt_deg, cfg.explore_tilt_deg),
                                 limits.pitch_min_deg, limits.pitch_max_deg))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                robot.move(pan, tilt)
            explore_target, explore_stalls = (pan, tilt), 0

    while budget() >= step_s - 1e-9:
        try:
            obs = robot.read(step_s)
        except RobotError as exc:
            if res.steps == 0:
                raise
            # a body that went away (or stopped streaming) ends the run; what is labelled stays
            res.error = str(exc)
            break
        if perception is None:
            perception = build_perception(int(obs.audio.sr))
        res.steps += 1
        res.seconds += step_s
        if progress is not None:
            progress(step_s)
        y = np.asarray(obs.audio.samples, dtype=np.float64)
        if int(obs.audio.sr) != cfg.sr:
            y = resample(y, int(obs.audio.sr), cfg.sr)
        t_end = float(obs.audio.t0) + step_s
        ring.push(y, float(obs.audio.t0), obs.head_track or (obs.head,))
        sig.push(obs.frames)
        p = perception.update(obs)
        loud = vad.update(y)
        if loud:
            last_active_t = t_end
        s = stack.push(p)
        action = controller.act(s, p)
        now = (float(obs.head.pan_deg), float(obs.head.tilt_deg))
        still = prev_now is not None and max(abs(now[0] - prev_now[0]), abs(now[1] - prev_now[1])) < 0.05
        prev_now = now

        # --- the state machine --------------------------------------------------------------
        if state == "idle" and explore_target is not None:
            # a deliberate glance away: onsets are ignored until the head gets there
            if max(abs(now[0] - explore_target[0]), abs(now[1] - explore_target[1])) < 0.5:
                explore_target = None
            elif still:
                # stopped short of the glance: a real body's watchdog stops a neck that gets no
                # command for a while (YarpRobot, 1 s). Send it again; after a few tries, give
                # the glance up and listen from here rather than wait for ever.
                explore_stalls += 1
                if explore_stalls > 3:
                    explore_target = None
                else:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        robot.move(*explore_target)
            continue
        if state == "idle" and p.speech_onset:
            res.onsets += 1
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                robot.move(*now)  # stop and listen
            track = obs.head_track or (obs.head,)
            moved = max(abs(h.pan_deg - now[0]) + abs(h.tilt_deg - now[1]) for h in track)
            # the onset step itself is kept when the head was still during it
            capture_t0 = t_end - step_s if moved <= cfg.still_tol_deg else t_end
            capture_end = capture_t0 + cfg.capture_s
            capture_steps = capture_active = 0
            onset_t = t_end
            state = "capture"
            pending = []
        if state == "capture":
            capture_steps += 1
            capture_active += bool(loud)
            if t_end + 1e-9 >= capture_end and capture_active < cfg.min_active_share * capture_steps:
                # too few loud steps during the capture: not the evidence of a talker
                drop("no_speech", cfg.chunks_per_onset)
                start_explore()
                continue
            if t_end + 1e-9 >= capture_end:
                for k in range(cfg.chunks_per_onset):
                    a = capture_t0 + k * cfg.chunk_hop_s
                    x = ring.chunk(a, n_chunk)
                    if x is None:
                        continue
                    poses = ring.poses(a, a + cfg.chunk_s)
                    spread = float(np.max(np.ptp(poses, axis=0)))
                    if spread > cfg.still_tol_deg:
                        drop("head_moved", 1)
                        continue
                    m = poses.mean(axis=0)
                    pending.append(Evidence(x.astype(np.float32), a + t_offset, float(m[0]), float(m[1]),
                                            onset=res.onsets - 1))
                res.kept += len(pending)
                fix_tid, fix_dirs = None, []
                state = "seek" if pending else "idle"
                if not pending:
                    start_explore()
            else:
                continue  # hold the head still: the controller's action is not applied
        elif state == "seek":
            # fixation: the same centred face, significant R_corr, for confirm_s
            ok = False
            if p.centred and p.centre_face is not None and obs.frames:
                last = obs.frames[-1]
                face = next((f for f in last.faces if int(f.track_id) == p.centre_face), None)
                inside = face is not None and face.box[0] > 0 and face.box[1] > 0 and \
                    face.box[0] + face.box[2] < camera.width and face.box[1] + face.box[3] < camera.height
                if inside:
                    r = sig.test(p.centre_face, ring, t_end, since=capture_t0 + cfg.min_evidence_lead_s)
                    if r is not None and r.significant(cfg.alpha):
                        ok = True
                        if fix_tid != p.centre_face:
                            fix_tid, fix_dirs = p.centre_face, []
                        pose_f = _pose_at(obs, last.t)
                        fix_dirs.append(relative_direction(*box_direction(face.box, camera), pose_f, (0.0, 0.0)))
            if not ok:
                fix_tid, fix_dirs = None, []
            if fix_dirs and len(fix_dirs) >= confirm_steps:
                # the face's world direction: mean of the confirming frames (unit vectors)
                from ..world.scene import direction_vector, vector_direction

                v = np.mean([direction_vector(a, e) for a, e in fix_dirs], axis=0)
                az_w, el_w, _ = vector_direction(v)
                for ev in pending:
                    az, el = relative_direction(float(az_w), float(el_w), (0.0, 0.0), (ev.pan_deg, ev.tilt_deg))
                    if cfg.max_label_azimuth_deg is not None and abs(az) > cfg.max_label_azimuth_deg:
                        drop("out_of_range", 1)
                        continue
                    if gate is not None:
                        a_est = gate.locate(ev.x.astype(np.float64), cfg.sr).azimuth_ego_deg
                        fa, fe = float(mirror_to_front(az)), float(mirror_to_front(a_est))
                        if cfg.consistency_mode == "itd":  # as far apart as the gate's angle is at the front
                            bad = abs(math.sin(math.radians(fa)) - math.sin(math.radians(fe))) > \
                                math.sin(math.radians(cfg.consistency_deg))
                        else:
                            bad = abs(fa - fe) > cfg.consistency_deg
                        if bad:
                            drop("inconsistent", 1)
                            continue
                    res.labelled.append(Evidence(ev.x, ev.t, ev.pan_deg, ev.tilt_deg, az, el, int(fix_tid), ev.onset))
                pending = []
                start_explore(float(az_w))
                continue
            if t_end - onset_t > cfg.seek_timeout_s:
                drop("timeout", len(pending))
                pending = []
                start_explore()
                continue
            if t_end - last_active_t >= cfg.silence_drop_s:
                drop("silence", len(pending))
                pending = []
                start_explore()
                continue
        if state == "seek":  # idle: the head stays where it glanced, listening
            d_pan, d_tilt = action_delta(int(action), ecfg)
            if d_pan or d_tilt:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    robot.step_head(d_pan, d_tilt)
    if pending:
        drop("end_of_run", len(pending))
    return res


def _pose_at(obs, t: float) -> tuple[float, float]:
    tr = obs.head_track or (obs.head,)
    ts = np.array([h.t for h in tr])
    return (float(np.interp(t, ts, [h.pan_deg for h in tr])), float(np.interp(t, ts, [h.tilt_deg for h in tr])))


# ---------------------------------------------------------------------------------------------
# simulated scenes and the whole run


def collection_scene(seed: int, config: CollectConfig = CollectConfig()):
    """A simulated collection scene (training voices only) and the head's start pose.

    Returns
    -------
    (Scene, pan0_deg, tilt0_deg)
    """
    from ..world.scene import make_scene

    cfg = config
    rng = np.random.default_rng([int(seed), 0xC011EC7])
    pool = training_clips()
    n = int(rng.integers(cfg.n_talkers[0], cfg.n_talkers[1] + 1))
    clips = [pool[k] for k in rng.permutation(len(pool))[:n]]
    check_training_voices(clips)
    scene = make_scene(
        n, duration_s=cfg.scene_s, seed=int(rng.integers(2**31 - 1)), rt60_s=cfg.rt60_s, snr_db=cfg.snr_db,
        clips=clips, span_deg=cfg.span_deg, min_separation_deg=cfg.min_separation_deg, turn_s=cfg.turn_s,
        pause_s=cfg.pause_s, p_overlap=cfg.p_overlap, sr=cfg.sr,
    )
    return scene, float(rng.uniform(-45.0, 45.0)), 0.0


def head_name(head) -> str:
    """Dataset head name: ``"icub-free-field"`` or the SOFA file's name."""
    return "icub-free-field" if str(head) == "icub" else Path(str(head)).name


def _write_log(folder: Path, log: dict) -> None:
    write_json(folder / LOG_NAME, log)


def _read_log(folder: Path) -> dict:
    p = folder / LOG_NAME
    if p.exists():
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError:
            pass
    return {}


def run_scene(k: int, *, seed: int, config: CollectConfig, head, controller, env_config, robot_factory=None,
              progress=None):
    """Run collection scene ``k`` of ``seed`` to its end: ``(SceneResult, truth)``.

    The one code path of serial and parallel collection (:func:`collect`, :func:`scene_task`).
    ``truth`` is the simulator's truth for the labels (quality metadata only).
    """
    from ..robot.sim import SimRobot
    from .quality import attach_truth

    scene, pan0, tilt0 = collection_scene(int(seed) * 100_003 + k, config)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = (robot_factory(scene, str(head), pan0, tilt0, config) if robot_factory
                 else SimRobot(scene, head=str(head), pan_deg=pan0, tilt_deg=tilt0))
    try:
        r = collect_scene(robot, controller, config=config, env_config=env_config,
                          rng=np.random.default_rng([int(seed), k, 7]), t_offset=k * SCENE_T_STRIDE,
                          progress=(lambda s: progress({"seconds": s})) if progress else None)
        truth = attach_truth(robot, r.labelled, sr=config.sr, t_offset=k * SCENE_T_STRIDE)
    finally:
        robot.close()
    return r, truth


_WORKER_CONTROLLERS: dict = {}


def scene_task(item) -> tuple:
    """``run_scene`` on a worker from ``(k, spec)``; spec = seed, config dict, policy, head.

    The controller is built once per worker process and reset at every scene (as in the
    serial run, whose controllers do not carry state across scenes).
    """
    k, spec = item
    key = (spec["policy"], spec["seed"])
    if key not in _WORKER_CONTROLLERS:
        _WORKER_CONTROLLERS.clear()
        _WORKER_CONTROLLERS[key] = make_controller(spec["policy"], seed=spec["seed"])
    controller, ecfg = _WORKER_CONTROLLERS[key]
    return run_scene(int(k), seed=spec["seed"], config=CollectConfig.from_dict(spec["config"]), head=spec["head"],
                     controller=controller, env_config=ecfg)


def collect(
    out,
    *,
    samples: int,
    head="icub",
    config: CollectConfig = CollectConfig(),
    policy: str = "scripted",
    seed: int = 0,
    resume: bool = False,
    overwrite: bool = False,
    max_scenes: int | None = None,
    progress=None,
    robot_factory=None,
    robot="sim",
    prefix: str = "/icub",
    host: str | None = None,
    port: int | None = None,
    transport: str = "auto",
    timeout: float = 2.0,
    face_detector="dlib",
    seconds: float | None = None,
    segment_s: float = 30.0,
    scene_map=None,
    yarp_options: dict | None = None,
) -> dict:
    """Collect ``samples`` self-labelled samples into the dataset ``out`` (simulated scenes or a body).

    With ``robot="yarp"`` (or a ready Robot object) the same collector runs on a real body
    instead: see :func:`_collect_body` (no scenes, no ground truth, label quality null with
    its reason). What follows describes the simulated run (``robot="sim"``).

    Scene ``k`` is drawn from ``(seed, k)`` (:func:`collection_scene`); each is run to its end by
    :func:`collect_scene`, its labels get the simulator's truth attached for quality only
    (:func:`speakerloc.selfsup.quality.attach_truth`), and its samples are committed to the
    dataset as one shard (a crash loses at most the scene under way). ``resume`` continues an
    interrupted dataset after its last committed scene, with the configuration stored in it.

    Parameters
    ----------
    out : path
        Dataset folder (:class:`speakerloc.selfsup.dataset.Dataset`).
    samples : int
        Stop once the dataset holds at least this many labelled samples.
    head : "icub" or SOFA path
        Simulated ears: the free-field pair in the room, or a measured set plus image-source
        reflections (:func:`speakerloc.world.acoustics.make_renderer`).
    policy : str
        ``"scripted"``, ``"random"``, ``"default"`` (the shipped policy) or a trained policy's path.
    robot_factory : callable(scene, head, pan0, tilt0, config) -> Robot, optional
        Default: a :class:`~speakerloc.robot.sim.SimRobot` (tests wrap it).
    progress : callable(event: dict), optional
        Called after every step (``{"seconds": s}``) and every scene (``{"scene": k, "n": len}``).
    robot : {"sim", "yarp"} or Robot
        ``"sim"``: simulated scenes (above). ``"yarp"``: the iCub over YARP, built by
        :func:`speakerloc.robot.factory.make_robot` from ``prefix``, ``host``, ``port``, ``transport``,
        ``timeout`` and ``face_detector``. A Robot object: that body (only its Robot protocol is
        used; it is closed at the end, like the YARP one).
    seconds : float, optional
        Body only: stop after this much robot time (default: at ``samples`` or Ctrl-C).
    segment_s : float
        Body only: labels are committed every ``segment_s`` seconds of robot time (a crash or
        Ctrl-C loses at most the segment under way).
    scene_map : callable(fn, items) -> iterator, optional
        Simulated scenes only: runs ``fn`` (:func:`scene_task`) over the scenes' items elsewhere
        and yields the results in the items' order (:func:`speakerloc.parallel.ray_map` spreads
        them over Ray workers); the dataset is then the serial one for the same seed. Not with
        ``policy="random"`` (its generator runs across scenes). Default: serial, in this process.

    Returns
    -------
    dict
        Counts (onsets, kept, labelled, dropped by reason), label quality
        (:func:`speakerloc.selfsup.quality.label_quality`) and where the dataset is.
    """
    from .dataset import Dataset
    from .quality import label_quality

    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise InputError(f"samples must be a positive integer, got {samples!r}")
    if not (isinstance(robot, str) and robot == "sim"):
        return _collect_body(out, samples=samples, body=robot, config=config, policy=policy, seed=seed,
                             resume=resume, overwrite=overwrite, progress=progress, prefix=prefix, host=host,
                             port=port, transport=transport, timeout=timeout, face_detector=face_detector,
                             seconds=seconds, segment_s=segment_s, yarp_options=yarp_options)
    out = Path(out)
    hname = head_name(head)
    mic = MIC_DISTANCE_M if hname == "icub-free-field" else 0.15
    if resume:
        if not (out / "meta.json").exists():
            raise InputError(f"--resume: {out} is not a dataset folder (no meta.json); start without --resume")
        ds = Dataset.open(out, "a", commit_every=1 << 30, fsync=False)
        meta = ds.metadata
        stored = dict(meta.config)
        if stored.get("kind") != "self-supervised collection":
            ds.close()
            raise InputError(f"--resume: {out} was not written by `speakerloc collect`")
        if meta.head != hname:
            ds.close()
            raise InputError(f"--resume: {out} was collected with head {meta.head!r}, not {hname!r}")
        config = CollectConfig.from_dict(stored["collect"])
        seed, policy = int(stored["seed"]), str(stored["policy"])
        log = _read_log(out)
        t = ds.arrays(fields=("t",))["t"]
        next_scene = int(t.max() // SCENE_T_STRIDE) + 1 if t.size else 0
        next_scene = max(next_scene, int(log.get("next_scene", 0)))
    else:
        if out.exists() and not overwrite:
            raise InputError(f"{out} already exists; pass --resume to continue it or --overwrite to replace it")
        # bad scene settings fail here, before an empty dataset is left on disk
        first_room = collection_scene(int(seed) * 100_003, config)[0].room
        if first_room.rt60_s > 0:
            from ..world.acoustics import room_absorption

            room_absorption(first_room)
        cfg_json = {"kind": "self-supervised collection", "collect": config.to_dict(), "seed": int(seed),
                    "policy": str(policy), "head": str(head),
                    "voices": {"train_clips": list(TRAIN_CLIPS), "test_clips": list(TEST_CLIPS),
                               "test_speech": list(TEST_SPEECH)}}
        ds = Dataset.create(out, sr=config.sr, head=hname, mic_distance_m=mic, label_source="self-supervised",
                            config=cfg_json, n_samples=int(round(config.chunk_s * config.sr)),
                            commit_every=1 << 30, fsync=False, overwrite=overwrite)
        log, next_scene = {}, 0
    counts = {k: int(log.get(k, 0)) for k in ("onsets", "kept", "labelled", "scenes")}
    dropped = dict.fromkeys(DROP_REASONS, 0)
    dropped.update({k: int(v) for k, v in log.get("dropped", {}).items()})
    seconds = float(log.get("seconds", 0.0))
    k = next_scene
    stop = None if max_scenes is None else next_scene + int(max_scenes)
    if scene_map is not None:
        if policy == "random":
            raise InputError("the random policy's generator runs across scenes, so its scenes cannot run "
                             "apart; collect with it serially (one worker)")
        if robot_factory is not None:
            raise InputError("a robot_factory runs in this process only; collect with it serially")
        # Scenes run ahead wherever scene_map sends them and come back in scene order; each is
        # committed here as one shard, so the dataset is the serial one and a lost worker loses
        # only its uncommitted scene.
        spec = {"seed": int(seed), "config": config.to_dict(), "policy": str(policy), "head": str(head)}
        scenes = scene_map(scene_task, ((j, spec) for j in range(k, stop if stop is not None else 1 << 62)))
    else:
        controller, ecfg = make_controller(policy, seed=seed)
        scenes = (run_scene(j, seed=seed, config=config, head=head, controller=controller, env_config=ecfg,
                            robot_factory=robot_factory, progress=progress)
                  for j in range(k, stop if stop is not None else 1 << 62))
    try:
        while len(ds) < samples and (stop is None or k < stop):
            r, truth = next(scenes)
            if r.labelled:
                ds.extend(np.stack([e.x for e in r.labelled]), [e.azimuth_deg for e in r.labelled],
                          [e.elevation_deg for e in r.labelled], pan_deg=[e.pan_deg for e in r.labelled],
                          tilt_deg=[e.tilt_deg for e in r.labelled], t=[e.t for e in r.labelled],
                          truth=truth)
                ds.commit()
            counts["onsets"] += r.onsets
            counts["kept"] += r.kept
            counts["labelled"] += len(r.labelled)
            counts["scenes"] += 1
            seconds += r.seconds
            for key, v in r.dropped.items():
                dropped[key] += v
            k += 1
            _write_log(out, {**counts, "dropped": dropped, "seconds": seconds, "next_scene": k})
            if progress is not None:
                progress({"scene": k, "n": len(ds)})
    finally:
        scenes.close()
        ds.close()
    q = label_quality(out)
    return {"dataset": str(out), "head": hname, "sr": config.sr, "samples": len(Dataset.open(out, "r")),
            **counts, "dropped": int(sum(dropped.values())), "dropped_by_reason": dropped,
            "simulated_seconds": round(seconds, 1), "quality": q}


#: What the label-quality fields say on a body without ground truth.
NO_TRUTH_REASON = ("no ground truth on a real robot: the labels are self-supervised only "
                   "(label quality needs a simulated run)")


def body_head_name(body, prefix: str = "/icub") -> str:
    """Dataset head name of a body: ``"icub-yarp:<prefix>"``, or ``"body:<class name>"``."""
    if isinstance(body, str):
        if body != "yarp":
            raise InputError(f"robot {body!r}: expected 'sim', 'yarp' or a Robot object")
        return f"icub-yarp:{prefix}"
    return f"body:{type(body).__name__}"


def _collect_body(out, *, samples: int, body, config: CollectConfig, policy: str, seed: int, resume: bool,
                  overwrite: bool, progress, prefix: str, host, port, transport: str, timeout: float,
                  face_detector, seconds: float | None, segment_s: float,
                  yarp_options: dict | None = None) -> dict:
    """:func:`collect` on a body (``"yarp"`` or a Robot object): self-labelling without truth.

    :func:`collect_scene` runs in segments of ``segment_s`` seconds of robot time; each
    segment's labels are committed as one shard (an onset still waiting for its fixation at a
    segment's end is counted ``end_of_run``). The evidence is stored at the rate the body's
    sound stream has (read once before the dataset is created; the collector resamples to it if
    the stream changes across sessions). No truth is attached: the quality fields are null,
    with ``reason``. The body is closed at the end whatever happens (Ctrl-C, errors): closing a
    YarpRobot stops the neck. Ctrl-C ends the run cleanly (``interrupted``), keeping every
    committed segment; ``resume`` continues the dataset with its stored configuration.
    """
    from dataclasses import replace

    from .dataset import Dataset
    from .quality import label_quality

    out = Path(out)
    hname = body_head_name(body, prefix)
    if seconds is not None and not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > 0):
        raise InputError(f"seconds must be a positive number of robot seconds, got {seconds!r}")
    if not (isinstance(segment_s, (int, float)) and math.isfinite(segment_s) and segment_s > 0):
        raise InputError(f"segment_s must be a positive number of seconds, got {segment_s!r}")
    stored = None
    if resume:
        if overwrite:
            raise InputError("resume and overwrite exclude each other")
        if not (out / "meta.json").exists():
            raise InputError(f"--resume: {out} is not a dataset folder (no meta.json); start without --resume")
        from .dataset import read_metadata

        meta = read_metadata(out)
        stored = dict(meta.config)
        if stored.get("kind") != "self-supervised collection":
            raise InputError(f"--resume: {out} was not written by `speakerloc collect`")
        if meta.head != hname:
            raise InputError(f"--resume: {out} was collected with head {meta.head!r}, not {hname!r}")
        config = CollectConfig.from_dict(stored["collect"])
        seed, policy = int(stored["seed"]), str(stored["policy"])
    elif out.exists() and not overwrite:
        raise InputError(f"{out} already exists; pass --resume to continue it or --overwrite to replace it")
    controller, ecfg = make_controller(policy, seed=seed)  # a bad policy fails before the body moves
    if isinstance(body, str):
        from ..robot.factory import make_robot

        robot = make_robot("yarp", prefix=prefix, host=host, port=port, transport=transport, timeout=timeout,
                           face_detector=face_detector, **(yarp_options or {}))
    else:
        robot = body
    ds = None
    interrupted, error = False, None
    try:
        if resume:
            ds = Dataset.open(out, "a", commit_every=1 << 30, fsync=True)
            log = _read_log(out)
        else:
            probe = robot.read(float(ecfg.step_s))  # the stream's rate: the evidence is stored at it
            config = replace(config, sr=int(probe.audio.sr))
            cfg_json = {"kind": "self-supervised collection", "collect": config.to_dict(), "seed": int(seed),
                        "policy": str(policy), "head": hname, "robot": "yarp" if isinstance(body, str) else hname,
                        "prefix": prefix if isinstance(body, str) else None, "stream_sr": int(probe.audio.sr),
                        "quality": None, "quality_reason": NO_TRUTH_REASON,
                        "voices": {"train_clips": list(TRAIN_CLIPS), "test_clips": list(TEST_CLIPS),
                                   "test_speech": list(TEST_SPEECH)}}
            ds = Dataset.create(out, sr=config.sr, head=hname, mic_distance_m=MIC_DISTANCE_M,
                                label_source="self-supervised", config=cfg_json,
                                n_samples=int(round(config.chunk_s * config.sr)), commit_every=1 << 30,
                                fsync=True, overwrite=overwrite)
            log = {}
        counts = {k: int(log.get(k, 0)) for k in ("onsets", "kept", "labelled", "segments")}
        dropped = dict.fromkeys(DROP_REASONS, 0)
        dropped.update({k: int(v) for k, v in log.get("dropped", {}).items()})
        total_s = float(log.get("seconds", 0.0))
        done = 0.0  # robot seconds in this session
        step_s = float(ecfg.step_s)
        k = counts["segments"]
        try:
            while len(ds) < samples:
                seg = segment_s if seconds is None else min(segment_s, seconds - done)
                if seg < step_s - 1e-9:
                    break
                r = collect_scene(robot, controller, config=config, env_config=ecfg,
                                  rng=np.random.default_rng([int(seed), k, 7]), max_seconds=seg,
                                  progress=(lambda s: progress({"seconds": s})) if progress else None)
                if r.labelled:
                    ds.extend(np.stack([e.x for e in r.labelled]), [e.azimuth_deg for e in r.labelled],
                              [e.elevation_deg for e in r.labelled], pan_deg=[e.pan_deg for e in r.labelled],
                              tilt_deg=[e.tilt_deg for e in r.labelled], t=[e.t for e in r.labelled])
                    ds.commit()
                counts["onsets"] += r.onsets
                counts["kept"] += r.kept
                counts["labelled"] += len(r.labelled)
                counts["segments"] += 1
                done += r.seconds
                total_s += r.seconds
                for key, v in r.dropped.items():
                    dropped[key] += v
                k += 1
                _write_log(out, {**counts, "dropped": dropped, "seconds": total_s})
                if progress is not None:
                    progress({"scene": k, "n": len(ds)})
                if r.error is not None:
                    error = r.error
                    break
        except KeyboardInterrupt:
            interrupted = True  # the committed segments stay; the one under way is lost
    finally:
        try:
            robot.close()  # stops the head
        finally:
            if ds is not None:
                ds.close()
    q = {**label_quality(out), "reason": NO_TRUTH_REASON}
    return {"dataset": str(out), "robot": "yarp" if isinstance(body, str) else hname, "head": hname,
            "sr": config.sr, "samples": len(Dataset.open(out, "r")), **counts,
            "dropped": int(sum(dropped.values())), "dropped_by_reason": dropped,
            "robot_seconds": round(done, 1), "total_robot_seconds": round(total_s, 1),
            "interrupted": interrupted, "error": error, "quality": q}
