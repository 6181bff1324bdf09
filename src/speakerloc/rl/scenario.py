"""Episodes for the head policy: who sits where, who talks when, where the head starts.

One :class:`ScenarioConfig` describes a *distribution* of episodes; :func:`draw_episode` draws
one :class:`EpisodeSpec` from a seed. The fast (training) and full (evaluation) fidelities read
the same spec: the fast world simulates it directly (geometry, turns, no audio), the full world
builds a :class:`~speakerloc.world.scene.Scene` with real voices and faces at exactly these
places and with exactly these turns (:func:`build_scene`).

The hard cases of the issue are all in the default training mixture:

- the talker out of view at the start (the head starts anywhere in its yaw range, people
  anywhere within ±``span_deg``; the camera sees ±35.5°);
- behind the head in the ego frame at the start (head at -40°, talker at +60° -> ego 100°, where
  a two-microphone head hears the front mirror, 80°);
- several faces of which one talks (``p_silent_face``);
- speaker changes mid-episode (turn-taking, 2-3 talkers);
- a talking radio with no face (``p_radio``), always on, behind or beside the head.

With neck yaw ±45° and a 71° camera, people within about ±80° world azimuth can be *seen*, but
a face is *centred* only when it falls in the face grid's centre cells (the central quarter of
the image width: about ±10° of ego azimuth), so only people within about ±55° can ever be
centred. Faces are therefore placed within ±``span_deg`` = 55° (and at elevations the centre
rows reach with the head level), so that every episode can be solved; "behind the head" stays
possible (head at -45°, talker at +55° -> ego 100°).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..angles import wrap_deg
from ..config import HeadConfig
from ..data import noise_files, speech_files
from ..errors import InputError
from ..world.random_scene import spread_azimuths
from ..world.scene import Person, Room, Scene, Turn, draw_turns
from ..world.voices import available_clips, load_noise, load_talker, load_voice


@dataclass(frozen=True)
class ScenarioConfig:
    """A distribution of episodes.

    Attributes
    ----------
    duration_s : float
        Episode length (s).
    n_talkers : (int, int)
        Inclusive range of talking faces that take turns.
    p_silent_face : float
        Probability of one extra face that never talks.
    p_radio : float
        Probability of one faceless source that talks all the time (behind or beside the head).
    span_deg : float
        Faces are placed within ±``span_deg`` world azimuth, at least ``min_separation_deg`` apart.
    turn_s, pause_s : (float, float)
        Turn and pause lengths (s), uniform.
    p_overlap : float
        Probability that the next turn starts before the current one ends.
    first_turn_s : (float, float)
        Start of the first turn (s).
    rt60_s : float
        Reverberation time (s) of the full-fidelity room.
    snr_db : float or None
        Talker-to-noise ratio (dB) of the full-fidelity scene.
    """

    duration_s: float = 12.0
    n_talkers: tuple[int, int] = (2, 3)
    p_silent_face: float = 0.25
    p_radio: float = 0.15
    span_deg: float = 55.0
    min_separation_deg: float = 25.0
    turn_s: tuple[float, float] = (2.5, 6.0)
    pause_s: tuple[float, float] = (0.3, 1.2)
    p_overlap: float = 0.15
    first_turn_s: tuple[float, float] = (0.3, 1.0)
    rt60_s: float = 0.3
    snr_db: float | None = 10.0

    def __post_init__(self):
        lo, hi = self.n_talkers
        if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi):
            raise InputError(f"n_talkers must be a range (lo, hi) with 1 <= lo <= hi, got {self.n_talkers}")
        for k in ("p_silent_face", "p_radio", "p_overlap"):
            v = getattr(self, k)
            if not 0.0 <= v <= 1.0:
                raise InputError(f"{k} must be a probability in [0, 1], got {v}")
        if not (math.isfinite(self.duration_s) and self.duration_s >= 2.0):
            raise InputError(f"duration_s must be >= 2 s, got {self.duration_s}")
        if not 0 < self.span_deg <= 90:
            raise InputError(f"span_deg must be in (0, 90], got {self.span_deg}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ScenarioConfig:
        d = dict(d)
        for k in ("n_talkers", "turn_s", "pause_s", "first_turn_s"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)


#: Named distributions. ``"train"``: the hard-case mixture; ``"eval"``: the issue's evaluation
#: (2-3 people with turn-taking, RT60 0.3 s, SNR 10 dB); ``"hard"``: every episode has a silent
#: face or a radio.
PRESETS: dict[str, ScenarioConfig] = {
    "train": ScenarioConfig(),
    "eval": ScenarioConfig(p_silent_face=0.0, p_radio=0.0),
    "hard": ScenarioConfig(p_silent_face=0.6, p_radio=0.5),
}


def preset(name_or_cfg) -> ScenarioConfig:
    """A :class:`ScenarioConfig` from a preset name (or passed through)."""
    if isinstance(name_or_cfg, ScenarioConfig):
        return name_or_cfg
    if name_or_cfg not in PRESETS:
        raise InputError(f"unknown scenario {name_or_cfg!r}; expected one of {sorted(PRESETS)}")
    return PRESETS[name_or_cfg]


@dataclass(frozen=True)
class PersonSpec:
    """One person of an episode: world direction (deg, + left / + up), distance (m), kind."""

    azimuth_deg: float
    elevation_deg: float
    distance_m: float
    mode: str  # "turns", "silent" or "continuous"
    has_face: bool


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: people, turns ``(person, start, end)`` in s, initial head pose, seed."""

    seed: int
    duration_s: float
    people: tuple[PersonSpec, ...]
    turns: tuple[tuple[int, float, float], ...]
    pan0_deg: float
    tilt0_deg: float = 0.0
    rt60_s: float = 0.3
    snr_db: float | None = 10.0
    extra: dict = field(default_factory=dict)

    def speaking(self, t: float) -> np.ndarray:
        """Bool (people,): who makes sound at ``t`` (s)."""
        out = np.array([p.mode == "continuous" for p in self.people], dtype=bool)
        for i, a, b in self.turns:
            if a <= t < b:
                out[i] = True
        return out


