"""FaceSync-style synchrony: canonical correlation of mouth features with band envelopes.

A :class:`SyncModel` holds two projections fitted without labels on aligned clips (each clip's
own mouth and own audio, at the clip's estimated audio-video lag): ``wx`` maps the
:mod:`~speakerloc.sync.features` mouth features to one number per frame, ``wy`` the audio band
envelopes, such that the two projections correlate as much as possible (regularised canonical
correlation analysis; Slaney & Covell 2000). Nothing says who talks: the only supervision is
that a clip's audio belongs to its face, which a robot gets from any single-person recording.

At run time, :func:`sync_window` correlates the two projections over a window (both features
detrended like the paper's R_corr and standardised within the window), and gives the same
effective-sample-size p-value as :func:`~speakerloc.sync.paper.r_corr_env`. Because the
projections are fixed in advance (not fitted to the window), that p needs no correction for
the fit. :func:`sync_lag_curve` gives r at every lag for the :class:`~speakerloc.sync.LagTracker`.

A second pair of projections uses the mouth area and its derivative only, for bodies that send
no landmarks.

References
----------
Slaney, M. & Covell, M. (2000). FaceSync: A linear operator for measuring synchronization of
video facial images and audio tracks. NIPS 13.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataNotFoundError, InputError
from .features import AREA_ONLY, MOUTH_FEATURES, N_BANDS, area_features, mouth_features, sample_at
from .paper import (
    DETREND_HZ,
    CorrResult,
    _detrend_matrix,
    _undefined,
    effective_n,
    nonstationary_factor,
    pearson_p,
)

#: Frames of temporal context each side (0 = none): with 2, the features of frames k-2..k+2 weigh in the
#: projection of frame k (a short FIR per feature, as FaceSync's stacked frames), so the model
#: can learn that the lips open a little before the sound; on the held-out families that lowered
#: the window AUC (0.84 -> 0.80 fitted on GRID), so it is off.
CONTEXT = 0
#: Mouth features the landmark projection uses (indices into MOUTH_FEATURES): the shapes only.
#: The three velocity features (lip speed, d/dt of height and area) add little on real footage
#: (window AUC on the held-out families 0.837 with, 0.826 without, fitted on GRID) but make the
#: projection jump with every discontinuity of a mouth track, such as the simulator's silent
#: faces that cycle through a clip's non-consecutive silent frames (r 0.4-0.5 against another
#: person's voice in the perception test scene).
USE_FEATURES = (0, 1, 2, 3, 4)
#: Ridge added to the standardised covariances in the CCA fit (fraction of the identity).
RIDGE = 0.05
#: The shipped model (fitted by ``speakerloc make-models sync``, :func:`~speakerloc.sync.evaluate.fit_families`).
DEFAULT_MODEL_PATH = Path(__file__).resolve().parent.parent / "models" / "sync" / "cca.json"


@dataclass(frozen=True)
class SyncModel:
    """Fixed projections of mouth features and audio band envelopes.

    Attributes
    ----------
    wx : ndarray, shape (n_mouth * (2 * CONTEXT + 1),)
        Weights of the standardised mouth features (``mouth_features``) of frames
        k-CONTEXT..k+CONTEXT (:func:`context`).
    wy : ndarray, shape (N_BANDS + 1,)
        Weights of the standardised audio features (bands, onset).
    wx_area, wy_area : ndarray
        The same for the area-only features (weights on :data:`~speakerloc.sync.features.AREA_ONLY`).
    rho : float
        Canonical correlation on the fitting clips (landmark model).
    fitted_on : tuple of str
        Clip families (or names) it was fitted on.
    mouth_features : tuple of str
        Names of the mouth columns ``wx`` weighs: :data:`~speakerloc.sync.features.MOUTH_FEATURES`,
        then any extra ones (a model saved before the key existed has none).
    """

    wx: np.ndarray
    wy: np.ndarray
    wx_area: np.ndarray
    wy_area: np.ndarray
    rho: float = 0.0
    rho_area: float = 0.0
    fitted_on: tuple = ()
    mouth_features: tuple = MOUTH_FEATURES

    @property
    def n_mouth(self) -> int:
        """Mouth feature columns a window must give (:data:`MOUTH_FEATURES`, then any extra ones
        such as :data:`~speakerloc.vision.flow.FLOW_FEATURES`)."""
        return len(self.mouth_features)

    @property
    def extra_features(self) -> tuple:
        """Names of the mouth columns after :data:`MOUTH_FEATURES` (empty for a landmark-only model)."""
        return tuple(self.mouth_features[len(MOUTH_FEATURES):])

    def to_dict(self) -> dict:
        return {"wx": self.wx.tolist(), "wy": self.wy.tolist(), "wx_area": self.wx_area.tolist(),
                "wy_area": self.wy_area.tolist(), "rho": self.rho, "rho_area": self.rho_area,
                "fitted_on": list(self.fitted_on), "mouth_features": list(self.mouth_features), "n_bands": N_BANDS}

    @classmethod
    def from_dict(cls, d: dict) -> SyncModel:
        try:
            m = cls(np.asarray(d["wx"], float), np.asarray(d["wy"], float), np.asarray(d["wx_area"], float),
                    np.asarray(d["wy_area"], float), float(d.get("rho", 0.0)), float(d.get("rho_area", 0.0)),
                    tuple(d.get("fitted_on", ())), tuple(d.get("mouth_features", MOUTH_FEATURES)))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"not a sync model: {exc}") from exc
        c = 2 * CONTEXT + 1
        if (m.wx.shape != (m.n_mouth * c,) or m.wy.shape != (N_BANDS + 1,)
                or m.wx_area.shape != (len(AREA_ONLY) * c,) or m.mouth_features[:len(MOUTH_FEATURES)] != MOUTH_FEATURES):
            raise InputError(f"sync model shapes {m.wx.shape}, {m.wy.shape}, {m.wx_area.shape} do not match "
                             f"{m.n_mouth} mouth features (the first {len(MOUTH_FEATURES)} {MOUTH_FEATURES}) "
                             f"and {N_BANDS + 1} audio features")
        return m

    def save(self, path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".part")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        tmp.replace(path)

    @classmethod
    def load(cls, path) -> SyncModel:
        path = Path(path)
        if not path.exists():
            raise DataNotFoundError(f"sync model {path} does not exist")
        return cls.from_dict(json.loads(path.read_text()))


_DEFAULT: SyncModel | None = None


def default_model() -> SyncModel:
    """The shipped :class:`SyncModel` (``models/sync/cca.json``), loaded once."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = SyncModel.load(DEFAULT_MODEL_PATH)
    return _DEFAULT


