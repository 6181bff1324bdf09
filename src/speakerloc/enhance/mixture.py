"""Two-talker binaural mixtures with their parts kept apart, for scoring the attended voice.

Built on the virtual world: real speech recordings as two continuously speaking, faceless
people in an image-source shoebox room, heard by a still head through a measured HRIR set
(``sofa+room``) or the iCub's free-field pair (``icub``), plus the scene's diffuse field of real
noise. Each talker's binaural image at the ears is rendered alone, so the target image (the
reference of every score) is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..data import noise_files
from ..errors import InputError
from ..world.acoustics import SceneAudio, make_renderer
from ..world.scene import Person, Room, Scene
from ..world.voices import Talker, load_noise, load_voice

#: Reflections (ms after the direct path) kept in the early target image.
EARLY_MS = 50.0


@dataclass(frozen=True)
class Mixture:
    """A binaural mixture and its parts (all (2, samples) at ``sr``; channel 0 left).

    Attributes
    ----------
    mix, target, interferer, noise : ndarray, shape (2, samples)
        ``mix = target + interferer + noise``.
    target_early : ndarray, shape (2, samples)
        The target through the direct path and the reflections of the first
        :data:`EARLY_MS` ms only: the reference that counts late reverberation as distortion.
    sr : int
    target_azimuth, interferer_azimuth : float
        Ego directions (deg, positive left).
    target_dry : ndarray, shape (samples,)
        The target's source signal (for the recogniser's reference text it is the same speech).
    info : dict
        Head, room, SNR, files.
    """

    mix: np.ndarray
    target: np.ndarray
    interferer: np.ndarray
    noise: np.ndarray
    target_early: np.ndarray
    sr: int
    target_azimuth: float
    interferer_azimuth: float
    target_dry: np.ndarray
    info: dict


def two_talker_mixture(
    target_path,
    interferer_path,
    *,
    target_azimuth: float,
    interferer_azimuth: float,
    head="icub",
    rt60_s: float = 0.3,
    room_size_m=(6.0, 5.0, 3.0),
    renderer_kwargs: dict | None = None,
    distance_m: float = 1.5,
    snr_db: float | None = 10.0,
    sir_db: float = 0.0,
    sr: int = 16_000,
    seed: int = 0,
    duration_s: float | None = None,
) -> Mixture:
    """Render a target and an interferer (real speech) in a room with diffuse real noise.

    Parameters
    ----------
    target_path, interferer_path : path or Talker
        Mono speech recordings (e.g. from :func:`speakerloc.data.speech_files`), or voices
        already loaded (:func:`speakerloc.world.voices.load_voice`) at ``sr``.
    target_azimuth, interferer_azimuth : float
        Directions (deg, positive left) from the head, on the horizontal plane.
    head : ``"icub"`` or a SOFA path / HRIRSet
        The ears (see :func:`speakerloc.world.acoustics.make_renderer`).
    rt60_s : float
        Reverberation time (s) of the image-source room.
    snr_db : float or None
        Target-to-diffuse-noise ratio at the ears (dB, both ears); ``None``: no noise.
    sir_db : float
        Target-to-interferer ratio at the ears (dB, both ears); 0 = equal level.
    renderer_kwargs : dict, optional
        Passed to :func:`speakerloc.world.acoustics.make_renderer` (e.g. ``mic_distance_m`` of
        the free-field pair).
    duration_s : float, optional
        Length (s); default the target's voiced length plus 0.3 s.
    """

    if abs(float(target_azimuth) - float(interferer_azimuth)) < 1e-9:
        raise InputError("target and interferer must come from different directions")
    tv, iv = (v if isinstance(v, Talker) else load_voice(v, sr=sr) for v in (target_path, interferer_path))
    dur = float(duration_s) if duration_s is not None else tv.duration + 0.3
    room = Room(tuple(room_size_m), float(rt60_s))
    head_pos = (0.4 * room.size_m[0], 0.5 * room.size_m[1], min(1.2, 0.5 * room.size_m[2]))
    people = (
        Person("target", float(target_azimuth), 0.0, distance_m, tv, False, "continuous"),
        Person("interferer", float(interferer_azimuth), 0.0, distance_m, iv, False, "continuous"),
    )
    noise, offsets = (), ()
    if snr_db is not None:
        rng = np.random.default_rng(seed)
        noise = tuple(load_noise(p, sr=sr) for p in noise_files())
        r = int(rng.integers(0, len(noise)))
        offsets = ((r, int(rng.integers(0, noise[r].size))),)
    scene = Scene(room, head_pos, people, (), dur, int(seed), int(sr), snr_db, noise, offsets)
    sa = SceneAudio(scene, make_renderer(scene, head, **(renderer_kwargs or {})))
    n = int(round(dur * sr))

    def still(times):
        return np.zeros((np.size(times), 2))

    tgt = sa.render_source(0, 0, n, still)
    early = _early_image(scene.dry(0, 0, n), sa.renderer.ir_at(0, 0.0, 0.0), sr)
    itf = sa.render_source(1, 0, n, still)
    pt, pi = np.mean(tgt**2), np.mean(itf**2)
    if not (pt > 0 and pi > 0):
        raise InputError("a talker is silent at the ears")
    itf = itf * np.sqrt(pt / (pi * 10 ** (sir_db / 10)))
    if snr_db is None:
        nz = np.zeros_like(tgt)
    else:
        nz = sa._noise(0, n)
        nz = nz * np.sqrt(pt / (np.mean(nz**2) * 10 ** (snr_db / 10)))
    mix = tgt + itf + nz
    peak = float(np.max(np.abs(mix)))
    g = 0.9 / peak if peak > 0.9 else 1.0
    dry = scene.dry(0, 0, n)
    info = {
        "head": str(getattr(head, "name", head)).split("/")[-1],
        "room_m": list(room.size_m), "rt60_s": float(rt60_s), "snr_db": snr_db, "sir_db": float(sir_db),
        "distance_m": float(distance_m), "target": str(getattr(target_path, "name", target_path)).split("/")[-1],
        "interferer": str(getattr(interferer_path, "name", interferer_path)).split("/")[-1], "sr": int(sr),
    }
    return Mixture(mix * g, tgt * g, itf * g, nz * g, early * g, int(sr), float(target_azimuth),
                   float(interferer_azimuth), dry, info)


def _early_image(dry: np.ndarray, h: np.ndarray, sr: int) -> np.ndarray:
    """``dry`` through the response ``h`` (2, taps) cut :data:`EARLY_MS` ms after its direct path."""

    env = np.max(np.abs(h), axis=0)
    t0 = int(np.argmax(env >= 0.1 * env.max()))
    cut = t0 + int(EARLY_MS * 1e-3 * sr)
    fade = max(1, int(0.005 * sr))
    he = h[:, : cut + fade].copy()
    if he.shape[1] > cut:
        he[:, cut:] *= np.cos(0.5 * np.pi * (np.arange(he.shape[1] - cut) + 0.5) / fade)[None, :]
    return signal.fftconvolve(dry[None, :], he, axes=-1)[:, : dry.size]