def draw_episode(seed: int, cfg: ScenarioConfig | str = "train", *, pan_limits=None) -> EpisodeSpec:
    """Draw one episode from a seed (same seed, same episode).

    Returns
    -------
    EpisodeSpec
        Talking faces first (mode ``"turns"``), then an optional silent face, then an optional radio.
    """
    cfg = preset(cfg)
    rng = np.random.default_rng([int(seed), 0x5EED])
    n_talk = int(rng.integers(cfg.n_talkers[0], cfg.n_talkers[1] + 1))
    n_silent = int(rng.random() < cfg.p_silent_face)
    n_radio = int(rng.random() < cfg.p_radio)
    n_faces = n_talk + n_silent
    az = spread_azimuths(n_faces, rng, span=cfg.span_deg, min_sep=cfg.min_separation_deg)
    az = [az[k] for k in rng.permutation(n_faces)]
    people = [
        PersonSpec(float(az[k]), float(rng.uniform(-5.0, 8.0)), float(rng.uniform(1.0, 2.0)),
                   "turns" if k < n_talk else "silent", True)
        for k in range(n_faces)
    ]
    for _ in range(n_radio):
        people.append(PersonSpec(float(wrap_deg(rng.uniform(100.0, 260.0))), 0.0,
                                 float(rng.uniform(1.0, 2.0)), "continuous", False))
    start = float(rng.uniform(*cfg.first_turn_s))
    raw = draw_turns(n_talk, cfg.duration_s, rng, turn_s=cfg.turn_s, pause_s=cfg.pause_s,
                     p_overlap=cfg.p_overlap, start_s=start)
    if pan_limits is None:  # the neck's range
        pan_limits = (HeadConfig().yaw_min_deg, HeadConfig().yaw_max_deg)
    pan0 = float(rng.uniform(*pan_limits))
    return EpisodeSpec(
        seed=int(seed), duration_s=float(cfg.duration_s), people=tuple(people),
        turns=tuple((int(w), float(a), float(b)) for w, a, b in raw), pan0_deg=pan0,
        rt60_s=cfg.rt60_s, snr_db=cfg.snr_db,
    )


def build_scene(spec: EpisodeSpec, *, seed_offset: int = 0, cache_dir=None):
    """The full-fidelity :class:`~speakerloc.world.scene.Scene` of an episode spec.

    Real talking-face clips (``shared/data/av``) give the talkers and the silent face, a real
    speech recording the radio, real noise the background; their choice is drawn from the seed.
    The extra faces' positions and the turns are exactly the spec's.
    """
    rng = np.random.default_rng([int(spec.seed) + int(seed_offset), 0xACE])
    pool = available_clips()
    faces = [p for p in spec.people if p.has_face]
    if len(faces) > len(pool):
        raise InputError(f"{len(faces)} faces asked for but only {len(pool)} real clips are available")
    chosen = [pool[k] for k in rng.permutation(len(pool))[: len(faces)]]
    speech = speech_files()
    people, k_face = [], 0
    for i, p in enumerate(spec.people):
        if p.has_face:
            tal = load_talker(chosen[k_face], cache_dir=cache_dir)
            k_face += 1
        else:
            tal = load_voice(speech[int(rng.integers(len(speech)))])
        people.append(Person(f"{tal.name}#{i}", p.azimuth_deg, p.elevation_deg, p.distance_m, tal,
                             p.has_face, p.mode))
    offset = {i: float(rng.uniform(0, 5.0)) for i in range(len(people))}
    turns = []
    for i, a, b in spec.turns:
        turns.append(Turn(i, a, b, offset[i]))
        offset[i] += b - a
    room = Room((6.0, 5.0, 3.0), float(spec.rt60_s))
    head_pos = (2.4, 2.5, 1.2)
    noise, offs = (), ()
    if spec.snr_db is not None:
        noise = tuple(load_noise(p) for p in noise_files())
        offs = tuple((int(r), int(rng.integers(0, noise[int(r)].size)))
                     for r in rng.integers(0, len(noise), size=8))
    return Scene(room, head_pos, tuple(people), tuple(turns), float(spec.duration_s), int(spec.seed),
                 snr_db=spec.snr_db, noise=noise, noise_offsets=offs)