def mouth_matrix(model: SyncModel, t, *, landmarks=None, area=None, extra=None) -> np.ndarray:
    """The mouth feature matrix ``model`` reads: landmark features if there are landmarks, else
    the area-only layout, then the model's extra columns.

    Parameters
    ----------
    model : SyncModel
    t : array_like, shape (n,)
        Frame times (s).
    landmarks : array_like, shape (n, 68, 2), optional
        :func:`~speakerloc.sync.features.mouth_features` of them; without them ``area`` is used.
    area : array_like, shape (n,), optional
        Mouth area (:func:`~speakerloc.sync.features.area_features`).
    extra : array_like, shape (n, len(model.extra_features)), optional
        The extra columns (e.g. :func:`~speakerloc.vision.flow.mouth_flow_features`); required
        when the model has extra features.

    Returns
    -------
    ndarray, shape (n, model.n_mouth)

    Raises
    ------
    InputError
        Neither landmarks nor area, or the model needs extra columns the caller did not give
        (or the other way round).
    """
    if landmarks is not None:
        X = mouth_features(t, landmarks)
    elif area is not None:
        X = area_features(t, area)
    else:
        raise InputError("mouth_matrix needs the landmarks or the mouth area")
    need = model.extra_features
    if extra is None:
        if need:
            raise InputError(f"this sync model (fitted on {model.fitted_on}) also weighs {need}, computed from the "
                             "video's pixels (speakerloc.vision.flow); only landmarks or mouth areas were given")
        return X
    E = np.asarray(extra, float)
    if E.shape != (X.shape[0], len(need)):
        raise InputError(f"extra mouth columns must be (n, {len(need)}) {need} with n = {X.shape[0]}, got {E.shape}")
    return np.concatenate([X, E], axis=1)


def context(X: np.ndarray, k: int = CONTEXT) -> np.ndarray:
    """Stack each row with its ``k`` neighbours either side: (n, f) -> (n, f * (2k + 1)); NaN at the edges."""
    if k <= 0:
        return X
    n, f = X.shape
    out = np.full((n, f * (2 * k + 1)), np.nan)
    for j, d in enumerate(range(-k, k + 1)):
        lo, hi = max(0, -d), min(n, n - d)
        out[lo:hi, j * f:(j + 1) * f] = X[lo + d:hi + d]
    return out


def _prep(t, X, Y, detrend_hz):
    """Detrend (Gaussian high-pass on the timestamps) and standardise columns; NaN-free input."""
    w = _detrend_matrix(t, np.ones(t.size, bool), detrend_hz)
    if w is not None:
        X = X - w @ X
        Y = Y - w @ Y
    X = X - X.mean(axis=0)
    Y = Y - Y.mean(axis=0)
    sx, sy = X.std(axis=0), Y.std(axis=0)
    return X, Y, sx, sy


