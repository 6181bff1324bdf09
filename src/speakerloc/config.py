"""iCub defaults, in one place. Angles in degrees, azimuth positive to the LEFT, elevation up.

Every part reads its defaults from here; the CLI and config files override them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from .errors import InputError

#: Pipeline sample rate (Hz). The iCub's microphones run at 48 kHz on the lab's robots.
SR = 48_000
#: Distance between the iCub's two microphones (m).
MIC_DISTANCE_M = 0.145
#: Speed of sound (m/s) at about 20 °C.
SPEED_OF_SOUND = 343.0
#: Gammatone defaults: number of bands and frequency range (Hz).
N_BANDS = 64
FMIN_HZ = 380.0
FMAX_HZ = 7800.0
#: Attention frame length (ms).
FRAME_MS = 85.0


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera on the head: image size (px) and field of view (degrees)."""

    width: int = 320
    height: int = 240
    hfov_deg: float = 71.0
    vfov_deg: float = 56.0
    fps: float = 25.0


@dataclass(frozen=True)
class HeadConfig:
    """Neck limits (degrees) and speed (degrees/s). +yaw turns the head left, +pitch up."""

    yaw_min_deg: float = -45.0
    yaw_max_deg: float = 45.0
    pitch_min_deg: float = -30.0
    pitch_max_deg: float = 22.0
    speed_dps: float = 30.0


@dataclass(frozen=True)
class ICubConfig:
    """The robot as the pipeline sees it."""

    sr: int = SR
    mic_distance_m: float = MIC_DISTANCE_M
    speed_of_sound: float = SPEED_OF_SOUND
    camera: CameraConfig = CameraConfig()
    head: HeadConfig = HeadConfig()


ICUB = ICubConfig()


#: Head models an :class:`AttentionConfig` may name besides ``"body"`` (the body's own ears).
ATTENTION_HEAD_MODELS = ("body", "free-field", "spherical", "measured")


@dataclass(frozen=True)
class AttentionConfig:
    """The audio attention of the loop, one setting for every part of one run.

    The environment, the collector, the live loop, the demo's figures and the saved policies and
    models all build their :class:`~speakerloc.audio.attention.BayesianAzimuthMap` from this (see
    ``BayesianAzimuthMap.from_config``) and write it to their ``config.json``.

    The full iCub setting (48 kHz, 64 bands) runs at about 60x real time on one core
    (``benchmarks/attention.py``); decimated to 16 kHz with 32 bands (still 380-7800 Hz, ITD beams
    with sub-lag interpolation) it costs several times less, which is what makes hundreds of
    full-fidelity episodes affordable. The five fuzzy labels are 30 degrees wide, far coarser than
    either setting's resolution (the demo's map: 68 % of frames within 10 degrees at 16 kHz/32
    bands, 76 % at 48 kHz/64; README).

    Attributes
    ----------
    sr : int
        Lowest rate (Hz) the audio is decimated to; the attention runs at ``rate_for(input_sr)``,
        the lowest ``input_sr / k`` that is still at least ``sr`` (48 kHz -> 16 kHz).
    n_bands : int
        Gammatone bands (ERB-spaced).
    fmin_hz, fmax_hz : float
        Centre frequencies of the lowest and highest band (Hz).
    frame_ms : float
        Attention frame (ms); rounded by the map to whole samples and beams.
    window_frames : int
        Frames whose evidence the map multiplies.
    head_model : str
        Ear model of the beams: ``"body"`` (the body's own, e.g. the simulator's measured HRIRs;
        the free-field iCub pair when the body has none), or a name of
        :data:`speakerloc.audio.headmodel.head_models`.
    """

    sr: int = 16_000
    n_bands: int = 32
    fmin_hz: float = FMIN_HZ
    fmax_hz: float = FMAX_HZ
    frame_ms: float = FRAME_MS
    window_frames: int = 12
    head_model: str = "body"

    def __post_init__(self):
        def is_int(v):
            return isinstance(v, int) and not isinstance(v, bool)

        if not (is_int(self.sr) and 8_000 <= self.sr <= 192_000):
            raise InputError(f"attention sr must be an integer in [8000, 192000] Hz, got {self.sr!r}")
        if not (is_int(self.n_bands) and 1 <= self.n_bands <= 256):
            raise InputError(f"attention n_bands must be an integer in [1, 256], got {self.n_bands!r}")
        if not (is_int(self.window_frames) and 1 <= self.window_frames <= 200):
            raise InputError(f"attention window_frames must be an integer in [1, 200], got {self.window_frames!r}")
        for name in ("fmin_hz", "fmax_hz", "frame_ms"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InputError(f"attention {name} must be a positive number, got {v!r}")
        if not self.fmin_hz < self.fmax_hz < self.sr / 2:
            raise InputError(f"attention bands need fmin_hz < fmax_hz < sr/2, got {self.fmin_hz}, "
                             f"{self.fmax_hz}, sr {self.sr}")
        if not 5.0 <= self.frame_ms <= 1000.0:
            raise InputError(f"attention frame_ms must be in [5, 1000] ms, got {self.frame_ms!r}")
        if self.head_model not in ATTENTION_HEAD_MODELS:
            raise InputError(f"attention head_model {self.head_model!r}: expected one of "
                             f"{', '.join(ATTENTION_HEAD_MODELS)}")

    def rate_for(self, input_sr: int) -> int:
        """Rate (Hz) the attention runs at for audio at ``input_sr``.

        The lowest ``input_sr / k`` (whole ``k``) that is still at least :attr:`sr`: 48 kHz (the
        iCub) gives 16 kHz; 44.1 kHz (YARP's default sound rate) gives 22.05 kHz; a stream already
        between ``sr`` and ``2 sr`` is used as it is.

        Raises
        ------
        InputError
            ``input_sr`` is below :attr:`sr`.
        """
        input_sr = int(input_sr)
        if input_sr < self.sr:
            raise InputError(f"audio at {input_sr} Hz: the attention needs at least {self.sr} Hz")
        k = max(1, input_sr // self.sr)
        while input_sr % k or input_sr // k < self.sr:
            k -= 1
        return input_sr // k

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> AttentionConfig:
        """From :meth:`to_dict`'s form; missing keys take the defaults, unknown keys are refused."""
        if d is None:
            return cls()
        if isinstance(d, AttentionConfig):
            return d
        if not isinstance(d, dict):
            raise InputError(f"attention config must be a mapping, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError(f"attention config: unknown key(s) {unknown}; expected {sorted(known)}")
        return cls(**d)


#: The loop's attention (every part of one run shares it unless told otherwise).
ATTENTION = AttentionConfig()
