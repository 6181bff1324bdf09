"""A learned time-frequency mask for the attended talker, steered by the head's own cues.

The mask network sees, per frame and bin, the binaural evidence *relative to the steering
direction* (so one network serves any direction and, through the head's own transfer functions,
any head):

* the interaural phase residual of the frame and of the short-time covariance (cos, sin of the
  cross-spectrum's phase minus the target direction's expected phase, from the head's RTF);
* the interaural level residual of both (dB minus the target direction's expected ILD);
* the covariance's coherence (direct sound vs diffuse field);
* the direction-likelihood mask of the ``"mask"`` method (:func:`speakerloc.audio.spatial.direction_posterior`);
* how far the best-matching direction lies from the target and how much worse the target fits;
* the reference ear's log power relative to its running mean, and the bin's frequency.

It is a small causal convolutional network over (time, frequency) (:class:`MaskNet`: dilated
convolutions in time, so it looks 30 frames (240 ms) back and none ahead, and a summary of the
whole frame; about 30 k weights), run frame
by frame with a history buffer by :class:`MaskStream`, so the output streams with the same
24 ms latency as the other methods.

Self-supervised training data (:func:`training_set`): single-talker segments rendered at known
directions (what the robot hears when one person talks, labelled with the direction it
localised), summed in pairs with diffuse noise; the target of the network is the ideal ratio of
the first segment's early image to the rest, which exists because the parts were recorded apart.
The shipped model is trained on the tuning head (MIT KEMAR), the Surrey Cortex head and bare
microphone pairs in the tuning room (6×5×3 m) with the tuning voices only (``speakerloc make-models enhance``); heads, room and voices of the
benchmark's test set are never seen.

Model files are read with :func:`speakerloc.modelfile.load_weights` (no code runs from the file)
and checked against the network's own shapes.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError, ModelFileError

#: Input channels of the shipped network's first version, in order (a model's ``config.json``
#: names its own, an ordered subset of :data:`ALL_FEATURES`).
FEATURES = ("ipd_cos", "ipd_sin", "ild", "ipd_cos_s", "ipd_sin_s", "ild_s", "coherence", "dir_mask",
            "log_power", "best_offset", "fit_gap", "freq")
#: Every input channel :func:`frame_features` computes, in order: :data:`FEATURES`, then spectral
#: ones (the other ear's log power relative to its running mean; the reference ear's log spectrum
#: relative to the frame's mean over frequency: the envelope and harmonics, whatever the level).
ALL_FEATURES = FEATURES + ("log_power_other", "log_spectrum")
#: What the mask multiplies: the reference ear, or the sum of both ears aligned by the head's RTF
#: at the target (the delay-and-sum filter, distortionless for the reference ear's direct sound).
MASKED = ("ear", "rtf-sum")
#: What a mask model file is called in messages.
WHAT = "speakerloc enhancement mask model"
#: Largest model file accepted (bytes of weights): the shipped one is ~100 kB.
MAX_BYTES = 8 << 20
#: Time constant (s) of the running mean of the log power feature.
LOGPOW_TAU_S = 2.0


@dataclass(frozen=True)
class MaskNetConfig:
    """Shape of :class:`MaskNet` (stored in the model's ``config.json``).

    Attributes
    ----------
    channels : int
        Width of every hidden layer.
    freq_kernel : int
        Kernel size across frequency (odd).
    dilations : tuple of int
        Time dilation of each kernel-3 causal layer.
    floor : float
        Smallest mask value (the output is ``floor + (1 - floor) * sigmoid``).
    global_context : bool
        Add to every bin a summary of the whole frame (the mean over frequency of the last
        layer, through a 1×1 layer): whether and where the target talks at other frequencies.
    gru_hidden : int
        With > 0, a GRU of this width runs over time in every bin (weights shared across bins)
        after the convolutions: context of any length at a per-frame cost.
    features : tuple of str
        The input channels (an ordered subset of :data:`ALL_FEATURES`).
    masked : str
        What the mask multiplies (:data:`MASKED`).
    """

    channels: int = 24
    freq_kernel: int = 5
    dilations: tuple = (1, 2, 4, 8)
    floor: float = 0.05
    global_context: bool = True
    gru_hidden: int = 0
    features: tuple = FEATURES
    masked: str = "ear"

    def __post_init__(self):
        if not (isinstance(self.gru_hidden, int) and 0 <= self.gru_hidden <= 256):
            raise InputError(f"gru_hidden must be an int in [0, 256], got {self.gru_hidden!r}")
        f = tuple(self.features)
        pos = [ALL_FEATURES.index(v) if v in ALL_FEATURES else -1 for v in f]
        if not f or min(pos) < 0 or pos != sorted(set(pos)):
            raise InputError(f"features must be an ordered subset of {list(ALL_FEATURES)}, got {list(f)}")
        object.__setattr__(self, "features", f)
        if self.masked not in MASKED:
            raise InputError(f"masked must be one of {list(MASKED)}, got {self.masked!r}")
        if not (isinstance(self.channels, int) and 1 <= self.channels <= 256):
            raise InputError(f"channels must be an int in [1, 256], got {self.channels!r}")
        if not (isinstance(self.freq_kernel, int) and self.freq_kernel % 2 == 1 and 1 <= self.freq_kernel <= 15):
            raise InputError(f"freq_kernel must be odd in [1, 15], got {self.freq_kernel!r}")
        d = tuple(self.dilations)
        if not d or not all(isinstance(v, int) and 1 <= v <= 64 for v in d):
            raise InputError(f"dilations must be ints in [1, 64], got {self.dilations!r}")
        object.__setattr__(self, "dilations", d)
        if not (isinstance(self.floor, (int, float)) and 0.0 <= self.floor < 1.0):
            raise InputError(f"floor must be in [0, 1), got {self.floor!r}")

    @property
    def history(self) -> int:
        """Frames of the past the network looks at (beyond the current one)."""
        return int(sum(2 * d for d in self.dilations))

    def to_dict(self) -> dict:
        """The ``net`` entry of ``config.json`` (the features are stored beside it)."""
        d = asdict(self) | {"dilations": list(self.dilations)}
        del d["features"]
        return d

    @property
    def feature_index(self) -> list[int]:
        """Rows of :func:`frame_features`' output the network reads."""
        return [ALL_FEATURES.index(v) for v in self.features]


class FeatureState:
    """Running state of the features of one stream (the log power's per-bin mean)."""

    def __init__(self, bins: int, hop: int, sr: int, freqs: np.ndarray):
        self.mean_lp: np.ndarray | None = None
        self.mean_lpo: np.ndarray | None = None
        self.rho = math.exp(-hop / (LOGPOW_TAU_S * sr))
        self.freq = np.clip(np.asarray(freqs, dtype=np.float64) / 8000.0, 0.0, 1.5)
        self.bins = bins


def frame_features(st: FeatureState, X, R, d, c, m, grid_az, az_front: float, ref: int) -> np.ndarray:
    """The network's input for one frame, shape (len(ALL_FEATURES), bins), float32.

    Parameters
    ----------
    st : FeatureState
    X : ndarray, shape (2, bins), complex
        The frame's spectra (channel 0 left).
    R : ndarray, shape (bins, 2, 2), complex
        The smoothed short-time covariance.
    d : ndarray, shape (2, bins), complex
        The head's RTF at the target, relative to the reference ear (``d[ref] = 1``).
    c : ndarray, shape (G, bins)
        Direction match of each grid direction (:func:`speakerloc.audio.spatial.direction_match`).
    m : ndarray, shape (bins,)
        The direction-likelihood mask.
    grid_az : ndarray, shape (G,)
        Grid directions (deg, front hemifield).
    az_front : float
        Target direction mirrored to the front (deg).
    ref : int
        Reference (output) ear.
    """
    o = 1 - ref
    xa, xb, db = X[ref], X[o], d[o]
    eps = 1e-12
    p = xa * np.conj(xb) * db
    p = p / (np.abs(p) + eps)
    exp_ild = -20.0 * np.log10(np.abs(db) + eps)  # expected 20 log10 |d_ref / d_other|
    ild = 10.0 * np.log10((np.abs(xa) ** 2 + eps) / (np.abs(xb) ** 2 + eps)) - exp_ild
    raa, rbb, rab = R[:, ref, ref].real, R[:, o, o].real, R[:, ref, o]
    ps = rab * db
    ps = ps / (np.abs(ps) + eps)
    ild_s = 10.0 * np.log10((raa + eps) / (rbb + eps)) - exp_ild
    coh = np.abs(rab) / np.sqrt(raa * rbb + eps)
    lp = np.log10(np.abs(xa) ** 2 + 1e-10)
    lpo = np.log10(np.abs(xb) ** 2 + 1e-10)
    if st.mean_lp is None:
        st.mean_lp, st.mean_lpo = lp.copy(), lpo.copy()
    st.mean_lp = st.rho * st.mean_lp + (1.0 - st.rho) * lp
    st.mean_lpo = st.rho * st.mean_lpo + (1.0 - st.rho) * lpo
    jt = int(np.argmin(np.abs(grid_az - az_front)))
    best = np.argmax(c, axis=0)
    off = np.abs(grid_az[best] - az_front) / 90.0
    gap = c[jt] - c[best, np.arange(c.shape[1])]
    f = np.stack([p.real, p.imag, np.clip(ild, -30, 30) / 10.0, ps.real, ps.imag, np.clip(ild_s, -30, 30) / 10.0,
                  coh, m, np.clip(lp - st.mean_lp, -6, 6) / 2.0, off, gap * 4.0, st.freq,
                  np.clip(lpo - st.mean_lpo, -6, 6) / 2.0, np.clip(lp - lp.mean(), -6, 6) / 2.0])
    return f.astype(np.float32)


def _torch():
    import torch  # lazy: about 1 s to import, needed by the learned method only

    # one frame is a few small products: a thread pool on a busy machine costs 30× more than it
    # saves (measured: 38 ms a frame with 2 threads under load, 1.4 ms with one)
    torch.set_num_threads(1)
    return torch


def make_net(cfg: MaskNetConfig):
    """The mask network (a torch module) of shape ``cfg``; input (B, C, T, F), output (B, T, F)."""
    torch = _torch()
    nn = torch.nn

    class MaskNet(nn.Module):
        def __init__(self):
            super().__init__()
            ch, kf = cfg.channels, cfg.freq_kernel
            layers, cin = [], len(cfg.features)
            for dl in cfg.dilations:
                layers.append(nn.Conv2d(cin, ch, (3, kf), dilation=(dl, 1), padding=(0, kf // 2)))
                cin = ch
            self.convs = nn.ModuleList(layers)
            if cfg.global_context:
                self.glob = nn.Conv2d(ch, ch, 1)
            if cfg.gru_hidden:
                self.gru = nn.GRU(ch, cfg.gru_hidden, batch_first=True)
            self.out = nn.Conv2d(cfg.gru_hidden or ch, 1, 1)

        def head(self, x, h0=None):
            """Mask (B, T, F) and the GRU's last state (or None) from the last convolution's
            output (B, ch, T, F); ``h0`` (1, B F, hidden): the GRU's state before it."""
            if cfg.global_context:
                x = x + torch.relu(self.glob(x.mean(dim=-1, keepdim=True)))
            h = None
            if cfg.gru_hidden:
                B, C, T, F = x.shape
                y, h = self.gru(x.permute(0, 3, 2, 1).reshape(B * F, T, C), h0)
                x = y.reshape(B, F, T, cfg.gru_hidden).permute(0, 3, 2, 1)
            return cfg.floor + (1.0 - cfg.floor) * torch.sigmoid(self.out(x)[:, 0]), h

        def forward(self, x):
            for conv, dl in zip(self.convs, cfg.dilations, strict=True):
                # causal in time: pad the past only
                x = torch.relu(conv(nn.functional.pad(x, (0, 0, 2 * dl, 0))))
            return self.head(x)[0]

    net = MaskNet()
    net.cfg = cfg
    return net


class MaskStream:
    """Runs a :class:`MaskNet` frame by frame (keeps each layer's past inputs).

    ``step(features)`` with features (C, bins) returns the mask (bins,) that the whole-sequence
    ``forward`` gives for that frame.
    """

    def __init__(self, net, cfg: MaskNetConfig):
        self.net, self.cfg = net, cfg
        self._hist: list | None = None
        self._h = None
        self._rows = cfg.feature_index

    def step(self, feat: np.ndarray) -> np.ndarray:
        """The mask (bins,) of the frame whose :func:`frame_features` are ``feat``."""
        torch = _torch()
        with torch.no_grad():
            x = torch.from_numpy(np.ascontiguousarray(feat[self._rows], dtype=np.float32))[None, :, None, :]
            if self._hist is None:
                self._hist = [torch.zeros((1, x.shape[1] if i == 0 else self.cfg.channels, 2 * dl, x.shape[-1]))
                              for i, dl in enumerate(self.cfg.dilations)]
            for i, conv in enumerate(self.net.convs):
                h = torch.cat([self._hist[i], x], dim=2)
                self._hist[i] = h[:, :, 1:]
                x = torch.relu(conv(h))
            y, self._h = self.net.head(x, self._h)
            y = y[0, 0]
        return y.numpy().astype(np.float64)


def default_model_dir() -> Path:
    """Where the shipped mask model lives (``speakerloc/models/enhance/``)."""
    return Path(__file__).resolve().parents[1] / "models" / "enhance"


def save_model(net, cfg: MaskNetConfig, out_dir, *, info: dict | None = None) -> Path:
    """Write ``mask.pt`` (weights only) and ``config.json`` into ``out_dir`` (atomically)."""
    from ..atomic import atomic_path, write_json

    torch = _torch()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "mask.pt") as tmp:
        torch.save({k: v.detach().clone() for k, v in net.state_dict().items()}, tmp)
    write_json(out / "config.json", {"net": cfg.to_dict(), "features": list(cfg.features), **(info or {})}, indent=1)
    return out / "mask.pt"


@lru_cache(maxsize=4)
def _load_cached(path: str, mtime: float):
    return _load(Path(path))


def load_model(path=None):
    """The mask network and its config from ``path`` (a folder with ``mask.pt`` + ``config.json``,
    or the ``mask.pt`` itself); default the shipped model.

    Raises
    ------
    ModelFileError
        Missing or foreign file, weights that do not fit the config, features the code does not
        compute.
    UnsafeModelFileError
        A file whose loading would run code.
    """
    p = Path(path) if path is not None else default_model_dir()
    if p.is_dir():
        p = p / "mask.pt"
    if not p.is_file():
        raise ModelFileError(f"{WHAT} {p} does not exist; make it with `speakerloc make-models enhance`")
    return _load_cached(str(p.resolve()), p.stat().st_mtime)


def _load(p: Path):
    from ..modelfile import check_state_dict, load_weights

    cj = p.with_name("config.json")
    try:
        doc = json.loads(cj.read_text())
        net_doc = {k: (tuple(v) if k == "dilations" else v) for k, v in doc["net"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ModelFileError(f"{cj}: not a readable config of a {WHAT}: {exc}") from exc
    try:
        cfg = MaskNetConfig(**net_doc, features=tuple(doc.get("features", [])))
    except InputError as exc:
        raise ModelFileError(f"{cj}: the model's inputs (features {doc.get('features')}) or shape are not "
                             f"what this code computes ({list(ALL_FEATURES)}): {exc}") from exc
    except TypeError as exc:
        raise ModelFileError(f"{cj}: not a readable config of a {WHAT}: {exc}") from exc
    state = load_weights(p, what=WHAT, max_bytes=MAX_BYTES)
    net = make_net(cfg)
    check_state_dict(state, net.state_dict(), path=p, what=WHAT)
    net.load_state_dict(state)
    net.eval()
    return net, cfg
