"""Binaural rendering of a scene for a moving head, chunk by chunk, faster than real time.

Three heads (a registry, :data:`renderers`; pick one with :func:`make_renderer`):

``"icub"``       the iCub's free-field pair: two omni microphones 0.145 m apart on the head's
                 ear axis, in a pyroomacoustics image-source shoebox room (anechoic when RT60 = 0);
                 early reflections (first :data:`EARLY_MS` ms) with exact fractional delays at
                 every 1° of yaw, the late tail at every 5°.
``"sofa"``       a measured HRIR/BRIR set (SOFA), nearest measured direction, anechoic: the
                 direct path with 1/r gain and propagation delay.
``"sofa+room"``  a measured set plus image-source reflections: the direct path and every early
                 reflection (first :data:`EARLY_MS` ms) through the measured HRIR of its own
                 arrival direction; the late reflections grouped into 30° azimuth sectors on the
                 horizontal plane, each sector through one HRIR (a documented approximation of the
                 diffuse tail: its interaural cues are those of its sector, its spectrum that of
                 the horizontal plane). Reflections follow the head pose in 5° steps, the
                 direct path in the measured set's own steps.

The head rotates, so every response depends on the head pose. A renderer maps (source, pose) to a
*key* (the quantised yaw — 1° by default — or the nearest measured direction) and caches one
response per key. The mixer (:class:`SceneAudio`) cuts time into hops of :data:`HOP` samples on
the absolute sample clock, takes the pose at each hop, and where the key changes from one hop to
the next it crossfades the two responses' outputs over that hop (raised-cosine, the weights sum to
one): head motion never clicks. A response may come in *parts* keyed at different pose steps
(:meth:`Renderer.parts`: the free-field pair's early part and late tail, the measured head's direct
path and reflections); a moving head is mixed part by part, each crossfaded at its own key
changes, which equals crossfading the whole responses (the weights of a part that does not change
sum to one) but convolves the long reverberant tail once per stretch of its coarse key instead of
at every change of the direct path. Image sources depend on the source only (the head turns the
microphones, not the room), so they are computed once per source. Each output range is computed as the *valid* part of an FFT
convolution of the source's dry signal including the response's length of history, and the dry
signal is a pure function of the scene; so a chunk's output does not depend on how time was cut
into chunks, and for a still head chunked output equals one long render.

Diffuse noise: two independent excerpts of one real noise recording, shaped by filters designed
from the head's own diffuse-field response (:meth:`Renderer.diffuse_spectra`: each ear's power
and the interaural cross-spectrum of a spherically isotropic field, sinc(kd) coherence for the
free-field pair, the average over all measured directions for a SOFA set), so the ears receive
noise with the coherence of a real diffuse field. (A sum of a few point sources, as
:func:`speakerloc.audio.render.diffuse_noise` once built, is coherent at its few directions' delays:
GCC-PHAT locks onto them at 20 dB SNR; hence this construction, shared with that function.) The field is scaled once per
scene so that the talker-to-noise ratio at the ears is the scene's ``snr_db``: SNR = mean over
talkers of one talker's power at the ears while it speaks (both ears, head at rest) over the
noise field's power, :func:`speakerloc.audio.render.mix_at_snr`'s definition computed once per
scene instead of per chunk so that chunks mix with the same gain.

References
----------
J. B. Allen, D. A. Berkley, "Image method for efficiently simulating small-room acoustics",
JASA 65(4), 1979. R. Scheibler et al., "Pyroomacoustics", ICASSP 2018 (image sources, Sabine
inversion). T. I. Laakso et al., "Splitting the unit delay", IEEE SP Mag. 1996 (windowed-sinc
fractional delays). E. A. P. Habets, S. Gannot, "Generating sensor signals in isotropic noise
fields", JASA 122(6), 2007 (coherence-shaped noise).
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
from scipy import fft as sfft
from scipy import signal

from ..audio.render import NOISE_TAPS, diffuse_filters
from ..errors import HeadModelError, InputError
from .freefield import FreeFieldRoomRenderer
from .measured import HRIRRenderer, HybridRenderer
from .renderer import (
    EARLY_MS,
    FD_HALF,
    MAX_CACHED,
    MAX_ORDER,
    RESPONSE_BYTES,
    Renderer,
    room_absorption,
)
from .scene import Scene
from .voices import LEVEL_RMS

__all__ = [
    "EARLY_MS", "FD_HALF", "HOP", "MAX_CACHED", "MAX_ORDER", "RESPONSE_BYTES", "SPECTRA_BYTES",
    "FreeFieldRoomRenderer", "HRIRRenderer", "HybridRenderer", "Renderer", "SceneAudio",
    "make_renderer", "renderers", "room_absorption",
]

#: Hop (samples) at which the head pose is sampled; responses crossfade over one hop (5 ms at 48 kHz).
HOP = 240
#: Memory (bytes) for the cached spectra of responses in the mixer (about 100 reverberant
#: responses at a 0.5 s read's FFT size).
SPECTRA_BYTES = 64 * 2**20


#: Registry of heads by name.
renderers: dict[str, type[Renderer]] = {
    "icub": FreeFieldRoomRenderer,
    "sofa": HRIRRenderer,
    "sofa+room": HybridRenderer,
}


def make_renderer(scene: Scene, head="icub", *, yaw_step_deg: float = 1.0, **kwargs) -> Renderer:
    """The renderer for a head: ``"icub"`` (free-field pair in the room), or a SOFA path / HRIRSet
    (``"sofa"`` when the room is anechoic, ``"sofa+room"`` otherwise).

    Raises
    ------
    HeadModelError
        Unknown head name, or a SOFA file that cannot be read.
    """
    if isinstance(head, str) and head in renderers and head != "icub":
        raise HeadModelError(f"head {head!r} needs a SOFA set: pass the SOFA path or an HRIRSet instead")
    if isinstance(head, str) and head == "icub":
        return FreeFieldRoomRenderer(scene, yaw_step_deg=yaw_step_deg, **kwargs)
    if isinstance(head, str) and not Path(head).suffix.lower() == ".sofa":
        raise HeadModelError(f"unknown head {head!r}: expected 'icub' or the path of a .sofa file")
    cls = HRIRRenderer if scene.room.rt60_s <= 0 else HybridRenderer
    return cls(scene, head, yaw_step_deg=yaw_step_deg, **kwargs)


def _fade_in(n: int) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(np.pi * (np.arange(n) + 0.5) / n)


class SceneAudio:
    """The binaural audio of a scene for a head trajectory, rendered on demand by sample range.

    Parameters
    ----------
    scene : Scene
    renderer : Renderer
    hop : int
        Pose sampling hop and crossfade length (samples).
    """

    def __init__(self, scene: Scene, renderer: Renderer, *, hop: int = HOP):
        if renderer.scene is not scene:
            raise InputError("the renderer was built for another scene")
        self.scene, self.renderer, self.hop = scene, renderer, int(hop)
        self._noise_firs = None
        self._spec: OrderedDict = OrderedDict()
        self._spec_bytes = 0
        self._noise_gain = None

    # -- noise ------------------------------------------------------------------------------
    def _diffuse_filters(self) -> np.ndarray:
        """The shaping FIRs (3, taps) of :func:`speakerloc.audio.render.diffuse_filters` for this head."""
        freqs = np.fft.rfftfreq(2 * NOISE_TAPS, 1.0 / self.scene.sr)
        return diffuse_filters(*self.renderer.diffuse_spectra(freqs), taps=NOISE_TAPS)

    def _noise(self, n0: int, n1: int) -> np.ndarray:
        """The unit diffuse noise field at the ears over ``[n0, n1)`` (before the SNR gain)."""
        sc = self.scene
        if sc.snr_db is None:
            return np.zeros((2, n1 - n0))
        if self._noise_firs is None:
            self._noise_firs = self._diffuse_filters()
        f = self._noise_firs
        L = f.shape[-1]
        x1 = sc.noise_stream(0, n0 - L + 1, n1)
        x2 = sc.noise_stream(1, n0 - L + 1, n1)
        y1 = self._valid_conv(x1, f[:2], "noise-1")  # (2, n): left, and x1's part of right
        y2 = self._valid_conv(x2, f[2:3], "noise-2")[0]
        return np.stack([y1[0], y1[1] + y2])

    def noise_field(self, n0: int, n1: int) -> np.ndarray:
        """The unit diffuse noise field at the ears (2, n1 - n0) over samples ``[n0, n1)``, before
        any SNR gain (for callers that mix at an SNR of their own definition)."""
        if self.scene.snr_db is None or not self.scene.noise:
            raise InputError("the scene has no noise recordings (snr_db None); no noise field to render")
        return self._noise(int(n0), int(n1))

    @property
    def noise_gain(self) -> float:
        """Gain applied to the unit noise field so that the talker-to-noise ratio is ``snr_db``."""
        if self._noise_gain is None:
            self._noise_gain = self._calibrate()
        return self._noise_gain

    def _calibrate(self) -> float:
        sc = self.scene
        if sc.snr_db is None:
            return 0.0
        powers = []
        for i, p in enumerate(sc.people):
            if not p.speaks:
                continue
            # the whole voice loop (up to 15 s): its power, not a lucky excerpt's
            x = p.talker.audio[: 15 * sc.sr]
            y = signal.fftconvolve(x[None, :], self.renderer.ir_at(i, 0.0, 0.0), axes=-1)[:, : x.size]
            powers.append(np.mean(y**2))
        if not powers:
            # nobody speaks (silent faces only): relative to a voice at its normal level at 1 m

            powers = [LEVEL_RMS**2]
        pn = float(np.mean(self._noise(0, 5 * sc.sr) ** 2))
        if not pn > 0:
            raise InputError("the noise recording is silent; cannot mix it at an SNR")
        return float(np.sqrt(np.mean(powers) / (pn * 10 ** (sc.snr_db / 10))))

    # -- sources ----------------------------------------------------------------------------
    def _stretches(self, keys: list, j0: int, n0: int, n1: int) -> list:
        """Where each key sounds over [n0, n1), hop by hop: ``(key, s, e, w)`` with ``[s, e)``
        relative to ``n0`` and ``w`` its weights there (1 in its hops, raised-cosine ramps at
        changes; ``None`` when all ones). ``keys[0]`` is the key of the hop before ``n0``'s."""
        H = self.hop
        if all(k == keys[0] for k in keys):  # still head (the common case): one response
            return [(keys[0], 0, n1 - n0, None)]
        ramp = _fade_in(H)
        done, live = [], {}  # live: key -> [start, length, ramps as (position, weights)]

        def close(key):
            s0, n, ramps = live.pop(key)
            w = None
            if ramps:
                w = np.ones(n)
                for pos, r in ramps:
                    w[pos : pos + r.size] = r
            done.append((key, s0, s0 + n, w))

        for jj in range(1, len(keys)):
            j = j0 + jj - 1
            a, b = max(j * H, n0), min((j + 1) * H, n1)
            if b <= a:
                continue
            k, kp = keys[jj], keys[jj - 1]
            if k == kp:
                active = {k: None}
            else:
                r = ramp[a - j * H : b - j * H]
                active = {k: r, kp: 1.0 - r}
            for key in [q for q in live if q not in active]:
                close(key)
            for key, r in active.items():
                st = live.get(key)
                if st is None:
                    st = live[key] = [a - n0, 0, []]
                if r is not None:
                    st[2].append((st[1], r))
                st[1] += b - a
        for key in list(live):
            close(key)
        return done

    def _valid_conv(self, x: np.ndarray, h: np.ndarray, ckey) -> np.ndarray:
        """Valid part of ``x (n,) * h (k, L)``: (k, n - L + 1). Response spectra are cached
        (least recently used dropped beyond :data:`SPECTRA_BYTES`): a still head convolves every
        chunk with the same response at the same FFT size, and a head sweeping back and forth
        meets the same poses again. FFT sizes are rounded up to a multiple of 1024 so that
        stretches of slightly different lengths share them."""

        L = h.shape[-1]
        m = x.size - L + 1
        nfft = sfft.next_fast_len(-(-x.size // 1024) * 1024, real=True)
        k = (ckey, nfft)
        H = self._spec.get(k)
        if H is None:
            H = self._spec[k] = sfft.rfft(h, nfft, axis=-1)
            self._spec_bytes += H.nbytes
            while self._spec_bytes > SPECTRA_BYTES and len(self._spec) > 1:
                self._spec_bytes -= self._spec.pop(next(iter(self._spec))).nbytes
        else:
            self._spec.move_to_end(k)
        return sfft.irfft(sfft.rfft(x, nfft) * H, nfft, axis=-1)[:, L - 1 : L - 1 + m]

    def render_source(self, i: int, n0: int, n1: int, pose_fn) -> np.ndarray:
        """Binaural image (2, n1 - n0) of source ``i`` over samples ``[n0, n1)`` (no noise).

        A head that keeps one pose key over the range (and the hop before it) is rendered with
        the whole response in one convolution. A moving head is rendered part by part
        (:meth:`Renderer.parts`), each part crossfaded at its own key changes, so a part that
        changes rarely (the long late tail) is convolved once per stretch of its key instead of
        once per change of the direct path. The parts sum to the whole response, so the two
        ways agree to rounding and a head that stops or starts does not click.
        """
        sc, H = self.scene, self.hop
        out = np.zeros((2, n1 - n0))
        if not sc.people[i].sounds or n1 <= n0:
            return out
        j0, j1 = n0 // H, -(-n1 // H)
        times = np.arange(j0 - 1, j1) * H / sc.sr
        poses = np.asarray(pose_fn(times), dtype=np.float64).reshape(-1, 2)
        keys = self.renderer.keys(i, poses)
        if all(k == keys[0] for k in keys):
            parts = [("full", keys)]
        else:
            parts = self.renderer.parts(i, keys)
        jobs = []  # (out slice start, end, part, key, dry start, response, weights)
        for part, pkeys in parts:
            for key, s, e, w in self._stretches(pkeys, j0, n0, n1):
                off, h = self.renderer.part_ir(i, part, key)
                a = n0 + s - off  # the dry sample the part's first tap hears at the stretch start
                if sc.is_silent(i, a - h.shape[-1] + 1, a + (e - s)):
                    continue
                jobs.append((s, e, part, key, a, h, w))
        if not jobs:
            return out
        # one read of the dry signal for all stretches (a pure function of the scene: slices of
        # it equal separate reads)
        lo = min(a - h.shape[-1] + 1 for _, _, _, _, a, h, _ in jobs)
        hi = max(a + (e - s) for s, e, _, _, a, _, _ in jobs)
        dry = sc.dry(i, lo, hi)
        for s, e, part, key, a, h, w in jobs:
            x = dry[a - h.shape[-1] + 1 - lo : a + (e - s) - lo]
            y = self._valid_conv(x, h, (i, part, key))
            out[:, s:e] += y if w is None else y * w
        return out

    def render(self, n0: int, n1: int, pose_fn, *, noise: bool = True) -> np.ndarray:
        """The ears' signals (2, n1 - n0) over samples ``[n0, n1)``: every source plus the noise.

        Parameters
        ----------
        n0, n1 : int
            Absolute sample range (sample 0 = scene time 0).
        pose_fn : callable
            ``pose_fn(times)`` → (n, 2) head (pan, tilt) in degrees at times (s).
        noise : bool
            Add the diffuse noise (when the scene has some).
        """
        n0, n1 = int(n0), int(n1)
        if n1 < n0:
            raise InputError(f"sample range [{n0}, {n1}) is reversed")
        out = np.zeros((2, n1 - n0))
        for i in range(len(self.scene.people)):
            out += self.render_source(i, n0, n1, pose_fn)
        if noise and self.scene.snr_db is not None and n1 > n0:
            g = self.noise_gain
            if g > 0:
                out += g * self._noise(n0, n1)
        return out
