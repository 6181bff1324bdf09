"""Several talkers for the deep localiser: a multi-label azimuth output trained on mixtures.

The single-source network (:mod:`.model`) ends in a softmax over 360 azimuth classes: one
direction per chunk. Here the same network (:class:`~.model.LocaliserNet`, the same features of
:mod:`.features`) is read as **one sigmoid per azimuth class**: class ``c`` is "a talker within a
few degrees of ``c``", so any number of talkers can be on at once. It is trained on **mixtures
built from single-talker chunks** of one or more :class:`~speakerloc.dataset.Dataset` s: ``k``
(1..``max_talkers``) chunks whose labels are at least ``min_separation_deg`` apart are each
brought to unit RMS (plus a small random level spread) and summed, and the target of class ``c``
is the largest of the talkers' wrapped Gaussians at ``c``. The chunks' labels are the dataset's
(self-)labels, so a self-supervised collection (``speakerloc collect``) gives a self-supervised
multi-source localiser; the ``truth`` group is never read. Features are computed from the summed
audio (GCC-PHAT of a mixture is not the sum of the GCC-PHATs), once, before training.

A two-ear free-field head cannot tell a front direction from its mirror behind: with
``front_only`` (the default) labels are folded onto the front hemifield before the targets are
made, and the read-out folds the back half onto the front.

Detections are the posterior's peaks whose sigmoid reaches a threshold, at least
``min_separation_deg`` apart; the count of talkers is never given. The threshold is calibrated
when the model is trained, on the validation mixtures (built from the most recent
``val_fraction`` of each dataset's chunks, never trained on) to a false-alarm rate: the share of
mixtures with at least one peak further than ``tol_deg`` from every label
(:func:`speakerloc.audio.multisource.calibrate_threshold`), and saved in the model file.

Model files: ``{"info_json", "state_dict"}`` as the single-source localiser's, format
``speakerloc-multisource-localiser``; read through :mod:`speakerloc.modelfile` (weights only, no
code from the file).

References
----------
W. He, P. Motlicek, J.-M. Odobez, "Deep neural networks for multiple speaker detection and
localization", ICRA 2018 (per-direction output with a peak threshold, an unknown number of
talkers). N. Ma, T. May, G. Brown, TASLP 25(12), 2017 (binaural multi-source DNN localisation).
"""

from __future__ import annotations

import json
import math
import random
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..angles import mirror_to_front, wrap_deg
from ..atomic import write_text
from ..audio.io import resample, validate_audio, validate_sr
from ..audio.multisource import calibrate_threshold
from ..data import portable_path
from ..dataset import Dataset
from ..errors import AudioInputError, InputError, ModelFileError, ModelMismatchError
from ..modelfile import check_state_dict, load_info_and_state
from .features import FeatureConfig, FeatureExtractor
from .model import LocaliserNet, NetConfig
from .train import _jsonable, _progress, save_model

torch.set_num_threads(1)

__all__ = ["MultiTrainConfig", "MultiTrainResult", "MultiSourceLocaliser", "SourcePeak", "train_multi",
           "build_mixtures", "multi_target", "posterior_peaks", "match_count", "MULTI_FORMAT",
           "default_multi_model_path", "MULTI_MODEL_NAME"]

MULTI_FORMAT = "speakerloc-multisource-localiser"
MULTI_VERSION = 1
#: largest multi-source model file read
_MAX_BYTES = 256 << 20
#: The shipped multi-source model (``model:multi-icub``): the iCub's free-field pair.
MULTI_MODEL_NAME = "multi-icub"


def default_multi_model_path() -> Path:
    """File of the shipped multi-source model (package data; it may be absent from an installation)."""
    return Path(__file__).resolve().parent.parent / "models" / "localiser" / f"{MULTI_MODEL_NAME}.pt"