def _cca(X, Y, ridge, *, stride: int, col: int):
    n = X.shape[0]
    cxx = X.T @ X / n + ridge * np.eye(X.shape[1])
    cyy = Y.T @ Y / n + ridge * np.eye(Y.shape[1])
    cxy = X.T @ Y / n

    def isqrt(c):
        v, e = np.linalg.eigh(c)
        return e @ np.diag(1 / np.sqrt(np.maximum(v, 1e-12))) @ e.T

    kx, ky = isqrt(cxx), isqrt(cyy)
    u, s, vt = np.linalg.svd(kx @ cxy @ ky)
    wx, wy = kx @ u[:, 0], ky @ vt[0]
    # sign: the mouth's opening (summed area weights, column ``col`` of every ``stride``) goes
    # with a louder projection
    if np.sum(wx[col::stride]) < 0:
        wx, wy = -wx, -wy
    return wx, wy, float(s[0])


def fit_sync_model(pairs, *, ridge: float = RIDGE, detrend_hz: float | None = DETREND_HZ,
                   chunk_s: float = 8.0, fitted_on=(), use=None, extra_features=()) -> SyncModel:
    """Fit the CCA projections on aligned (own-audio) clips.

    Parameters
    ----------
    pairs : iterable of (t, mouth_feats, audio_feats)
        ``t`` (n,) frame times (s), ``mouth_feats`` (n, 8 + len(extra_features)) from
        :func:`~speakerloc.sync.features.mouth_features` (then the extra columns, e.g.
        :func:`~speakerloc.vision.flow.mouth_flow_features`),
        ``audio_feats`` (n, N_BANDS + 1) the clip's own band envelopes sampled at ``t`` + its lag.
    ridge : float
        Regularisation (fraction of the identity added to the standardised covariances).
    chunk_s : float
        Clips are detrended and standardised in chunks of this length (s) so that every clip
        weighs by its duration and the scale matches a run-time window's.
    use : tuple of int, optional
        Mouth feature columns given a weight (the others get 0; default :data:`USE_FEATURES`
        and every extra column).
    extra_features : tuple of str
        Names of the columns after :data:`~speakerloc.sync.features.MOUTH_FEATURES`.

    Returns
    -------
    SyncModel
    """
    xs, ys = [], []
    names = (*MOUTH_FEATURES, *extra_features)
    if use is None:
        use = (*USE_FEATURES, *range(len(MOUTH_FEATURES), len(names)))
    mask = np.zeros(len(names))
    mask[list(use)] = 1.0
    for t, X, Y in pairs:
        t = np.asarray(t, float)
        X = np.asarray(X, float)
        if X.shape[1] != len(names):
            raise InputError(f"mouth_feats must have {len(names)} columns {names}, got {X.shape[1]}")
        X = X * mask
        Y = np.asarray(Y, float)
        X = np.concatenate([context(X), context(X[:, list(AREA_ONLY)])], axis=1)
        ok = np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(Y), axis=1)
        t, X, Y = t[ok], X[ok], Y[ok]
        if t.size < 20:
            continue
        edges = np.arange(t[0], t[-1] + chunk_s, chunk_s)
        for a in edges:
            sel = (t >= a) & (t < a + chunk_s)
            if sel.sum() < 20:
                continue
            x, y, sx, sy = _prep(t[sel], X[sel], Y[sel], detrend_hz)
            xs.append(x / np.maximum(sx, 1e-12))
            ys.append(y / np.maximum(sy, 1e-12))
    if not xs:
        raise InputError("no usable clip to fit the sync model on (need >= 20 valid frames)")
    X, Y = np.concatenate(xs), np.concatenate(ys)
    nf = len(names) * (2 * CONTEXT + 1)
    wx, wy, rho = _cca(X[:, :nf], Y, ridge, stride=len(names), col=2)
    wxa, wya, rho_a = _cca(X[:, nf:], Y, ridge, stride=len(AREA_ONLY), col=0)
    return SyncModel(wx, wy, wxa, wya, rho, rho_a, tuple(fitted_on), names)


def _project(model: SyncModel, X: np.ndarray):
    """Mouth columns (with context) and weights: all landmark features if present, else area only."""
    if np.mean(np.all(np.isfinite(X), axis=1)) >= 0.5:
        return context(X), model.wx, model.wy
    return context(X[:, list(AREA_ONLY)]), model.wx_area, model.wy_area


def _valid_window(t, X, min_samples, min_coverage):
    n_all = t.size
    ok = np.all(np.isfinite(X), axis=1)
    return ok, n_all, int(ok.sum()) >= max(min_samples, min_coverage * n_all)


