"""iCub defaults, in one place. Angles in degrees, azimuth positive to the LEFT, elevation up.

Every part reads its defaults from here; the CLI and config files override them.
"""

from __future__ import annotations

from dataclasses import dataclass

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