@dataclass
class MultiTrainConfig:
    """Every knob of a multi-source training run (saved in the model file)."""

    datasets: tuple[str, ...] = ()
    out: str = "multisource.pt"
    seed: int = 0
    # mixtures
    n_mixtures: int = 12_000          # training mixtures (validation: val_fraction of this, from val chunks)
    max_talkers: int = 3
    talker_weights: tuple[float, ...] = (0.2, 0.4, 0.4)  # share of mixtures with 1, 2, ... talkers
    min_separation_deg: float = 20.0  # of the labels mixed (folded when front_only)
    level_spread_db: float = 3.0      # each talker's level: unit RMS times ±this (uniform, dB)
    front_only: bool = True
    # label-preserving variations of each chunk taken into a mixture: the ears swapped with the
    # label negated (a left-right symmetric head: twice the directions the labels cover), and a
    # circular time shift (another overlap of the talkers in time and frequency)
    swap_ears: bool = True
    circular_shift: bool = True
    # the per-band level / spectral-shape / coherence cues as inputs; off: zeros (a free-field
    # pair has no head shadow, and a voice's spectral shape lets a network trained on few
    # collected onsets remember them instead of their directions)
    use_cues: bool = True
    # fresh training mixtures (and features) every this many epochs (0: one set for the whole run)
    remix_every: int = 0
    # optimisation
    epochs: int = 30
    batch_size: int = 128
    lr: float = 2e-3
    weight_decay: float = 1e-4
    val_fraction: float = 0.15
    time_limit_s: float | None = None
    sigma_az_deg: float = 4.0
    # detection threshold calibration on the validation mixtures
    false_alarm_rate: float = 0.1
    tol_deg: float = 10.0
    peak_separation_deg: float = 15.0
    # features (FeatureConfig's defaults)
    frame_s: float = FeatureConfig.frame_s
    n_bands: int = FeatureConfig.n_bands
    fmin_hz: float = FeatureConfig.fmin_hz
    fmax_hz: float = FeatureConfig.fmax_hz
    max_itd_s: float = FeatureConfig.max_itd_s
    n_lags: int = FeatureConfig.n_lags
    # network (LocaliserNet's; its elevation head is left untrained)
    conv_channels: tuple[int, ...] = (48, 48, 32)
    cue_hidden: int = 64
    hidden: int = 128
    dropout: float = 0.1
    # start from a single-source localiser's weights (its first member; same features and shape):
    # its trunk already reads the interaural cues of this head from many more (self-)labels
    init_from: str | None = None
    progress: bool = True
    command: str = field(default_factory=lambda: " ".join(sys.argv))


@dataclass
class MultiTrainResult:
    """What :func:`train_multi` returns."""

    model_path: Path
    threshold: float
    best_epoch: int
    validation: dict
    n_params: int
    train_seconds: float


@dataclass(frozen=True)
class SourcePeak:
    """One talker hypothesis: ego azimuth (deg, positive left) and its sigmoid in [0, 1]."""

    azimuth_deg: float
    score: float


def check_multi_config(cfg: MultiTrainConfig) -> None:
    """Refuse out-of-range options before any work.

    Raises
    ------
    InputError
        Naming the option and the accepted range.
    """
    def bad(name, v, want):
        raise InputError(f"{name} must be {want}, got {v!r}")

    for name in ("n_mixtures", "max_talkers", "epochs", "batch_size", "n_bands", "n_lags", "hidden", "cue_hidden"):
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            bad(name, v, "an integer >= 1")
    if cfg.batch_size < 2:
        bad("batch_size", cfg.batch_size, "an integer >= 2 (BatchNorm needs two samples)")
    w = np.asarray(cfg.talker_weights, dtype=np.float64)
    if w.size != cfg.max_talkers or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        bad("talker_weights", cfg.talker_weights, f"{cfg.max_talkers} non-negative weights with a positive sum")
    for name, lo, hi in (("min_separation_deg", 0.0, 90.0), ("level_spread_db", 0.0, 30.0), ("lr", 1e-8, 1.0),
                         ("weight_decay", 0.0, 1.0), ("sigma_az_deg", 0.1, 45.0), ("tol_deg", 0.1, 90.0),
                         ("peak_separation_deg", 0.0, 90.0), ("dropout", 0.0, 0.95)):
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            bad(name, v, f"a finite number in [{lo:g}, {hi:g}]")
    if isinstance(cfg.remix_every, bool) or not isinstance(cfg.remix_every, (int, np.integer)) or cfg.remix_every < 0:
        bad("remix_every", cfg.remix_every, "an integer >= 0")
    for name in ("val_fraction", "false_alarm_rate"):
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0 < v < 1):
            bad(name, v, "in (0, 1)")
    if cfg.time_limit_s is not None and not (isinstance(cfg.time_limit_s, (int, float))
                                             and math.isfinite(cfg.time_limit_s) and cfg.time_limit_s > 0):
        bad("time_limit_s", cfg.time_limit_s, "a finite number of seconds > 0 (or None)")
    if not cfg.datasets:
        raise InputError("no dataset given: need at least one dataset folder of single-talker chunks")


