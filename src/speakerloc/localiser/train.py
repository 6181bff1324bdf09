"""Train the deep localiser on a dataset's labels (one file, top to bottom, CleanRL style).

Every hyper-parameter is a field of :class:`LocaliserTrainConfig`. :func:`train` reads the dataset, makes
features (the chunk itself plus ``augment_copies`` noisy, re-levelled copies of it: augmentation
is done once, before training, so an epoch costs only the network), splits off the most recent
``val_fraction`` of samples in collection order for validation (overlapping windows of one
moment never straddle the split), trains with AdamW and a cosine schedule, keeps the epoch with
the lowest validation azimuth error and writes the files below. With ``members > 1`` the model is
an ensemble of that many networks (own initialisation and batch order each, posteriors averaged).
With ``clean_deg`` the fit is done twice: the self-labels the first network disagrees with by
more than ``clean_deg`` (a wrong-person label is usually tens of degrees off, a right one a few)
are dropped, with their augmented copies, and a fresh network is trained on the rest; which
samples went is recorded in the model's provenance (``cleaning``).

- ``MODEL.pt``          the network, its feature and network configs and the provenance
                        (training command, dataset path and content hash, every hyper-parameter);
- ``MODEL.json``        that provenance again, readable (not needed to load the model);
- ``MODEL.curve.json``  per-epoch train/val loss and val MAE;
- ``MODEL.curve.png``   the same as a figure.

Only the dataset's labels (``azimuth_deg``, ``elevation_deg``) are used: the ``truth`` group is
never read here.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import random
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from ..angles import mirror_to_front, wrap_deg
from ..atomic import write_bytes, write_text
from ..audio.headmodel import FreeFieldHead, SphericalHead
from ..data import portable_path
from ..dataset import Dataset
from ..errors import InputError
from .features import FeatureConfig, FeatureExtractor
from .model import (
    NetConfig,
    azimuth_target,
    build_net,
    decode_azimuth,
    decode_elevation,
    elevation_target,
)

torch.set_num_threads(1)

MODEL_FORMAT = "speakerloc-localiser"
#: 2: ``net.members`` (an ensemble of networks in one file); version-1 files are one network.
MODEL_VERSION = 2


@dataclass
class LocaliserTrainConfig:
    """Every knob of a training run (saved in the model file)."""

    dataset: str = ""
    out: str = "localiser.pt"
    seed: int = 0
    # optimisation
    epochs: int = 30
    batch_size: int = 128
    lr: float = 2e-3
    weight_decay: float = 1e-4
    val_fraction: float = 0.15
    time_limit_s: float | None = None  # stop after this much training wall time (s)
    max_samples: int | None = None     # use only the first N samples of the dataset
    # targets
    sigma_az_deg: float = 4.0
    sigma_el_deg: float = 5.0
    el_weight: float = 0.5
    # augmentation (noise and level), applied to the raw chunk before the features
    augment_copies: int = 2
    aug_snr_db: tuple[float, float] = (0.0, 30.0)
    aug_gain_db: tuple[float, float] = (-20.0, 6.0)
    aug_max_correlation: float = 0.8
    # label cleaning: refit without the self-labels a first fit disagrees with by > clean_deg
    clean_deg: float | None = None
    # direction balance: weight each sample by the inverse share of labels in its balance_bin_deg
    # azimuth bin (capped at balance_max_weight x the mean), in the loss and in the validation MAE
    # that picks the epoch, so the fit and the epoch choice see every direction alike
    balance_azimuth: bool = False
    balance_bin_deg: float = 10.0
    balance_max_weight: float = 8.0
    # cue rows the network does not see ("ild", "shape": both ears' spectral shape, "coherence"):
    # their standardisation scale is set so large that they enter as zeros, so the model file's
    # format is unchanged. On a pinna-less pair the shape carries the talker's voice, not the
    # direction, and a few training voices are memorised through it
    mute_cues: tuple[str, ...] = ()
    # features (defaults: FeatureConfig's, defined there once)
    frame_s: float = FeatureConfig.frame_s
    n_bands: int = FeatureConfig.n_bands
    fmin_hz: float = FeatureConfig.fmin_hz
    fmax_hz: float = FeatureConfig.fmax_hz
    max_itd_s: float = FeatureConfig.max_itd_s
    n_lags: int = FeatureConfig.n_lags
    # network
    conv_channels: tuple[int, ...] = (48, 48, 32)
    cue_hidden: int = 64
    hidden: int = 128
    dropout: float = 0.1
    members: int = 1  # networks trained side by side (own init and batch order), posteriors averaged
    # the physical prior (speakerloc.localiser.model): the azimuth logits are the band-weighted GCC
    # read at each class's delay under itd_prior_head ("free-field": D sin(a) / c; "spherical":
    # Woodworth's sphere of radius D / 2; D = the dataset's microphone distance) plus the learned
    # residual, so directions without labels keep the physical map. False: the network alone
    itd_prior: bool = False
    itd_prior_head: str = "free-field"
    # with itd_prior: weight of the residual's mean square in the loss (model docstring: without
    # it the classes no label reaches are pushed down and the prior's map there is lost)
    residual_l2: float = 0.1
    el_min_deg: float = -90.0
    el_max_deg: float = 90.0
    el_step_deg: float = 5.0
    # bookkeeping
    progress: bool = True
    command: str = field(default_factory=lambda: " ".join(sys.argv))


@dataclass
class TrainResult:
    """What :func:`train` returns: where the files are, the curve, the chosen epoch."""

    model_path: Path
    curve_json: Path
    curve_png: Path | None
    curve: list[dict]
    best_epoch: int
    best_val_mae_deg: float
    n_params: int
    train_seconds: float


#: the rows of :attr:`Features.cues` by name (``mute_cues``)
CUE_ROWS = {"ild": slice(0, 1), "shape": slice(1, 3), "coherence": slice(3, 4)}
#: the standardisation scale of a muted cue row: its standardised value is ~1e-9, i.e. zero
_MUTED_STD = 1e9

#: (name, lowest, highest, lowest included) of the float options; a NaN or infinity is refused
_RANGES = (
    ("lr", 0.0, 1.0, False), ("weight_decay", 0.0, 1.0, True), ("sigma_az_deg", 0.0, 90.0, False),
    ("sigma_el_deg", 0.0, 90.0, False), ("el_weight", 0.0, 100.0, True), ("frame_s", 0.0, 1.0, False),
    ("fmin_hz", 0.0, 1e5, True), ("fmax_hz", 0.0, 1e5, False), ("max_itd_s", 0.0, 0.01, False),
    ("dropout", 0.0, 1.0, True), ("aug_max_correlation", 0.0, 1.0, True),
    ("balance_bin_deg", 0.0, 180.0, False), ("balance_max_weight", 1.0, 1e3, True),
    ("residual_l2", 0.0, 1e3, True),
)


def check_config(cfg: LocaliserTrainConfig) -> None:
    """Refuse non-finite or out-of-range numbers before any work (a NaN learning rate used to
    train for the whole run, then fail saving a ``None`` state).

    Raises
    ------
    InputError
        Naming the option, its value and the accepted range.
    """
    def bad(name, v, want):
        raise InputError(f"{name} must be {want}, got {v!r}")

    for name, lo, hi, lo_ok in _RANGES:
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or not (lo <= v if lo_ok else lo < v) or v > hi:
            bad(name, v, f"a finite number in {'[' if lo_ok else '('}{lo:g}, {hi:g}]")
    for name in ("epochs", "batch_size", "n_bands", "n_lags", "cue_hidden", "hidden", "members"):
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            bad(name, v, "an integer >= 1")
    if isinstance(cfg.augment_copies, bool) or not isinstance(cfg.augment_copies, (int, np.integer)) \
            or cfg.augment_copies < 0:
        bad("augment_copies", cfg.augment_copies, "an integer >= 0")
    for name in ("val_fraction",):
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0 < v < 1):
            bad(name, v, "in (0, 1)")
    if cfg.time_limit_s is not None and not (isinstance(cfg.time_limit_s, (int, float))
                                             and math.isfinite(cfg.time_limit_s) and cfg.time_limit_s > 0):
        bad("time_limit_s", cfg.time_limit_s, "a finite number of seconds > 0 (or None)")
    if cfg.max_samples is not None and (isinstance(cfg.max_samples, bool) or not isinstance(cfg.max_samples, int)
                                        or cfg.max_samples < 1):
        bad("max_samples", cfg.max_samples, "an integer >= 1 (or None)")
    if cfg.clean_deg is not None and not (isinstance(cfg.clean_deg, (int, float)) and math.isfinite(cfg.clean_deg)
                                          and cfg.clean_deg > 0):
        bad("clean_deg", cfg.clean_deg, "> 0 degrees, finite (or None: no cleaning)")
    if not isinstance(cfg.itd_prior, bool):
        bad("itd_prior", cfg.itd_prior, "True or False")
    if cfg.itd_prior_head not in PRIOR_HEADS:
        bad("itd_prior_head", cfg.itd_prior_head, f"one of {list(PRIOR_HEADS)}")
    if isinstance(cfg.mute_cues, str) or not all(c in CUE_ROWS for c in cfg.mute_cues):
        bad("mute_cues", cfg.mute_cues, f"a list of cue names out of {sorted(CUE_ROWS)}")
    for name in ("aug_snr_db", "aug_gain_db"):
        v = getattr(cfg, name)
        if len(v) != 2 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v) or v[0] > v[1]:
            bad(name, v, "a (low, high) pair of finite dB values with low <= high")


#: the head models of the physical prior (``itd_prior_head``), built from the microphone distance
PRIOR_HEADS = ("free-field", "spherical")


def prior_delays(cfg: LocaliserTrainConfig, mic_distance_m: float, azimuth_deg) -> tuple[float, ...]:
    """The prior's interaural delay (s) at each azimuth class under ``cfg.itd_prior_head``.

    Raises
    ------
    InputError
        An unknown head model, or delays beyond the lag grid (``max_itd_s``).
    """
    if cfg.itd_prior_head == "free-field":
        head = FreeFieldHead(mic_distance_m)
    elif cfg.itd_prior_head == "spherical":
        head = SphericalHead(mic_distance_m / 2)
    else:
        raise InputError(f"itd_prior_head must be one of {list(PRIOR_HEADS)}, got {cfg.itd_prior_head!r}")
    if head.max_itd > cfg.max_itd_s:
        raise InputError(f"itd_prior: the {cfg.itd_prior_head} head's largest delay ({head.max_itd * 1e3:.2f} ms, "
                         f"ears {mic_distance_m} m apart) is beyond the lag grid's max_itd_s "
                         f"({cfg.max_itd_s * 1e3:.2f} ms); raise max_itd_s")
    return tuple(float(v) for v in head.itd(np.asarray(azimuth_deg, dtype=np.float64)))


def augment(x: np.ndarray, rng: np.random.Generator, cfg: LocaliserTrainConfig) -> np.ndarray:
    """Noise and level augmentation of chunks (N, 2, n).

    Each chunk gets a random gain (dB uniform in ``aug_gain_db``) and additive binaural noise at
    a random SNR (``aug_snr_db``): Gaussian, spectrally tilted by a random power-law slope and
    correlated between the ears with a random zero-lag coefficient in [0, ``aug_max_correlation``]
    (uncorrelated sensor noise ... a diffuse field's coherent low end).
    """
    n_chunks, _, n = x.shape
    x = x.astype(np.float64)
    gain = 10 ** (rng.uniform(*cfg.aug_gain_db, size=(n_chunks, 1, 1)) / 20)
    white = rng.standard_normal((n_chunks, 2, n))
    rho = rng.uniform(0, cfg.aug_max_correlation, size=(n_chunks, 1))
    white[:, 1] = rho * white[:, 0] + np.sqrt(1 - rho**2) * white[:, 1]
    spec = np.fft.rfft(white, axis=-1)
    f = np.fft.rfftfreq(n)
    f[0] = f[1]
    slope = rng.uniform(-1.5, 0.5, size=(n_chunks, 1, 1))  # 0 = white, -1 = pink, -2 = brown
    noise = np.fft.irfft(spec * (f[None, None] / f[1]) ** (slope / 2), n=n, axis=-1)
    ps = np.mean(x**2, axis=(1, 2), keepdims=True)
    pn = np.mean(noise**2, axis=(1, 2), keepdims=True)
    snr = rng.uniform(*cfg.aug_snr_db, size=(n_chunks, 1, 1))
    noise *= np.sqrt(ps / (pn * 10 ** (snr / 10)))
    return (gain * (x + noise)).astype(np.float32)


def _features_of(ds: Dataset, fx: FeatureExtractor, cfg: LocaliserTrainConfig, rng, n: int, progress):
    """Features of the first ``n`` samples: the chunk, then ``augment_copies`` augmented copies."""
    gcc, cues, az, el, idx = [], [], [], [], []
    for blk in ds.iter_batches(128, fields=("x", "azimuth_deg", "elevation_deg"), stop=n):
        versions = [blk["x"]] + [augment(blk["x"], rng, cfg) for _ in range(cfg.augment_copies)]
        for copy, xv in enumerate(versions):
            f = fx(xv)
            gcc.append(f.gcc)
            cues.append(f.cues)
            az.append(blk["azimuth_deg"])
            el.append(blk["elevation_deg"])
            idx.append(np.stack([blk["index"], np.full(len(blk["index"]), copy)], 1))
        progress(len(blk["index"]))
    cat = np.concatenate
    return cat(gcc), cat(cues), cat(az), cat(el), cat(idx)


def direction_weights(azimuth_deg, *, bin_deg: float = 10.0, max_weight: float = 8.0) -> np.ndarray:
    """Per-sample weights (mean 1) inversely proportional to the share of labels in each sample's
    ``bin_deg`` azimuth bin, each capped at ``max_weight`` before the normalisation.

    Self-labels pile up where the talkers were fixated (mostly ahead); a fit that weights every
    sample alike learns that prior and pulls lateral estimates inwards, while the localiser is
    scored over directions spread evenly. Weighting by the inverse label density turns the
    learnt posterior into one under a flat prior over the labelled directions.
    """
    az = np.asarray(azimuth_deg, float)
    if az.size == 0:
        return np.ones(0)
    k = np.floor((wrap_deg(az) + 180.0) / bin_deg).astype(int)
    counts = np.bincount(k)
    w = 1.0 / counts[k]
    w = w / w.mean()
    w = np.minimum(w, max_weight)
    return w / w.mean()


def _progress(enabled: bool, total: int, description: str):
    """A rich progress bar (or nothing); returns (context manager, advance(n), set_text(s))."""
    if not enabled:
        return contextlib.nullcontext(), (lambda n=1: None), (lambda s: None)
    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeRemainingColumn(), TextColumn("{task.fields[info]}"), transient=False)
    task = bar.add_task(description, total=total, info="")
    return bar, (lambda n=1: bar.advance(task, n)), (lambda s: bar.update(task, info=s))


def train(cfg: LocaliserTrainConfig) -> TrainResult:
    """Train a localiser on ``cfg.dataset`` and write ``cfg.out`` (+ curve JSON/PNG beside it)."""
    check_config(cfg)
    # 1. seeds: Python, numpy, torch; one thread (the machine is shared; inference is one core)
    torch.set_num_threads(1)
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)

    # 2. the dataset and its sample rate / head, which the model inherits
    ds = Dataset.open(cfg.dataset, "r")
    meta = ds.metadata
    n = len(ds) if cfg.max_samples is None else min(len(ds), int(cfg.max_samples))
    if isinstance(cfg.members, bool) or not isinstance(cfg.members, int) or cfg.members < 1:
        raise InputError(f"members must be an integer >= 1, got {cfg.members!r}")
    if cfg.clean_deg is not None and not cfg.clean_deg > 0:
        raise InputError(f"clean_deg must be > 0 degrees (or None: no cleaning), got {cfg.clean_deg!r}")
    if not 0 < cfg.val_fraction < 1:
        raise InputError(f"val_fraction must be in (0, 1), got {cfg.val_fraction}")
    n_val = max(1, int(round(n * cfg.val_fraction)))
    if n - n_val < 8:
        raise InputError(f"dataset {cfg.dataset} has {n} samples; need at least {8 + n_val} to train and validate")
    prior_itd = prior_delays(cfg, meta.mic_distance_m, NetConfig().azimuth_grid) if cfg.itd_prior else None
    fcfg = FeatureConfig(sr=meta.sr, frame_s=cfg.frame_s, n_bands=cfg.n_bands, fmin_hz=cfg.fmin_hz,
                         fmax_hz=min(cfg.fmax_hz, 0.45 * meta.sr), max_itd_s=cfg.max_itd_s,
                         n_lags=cfg.n_lags)
    ncfg = NetConfig(n_bands=cfg.n_bands, n_lags=cfg.n_lags, conv_channels=tuple(cfg.conv_channels),
                     cue_hidden=cfg.cue_hidden, hidden=cfg.hidden, dropout=cfg.dropout,
                     el_min_deg=cfg.el_min_deg, el_max_deg=cfg.el_max_deg, el_step_deg=cfg.el_step_deg,
                     members=cfg.members,
                     prior_itd_s=prior_itd,
                     prior_max_lag_s=fcfg.max_itd_s)
    fx = FeatureExtractor(fcfg)

    # 3. features (with augmentation), once; then the split by collection order
    bar, advance, _ = _progress(cfg.progress, n, "features")
    with bar:
        gcc, cues, az, el, idx = _features_of(ds, fx, cfg, rng, n, advance)
    data_hash = ds.content_hash(stop=n)
    is_val = idx[:, 0] >= n - n_val
    is_train = ~is_val
    is_val &= idx[:, 1] == 0  # validate on the recorded chunks, not on augmented copies

    def tensors(mask):
        w = (direction_weights(az[mask], bin_deg=cfg.balance_bin_deg, max_weight=cfg.balance_max_weight)
             if cfg.balance_azimuth else np.ones(int(mask.sum())))
        return (torch.from_numpy(gcc[mask]), torch.from_numpy(cues[mask]),
                torch.from_numpy(azimuth_target(az[mask], ncfg, cfg.sigma_az_deg).astype(np.float32)),
                torch.from_numpy(elevation_target(el[mask], ncfg, cfg.sigma_el_deg).astype(np.float32)),
                torch.from_numpy(w.astype(np.float32)))

    def loss_fn(out, t_az, t_el, w):
        # KL(target || posterior): the soft targets' own entropy is subtracted, so 0 = perfect;
        # each sample weighted by w (ones, or the direction balance), normalised by the weights.
        # For an ensemble, `out` is the log of the mean posterior (validation) or one member's.
        la = (torch.special.xlogy(t_az, t_az) - t_az * torch.log_softmax(out[0], 1)).sum(1)
        le = (torch.special.xlogy(t_el, t_el) - t_el * torch.log_softmax(out[1], 1)).sum(1)
        return ((la + cfg.el_weight * le) * w).sum() / w.sum()

    def predict(net, g, c):
        net.eval()
        with torch.no_grad():
            out = [net(g[s : s + 1024], c[s : s + 1024]) for s in range(0, g.shape[0], 1024)]
        return torch.cat([o[0] for o in out]), torch.cat([o[1] for o in out])

    def fit(train_mask, val_mask, description):
        """4.+5. A fresh network trained on ``train_mask``; the epoch best on ``val_mask`` wins."""
        tr, va = tensors(train_mask), tensors(val_mask)
        az_val, el_val, w_val = az[val_mask], el[val_mask], va[4].numpy().astype(np.float64)
        # the network, with the cue standardisation fitted on the training split
        net = build_net(ncfg)
        std = tr[1].std(0, keepdim=True).clamp_min(1e-3)
        for name in cfg.mute_cues:
            std[:, CUE_ROWS[name]] = _MUTED_STD
        net.set_cue_standardisation(tr[1].mean(0, keepdim=True), std)
        if cfg.itd_prior:
            # each band in proportion to its width (its weight mass over the FFT bins): every
            # Hz counts alike, as in a full-band GCC-PHAT, not every ERB band alike (the narrow
            # low bands would blunt the peak)
            net.set_prior_band_weights(fx.band_widths)
        opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        steps_per_epoch = int(np.ceil(tr[0].shape[0] / cfg.batch_size))
        sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, epochs=cfg.epochs,
                                                    steps_per_epoch=steps_per_epoch, pct_start=0.15)
        # one pass over shuffled training features per epoch, then validation. Each member of
        # an ensemble has its own batch order and its own loss; their mean is optimised.
        curve, best, best_state = [], (np.inf, -1), None
        t0 = time.perf_counter()
        bar, advance, info = _progress(cfg.progress, cfg.epochs, description)
        with bar:
            for epoch in range(1, cfg.epochs + 1):
                net.train()
                members = net.members if cfg.members > 1 else [net]
                perms = [torch.from_numpy(rng.permutation(tr[0].shape[0])) for _ in members]
                tot, cnt = 0.0, 0
                for s in range(0, perms[0].numel(), cfg.batch_size):
                    if perms[0][s : s + cfg.batch_size].numel() < 2:  # BatchNorm needs two samples
                        continue
                    loss = 0.0
                    for m, perm in zip(members, perms, strict=True):
                        b = perm[s : s + cfg.batch_size]
                        loss = loss + loss_fn(m(tr[0][b], tr[1][b]), tr[2][b], tr[3][b], tr[4][b])
                        if cfg.itd_prior and cfg.residual_l2 > 0:
                            loss = loss + cfg.residual_l2 * m.residual.square().mean()
                    loss = loss / len(members)
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
                    if sched.last_epoch + 1 < sched.total_steps:
                        sched.step()
                    tot += loss.item() * b.numel()
                    cnt += b.numel()
                o_az, o_el = predict(net, va[0], va[1])
                val_loss = float(loss_fn((o_az, o_el), va[2], va[3], va[4]))
                est_az, _ = decode_azimuth(torch.softmax(o_az, 1).numpy(), ncfg)
                est_el = decode_elevation(torch.softmax(o_el, 1).numpy(), ncfg)
                mae = float(np.average(np.abs((est_az - az_val + 180.0) % 360.0 - 180.0), weights=w_val))
                mae_el = float(np.mean(np.abs(est_el - el_val)))
                elapsed = time.perf_counter() - t0
                curve.append({"epoch": epoch, "train_loss": tot / max(cnt, 1), "val_loss": val_loss,
                              "val_mae_deg": mae, "val_elevation_mae_deg": mae_el,
                              "lr": float(opt.param_groups[0]["lr"]), "seconds": elapsed})
                if mae < best[0]:
                    best = (mae, epoch)
                    best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
                advance()
                info(f"loss {tot / max(cnt, 1):.3f}/{val_loss:.3f}  val MAE {mae:.1f}°")
                if cfg.time_limit_s is not None and elapsed >= cfg.time_limit_s:
                    break
        net.load_state_dict(best_state)
        return net, curve, best, best_state

    t0 = time.perf_counter()
    net, curve, best, best_state = fit(is_train, is_val, "training")
    cleaning = None
    if cfg.clean_deg is not None:
        # 6. label cleaning: a self-label the first network disagrees with by more than
        #    clean_deg (both folded onto the front, so a two-ear front/back ambiguity is no
        #    disagreement) is most likely a wrong-person label; drop it with its copies, refit.
        rec = idx[:, 1] == 0
        o_az, _ = predict(net, torch.from_numpy(gcc[rec]), torch.from_numpy(cues[rec]))
        est, _ = decode_azimuth(torch.softmax(o_az, 1).numpy(), ncfg)
        off = np.abs(mirror_to_front(est) - mirror_to_front(az[rec])) > cfg.clean_deg
        bad = np.zeros(n, bool)
        bad[idx[rec, 0][off]] = True
        keep = ~bad[idx[:, 0]]
        if (is_train & keep).sum() < 8 or (is_val & keep).sum() < 1:
            raise InputError(f"label cleaning at {cfg.clean_deg}° would leave too few samples; raise clean_deg")
        cleaning = {"threshold_deg": cfg.clean_deg, "n_dropped": int(bad.sum()),
                    "dropped_indices": np.flatnonzero(bad).tolist(), "first_pass_best_epoch": best[1],
                    "first_pass_best_val_mae_deg": best[0]}
        net, curve, best, best_state = fit(is_train & keep, is_val & keep, "training (cleaned labels)")
    train_seconds = time.perf_counter() - t0

    # 7. write the model (atomically), the curve and its figure
    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    info_dict = {
        "format": MODEL_FORMAT, "version": MODEL_VERSION,
        "sr": meta.sr, "head": meta.head, "mic_distance_m": meta.mic_distance_m,
        "features": fcfg.to_dict(), "net": ncfg.to_dict(),
        "train": _jsonable(asdict(cfg)),
        "dataset": {"path": portable_path(cfg.dataset), "hash": data_hash, "n_samples": n,
                    "n_val": n_val, "label_source": meta.label_source, "chunk_s": meta.chunk_s,
                    "created": meta.created},
        "cleaning": cleaning,
        "result": {"best_epoch": best[1], "best_val_mae_deg": best[0], "epochs_run": len(curve),
                   "train_seconds": train_seconds, "n_params": net.n_params()},
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "torch": torch.__version__,
    }
    save_model(out, best_state, info_dict)
    # the same provenance, human-readable (the .pt alone is enough to load the model)
    _atomic_text(out.with_suffix(".json"), json.dumps(info_dict, indent=2))
    curve_json = out.with_suffix(".curve.json")
    _atomic_text(curve_json, json.dumps({"model": out.name, "best_epoch": best[1], "curve": curve}, indent=1))
    curve_png = _plot_curve(curve, out.with_suffix(".curve.png"), title=f"{out.name} on {Path(cfg.dataset).name}")
    return TrainResult(out, curve_json, curve_png, curve, best[1], best[0], net.n_params(), train_seconds)


def save_model(path: Path, state: dict, info: dict) -> None:
    """One file: ``{"info_json": str, "state_dict": {...}}``, written atomically."""
    buf = io.BytesIO()  # in memory: torch names the zip's folder after the (temporary) file
    torch.save({"info_json": json.dumps(info), "state_dict": state}, buf)
    write_bytes(path, buf.getvalue())


def _atomic_text(path: Path, text: str) -> None:
    write_text(path, text + "\n")


def _jsonable(d):
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, (tuple, list)):
        return [_jsonable(v) for v in d]
    return d


def _plot_curve(curve: list[dict], path: Path, *, title: str) -> Path | None:
    # matplotlib (about 0.5 s to import) only here: `speakerloc localise` and `evaluate` import
    # this module (the model format) and never draw
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [c["epoch"] for c in curve]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.4))
    a1.plot(ep, [c["train_loss"] for c in curve], label="train")
    a1.plot(ep, [c["val_loss"] for c in curve], label="validation")
    a1.set_xlabel("epoch")
    a1.set_ylabel("KL(target ‖ posterior)")
    a1.set_yscale("log")
    a1.legend()
    a2.plot(ep, [c["val_mae_deg"] for c in curve], color="C2")
    a2.set_xlabel("epoch")
    a2.set_ylabel("validation azimuth MAE (°)")
    a2.set_yscale("log")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    try:
        fig.savefig(buf, dpi=110, format="png")
    finally:
        plt.close(fig)
    write_bytes(path, buf.getvalue())
    return path