def sync_lag_curve(model: SyncModel, mouth_t, mouth_feats, env, rate: float, env_t0: float, lags, *,
                   detrend_hz: float | None = DETREND_HZ, min_samples: int = 10, min_coverage: float = 0.5,
                   min_std: float = 1e-4) -> tuple[np.ndarray, int]:
    """r of the projections at every lag of ``lags`` (s); ``(all NaN, 0)`` when undefined.

    Parameters
    ----------
    mouth_t : array_like, shape (n,)
    mouth_feats : array_like, shape (n, model.n_mouth)
    env : ndarray, shape (N_BANDS + 1, m)
        :func:`~speakerloc.sync.features.band_envelopes` at ``rate`` Hz from ``env_t0``.
    lags : array_like, shape (k,)
    """
    t = np.asarray(mouth_t, float).ravel()
    X = np.asarray(mouth_feats, float)
    lags = np.asarray(lags, float).ravel()
    if X.shape != (t.size, model.n_mouth):
        raise InputError(f"mouth_feats must be (n, {model.n_mouth}) {model.mouth_features} with n = {t.size}, "
                         f"got {X.shape}")
    X, wx, wy = _project(model, X)
    ok, n_all, enough = _valid_window(t, X, min_samples, min_coverage)
    out = np.full(lags.size, np.nan)
    if not enough:
        return out, 0
    Ys = np.stack([sample_at(t + lg, env, rate, env_t0) for lg in lags])  # (k, n, f)
    ok &= np.all(np.isfinite(Ys), axis=(0, 2))
    n = int(ok.sum())
    if n < max(min_samples, min_coverage * n_all):
        return out, 0
    tv = t[ok]
    w = _detrend_matrix(tv, np.ones(n, bool), detrend_hz)
    x = X[ok]
    if w is not None:
        x = x - w @ x
    x = x - x.mean(axis=0)
    sx = x.std(axis=0)
    if np.any(sx < min_std * 0.1):
        return out, 0
    u = (x / sx) @ wx
    u = u - u.mean()
    for k in range(lags.size):
        y = Ys[k][ok]
        if w is not None:
            y = y - w @ y
        y = y - y.mean(axis=0)
        sy = y.std(axis=0)
        if np.any(sy <= 1e-12):
            continue
        v = (y / sy) @ wy
        v = v - v.mean()
        out[k] = float(u @ v / max(np.sqrt((u @ u) * (v @ v)), 1e-300))
    return out, n


def sync_window(model: SyncModel, mouth_t, mouth_feats, env, rate: float, env_t0: float, *, lag_s: float = 0.0,
                detrend_hz: float | None = DETREND_HZ, min_samples: int = 10, min_coverage: float = 0.5,
                min_std: float = 1e-4) -> CorrResult:
    """Synchrony of one face over one window at a given lag, with the calibrated p.

    Same arguments as :func:`sync_lag_curve` (one lag ``lag_s``). Returns a
    :class:`~speakerloc.sync.paper.CorrResult` (``channel`` 0 = the beam / ear mix).
    """
    t = np.asarray(mouth_t, float).ravel()
    X = np.asarray(mouth_feats, float)
    if X.shape != (t.size, model.n_mouth):
        raise InputError(f"mouth_feats must be (n, {model.n_mouth}) {model.mouth_features} with n = {t.size}, "
                         f"got {X.shape}")
    Xp, wx, wy = _project(model, X)
    ok, n_all, enough = _valid_window(t, Xp, min_samples, min_coverage)
    if not enough:
        return _undefined(f"{int(ok.sum())} of {n_all} mouth samples usable", lag_s=lag_s, n=int(ok.sum()))
    Y = sample_at(t + lag_s, env, rate, env_t0)
    ok &= np.all(np.isfinite(Y), axis=1)
    n = int(ok.sum())
    if n < max(min_samples, min_coverage * n_all):
        return _undefined(f"{n} of {n_all} samples usable (audio does not cover the window)", lag_s=lag_s, n=n)
    tv = t[ok]
    x, y, sx, sy = _prep(tv, Xp[ok], Y[ok], detrend_hz)
    if np.any(sx < min_std * 0.1):
        return _undefined("mouth does not move", lag_s=lag_s, n=n)
    if np.any(sy <= 1e-12):
        return _undefined("audio is silent or constant over the window", lag_s=lag_s, n=n)
    u = (x / sx) @ wx
    v = (y / sy) @ wy
    u, v = u - u.mean(), v - v.mean()
    r = float(np.clip(u @ v / max(np.sqrt((u @ u) * (v @ v)), 1e-300), -1.0, 1.0))
    n_eff = float(np.clip(effective_n(u, v) * nonstationary_factor(tv, u, v), 3.0, n))
    return CorrResult(r, float(pearson_p(r, n)), float(pearson_p(r, n_eff)), 0, lag_s=float(lag_s), n=n,
                      n_eff=n_eff, defined=True)
