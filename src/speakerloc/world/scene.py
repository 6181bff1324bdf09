"""The scene: a room, the robot's head in it, and people who take turns speaking.

Geometry: the room is a shoebox ``[0, Lx] × [0, Ly] × [0, Lz]`` (m). The head's centre sits at
``head_position``; at rest (pan 0, tilt 0) it looks along +x, +y is its LEFT and +z is up. A
person's position is given from the head centre: ``azimuth_world`` (deg, + left, in the room's
frame = ego azimuth at pan 0), ``elevation_world`` (deg, + up) and ``distance_m``.

People are of five kinds (``Person.mode``):

``"turns"``       takes part in the conversation (face and real voice, or a voice without face).
``"continuous"``  speaks all the time (a radio: concatenated real speech).
``"silent"``      a face that never speaks: a listener (the clip's own quiet stretches, in time
                  order, :func:`speakerloc.world.voices.listener_track`).
``"muted"``       a face on a muted screen: its mouth talks all the time (the clip's real talking
                  track), its voice is never rendered.
``"whisper"``     someone whispering to a neighbour: a talking mouth in bursts of its own (not part of
                  the conversation) with the real voice far below the room level
                  (``Person.level_db``, :data:`WHISPER_DB` by default).

The last two are *talkers nobody hears*: :meth:`Scene.speaking` (the truth of who is talking, for
labels and rewards) leaves them out, :meth:`Scene.talking` (whose mouth moves with speech) has them.

The turn schedule is drawn once from the scene's seed: turns of ``turn_s`` seconds, separated by
pauses, and with probability ``p_overlap`` the next talker starts before the current one ends.
Everything here is cheap and audio-free: :meth:`Scene.state` tells who speaks and where every
person is (world and ego directions) for any time and head pose, which is what a fast RL
training mode needs. A scene drawn from a seed is :func:`speakerloc.world.random_scene.make_scene`;
rendering lives in :mod:`speakerloc.world.acoustics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..audio.headmodel import wrap_deg
from ..config import SR
from ..errors import InputError
from ..vision.mouth import mouth_area as lm_area
from .geometry import direction_vector, head_rotation, vector_direction
from .voices import Talker

#: Fade (s) at the start and end of every turn, so a voice never starts or stops with a click.
TURN_FADE_S = 0.01
#: Level (dB re a normal voice, before distance) of a whisperer: with the default 20 dB SNR it is
#: 10 dB below the room's noise, heard by nobody across the room.
WHISPER_DB = -30.0
#: A face settles from its last spoken frame into the listener over this long (s) after a turn, and
#: leaves it for its first spoken frame over this long before the next one (the mouth closes after
#: the last word and prepares the first), instead of jumping there in one frame.
EDGE_S = 0.2
#: Kinds of people (see the module docstring).
MODES = ("turns", "continuous", "silent", "muted", "whisper")


@dataclass(frozen=True)
class Room:
    """A shoebox room: ``size_m`` (Lx, Ly, Lz) in metres and reverberation time ``rt60_s`` (0 = anechoic)."""

    size_m: tuple[float, float, float] = (6.0, 5.0, 3.0)
    rt60_s: float = 0.0

    def __post_init__(self):
        s = tuple(float(v) for v in self.size_m)
        if len(s) != 3 or not all(math.isfinite(v) and v > 0.5 for v in s):
            raise InputError(f"room size must be 3 lengths > 0.5 m, got {self.size_m}")
        if not (math.isfinite(self.rt60_s) and 0.0 <= self.rt60_s <= 2.0):
            raise InputError(f"rt60_s must be in [0, 2] s (0 = anechoic), got {self.rt60_s}")
        object.__setattr__(self, "size_m", s)


@dataclass(frozen=True, eq=False)
class Person:
    """Someone (or something) in the scene.

    Attributes
    ----------
    name : str
    azimuth_deg, elevation_deg : float
        Direction from the head centre in the room frame (deg; azimuth + left, elevation + up).
    distance_m : float
        Distance from the head centre (m).
    talker : Talker or None
        The real voice (and mouth track when it has a face); ``None`` for a silent face.
    has_face : bool
        Whether the camera can see a face (a talker without mouth track cannot have one).
    mode : str
        One of :data:`MODES`: ``"turns"``, ``"continuous"``, ``"silent"``, ``"muted"`` or ``"whisper"``.
    level_db : float
        Voice level (dB) relative to a normal voice (:data:`~speakerloc.world.voices.LEVEL_RMS`);
        ``None`` means 0 dB, or :data:`WHISPER_DB` for a whisperer.
    """

    name: str
    azimuth_deg: float
    elevation_deg: float
    distance_m: float
    talker: Talker | None = None
    has_face: bool = True
    mode: str = "turns"
    level_db: float | None = None

    def __post_init__(self):
        for k in ("azimuth_deg", "elevation_deg", "distance_m"):
            if not math.isfinite(float(getattr(self, k))):
                raise InputError(f"person {self.name!r}: {k} must be finite, got {getattr(self, k)}")
        if not self.distance_m > 0.3:
            raise InputError(f"person {self.name!r}: distance_m must be > 0.3 m, got {self.distance_m}")
        if not -90.0 <= self.elevation_deg <= 90.0:
            raise InputError(f"person {self.name!r}: elevation_deg must be in [-90, 90], got {self.elevation_deg}")
        if self.mode not in MODES:
            raise InputError(f"person {self.name!r}: mode must be one of {', '.join(MODES)}; got {self.mode!r}")
        if self.level_db is None:
            object.__setattr__(self, "level_db", WHISPER_DB if self.mode == "whisper" else 0.0)
        if not (math.isfinite(float(self.level_db)) and float(self.level_db) <= 20.0):
            raise InputError(f"person {self.name!r}: level_db must be finite and <= 20 dB, got {self.level_db}")
        if self.mode in ("muted", "whisper") and not self.has_face:
            raise InputError(f"person {self.name!r}: a {self.mode} talker is a face (nobody hears it); "
                             "give it a talking-face clip and has_face=True")
        if self.mode != "silent" and self.talker is None:
            raise InputError(f"person {self.name!r} speaks (mode {self.mode!r}) but has no talker (voice)")
        if self.has_face and self.talker is not None and not self.talker.has_face:
            raise InputError(
                f"person {self.name!r} has a face but its voice {self.talker.name!r} has no mouth track; "
                "use a talking-face clip (load_talker) or has_face=False"
            )
        if self.mode == "silent" and self.has_face and self.talker is None:
            raise InputError(
                f"silent face {self.name!r} needs a talker (a real clip) for its closed-mouth frames"
            )

    @property
    def speaks(self) -> bool:
        """Heard talking: takes turns in the conversation or speaks all the time."""
        return self.mode in ("turns", "continuous")

    @property
    def sounds(self) -> bool:
        """Makes sound at all (a whisperer does, at its low level; a muted screen does not)."""
        return self.mode in ("turns", "continuous", "whisper")

    @property
    def gain(self) -> float:
        """Linear gain of the voice (from :attr:`level_db`)."""
        return float(10.0 ** (float(self.level_db) / 20.0))


@dataclass(frozen=True)
class Turn:
    """Person ``person`` (index) speaks from ``start`` to ``end`` (s), its loop at ``offset`` (s)."""

    person: int
    start: float
    end: float
    offset: float = 0.0


@dataclass(frozen=True)
class PersonState:
    """Where one person is and whether they speak, at one instant and head pose.

    ``speaking`` is heard speech (the truth of who is talking); ``talking`` is a mouth moving with
    speech, heard or not (a muted screen, a whisperer): talking and not speaking is a talker
    nobody hears.
    """

    name: str
    speaking: bool
    has_face: bool
    azimuth_world: float
    elevation_world: float
    azimuth_ego: float
    elevation_ego: float
    distance_m: float
    talking: bool = False
    mode: str = "turns"


@dataclass(frozen=True)
class SceneState:
    """The scene at time ``t`` (s) for head pose (pan, tilt) in degrees; no audio involved."""

    t: float
    pan_deg: float
    tilt_deg: float
    people: tuple[PersonState, ...]

    @property
    def speaking(self) -> tuple[int, ...]:
        """Indices of the people speaking at ``t``."""
        return tuple(i for i, p in enumerate(self.people) if p.speaking)


def draw_turns(
    n_takers: int,
    duration_s: float,
    rng: np.random.Generator,
    *,
    turn_s: tuple[float, float] = (1.5, 4.0),
    pause_s: tuple[float, float] = (0.3, 1.2),
    p_overlap: float = 0.2,
    overlap_s: tuple[float, float] = (0.2, 0.8),
    start_s: float = 0.5,
) -> list[tuple[int, float, float]]:
    """A conversation: ``(taker, start, end)`` turns covering ``duration_s`` seconds.

    The next talker is drawn among the others (never the one who just spoke, when there are two
    or more); a pause follows each turn, or, with probability ``p_overlap``, the next turn starts
    ``overlap_s`` before the current one ends.
    """
    if n_takers <= 0:
        return []
    turns: list[tuple[int, float, float]] = []
    t, last = float(start_s), -1
    last_end = [-np.inf] * n_takers
    while t < duration_s:
        choices = [k for k in range(n_takers) if k != last] or [0]
        who = int(choices[rng.integers(len(choices))])
        d = float(rng.uniform(*turn_s))
        t = max(t, last_end[who] + 0.2)  # nobody overlaps their own previous turn
        if t >= duration_s:
            break
        end = min(t + d, duration_s)
        last_end[who] = end
        turns.append((who, t, end))
        last = who
        if n_takers > 1 and rng.random() < p_overlap:
            t = end - float(rng.uniform(*overlap_s))
            t = max(t, turns[-1][1] + 0.3)
        else:
            t = end + float(rng.uniform(*pause_s))
    return turns


@dataclass(frozen=True, eq=False)
class Scene:
    """A room, the head's position, people, their turns, and the background noise.

    Attributes
    ----------
    room : Room
    head_position : tuple of float
        Head centre (m) in room coordinates.
    people : tuple of Person
    turns : tuple of Turn
        Sorted by start time.
    duration_s : float
        Length of the scene (s).
    seed : int
    sr : int
        Rendering rate (Hz).
    snr_db : float or None
        Talker-to-diffuse-noise ratio (dB) at the ears; ``None`` for no noise.
    noise : tuple of ndarray
        Real noise recordings (mono, RMS 1, at ``sr``) feeding the diffuse field.
    noise_offsets : tuple of (int, int)
        (recording index, start sample) of the diffuse noise, drawn from the seed (the first
        entry is the one the renderer uses; see :meth:`noise_stream`).
    """

    room: Room
    head_position: tuple[float, float, float]
    people: tuple[Person, ...]
    turns: tuple[Turn, ...]
    duration_s: float
    seed: int = 0
    sr: int = SR
    snr_db: float | None = None
    noise: tuple = ()
    noise_offsets: tuple = ()
    _by_person: dict = field(default_factory=dict, repr=False)
    _ego_cache: dict = field(default_factory=dict, repr=False)
    _turn_arrays: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        h = np.asarray(self.head_position, dtype=np.float64)
        size = np.asarray(self.room.size_m)
        if h.shape != (3,) or np.any(h < 0.2) or np.any(h > size - 0.2):
            raise InputError(
                f"head position {tuple(h)} must lie inside the room {self.room.size_m} with 0.2 m to spare"
            )
        if not self.duration_s > 0:
            raise InputError(f"scene duration must be > 0 s, got {self.duration_s}")
        if self.snr_db is not None and not (isinstance(self.snr_db, (int, float)) and math.isfinite(self.snr_db)):
            raise InputError(f"snr_db must be a finite number of dB or None (no noise), got {self.snr_db!r}")
        if self.snr_db is not None and not self.noise:
            raise InputError("snr_db is set but no noise recordings were given")
        for p in self.people:
            pos = self.position(p)
            if np.any(pos < 0.1) or np.any(pos > size - 0.1):
                raise InputError(
                    f"person {p.name!r} at azimuth {p.azimuth_deg:.0f}°, elevation {p.elevation_deg:.0f}°, "
                    f"{p.distance_m:.2f} m from the head falls outside the room {self.room.size_m} "
                    f"(position {np.round(pos, 2).tolist()} m); move it closer or enlarge the room"
                )
        for tr in self.turns:
            if not 0 <= tr.person < len(self.people):
                raise InputError(f"turn for person {tr.person} but the scene has {len(self.people)} people")
        by: dict[int, list[Turn]] = {i: [] for i in range(len(self.people))}
        for tr in sorted(self.turns, key=lambda x: x.start):
            by[tr.person].append(tr)
        for i, trs in by.items():
            for a, b in zip(trs[:-1], trs[1:], strict=True):
                if b.start < a.end:
                    raise InputError(f"person {self.people[i].name!r} has overlapping turns at {b.start:.2f} s")
        self._by_person.update(by)
        # sorted start/end/offset arrays per person: turn lookups by binary search
        self._turn_arrays.update({
            i: (np.array([t.start for t in trs]), np.array([t.end for t in trs]), np.array([t.offset for t in trs]))
            for i, trs in by.items()
        })

    # ---- geometry -------------------------------------------------------------------------
    def position(self, person) -> np.ndarray:
        """Room coordinates (m) of a person (index or :class:`Person`)."""
        p = self.people[person] if isinstance(person, (int, np.integer)) else person
        return np.asarray(self.head_position) + p.distance_m * direction_vector(p.azimuth_deg, p.elevation_deg)

    def ego_direction(self, person, pan_deg, tilt_deg) -> tuple[float, float, float]:
        """(azimuth_ego, elevation_ego, distance) of a person for a head pose (deg, deg, m)."""
        i = person if isinstance(person, (int, np.integer)) else self.people.index(person)
        key = (int(i), float(pan_deg), float(tilt_deg))
        hit = self._ego_cache.get(key)
        if hit is None:
            v = self.position(i) - np.asarray(self.head_position)
            az, el, r = vector_direction(head_rotation(pan_deg, tilt_deg).T @ v)
            if len(self._ego_cache) > 100_000:  # a long moving-head run: start afresh
                self._ego_cache.clear()
            hit = self._ego_cache[key] = (float(az), float(el), float(r))
        return hit

    # ---- who speaks -----------------------------------------------------------------------
    def person_turns(self, i: int) -> list[Turn]:
        """Turns of person ``i``, in time order."""
        return self._by_person.get(i, [])

    def speaking(self, t) -> np.ndarray:
        """Who speaks, heard, at time(s) ``t`` (s): bool array (people,) or (n, people).

        Muted screens and whisperers are not speaking (nobody hears them); see :meth:`talking`."""
        return self._talk(t, heard_only=True)

    def talking(self, t) -> np.ndarray:
        """Whose mouth moves with speech at time(s) ``t`` (s), heard or not: (people,) or (n, people)."""
        return self._talk(t, heard_only=False)

    def _talk(self, t, *, heard_only: bool) -> np.ndarray:
        tt = np.asarray(t, dtype=np.float64)
        out = np.zeros(tt.shape + (len(self.people),), dtype=bool)
        for i, p in enumerate(self.people):
            if p.mode == "silent" or (heard_only and not p.speaks):
                continue
            if p.mode in ("continuous", "muted"):
                out[..., i] = (tt >= 0) & (tt < self.duration_s)
            else:
                out[..., i] = self._turn_index(i, tt) >= 0
        return out

    def _turn_index(self, i: int, tt: np.ndarray) -> np.ndarray:
        """Index of person ``i``'s turn containing each time (-1 outside every turn)."""
        starts, ends, _ = self._turn_arrays[i]
        if starts.size == 0:
            return np.full(np.shape(tt), -1, dtype=np.int64)
        k = np.searchsorted(starts, tt, side="right") - 1
        inside = (k >= 0) & (tt < ends[np.maximum(k, 0)])
        return np.where(inside, k, -1)

    def state(self, t: float, pan_deg: float = 0.0, tilt_deg: float = 0.0) -> SceneState:
        """Who speaks and where everyone is at time ``t`` for the given head pose. No audio."""
        sp = self.speaking(float(t))
        tk = self.talking(float(t))
        people = []
        for i, p in enumerate(self.people):
            az_e, el_e, r = self.ego_direction(i, pan_deg, tilt_deg)
            people.append(PersonState(
                name=p.name, speaking=bool(sp[i]), has_face=p.has_face,
                azimuth_world=float(wrap_deg(p.azimuth_deg)), elevation_world=float(p.elevation_deg),
                azimuth_ego=az_e, elevation_ego=el_e, distance_m=r, talking=bool(tk[i]), mode=p.mode,
            ))
        return SceneState(t=float(t), pan_deg=float(pan_deg), tilt_deg=float(tilt_deg), people=tuple(people))

    # ---- signals --------------------------------------------------------------------------
    def active_span(self, i: int) -> list[tuple[int, int]]:
        """Sample ranges ``[a, b)`` during which person ``i`` makes sound."""
        p = self.people[i]
        n_end = int(round(self.duration_s * self.sr))
        if not p.sounds:
            return []
        if p.mode == "continuous":
            return [(0, n_end)]
        return [(int(round(tr.start * self.sr)), int(round(tr.end * self.sr))) for tr in self.person_turns(i)]

    def dry(self, i: int, n0: int, n1: int) -> np.ndarray:
        """The dry (source) signal of person ``i`` over samples ``[n0, n1)``; zeros outside turns.

        A pure function of the scene: any range (negative start included) can be asked for at
        any time, which is what makes chunked rendering equal to one long render.
        """
        out = np.zeros(max(0, n1 - n0))
        p = self.people[i]
        if not p.sounds or n1 <= n0:
            return out
        tal = p.talker
        fade = max(1, int(TURN_FADE_S * self.sr))
        spans = self.active_span(i)
        offs = [0.0] if p.mode == "continuous" else [tr.offset for tr in self.person_turns(i)]
        for (a, b), off in zip(spans, offs, strict=True):
            lo, hi = max(a, n0), min(b, n1)
            if hi <= lo:
                continue
            seg = tal.samples(int(round(off * self.sr)) + (lo - a), hi - lo)
            k = np.arange(lo, hi)
            ramp = np.minimum(1.0, np.minimum((k - a + 0.5) / fade, (b - k - 0.5) / fade))
            out[lo - n0 : hi - n0] += seg * np.clip(ramp, 0.0, 1.0)
        return out if p.level_db == 0 else out * p.gain

    def is_silent(self, i: int, n0: int, n1: int) -> bool:
        """True when person ``i`` makes no sound over ``[n0, n1)``."""
        if not self.people[i].sounds:
            return True
        return all(b <= n0 or a >= n1 for a, b in self.active_span(i))

    def mouth_area(self, i: int, t) -> np.ndarray:
        """Mouth area of person ``i``'s face at time(s) ``t``: the real track while speaking,
        the clip's listener track (its quiet stretches, :func:`~speakerloc.world.voices.listener_track`)
        otherwise, blended over :data:`EDGE_S` next to a turn. NaN where the real face was missed."""
        out, _ = self.mouth_sample(i, t, landmarks=False)
        return out if np.ndim(t) else out.reshape(())

    def mouth_sample(self, i: int, t, *, landmarks: bool = True):
        """Mouth area (n,) and landmarks (n, 68, 2) (face-box units, ``None`` without them or when
        ``landmarks`` is False) of person ``i`` at time(s) ``t``, from one lookup (the camera's)."""
        p = self.people[i]
        if not p.has_face:
            raise InputError(f"person {p.name!r} has no face")
        tal = p.talker
        blend = self._mouth_blend(i, t)
        speaking, idx, w, edge = blend
        out = np.where(speaking, tal.mouth_area[np.where(speaking, idx, 0)],
                       tal.listen_area[np.where(speaking, 0, idx)])
        has_lm = tal.landmarks is not None
        lm = self._landmarks(i, t, blend) if has_lm and (landmarks or np.any(w > 0)) else None
        if np.any(w > 0):
            if lm is not None:
                # from the blended landmarks, so that the camera's landmarks give this area back

                out = np.where(w > 0, lm_area(lm), out)
            else:
                out = np.where(w > 0, w * tal.mouth_area[edge] + (1 - w) * out, out)
        return out, (lm if landmarks else None)

    def _mouth_frames(self, i: int, t) -> tuple[np.ndarray, np.ndarray]:
        """For each time: whether the face shows its speaking track, and the frame index
        (into the talker's speaking frames, or into its listener track)."""
        p = self.people[i]
        if not p.has_face:
            raise InputError(f"person {p.name!r} has no face")
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        tal = p.talker
        if p.mode in ("continuous", "muted"):
            return np.ones(tt.shape, bool), tal.mouth_index(tt)
        idx = tal.idle_index(tt)
        speaking = np.zeros(tt.shape, bool)
        if p.mode in ("turns", "whisper"):
            k = self._turn_index(i, tt)
            speaking = k >= 0
            if speaking.any():
                starts, _, offs = self._turn_arrays[i]
                idx = idx.copy()
                idx[speaking] = tal.mouth_index(offs[k[speaking]] + tt[speaking] - starts[k[speaking]])
        return speaking, idx

    def _mouth_blend(self, i: int, t):
        """:meth:`_mouth_frames` plus, outside turns, the weight ``w`` (0..1) of the nearest turn's
        edge frame (its last spoken frame after it, its first before it) within :data:`EDGE_S`."""
        speaking, idx = self._mouth_frames(i, t)
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        w = np.zeros(tt.shape)
        edge = np.zeros(tt.shape, dtype=np.int64)
        p = self.people[i]
        starts, ends, offs = self._turn_arrays.get(i, (np.zeros(0),) * 3)
        if p.mode not in ("turns", "whisper") or starts.size == 0:
            return speaking, idx, w, edge
        tal = p.talker
        out = ~speaking
        kp = np.searchsorted(ends, tt, side="right") - 1  # the last turn ended at or before t
        kn = np.searchsorted(starts, tt, side="right")  # the next turn starts after t
        dt_after = np.where(kp >= 0, tt - ends[np.maximum(kp, 0)], np.inf)
        dt_before = np.where(kn < starts.size, starts[np.minimum(kn, starts.size - 1)] - tt, np.inf)
        w_after = np.clip(1.0 - dt_after / EDGE_S, 0.0, 1.0)
        w_before = np.clip(1.0 - dt_before / EDGE_S, 0.0, 1.0)
        after = w_after >= w_before
        w = np.where(out, np.maximum(w_after, w_before), 0.0)
        if not np.any(w > 0):  # the common case: away from every turn's edge
            return speaking, idx, w, edge
        kpc, knc = np.maximum(kp, 0), np.minimum(kn, starts.size - 1)
        last = tal.mouth_index(offs[kpc] + np.maximum(ends[kpc] - starts[kpc] - 1e-6, 0.0))
        first = tal.mouth_index(offs[knc])
        edge = np.where(after, last, first)
        # a missed face at the edge frame: no blend (the listener alone)
        w = np.where(np.isfinite(tal.mouth_area[edge]), w, 0.0)
        return speaking, idx, w, edge

    def _landmarks(self, i: int, t, blend=None) -> np.ndarray:
        """Landmarks (n, 68, 2) of person ``i`` at times ``t``, blended like :meth:`mouth_area`."""
        tal = self.people[i].talker
        speaking, idx, w, edge = blend if blend is not None else self._mouth_blend(i, t)
        lm = np.where(speaking[:, None, None], tal.landmarks[np.where(speaking, idx, 0)],
                      tal.listen_landmarks[np.where(speaking, 0, idx)])
        if np.any(w > 0):
            ww = w[:, None, None]
            lm = np.where(ww > 0, ww * tal.landmarks[edge] + (1 - ww) * lm, lm).astype(np.float32)
        return lm

    def mouth_landmarks(self, i: int, t: float) -> np.ndarray | None:
        """The real 68 landmarks (68, 2) of person ``i``'s face at time ``t``, in face-box units
        (centred, divided by the box width); ``None`` when the clip has no landmarks."""
        tal = self.people[i].talker
        if tal is None or tal.landmarks is None:
            return None
        return self._landmarks(i, float(t))[0]

    def noise_stream(self, k: int, n0: int, n1: int) -> np.ndarray:
        """Independent noise stream ``k`` (0 or 1) over ``[n0, n1)``: the scene's drawn recording,
        looped, from its drawn start (stream 0) or half the recording later (stream 1), so both
        streams share the recording's spectrum and are uncorrelated."""
        rec, start = self.noise_offsets[0]
        return self.noise_dry(0, n0, n1, start=start + k * (self.noise[rec].size // 2))

    def noise_dry(self, d: int, n0: int, n1: int, *, start: int | None = None) -> np.ndarray:
        """Looped real noise recording of drawn excerpt ``d`` over samples ``[n0, n1)``."""
        rec, start0 = self.noise_offsets[d]
        start = start0 if start is None else int(start)
        x = self.noise[rec]
        a = (start + n0) % x.size
        n = n1 - n0
        if a + n <= x.size:
            return x[a : a + n].copy()
        parts, need = [x[a:]], n - (x.size - a)
        while need > 0:
            parts.append(x[: min(need, x.size)])
            need -= parts[-1].size
        return np.concatenate(parts)