# ------------------------------------------------------------------------------------------------
# mixtures and targets

def build_mixtures(x: np.ndarray, az_deg: np.ndarray, n: int, rng: np.random.Generator, *,
                   weights=(0.2, 0.4, 0.4), min_separation_deg: float = 20.0, level_spread_db: float = 3.0,
                   front_only: bool = True, swap_ears: bool = False, circular_shift: bool = False,
                   max_tries: int = 50):
    """``n`` mixtures of 1..len(weights) single-talker chunks whose labels are apart.

    Parameters
    ----------
    x : ndarray, shape (chunks, 2, samples)
    az_deg : ndarray, shape (chunks,)
        Each chunk's label (deg).
    n : int
    rng : numpy Generator
    weights : sequence of float
        Relative frequency of 1, 2, ... talkers.
    min_separation_deg : float
        Labels of one mixture at least this far apart (after folding when ``front_only``).
    level_spread_db : float
        Each talker at unit RMS times a gain uniform in ±this (dB).
    swap_ears : bool
        Half of the chunks taken with the ears swapped and the label negated (a symmetric head).
    circular_shift : bool
        Each chunk taken circularly shifted in time by a random offset.

    Returns
    -------
    mixtures : ndarray, shape (n, 2, samples), float32
    labels : ndarray, shape (n, len(weights)), NaN where a mixture has fewer talkers
    """
    x = np.asarray(x)
    lab = np.asarray(az_deg, dtype=np.float64)
    lab = mirror_to_front(lab) if front_only else wrap_deg(lab)
    if x.ndim != 3 or x.shape[1] != 2 or x.shape[0] != lab.size or x.shape[0] < 1:
        raise InputError(f"need chunks (N, 2, samples) and N labels, got {x.shape} and {lab.shape}")
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    rms = np.sqrt(np.mean(np.square(x, dtype=np.float64), axis=(1, 2)))
    usable = np.flatnonzero(rms > 0)
    if usable.size == 0:
        raise InputError("every chunk is silent: no mixture can be made")
    out = np.zeros((n, 2, x.shape[2]), np.float32)
    labels = np.full((n, w.size), np.nan)
    for i in range(n):
        k = int(rng.choice(w.size, p=w)) + 1
        picks: list[tuple[int, float]] = []
        for _ in range(max_tries * k):
            j = int(usable[rng.integers(usable.size)])
            sign = -1.0 if swap_ears and rng.random() < 0.5 else 1.0
            if all(abs(float(wrap_deg(sign * lab[j] - sign_p * lab[p]))) >= min_separation_deg for p, sign_p in picks):
                picks.append((j, sign))
                if len(picks) == k:
                    break
        y = np.zeros((2, x.shape[2]))
        for t, (j, sign) in enumerate(picks):
            g = 10 ** (rng.uniform(-level_spread_db, level_spread_db) / 20.0)
            c = x[j, ::-1] if sign < 0 else x[j]
            if circular_shift:
                c = np.roll(c, int(rng.integers(x.shape[2])), axis=-1)
            y += c * (g / rms[j])
            labels[i, t] = float(wrap_deg(sign * lab[j]))
        out[i] = 0.1 * y
    return out, labels


def multi_target(labels: np.ndarray, cfg: NetConfig, sigma_deg: float) -> np.ndarray:
    """Per-class targets (N, n_azimuth) in [0, 1]: the largest of the talkers' wrapped Gaussians.

    ``labels`` (N, K) in degrees, NaN where a mixture has fewer than K talkers.
    """
    lab = np.asarray(labels, dtype=np.float64)
    t = np.zeros((lab.shape[0], cfg.n_azimuth))
    for k in range(lab.shape[1]):
        col = lab[:, k]
        ok = np.isfinite(col)
        d = wrap_deg(np.where(ok, col, 0.0)[:, None] - cfg.azimuth_grid[None])
        g = np.exp(-0.5 * (d / sigma_deg) ** 2) * ok[:, None]
        t = np.maximum(t, g)
    return t.astype(np.float32)


