"""A scene drawn from a seed (:func:`make_scene`): real talking faces from ``shared/data/av``, and
optionally faceless talkers, radios, listeners, muted screens, whisperers, noise sources and a
diffuse noise field, with a conversation's turns (:func:`.scene.draw_turns`)."""

from __future__ import annotations

import math

import numpy as np

from ..audio.headmodel import wrap_deg
from ..config import SR
from ..data import noise_files, speech_files
from ..errors import InputError
from .scene import WHISPER_DB, Person, Room, Scene, Turn, draw_turns
from .voices import available_clips, load_noise, load_talker, load_voice


def spread_azimuths(n: int, rng: np.random.Generator, *, span: float, min_sep: float) -> list[float]:
    """``n`` sorted azimuths (deg) in ``[-span, span]`` at least ``min_sep`` apart (evenly spaced
    when random draws keep colliding)."""
    for _ in range(2000):
        az = np.sort(rng.uniform(-span, span, size=n))
        if n < 2 or np.min(np.diff(az)) >= min_sep:
            return [float(a) for a in az]
    # evenly spaced when random draws keep colliding (many people in a narrow span)
    return [float(a) for a in np.linspace(-span, span, n)]


def make_scene(
    n_people: int = 2,
    *,
    duration_s: float = 20.0,
    seed: int = 0,
    rt60_s: float = 0.0,
    room_size_m: tuple[float, float, float] = (6.0, 5.0, 3.0),
    head_position: tuple[float, float, float] | None = None,
    azimuths_deg=None,
    elevations_deg=None,
    distances_m=None,
    n_hidden: int = 0,
    n_radios: int = 0,
    n_silent_faces: int = 0,
    n_muted: int = 0,
    n_whisperers: int = 0,
    whisper_db: float = WHISPER_DB,
    n_noise_sources: int = 0,
    snr_db: float | None = 20.0,
    n_noise_directions: int = 8,
    clips=None,
    span_deg: float = 60.0,
    min_separation_deg: float = 20.0,
    turn_s: tuple[float, float] = (1.5, 4.0),
    pause_s: tuple[float, float] = (0.3, 1.2),
    p_overlap: float = 0.2,
    sr: int = SR,
    cache_dir=None,
) -> Scene:
    """Draw a scene from a seed: ``n_people`` real talking faces, optional extras, noise.

    Parameters
    ----------
    n_people : int
        Talkers with a face (real clips from ``shared/data/av``, one identity per clip).
    duration_s : float
        Scene length (s).
    seed : int
        Seeds positions, clip choice, turns and noise excerpts: same seed, same scene.
    rt60_s : float
        Reverberation time (s); 0 = anechoic.
    room_size_m, head_position
        Room (m) and head centre (default: 40 % along x, centred in y, 1.2 m high).
    azimuths_deg, elevations_deg, distances_m : sequence of float, optional
        Talkers' directions (room frame) and distances; drawn when not given (azimuths in
        ±``span_deg`` at least ``min_separation_deg`` apart, elevation −5…+10°, 1.0–2.0 m).
    n_hidden : int
        Extra talkers without a face (real speech files) who take turns, placed behind or beside.
    n_radios : int
        Faceless sources that speak all the time (real speech files concatenated).
    n_silent_faces : int
        Faces that never speak: listeners (real clips' quiet stretches, in time order).
    n_muted : int
        Faces on a muted screen: the real talking mouth all the time, no sound. Talkers nobody hears.
    n_whisperers : int
        Faces whispering to a neighbour: real talking mouths in bursts of their own (1–3 s, pauses
        of 1–4 s) with the real voice at ``whisper_db``. Talkers nobody hears.
    whisper_db : float
        Whisperers' voice level (dB re a normal voice, before distance).
    n_noise_sources : int
        Point sources of real noise (dishes, a bike...) that never stop, without a face.
    snr_db : float or None
        Talker-to-diffuse-noise ratio (dB); ``None`` for no noise.
    clips : sequence of path, optional
        Clips to draw the talkers from (default :func:`voices.available_clips`).
    """
    for name, v in (("n_people", n_people), ("n_hidden", n_hidden), ("n_radios", n_radios),
                    ("n_silent_faces", n_silent_faces), ("n_muted", n_muted), ("n_whisperers", n_whisperers),
                    ("n_noise_sources", n_noise_sources)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise InputError(f"{name} must be a non-negative integer, got {v!r}")
    if not (isinstance(whisper_db, (int, float)) and math.isfinite(whisper_db) and whisper_db <= 0):
        raise InputError(f"whisper_db must be a level <= 0 dB re a normal voice, got {whisper_db!r}")
    if n_people + n_hidden + n_radios + n_silent_faces + n_muted + n_whisperers + n_noise_sources == 0:
        raise InputError("a scene needs at least one person or source")
    if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"duration_s must be > 0 s, got {duration_s!r}")
    rng = np.random.default_rng(seed)
    room = Room(tuple(room_size_m), float(rt60_s))
    if head_position is None:
        head_position = (0.4 * room.size_m[0], 0.5 * room.size_m[1], min(1.2, 0.5 * room.size_m[2]))
    pool = list(clips) if clips is not None else available_clips()
    n_faces = n_people + n_silent_faces + n_muted + n_whisperers
    if n_faces > len(pool):
        raise InputError(f"{n_faces} faces asked for but only {len(pool)} real clips are available")
    chosen = [pool[k] for k in rng.permutation(len(pool))[:n_faces]]

    def given(seq, n, what):
        if seq is None:
            return None
        seq = [float(v) for v in seq]
        if len(seq) != n:
            raise InputError(f"{what} has {len(seq)} values for {n} talkers")
        return seq

    az = given(azimuths_deg, n_faces, "azimuths_deg") or spread_azimuths(
        n_faces, rng, span=span_deg, min_sep=min_separation_deg)
    el = given(elevations_deg, n_faces, "elevations_deg") or [float(v) for v in rng.uniform(-5, 10, n_faces)]
    dist = given(distances_m, n_faces, "distances_m") or [float(v) for v in rng.uniform(1.0, 2.0, n_faces)]
    if azimuths_deg is None:
        order = rng.permutation(n_faces)  # which clip sits where is random too
        az = [az[k] for k in order]

    people: list[Person] = []
    for k in range(n_faces):
        tal = load_talker(chosen[k], sr=sr, cache_dir=cache_dir)
        mode = ("turns" if k < n_people else "silent" if k < n_people + n_silent_faces
                else "muted" if k < n_people + n_silent_faces + n_muted else "whisper")
        people.append(Person(f"{tal.name}", az[k], el[k], dist[k], tal, True, mode,
                             float(whisper_db) if mode == "whisper" else 0.0))
    speech = speech_files()
    if n_hidden + n_radios:
        picks = rng.permutation(len(speech))
        for j in range(n_hidden + n_radios):
            path = speech[picks[j % len(speech)]]
            v = load_voice(path, sr=sr)
            a = float(rng.uniform(100.0, 260.0))  # behind or beside: heard, never seen
            d = float(rng.uniform(1.0, 2.0))
            mode = "turns" if j < n_hidden else "continuous"
            people.append(Person(f"{v.name}", float(wrap_deg(a)), 0.0, d, v, False, mode))

    if n_noise_sources:
        nf = noise_files()
        for _ in range(n_noise_sources):
            v = load_voice(nf[int(rng.integers(len(nf)))], sr=sr)
            a = float(rng.uniform(-180.0, 180.0))
            d = float(rng.uniform(1.0, 2.0))
            people.append(Person(f"noise:{v.name}", a, 0.0, d, v, False, "continuous"))

    takers = [i for i, p in enumerate(people) if p.mode == "turns"]
    raw = draw_turns(len(takers), duration_s, rng, turn_s=turn_s, pause_s=pause_s, p_overlap=p_overlap)
    turns, offset = [], {i: 0.0 for i in takers}
    for who, a, b in raw:
        i = takers[who]
        turns.append(Turn(i, a, b, offset[i]))
        offset[i] += b - a
    # whisperers: bursts of their own beside the conversation, which goes on as if they were not there
    for i in (i for i, p in enumerate(people) if p.mode == "whisper"):
        off = 0.0
        for _, a, b in draw_turns(1, duration_s, rng, turn_s=(1.0, 3.0), pause_s=(1.0, 4.0), p_overlap=0.0,
                                  start_s=float(rng.uniform(0.0, 2.0))):
            turns.append(Turn(i, a, b, off))
            off += b - a
    noise, offsets = (), ()
    if snr_db is not None:
        noise = tuple(load_noise(p, sr=sr) for p in noise_files())
        r = int(rng.integers(0, len(noise)))  # one recording: two uncorrelated excerpts of it
        offsets = ((r, int(rng.integers(0, noise[r].size))),)
    turns.sort(key=lambda tr: tr.start)
    return Scene(room, tuple(float(v) for v in head_position), tuple(people), tuple(turns),
                 float(duration_s), int(seed), int(sr), snr_db, noise, offsets)
