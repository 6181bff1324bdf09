"""The deep localiser network and its output coding.

Azimuth is coded over the full circle as ``n_azimuth`` classes (1° bins by default) with a
wrapped-Gaussian soft target; elevation as classes over [el_min, el_max] with a Gaussian target.
Decoding takes the posterior's peak and refines it with the circular mean of the bins around it,
so the estimate is not quantised to the bin width. A two-microphone head cannot tell front from
back by time cues alone; the full-circle coding lets the network use spectral (pinna/torso) cues
where the data has them and spreads its mass over both mirror images where it does not.

Network: a 1-D convolution stack over interaural lags with the frequency bands as channels (GCC
pattern), a small dense layer for the per-band level/coherence cues, a shared trunk and two heads.

A model may hold several such networks (``NetConfig.members``), trained side by side from
different initialisations and batch orders; their posteriors are averaged. With a thousand or two
self-labels one network's azimuth map wobbles by a degree or two from direction to direction
(variance, not bias: two seeds wobble differently), and the average of a few cancels most of it.

References
----------
W. He, P. Motlicek, J.-M. Odobez, "Deep neural networks for multiple speaker detection and
localization", ICRA 2018 (Gaussian-coded DOA posterior over 360 classes).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
import torch
from torch import nn

from ..angles import wrap_deg
from .features import N_CUES

torch.set_num_threads(1)


@dataclass(frozen=True)
class NetConfig:
    """Network shape (saved in every model file)."""

    n_bands: int = 32
    n_lags: int = 81
    conv_channels: tuple[int, ...] = (48, 48, 32)
    cue_hidden: int = 64
    hidden: int = 128
    dropout: float = 0.1
    n_azimuth: int = 360
    el_min_deg: float = -90.0
    el_max_deg: float = 90.0
    el_step_deg: float = 5.0
    members: int = 1

    @property
    def n_elevation(self) -> int:
        return int(round((self.el_max_deg - self.el_min_deg) / self.el_step_deg)) + 1

    @property
    def azimuth_grid(self) -> np.ndarray:
        """Class centres (deg) in [-180, 180)."""
        return -180.0 + np.arange(self.n_azimuth) * 360.0 / self.n_azimuth

    @property
    def elevation_grid(self) -> np.ndarray:
        return self.el_min_deg + np.arange(self.n_elevation) * self.el_step_deg

    def to_dict(self) -> dict:
        return {**asdict(self), "conv_channels": list(self.conv_channels)}

    @classmethod
    def from_dict(cls, d: dict) -> NetConfig:
        return cls(**{**d, "conv_channels": tuple(d["conv_channels"])})

    def member(self) -> NetConfig:
        """The config of one member network."""
        return replace(self, members=1)


class LocaliserNet(nn.Module):
    """GCC (N, bands, lags) + cues (N, 4, bands) → azimuth logits (N, n_azimuth), elevation logits."""

    def __init__(self, cfg: NetConfig = NetConfig()):
        super().__init__()
        self.cfg = cfg
        layers, c_in, n = [], cfg.n_bands, cfg.n_lags
        for i, c_out in enumerate(cfg.conv_channels):
            stride = 1 if i == 0 else 2
            k = 7 if i == 0 else 5
            layers += [nn.Conv1d(c_in, c_out, k, stride=stride, padding=k // 2),
                       nn.BatchNorm1d(c_out), nn.ReLU()]
            n = (n + 2 * (k // 2) - k) // stride + 1
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        self.cue = nn.Sequential(nn.Linear(N_CUES * cfg.n_bands, cfg.cue_hidden), nn.ReLU())
        self.trunk = nn.Sequential(
            nn.Linear(c_in * n + cfg.cue_hidden, cfg.hidden), nn.ReLU(), nn.Dropout(cfg.dropout),
            nn.Linear(cfg.hidden, cfg.hidden), nn.ReLU(),
        )
        self.az_head = nn.Linear(cfg.hidden, cfg.n_azimuth)
        self.el_head = nn.Linear(cfg.hidden, cfg.n_elevation)
        # Standardisation of the cues, fitted on the training split and saved with the weights.
        self.register_buffer("cue_mean", torch.zeros(1, N_CUES, cfg.n_bands))
        self.register_buffer("cue_std", torch.ones(1, N_CUES, cfg.n_bands))

    def forward(self, gcc: torch.Tensor, cues: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cues = (cues - self.cue_mean) / self.cue_std
        h = self.conv(gcc).flatten(1)
        z = self.trunk(torch.cat([h, self.cue(cues.flatten(1))], dim=1))
        return self.az_head(z), self.el_head(z)

    def n_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def member_logits(self, gcc, cues) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return [self(gcc, cues)]

    def set_cue_standardisation(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.cue_mean.copy_(mean)
        self.cue_std.copy_(std)


class LocaliserEnsemble(nn.Module):
    """``cfg.members`` :class:`LocaliserNet` s whose posteriors are averaged.

    :meth:`forward` returns the log of the mean posterior (a valid logit: its softmax is the mean
    posterior), so callers treat it like one network; :meth:`member_logits` gives each member's
    own logits, for training each member on its own loss.
    """

    def __init__(self, cfg: NetConfig):
        super().__init__()
        if cfg.members < 1:
            raise ValueError(f"members must be >= 1, got {cfg.members}")
        self.cfg = cfg
        self.members = nn.ModuleList(LocaliserNet(cfg.member()) for _ in range(cfg.members))

    def member_logits(self, gcc, cues) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return [m(gcc, cues) for m in self.members]

    def forward(self, gcc, cues):
        outs = self.member_logits(gcc, cues)
        k = torch.log(torch.tensor(float(len(outs))))
        az = torch.logsumexp(torch.stack([torch.log_softmax(o[0], 1) for o in outs]), 0) - k
        el = torch.logsumexp(torch.stack([torch.log_softmax(o[1], 1) for o in outs]), 0) - k
        return az, el

    def set_cue_standardisation(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        for m in self.members:
            m.cue_mean.copy_(mean)
            m.cue_std.copy_(std)

    def n_params(self) -> int:
        return sum(p.numel() for p in self.parameters())


def build_net(cfg: NetConfig) -> LocaliserNet | LocaliserEnsemble:
    """One :class:`LocaliserNet` (``members == 1``, the layout of version-1 model files) or a
    :class:`LocaliserEnsemble`."""
    return LocaliserNet(cfg) if cfg.members == 1 else LocaliserEnsemble(cfg)


def azimuth_target(azimuth_deg, cfg: NetConfig, sigma_deg: float) -> np.ndarray:
    """Wrapped-Gaussian soft target (N, n_azimuth), each row summing to 1."""
    d = wrap_deg(np.asarray(azimuth_deg, float)[:, None] - cfg.azimuth_grid[None])
    t = np.exp(-0.5 * (d / sigma_deg) ** 2)
    return t / t.sum(1, keepdims=True)


def elevation_target(elevation_deg, cfg: NetConfig, sigma_deg: float) -> np.ndarray:
    """Gaussian soft target over the elevation classes (N, n_elevation)."""
    d = np.asarray(elevation_deg, float)[:, None] - cfg.elevation_grid[None]
    t = np.exp(-0.5 * (d / sigma_deg) ** 2)
    return t / t.sum(1, keepdims=True)


def decode_azimuth(prob: np.ndarray, cfg: NetConfig, *, half_width_deg: float = 10.0,
                   conf_width_deg: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Posterior (N, n_azimuth) → azimuth (deg, (-180, 180]) and confidence in [0, 1].

    The estimate is the circular mean of the bins within ``half_width_deg`` of the peak; the
    confidence is the posterior mass within ``conf_width_deg`` of the estimate.
    """
    grid = cfg.azimuth_grid
    k = np.argmax(prob, axis=1)
    d = wrap_deg(grid[None] - grid[k][:, None])
    near = np.abs(d) <= half_width_deg
    w = prob * near
    rad = np.deg2rad(grid)
    az = np.rad2deg(np.arctan2((w * np.sin(rad)).sum(1), (w * np.cos(rad)).sum(1)))
    az = np.where(az <= -180.0, az + 360.0, az)
    d2 = np.abs(wrap_deg(grid[None] - az[:, None]))
    conf = (prob * (d2 <= conf_width_deg)).sum(1)
    return az, conf


def decode_elevation(prob: np.ndarray, cfg: NetConfig, *, half_width_deg: float = 10.0) -> np.ndarray:
    """Posterior (N, n_elevation) → elevation (deg): mean of the bins near the peak."""
    grid = cfg.elevation_grid
    k = np.argmax(prob, axis=1)
    near = np.abs(grid[None] - grid[k][:, None]) <= half_width_deg
    w = prob * near
    return (w * grid[None]).sum(1) / np.maximum(w.sum(1), 1e-12)
