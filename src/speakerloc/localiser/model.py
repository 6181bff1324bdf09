"""The deep localiser network and its output coding.

Azimuth is coded over the full circle as ``n_azimuth`` classes (1° bins by default) with a
wrapped-Gaussian soft target; elevation as classes over [el_min, el_max] with a Gaussian target.
Decoding takes the posterior's peak and refines it with the circular mean of the bins around it,
so the estimate is not quantised to the bin width. A two-microphone head cannot tell front from
back by time cues alone; the full-circle coding lets the network use spectral (pinna/torso) cues
where the data has them and spreads its mass over both mirror images where it does not.

Network: a 1-D convolution stack over interaural lags with the frequency bands as channels (GCC
pattern), a small dense layer for the per-band level/coherence cues, a shared trunk and two heads.

Physical prior (``NetConfig.prior_itd_s`` set): the azimuth logits are the sum of a fixed-form
physical term and the learned head,

    logit(a) = κ · Σ_b softmax(β)_b gcc[b, τ(a)]  +  head(z)(a),

i.e. the band-weighted GCC read at each azimuth class's interaural delay τ(a) under a head
model (free field ``τ = D sin(a) / c`` for the iCub's bare pair; a GCC-PHAT posterior over
azimuth; front and back images get the same delay, as they must), plus the network's residual.
``κ`` (sharpness) and the band weights ``β`` are ``n_bands + 1`` learned numbers; training starts
``β`` in proportion to the bands' widths (every Hz alike, as a full-band GCC-PHAT: with every ERB
band alike the narrow low bands blunt the peak, and the demo's prior alone erred by 15.1° over
−90…90° instead of 5.9°). The head starts at zero, so an untrained network is that GCC-PHAT
posterior. In the demo's room (seed 0) the trained prior alone (residual zeroed) erred by 5.9° /
3.5° (−90…90° / labelled range), prior and residual 5.1° / 3.0°, GCC-PHAT 8.0° / 4.2°, the
network without the prior 14.1° / 8.0°. What the labels teach is then only the
correction: the room's and the head's departures from the free-field delays, the bands to trust,
the front/back side and the noise-robust shape of the peak. Where there are no labels (the robot
rarely fixates talkers beyond ±70°) the soft-max loss's gradient on the residual is tiny (it is
``posterior − target``, and a frontal sample's posterior puts little mass there) but always of
one sign, and Adam, which scales steps by the gradient's typical size, would still drive those
classes down until no lateral estimate survives (trained on ±40° of a dummy head, 64° error at
60-90° against 44° for the network alone). Training therefore adds ``residual_l2 · mean(head²)``
(:class:`~speakerloc.localiser.train.LocaliserTrainConfig`): the residual moves only where the
labels pay for it, and the map beyond them stays the physical one (7° on that test).
The prior needs only the head model's delays (from the microphone distance: the robot's
geometry, not a label). It is only as right as that model: on a dummy head whose shadow makes
the delays reach 0.73 ms at 90° where a bare pair 0.15 m apart has 0.44 ms, free-field delays
leave every source beyond ~50° without a class that reads its lag (a spherical head fits it).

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
    # the physical prior (module docstring): the head model's interaural delay (s) of each
    # azimuth class and the lag grid's half-width (s, the features' max_itd_s). None: no prior
    # (the layout of every model file written before it)
    prior_itd_s: tuple[float, ...] | None = None
    prior_max_lag_s: float = 1.0e-3
    prior_gain: float = 20.0  # κ's starting value: the prior's sharpness before training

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
        d = {**asdict(self), "conv_channels": list(self.conv_channels)}
        if self.prior_itd_s is not None:
            d["prior_itd_s"] = [float(v) for v in self.prior_itd_s]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> NetConfig:
        d = {**d, "conv_channels": tuple(d["conv_channels"])}
        if d.get("prior_itd_s") is not None:
            if len(d["prior_itd_s"]) != d.get("n_azimuth", cls.n_azimuth):
                raise ValueError(f"prior_itd_s has {len(d['prior_itd_s'])} delays for "
                                 f"{d.get('n_azimuth', cls.n_azimuth)} azimuth classes")
            d["prior_itd_s"] = tuple(float(v) for v in d["prior_itd_s"])
        return cls(**d)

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
        if cfg.prior_itd_s is not None:
            # the residual starts at zero: before training the azimuth posterior is the prior's
            nn.init.zeros_(self.az_head.weight)
            nn.init.zeros_(self.az_head.bias)
            self.prior_band_logits = nn.Parameter(torch.zeros(cfg.n_bands))
            self.prior_log_gain = nn.Parameter(torch.tensor(float(np.log(cfg.prior_gain))))
            # not saved: it follows from the config (linear interpolation of the lag grid at τ(a))
            self.register_buffer("prior_interp", torch.from_numpy(prior_interpolation(cfg)), persistent=False)
        # Standardisation of the cues, fitted on the training split and saved with the weights.
        self.register_buffer("cue_mean", torch.zeros(1, N_CUES, cfg.n_bands))
        self.register_buffer("cue_std", torch.ones(1, N_CUES, cfg.n_bands))

    def forward(self, gcc: torch.Tensor, cues: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cues = (cues - self.cue_mean) / self.cue_std
        h = self.conv(gcc).flatten(1)
        z = self.trunk(torch.cat([h, self.cue(cues.flatten(1))], dim=1))
        az = self.az_head(z)
        if self.cfg.prior_itd_s is not None:
            self.residual = az  # kept for the training loss, which penalises its size
            az = az + self.prior_logits(gcc)
        return az, self.el_head(z)

    def prior_logits(self, gcc: torch.Tensor) -> torch.Tensor:
        """The physical term (N, n_azimuth): κ · band-weighted GCC at each class's delay τ(a)."""
        w = torch.softmax(self.prior_band_logits, 0)
        return torch.exp(self.prior_log_gain) * (torch.einsum("nbl,b->nl", gcc, w) @ self.prior_interp)

    def n_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def member_logits(self, gcc, cues) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return [self(gcc, cues)]

    def set_cue_standardisation(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.cue_mean.copy_(mean)
        self.cue_std.copy_(std)

    def set_prior_band_weights(self, weights) -> None:
        """Start the prior's band weights at ``weights`` (n_bands, > 0; normalised by the softmax)."""
        with torch.no_grad():
            self.prior_band_logits.copy_(torch.log(torch.as_tensor(weights, dtype=torch.float32)))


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

    def set_prior_band_weights(self, weights) -> None:
        for m in self.members:
            m.set_prior_band_weights(weights)

    def n_params(self) -> int:
        return sum(p.numel() for p in self.parameters())


def build_net(cfg: NetConfig) -> LocaliserNet | LocaliserEnsemble:
    """One :class:`LocaliserNet` (``members == 1``, the layout of version-1 model files) or a
    :class:`LocaliserEnsemble`."""
    return LocaliserNet(cfg) if cfg.members == 1 else LocaliserEnsemble(cfg)


def prior_interpolation(cfg: NetConfig) -> np.ndarray:
    """(n_lags, n_azimuth) float32: column ``a`` reads a lag curve linearly at azimuth class
    ``a``'s delay ``cfg.prior_itd_s[a]`` (clipped to the lag grid)."""
    tau = np.asarray(cfg.prior_itd_s, dtype=np.float64)
    pos = np.clip((tau + cfg.prior_max_lag_s) / (2 * cfg.prior_max_lag_s) * (cfg.n_lags - 1), 0, cfg.n_lags - 1)
    lo = np.minimum(np.floor(pos).astype(int), cfg.n_lags - 2)
    frac = pos - lo
    m = np.zeros((cfg.n_lags, cfg.n_azimuth), np.float32)
    cols = np.arange(cfg.n_azimuth)
    m[lo, cols] = 1 - frac
    m[lo + 1, cols] += frac
    return m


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