def fold_front(prob: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Fold a full-circle map (N, C) onto the front: each front class takes the larger of itself
    and its mirror image; the back classes become 0."""
    prob = np.asarray(prob, dtype=np.float64)
    mirror = np.asarray(mirror_to_front(grid), dtype=np.float64)
    step = 360.0 / grid.size
    idx = np.round((mirror - grid[0]) / step).astype(int) % grid.size
    front = np.abs(wrap_deg(grid)) <= 90.0
    out = np.zeros_like(prob)
    # np.maximum.at: several back classes fold onto one front class at the ±90° edges
    for c in np.flatnonzero(~front):
        out[..., idx[c]] = np.maximum(out[..., idx[c]], prob[..., c])
    out[..., front] = np.maximum(out[..., front], prob[..., front])
    return out


def posterior_peaks(prob, grid, *, threshold: float, min_separation_deg: float = 15.0,
                    max_sources: int = 6) -> list[SourcePeak]:
    """Peaks of one per-class sigmoid map (C,) at or above ``threshold``, strongest first.

    A peak is a circular local maximum; its position is refined with a parabola through it and
    its neighbours. Of two peaks closer than ``min_separation_deg`` only the higher is kept.
    """
    p = np.asarray(prob, dtype=np.float64)
    g = np.asarray(grid, dtype=np.float64)
    if p.ndim != 1 or p.shape != g.shape:
        raise InputError(f"posterior must have shape {g.shape}, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("posterior contains NaN or inf")
    if not (math.isfinite(threshold) and 0.0 <= threshold <= 1.0):
        raise InputError(f"threshold must be in [0, 1], got {threshold!r}")
    step = 360.0 / g.size
    left, right = np.roll(p, 1), np.roll(p, -1)
    idx = np.flatnonzero((p >= left) & (p > right) & (p >= threshold))
    idx = idx[np.argsort(-p[idx], kind="stable")]
    kept: list[SourcePeak] = []
    for i in idx:
        a, b, c = left[i], p[i], right[i]
        den = a - 2 * b + c
        off = float(np.clip(0.5 * (a - c) / den, -0.5, 0.5)) if den < 0 else 0.0
        az = float(wrap_deg(g[i] + off * step))
        if any(abs(float(wrap_deg(az - k.azimuth_deg))) < min_separation_deg for k in kept):
            continue
        kept.append(SourcePeak(az, float(b)))
        if len(kept) >= max_sources:
            break
    return kept


def match_count(est, truth, tol_deg: float) -> int:
    """One-to-one matches within ``tol_deg`` between estimated and true azimuths (greedy, closest first)."""
    pairs = sorted((abs(float(wrap_deg(e - t))), i, j) for i, e in enumerate(est) for j, t in enumerate(truth))
    ui, uj, hits = set(), set(), 0
    for d, i, j in pairs:
        if d <= tol_deg and i not in ui and j not in uj:
            ui.add(i)
            uj.add(j)
            hits += 1
    return hits


def _prf(tp: int, n_est: int, n_true: int) -> dict:
    p = tp / n_est if n_est else 0.0
    r = tp / n_true if n_true else 0.0
    return {"precision": round(p, 4), "recall": round(r, 4), "f1": round(2 * p * r / (p + r) if p + r else 0.0, 4)}


# ------------------------------------------------------------------------------------------------
# training

def _read_chunks(paths, n_val_frac):
    """Chunks and labels of every dataset; the most recent ``n_val_frac`` of each is validation."""
    xs_tr, az_tr, xs_va, az_va, metas, hashes, counts = [], [], [], [], [], [], []
    for p in paths:
        ds = Dataset.open(p, "r")
        m = ds.metadata
        if metas and (m.sr, m.head) != (metas[0].sr, metas[0].head):
            raise InputError(f"dataset {p} is {m.sr} Hz / {m.head!r}, the first is {metas[0].sr} Hz / "
                             f"{metas[0].head!r}: one model learns one head at one rate")
        a = ds.arrays(fields=("x", "azimuth_deg"))
        n = len(a["azimuth_deg"])
        if n < 4:
            raise InputError(f"dataset {p} has {n} samples; need at least 4")
        n_val = max(1, int(round(n * n_val_frac)))
        xs_tr.append(a["x"][: n - n_val])
        az_tr.append(a["azimuth_deg"][: n - n_val])
        xs_va.append(a["x"][n - n_val :])
        az_va.append(a["azimuth_deg"][n - n_val :])
        metas.append(m)
        hashes.append(ds.content_hash())
        counts.append(n)
    lens = {x.shape[-1] for x in xs_tr + xs_va}
    if len(lens) != 1:
        raise InputError(f"the datasets' chunks differ in length ({sorted(lens)} samples)")
    cat = np.concatenate
    return cat(xs_tr), cat(az_tr), cat(xs_va), cat(az_va), metas, hashes, counts


def _features(fx: FeatureExtractor, mix: np.ndarray):
    f = fx.batched(mix, batch_size=128)
    return f.gcc, f.cues


def _mixture_features(fx, x, az, n, rng, cfg, advance, *, augment: bool = True):
    """Features and labels of ``n`` mixtures, made and featurised in blocks (bounded memory)."""
    gcc, cues, labels = [], [], []
    block = 512
    for s in range(0, n, block):
        m, lab = build_mixtures(x, az, min(block, n - s), rng, weights=cfg.talker_weights,
                                min_separation_deg=cfg.min_separation_deg, level_spread_db=cfg.level_spread_db,
                                front_only=cfg.front_only, swap_ears=cfg.swap_ears and augment,
                                circular_shift=cfg.circular_shift and augment)
        g, c = _features(fx, m)
        if not cfg.use_cues:
            c = np.zeros_like(c)
        gcc.append(g)
        cues.append(c)
        labels.append(lab)
        advance(m.shape[0])
    return np.concatenate(gcc), np.concatenate(cues), np.concatenate(labels)


def _sigmoid_map(net, gcc, cues, *, front_only: bool) -> np.ndarray:
    net.eval()
    out = []
    with torch.no_grad():
        for s in range(0, gcc.shape[0], 1024):
            o, _ = net(torch.as_tensor(gcc[s : s + 1024]), torch.as_tensor(cues[s : s + 1024]))
            out.append(torch.sigmoid(o).numpy())
    p = np.concatenate(out) if out else np.zeros((0, net.cfg.n_azimuth))
    return fold_front(p, net.cfg.azimuth_grid) if front_only else p


def _evaluate(prob, labels, grid, *, threshold, tol_deg, sep_deg) -> dict:
    """Precision/recall/F1 per talker count and overall, and the false scores for calibration."""
    by: dict[int, list] = {}
    false_scores = []
    for p, lab in zip(prob, labels, strict=True):
        truth = [float(t) for t in lab if np.isfinite(t)]
        peaks = posterior_peaks(p, grid, threshold=0.0, min_separation_deg=sep_deg)
        fs = [k.score for k in peaks if min(abs(float(wrap_deg(k.azimuth_deg - t))) for t in truth) > tol_deg]
        false_scores.append(max(fs, default=0.0))
        est = [k.azimuth_deg for k in peaks if k.score >= threshold]
        by.setdefault(len(truth), []).append((match_count(est, truth, tol_deg), len(est), len(truth)))
    res = {str(k): {**_prf(*np.sum(v, axis=0)), "mixtures": len(v)} for k, v in sorted(by.items())}
    allv = [r for v in by.values() for r in v]
    res["all"] = {**_prf(*np.sum(allv, axis=0)), "mixtures": len(allv)}
    return {"by_talkers": res, "false_scores": np.asarray(false_scores)}


def train_multi(cfg: MultiTrainConfig) -> MultiTrainResult:
    """Train a multi-source localiser on mixtures of ``cfg.datasets``' chunks; write ``cfg.out``
    (and ``cfg.out`` with ``.json``: the same provenance, readable)."""
    check_multi_config(cfg)
    torch.set_num_threads(1)
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)

    x_tr, az_tr, x_va, az_va, metas, hashes, counts = _read_chunks(list(cfg.datasets), cfg.val_fraction)
    meta = metas[0]
    fcfg = FeatureConfig(sr=meta.sr, frame_s=cfg.frame_s, n_bands=cfg.n_bands, fmin_hz=cfg.fmin_hz,
                         fmax_hz=min(cfg.fmax_hz, 0.45 * meta.sr), max_itd_s=cfg.max_itd_s, n_lags=cfg.n_lags)
    ncfg = NetConfig(n_bands=cfg.n_bands, n_lags=cfg.n_lags, conv_channels=tuple(cfg.conv_channels),
                     cue_hidden=cfg.cue_hidden, hidden=cfg.hidden, dropout=cfg.dropout)
    fx = FeatureExtractor(fcfg)
    n_val = max(cfg.batch_size, int(round(cfg.n_mixtures * cfg.val_fraction)))
    bar, advance, _ = _progress(cfg.progress, cfg.n_mixtures + n_val, "mixtures → features")
    with bar:
        g_tr, c_tr, l_tr = _mixture_features(fx, x_tr, az_tr, cfg.n_mixtures, rng, cfg, advance)
        # validation mixtures as recorded: no swapped ears, no shifts
        g_va, c_va, l_va = _mixture_features(fx, x_va, az_va, n_val, rng, cfg, advance, augment=False)
    t_tr = torch.from_numpy(multi_target(l_tr, ncfg, cfg.sigma_az_deg))
    t_va = torch.from_numpy(multi_target(l_va, ncfg, cfg.sigma_az_deg))
    g_tr, c_tr = torch.from_numpy(g_tr), torch.from_numpy(c_tr)
    g_va, c_va = torch.from_numpy(g_va), torch.from_numpy(c_va)

    net = LocaliserNet(ncfg)
    init = None
    if cfg.init_from is not None:
        init = _init_state(cfg.init_from, fcfg, ncfg, meta.head)
        net.load_state_dict(init["state"])  # with its cue standardisation: the trunk was fitted to it
    else:
        net.set_cue_standardisation(c_tr.mean(0, keepdim=True), c_tr.std(0, keepdim=True).clamp_min(1e-3))
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps = int(np.ceil(g_tr.shape[0] / cfg.batch_size))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, epochs=cfg.epochs, steps_per_epoch=steps,
                                                pct_start=0.15)
    bce = torch.nn.BCEWithLogitsLoss()
    curve, best, best_state = [], (np.inf, -1), None
    t0 = time.perf_counter()
    bar, advance, info = _progress(cfg.progress, cfg.epochs, "training (multi-source)")
    with bar:
        for epoch in range(1, cfg.epochs + 1):
            if cfg.remix_every and epoch > 1 and (epoch - 1) % cfg.remix_every == 0:
                g, c, lab = _mixture_features(fx, x_tr, az_tr, cfg.n_mixtures, rng, cfg, lambda n: None)
                g_tr, c_tr = torch.from_numpy(g), torch.from_numpy(c)
                t_tr = torch.from_numpy(multi_target(lab, ncfg, cfg.sigma_az_deg))
            net.train()
            perm = torch.from_numpy(rng.permutation(g_tr.shape[0]))
            tot, cnt = 0.0, 0
            for s in range(0, perm.numel(), cfg.batch_size):
                b = perm[s : s + cfg.batch_size]
                if b.numel() < 2:
                    continue
                loss = bce(net(g_tr[b], c_tr[b])[0], t_tr[b])
                opt.zero_grad()
                loss.backward()
                opt.step()
                if sched.last_epoch + 1 < sched.total_steps:
                    sched.step()
                tot += loss.item() * b.numel()
                cnt += b.numel()
            net.eval()
            with torch.no_grad():
                o_va = torch.cat([net(g_va[s : s + 1024], c_va[s : s + 1024])[0] for s in range(0, g_va.shape[0], 1024)])
                val = float(bce(o_va, t_va))
            elapsed = time.perf_counter() - t0
            curve.append({"epoch": epoch, "train_loss": tot / max(cnt, 1), "val_loss": val, "seconds": elapsed})
            if val < best[0]:
                best = (val, epoch)
                best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
            advance()
            info(f"loss {tot / max(cnt, 1):.4f}/{val:.4f}")
            if cfg.time_limit_s is not None and elapsed >= cfg.time_limit_s:
                break
    train_seconds = time.perf_counter() - t0
    net.load_state_dict(best_state)

    # the detection threshold: the validation mixtures' false-alarm rate
    prob = _sigmoid_map(net, g_va.numpy(), c_va.numpy(), front_only=cfg.front_only)
    ev0 = _evaluate(prob, l_va, ncfg.azimuth_grid, threshold=1.0, tol_deg=cfg.tol_deg,
                    sep_deg=cfg.peak_separation_deg)
    thr = calibrate_threshold(ev0["false_scores"], false_alarm_rate=cfg.false_alarm_rate)
    ev = _evaluate(prob, l_va, ncfg.azimuth_grid, threshold=thr, tol_deg=cfg.tol_deg, sep_deg=cfg.peak_separation_deg)

    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    info_dict = {
        "format": MULTI_FORMAT, "version": MULTI_VERSION,
        "sr": meta.sr, "head": meta.head, "mic_distance_m": meta.mic_distance_m,
        "features": fcfg.to_dict(), "net": ncfg.to_dict(),
        "detection": {"threshold": thr, "false_alarm_rate": cfg.false_alarm_rate, "tol_deg": cfg.tol_deg,
                      "min_separation_deg": cfg.peak_separation_deg, "front_only": cfg.front_only,
                      "use_cues": cfg.use_cues,
                      "calibrated_on": f"{n_val} validation mixtures (self-labels of the last "
                                       f"{cfg.val_fraction:.0%} of each dataset)"},
        "train": _jsonable(asdict(cfg)),
        "datasets": [{"path": portable_path(p), "hash": h, "n_samples": c, "label_source": m.label_source,
                      "chunk_s": m.chunk_s} for p, h, m, c in zip(cfg.datasets, hashes, metas, counts, strict=True)],
        "chunks": {"train": int(x_tr.shape[0]), "validation": int(x_va.shape[0])},
        "init_from": None if init is None else init["provenance"],
        "result": {"best_epoch": best[1], "best_val_loss": best[0], "epochs_run": len(curve),
                   "train_seconds": train_seconds, "n_params": net.n_params(), "validation": ev["by_talkers"]},
        "curve": curve,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "torch": torch.__version__,
    }
    save_model(out, best_state, info_dict)
    write_text(out.with_suffix(".json"), json.dumps(info_dict, indent=2) + "\n")
    return MultiTrainResult(out, thr, best[1], ev["by_talkers"], net.n_params(), train_seconds)


def _init_state(spec, fcfg: FeatureConfig, ncfg: NetConfig, head: str) -> dict:
    """The first member of a single-source localiser, to start from (same head, features, shape)."""
    from .infer import DeepLocaliser  # the single-source file format and its checks

    src = DeepLocaliser.load(spec)
    if src.head != head:
        raise InputError(f"init_from {spec}: trained on head {src.head!r}, the datasets are {head!r}")
    if FeatureConfig(**src.info["features"]) != fcfg:
        raise InputError(f"init_from {spec}: its features {src.info['features']} differ from this run's {fcfg.to_dict()}")
    state = src.net.state_dict()
    if any(k.startswith("members.") for k in state):
        state = {k[len("members.0."):]: v for k, v in state.items() if k.startswith("members.0.")}
    want = LocaliserNet(ncfg).state_dict()
    if {k: tuple(v.shape) for k, v in state.items()} != {k: tuple(v.shape) for k, v in want.items()}:
        raise InputError(f"init_from {spec}: its network shape differs from this run's ({src.info['net']})")
    d = src.info.get("dataset", {})
    return {"state": state, "provenance": {"model": portable_path(src.path) if src.path else str(spec),
                                           "dataset_hash": d.get("hash"), "label_source": d.get("label_source"),
                                           "n_samples": d.get("n_samples")}}


# ------------------------------------------------------------------------------------------------
# inference

class MultiSourceLocaliser:
    """A trained multi-source localiser (build with :meth:`load`).

    Attributes: ``sr``, ``head``, ``threshold`` (calibrated when trained), ``front_only``,
    ``info`` (the model file's provenance).
    """

    def __init__(self, net: LocaliserNet, features: FeatureConfig, info: dict, *, path: Path | None = None):
        self.net = net.eval()
        self.features = FeatureExtractor(features)
        self.info = info
        self.path = path
        self.sr = int(info["sr"])
        self.head = str(info["head"])
        det = info["detection"]
        self.threshold = float(det["threshold"])
        self.front_only = bool(det["front_only"])
        self.min_separation_deg = float(det["min_separation_deg"])
        self.use_cues = bool(det.get("use_cues", True))

    def __repr__(self) -> str:
        return f"MultiSourceLocaliser({str(self.path or '')!r}, sr={self.sr}, head={self.head!r}, thr={self.threshold:.3f})"

    @classmethod
    def load(cls, path) -> MultiSourceLocaliser:
        """Load a file written by :func:`train_multi` (weights only: no code runs from the file).

        Raises
        ------
        InputError
            No such file.
        ModelFileError
            Not a multi-source localiser file, or its weights do not fit its configuration.
        ModelMismatchError
            A newer format version.
        """
        s = str(path)
        if s in (MULTI_MODEL_NAME, f"model:{MULTI_MODEL_NAME}"):
            path = default_multi_model_path()
        path = Path(path)
        if not path.is_file():
            raise InputError(f"multi-source model file {path} does not exist (the shipped one is rebuilt by "
                             "`speakerloc train-multi-localiser`, see models/localiser/REPRODUCE.md)")
        what = "speakerloc multi-source localiser file"
        info, state = load_info_and_state(path, what=what, max_bytes=_MAX_BYTES)
        if info.get("format") != MULTI_FORMAT:
            raise ModelFileError(f"{path} is not a {what} (format={info.get('format')!r})")
        if not isinstance(info.get("version"), int):
            raise ModelFileError(f"{path}: version {info.get('version')!r} is not an integer")
        if info["version"] > MULTI_VERSION:
            raise ModelMismatchError(f"{path} has version {info['version']}; this speakerloc reads up to {MULTI_VERSION}")
        try:
            ncfg = NetConfig.from_dict(info["net"])
            if ncfg.members != 1:
                raise ValueError("a multi-source model is one network")
            net = LocaliserNet(ncfg)
            feats = FeatureConfig(**info["features"])
            thr = float(info["detection"]["threshold"])
            if not 0.0 <= thr <= 1.0:
                raise ValueError(f"threshold {thr} outside [0, 1]")
        except (KeyError, TypeError, ValueError, InputError) as exc:
            raise ModelFileError(f"{path}: its network, feature or detection configuration is not valid ({exc})") from exc
        check_state_dict(state, net.state_dict(), path=path, what="multi-source localiser")
        net.load_state_dict(state)
        return cls(net, feats, info, path=path)

    def posterior_batch(self, x, sr: int | None = None) -> np.ndarray:
        """Per-class sigmoids (N, n_azimuth) of chunks ``(N, 2, n)`` at ``sr`` (default the
        model's), folded onto the front when the model is ``front_only``."""
        x = np.asarray(x)
        if x.ndim != 3 or x.shape[1] != 2 or x.shape[0] == 0:
            raise AudioInputError(f"chunks must have shape (batch >= 1, 2, samples), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise AudioInputError("chunks contain NaN or inf samples")
        sr = self.sr if sr is None else validate_sr(sr)
        if sr != self.sr:
            x = resample(x, sr, self.sr)
        f = self.features.batched(np.asarray(x, np.float32), batch_size=128)
        cues = f.cues if self.use_cues else np.zeros_like(f.cues)
        return _sigmoid_map(self.net, f.gcc, cues, front_only=self.front_only)

    def locate(self, y, sr: int, *, threshold: float | None = None, max_sources: int = 6) -> list[SourcePeak]:
        """Talkers in one binaural chunk ``y`` (2, n) at ``sr`` (any rate), strongest first.

        ``threshold`` : sigmoid a peak must reach (default the calibrated one).
        """
        y = validate_audio(y, validate_sr(sr), channels=2, name="binaural audio")
        p = self.posterior_batch(y[None], sr)[0]
        return posterior_peaks(p, self.net.cfg.azimuth_grid, threshold=self.threshold if threshold is None
                               else float(threshold), min_separation_deg=self.min_separation_deg,
                               max_sources=max_sources)

    def localise(self, y, sr: int, *, win_s: float = 0.5, hop_s: float = 0.25,
                 threshold: float | None = None) -> list[tuple[float, list[SourcePeak]]]:
        """(window centre time in s, talkers) of every ``win_s`` window every ``hop_s`` seconds."""
        if not (math.isfinite(win_s) and win_s > 0 and math.isfinite(hop_s) and hop_s > 0):
            raise InputError(f"win_s and hop_s must be positive, got {win_s!r}, {hop_s!r}")
        sr = validate_sr(sr)
        y = validate_audio(y, sr, channels=2, name="binaural audio")
        if sr != self.sr:
            y = resample(y, sr, self.sr)
        w, h = max(1, int(round(win_s * self.sr))), max(1, int(round(hop_s * self.sr)))
        starts = [0] if y.shape[1] <= w else list(range(0, y.shape[1] - w + 1, h))
        thr = self.threshold if threshold is None else float(threshold)
        out = []
        for s0 in range(0, len(starts), 64):
            chunk_starts = starts[s0 : s0 + 64]
            x = np.stack([y[:, s : s + w] for s in chunk_starts])
            probs = self.posterior_batch(x)
            for s, p in zip(chunk_starts, probs, strict=True):
                out.append(((s + min(w, y.shape[1]) / 2) / self.sr,
                            posterior_peaks(p, self.net.cfg.azimuth_grid, threshold=thr,
                                            min_separation_deg=self.min_separation_deg)))
        return out
