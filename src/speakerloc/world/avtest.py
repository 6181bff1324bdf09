"""The robot-ears evaluation set: real talking-face clips side by side, heard through the iCub's ears.

:func:`render_composite` places 2 or 3 shared clips (``shared/data/av``) in front of the robot, in
view of its camera, at known directions. Every face's video plays all the time (each at its own
phase of its clip, so their mouths are not in lockstep); the sound takes turns drawn from a seed:
during face ``k``'s turn it is face ``k``'s own recorded voice at the same clip instant, the others
are muted. So in every turn one face matches the audio and the others are real talking faces that
do not, which is the "who is talking" question. Unlike the mono composites of
:mod:`speakerloc.vision.compose`, the voice is rendered binaurally from the talker's direction
through the robot's ears: the iCub's free-field microphone pair (0.145 m) in a shoebox room of
image sources (pyroomacoustics, RT60 by Sabine's formula), or a measured SOFA head, with the
real diffuse noise of :mod:`speakerloc.world.acoustics` mixed at a requested SNR.

The mouth tracks are the clips' own measured mouth areas (and 68 landmarks) from the cached face
tracks (:func:`speakerloc.world.voices.load_talker`), sampled at the camera's frame times. Clock:
audio sample 0 and frame time 0 are both scene time 0; the clips keep their own audio-video
offsets (VoxCeleb2 interview crops carry about +100 ms), as a robot's camera and microphones would
have latencies of their own.

SNR definition: the talker's image at both ears over the noise field at both ears, both powers
averaged over the same samples, those inside turns (the real noise recordings are not stationary:
the ratio is met where the faces are judged); it is met exactly by construction (the gain is
computed from the rendered images) and :attr:`Composite.snr_db` reports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import SR, CameraConfig
from ..data import av_clips, noise_files
from ..errors import InputError
from .acoustics import SceneAudio, make_renderer
from .scene import Person, Room, Scene, Turn, draw_turns
from .voices import load_noise, load_talker

#: Largest |azimuth| (deg) of a face: inside the default camera's half field of view (35.5°)
#: with room for the face's width.
MAX_AZIMUTH_DEG = 30.0


@dataclass(frozen=True, eq=False)
class Composite:
    """One robot-ears composite: binaural audio, per-face mouth tracks, directions and the truth.

    Attributes
    ----------
    audio : ndarray, shape (2, samples)
        The ears' signals (channel 0 = left): the talkers' images plus the diffuse noise.
    speech : ndarray, shape (2, samples)
        The talkers' images alone (reverberant, no noise).
    noise : ndarray, shape (2, samples)
        The diffuse noise alone, at its mixing gain (``audio = speech + noise``).
    sr : int
        Audio rate (Hz); sample ``n`` is at scene time ``t0 + n / sr``.
    t0 : float
        Time (s) of the first audio sample (0).
    frame_t : ndarray, shape (frames,)
        Camera frame times (s), at ``fps``.
    mouth_area : ndarray, shape (faces, frames)
        Each face's measured mouth area at the frame times (NaN where the real face was missed).
    landmarks : ndarray, shape (faces, frames, 68, 2) or None
        The same frames' 68 landmarks in face-box units (centred, divided by the box width).
    names, sources : tuple of str
        Clip names and paths, one per face (face ``k`` sits at ``azimuth_ego[k]``).
    azimuth_ego, elevation_ego, distance_m : ndarray, shape (faces,)
        Each face's direction (deg, + left / + up) and distance (m) from the head, head at rest.
    turns : tuple of (float, float, int)
        Who talks when: ``(t_start, t_end, face)`` in s, in time order, never overlapping.
    phase_s : ndarray, shape (faces,)
        Where (s) in its clip's loop each face is at scene time 0.
    rt60_s, snr_db : float
        Room and achieved talker-to-noise ratio (dB).
    seed : int
    head : str
        The ears: ``"icub"`` or the SOFA path.
    head_model : HeadModel
        ITD ↔ azimuth of those ears (:class:`~speakerloc.audio.headmodel.FreeFieldHead` for the
        iCub pair, the measured set's own ITDs for a SOFA head), e.g. to steer a binaural beam
        at a face's direction.
    """

    audio: np.ndarray
    speech: np.ndarray
    noise: np.ndarray
    sr: int
    t0: float
    frame_t: np.ndarray
    mouth_area: np.ndarray
    landmarks: np.ndarray | None
    names: tuple[str, ...]
    sources: tuple[str, ...]
    azimuth_ego: np.ndarray
    elevation_ego: np.ndarray
    distance_m: np.ndarray
    turns: tuple[tuple[float, float, int], ...]
    phase_s: np.ndarray
    rt60_s: float
    snr_db: float
    seed: int
    head: str
    head_model: object = None

    @property
    def duration(self) -> float:
        """Length (s)."""
        return self.audio.shape[1] / self.sr

    @property
    def n_faces(self) -> int:
        return len(self.names)

    @property
    def audio_t(self) -> np.ndarray:
        """Timestamps (s) of the audio samples, shape (samples,)."""
        return self.t0 + np.arange(self.audio.shape[1]) / self.sr

    def talker_at(self, t) -> np.ndarray:
        """Face talking at each time (s): its index, or ``-1`` when nobody talks."""
        t = np.asarray(t, dtype=np.float64)
        out = np.full(t.shape, -1, dtype=np.int64)
        for a, b, k in self.turns:
            out[(t >= a) & (t < b)] = k
        return out


def _default_azimuths(n: int) -> list[float]:
    # faces spread over the view, the first on the left (positive azimuth)
    return [float(v) for v in np.linspace(20.0, -20.0, n)] if n > 2 else [15.0, -15.0][:n]


def _check_turns(turns, n_faces: int, duration_s: float) -> list[tuple[float, float, int]]:
    out = []
    for item in turns:
        try:
            a, b, k = float(item[0]), float(item[1]), int(item[2])
        except (TypeError, ValueError, IndexError) as exc:
            raise InputError(f"turn {item!r}: expected (t_start, t_end, face)") from exc
        if not (0 <= a < b <= duration_s and math.isfinite(a) and math.isfinite(b)):
            raise InputError(f"turn {item!r}: expected 0 <= t_start < t_end <= duration_s ({duration_s} s)")
        if not 0 <= k < n_faces:
            raise InputError(f"turn {item!r}: face {k} but there are {n_faces} faces")
        out.append((a, b, k))
    out.sort()
    for (_, b0, _), (a1, _, _) in zip(out[:-1], out[1:], strict=True):
        if a1 < b0:
            raise InputError(f"turns overlap at {a1:.2f} s: one talker at a time (turn ending {b0:.2f} s)")
    return out


def render_composite(
    clips,
    *,
    seed: int = 0,
    duration_s: float = 20.0,
    rt60_s: float = 0.3,
    snr_db: float | None = 10.0,
    azimuths_deg=None,
    distance_m: float = 1.5,
    elevation_deg: float = 0.0,
    turns=None,
    turn_s: tuple[float, float] = (2.0, 4.0),
    pause_s: tuple[float, float] = (0.2, 0.6),
    lead_s: float = 0.5,
    head: str = "icub",
    noise: int | None = None,
    room_size_m: tuple[float, float, float] = (8.0, 6.0, 4.0),
    sr: int = SR,
    camera: CameraConfig | None = None,
    cache_dir=None,
) -> Composite:
    """Render 2 or 3 real talking-face clips side by side, heard through the robot's ears.

    Parameters
    ----------
    clips : sequence of path
        2 or 3 clips from :func:`speakerloc.data.av_clips` (different people).
    seed : int
        Seeds the turns (when not given), each face's phase in its clip and the noise excerpt.
    duration_s : float
        Length (s).
    rt60_s : float
        Reverberation time (s) of the room; 0 = anechoic.
    snr_db : float or None
        Talker-to-diffuse-noise ratio (dB, see the module docstring); ``None`` for no noise.
    azimuths_deg : sequence of float, optional
        Each face's azimuth (deg, + left), within ±:data:`MAX_AZIMUTH_DEG` (in view). Default: 2
        faces at +15/−15°, 3 at +20/0/−20°.
    distance_m, elevation_deg : float
        Faces' distance (m) and elevation (deg) from the head.
    turns : sequence of (float, float, int), optional
        Who talks when, ``(t_start, t_end, face)`` in s; by default drawn from ``seed``: after
        ``lead_s`` of nobody, turns of ``turn_s`` seconds separated by pauses of ``pause_s``,
        never the same face twice in a row.
    head : str
        ``"icub"`` (the free-field pair in the image-source room) or a SOFA file path (measured
        head, plus image-source reflections when the room reverberates).
    noise : int, optional
        Index of the noise recording (:func:`speakerloc.data.noise_files`); drawn from ``seed``.
    room_size_m : (float, float, float)
        Room (m); the head sits at 40 % along x, centred in y, 1.2 m high. The default lab
        (8 × 6 × 4 m) takes RT60 up to about 0.68 s within the image-source order limit.
    sr : int
        Audio rate (Hz).
    camera : CameraConfig, optional
        Frame rate of the mouth tracks (default 25 frames/s).
    cache_dir : path, optional
        Face-track cache (default ``$SPEAKERLOC_CACHE`` or ``~/.cache/speakerloc``).

    Returns
    -------
    Composite

    Raises
    ------
    InputError
        Not 2 or 3 clips, the same clip twice, a face out of view, bad turns or levels.
    """

    clips = [Path(c) for c in clips]
    if len(clips) not in (2, 3):
        raise InputError(f"render_composite takes 2 or 3 clips, got {len(clips)}")
    if len({c.resolve() for c in clips}) != len(clips):
        raise InputError("the same clip appears twice; a composite needs different people")
    if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 1.0):
        raise InputError(f"duration_s must be > 1 s, got {duration_s!r}")
    if snr_db is not None and not (math.isfinite(snr_db) and -30.0 <= snr_db <= 60.0):
        raise InputError(f"snr_db must be in [-30, 60] dB (or None for no noise), got {snr_db!r}")
    n_faces = len(clips)
    az = _default_azimuths(n_faces) if azimuths_deg is None else [float(a) for a in azimuths_deg]
    if len(az) != n_faces:
        raise InputError(f"azimuths_deg has {len(az)} values for {n_faces} faces")
    if any(not (math.isfinite(a) and abs(a) <= MAX_AZIMUTH_DEG) for a in az):
        raise InputError(f"azimuths_deg {az}: every face must be in view, |azimuth| <= {MAX_AZIMUTH_DEG}°")
    cam = camera if camera is not None else CameraConfig()
    rng = np.random.default_rng(seed)
    talkers = [load_talker(c, sr=sr, cache_dir=cache_dir) for c in clips]
    phase = np.array([float(rng.uniform(0.0, tal.duration)) for tal in talkers])
    if turns is None:
        raw = draw_turns(n_faces, float(duration_s), rng, turn_s=turn_s, pause_s=pause_s, p_overlap=0.0,
                         start_s=float(lead_s))
        turns = [(a, b, k) for k, a, b in raw]
    turns = _check_turns(turns, n_faces, float(duration_s))

    room = Room(tuple(room_size_m), float(rt60_s))
    head_pos = (0.4 * room.size_m[0], 0.5 * room.size_m[1], min(1.2, 0.5 * room.size_m[2]))
    people = tuple(Person(tal.name, az[k], float(elevation_deg), float(distance_m), tal, True, "turns")
                   for k, tal in enumerate(talkers))
    # each turn plays the talker's loop at scene time + its phase: the voice is the clip's own at
    # the instant its face shows (Turn.offset is the loop time at the turn's start)
    sc_turns = tuple(Turn(k, a, b, float(phase[k] + a)) for a, b, k in turns)
    files = noise_files()
    r = int(rng.integers(len(files))) if noise is None else int(noise)
    if not 0 <= r < len(files):
        raise InputError(f"noise {noise}: there are {len(files)} noise recordings (0..{len(files) - 1})")
    rec = load_noise(files[r], sr=sr)
    scene = Scene(room, head_pos, people, sc_turns, float(duration_s), int(seed), int(sr),
                  snr_db if snr_db is not None else 0.0, (rec,), ((0, int(rng.integers(rec.size))),))
    renderer = make_renderer(scene, head)
    mixer = SceneAudio(scene, renderer)
    n = int(round(duration_s * sr))
    still = lambda ts: np.zeros((np.size(ts), 2))  # noqa: E731  (the head at rest)
    speech = np.zeros((2, n))
    for k in range(n_faces):
        speech += mixer.render_source(k, 0, n, still)
    inside = np.zeros(n, bool)
    for a, b, _ in turns:
        inside[int(round(a * sr)) : int(round(b * sr))] = True
    noise_field = np.zeros((2, n))
    achieved = math.inf
    if snr_db is not None:
        unit = mixer.noise_field(0, n)
        ps = float(np.mean(speech[:, inside] ** 2)) if inside.any() else 0.0
        pn = float(np.mean(unit[:, inside] ** 2)) if inside.any() else 0.0
        if not (ps > 0 and pn > 0):
            raise InputError("nobody talks in the composite (or the noise is silent): cannot mix at an SNR")
        noise_field = unit * math.sqrt(ps / (pn * 10 ** (snr_db / 10)))
        achieved = 10 * math.log10(ps / float(np.mean(noise_field[:, inside] ** 2)))

    frame_t = np.arange(int(math.floor(duration_s * cam.fps + 1e-9))) / cam.fps
    mouth = np.stack([tal.mouth_area[tal.mouth_index(phase[k] + frame_t)] for k, tal in enumerate(talkers)])
    lms = None
    if all(tal.landmarks is not None for tal in talkers):
        lms = np.stack([tal.landmarks[tal.mouth_index(phase[k] + frame_t)] for k, tal in enumerate(talkers)])
    dirs = [scene.ego_direction(k, 0.0, 0.0) for k in range(n_faces)]
    return Composite(
        audio=speech + noise_field, speech=speech, noise=noise_field, sr=int(sr), t0=0.0,
        frame_t=frame_t, mouth_area=mouth, landmarks=lms,
        names=tuple(tal.name for tal in talkers), sources=tuple(str(c) for c in clips),
        azimuth_ego=np.array([d[0] for d in dirs]), elevation_ego=np.array([d[1] for d in dirs]),
        distance_m=np.array([d[2] for d in dirs]), turns=tuple(turns), phase_s=phase,
        rt60_s=float(rt60_s), snr_db=float(achieved), seed=int(seed),
        head=head if isinstance(head, str) else str(head), head_model=renderer.head_model(),
    )


#: The clip families of ``shared/data/av`` (folder names).
FAMILIES = ("grid", "lrs2", "retalking", "voxceleb2")


def evaluation_set(
    families=FAMILIES,
    *,
    n_faces: int = 2,
    rt60s=(0.3, 0.6),
    snrs=(10.0, 0.0),
    per_condition: int = 4,
    seed: int = 0,
    duration_s: float = 20.0,
    sr: int = 16_000,
    **kwargs,
):
    """The robot-ears evaluation set: composites of clips from ``families`` in every room and SNR.

    Tune on one family and test on the others: ``evaluation_set(("lrs2", "retalking",
    "voxceleb2"))`` holds no GRID face. Faces of one composite are different clips, drawn from the
    pooled families (seeded); every condition sees the same draws, so conditions compare on the
    same faces and turns.

    Parameters
    ----------
    families : sequence of str
        Clip families (folders of ``shared/data/av``: :data:`FAMILIES`).
    n_faces : int
        2 or 3 faces per composite.
    rt60s, snrs : sequence of float
        Rooms (RT60, s) and talker-to-noise ratios (dB) crossed.
    per_condition : int
        Composites per (RT60, SNR).
    seed : int
    duration_s, sr
        Length (s) and audio rate (Hz) of each composite.
    **kwargs
        Passed to :func:`render_composite` (``head``, ``distance_m``, ``turn_s``...).

    Yields
    ------
    (dict, Composite)
        ``{"rt60_s", "snr_db", "index", "families", "clips"}`` and the composite.

    Raises
    ------
    InputError
        Unknown family, or fewer clips than faces.
    """

    fams = [str(f) for f in families]
    bad = [f for f in fams if f not in FAMILIES]
    if bad:
        raise InputError(f"unknown clip families {bad}; expected some of {', '.join(FAMILIES)}")
    pool = sorted(p for p in av_clips() if p.parent.name in fams)
    if len(pool) < n_faces:
        raise InputError(f"families {fams} hold {len(pool)} clips, fewer than {n_faces} faces")
    rng = np.random.default_rng(seed)
    draws = [(int(rng.integers(2**31)), [pool[k] for k in rng.choice(len(pool), n_faces, replace=False)])
             for _ in range(int(per_condition))]
    for rt in rt60s:
        for snr in snrs:
            for j, (s, clips) in enumerate(draws):
                comp = render_composite(clips, seed=s, rt60_s=float(rt), snr_db=snr, duration_s=duration_s,
                                        sr=sr, **kwargs)
                yield ({"rt60_s": float(rt), "snr_db": snr, "index": j,
                        "families": [c.parent.name for c in clips], "clips": [c.name for c in clips]}, comp)
