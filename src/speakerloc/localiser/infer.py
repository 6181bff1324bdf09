"""Use a trained localiser: load a model file, locate a chunk, localise a recording over time.

Audio at any rate is resampled to the model's rate (:func:`speakerloc.audio.io.resample`). A
*dataset* of another rate or head than the model's is refused (:class:`ModelMismatchError`): its
samples were recorded through other ears, and the model's numbers on it would mean nothing.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..angles import mirror_to_front, wrap_deg

# audio_io by module: file reading is looked up at call time (tests stand in for it)
from ..audio import doa
from ..audio import io as audio_io
from ..audio.io import resample, validate_audio, validate_sr
from ..dataset import Dataset
from ..errors import (
    AudioInputError,
    InputError,
    ModelFileError,
    ModelMismatchError,
    SpeakerlocWarning,
)
from ..modelfile import check_state_dict, load_info_and_state
from .features import FeatureConfig, FeatureExtractor
from .model import (
    LocaliserEnsemble,
    LocaliserNet,
    NetConfig,
    build_net,
    decode_azimuth,
    decode_elevation,
)
from .shipped import MODEL_NAMES, default_model_path
from .train import MODEL_FORMAT, MODEL_VERSION

torch.set_num_threads(1)

#: largest localiser file read (the shipped ones are 3.3 MB; an ensemble of 5 large nets ~100 MB)
_MAX_MODEL_BYTES = 512 << 20


#: Why a window has no estimate (:attr:`Track.defined` False).
SILENT_REASON = "silent in one ear (digital silence): no interaural cue can be measured"


@dataclass(frozen=True)
class Track:
    """Estimates over time, one per window.

    Attributes
    ----------
    times : ndarray, shape (windows,)
        Centre of each window (s from the start of the recording).
    azimuth_deg, elevation_deg, confidence : ndarray, shape (windows,)
    level_db : ndarray, shape (windows,)
        Window level (dB re full scale): low values mark silence, where estimates mean little.
    """

    times: np.ndarray
    azimuth_deg: np.ndarray
    elevation_deg: np.ndarray
    confidence: np.ndarray
    level_db: np.ndarray
    #: shape (windows,) bool: False where no estimate exists (the window is silent in an ear);
    #: there ``azimuth_deg``, ``elevation_deg`` and ``confidence`` are NaN. ``None``: all defined.
    defined: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.times.size)

    @property
    def n_undefined(self) -> int:
        return 0 if self.defined is None else int(np.sum(~self.defined))

    def to_dict(self) -> dict:
        """Lists per window; an undefined estimate is ``None`` (JSON ``null``) and ``reason``
        says why (``None`` where the estimate is defined)."""
        out = {}
        for k in ("times", "azimuth_deg", "elevation_deg", "confidence", "level_db"):
            v = np.asarray(getattr(self, k), dtype=np.float64).round(4)
            out[k] = [float(a) if np.isfinite(a) else None for a in v]
        ok = np.ones(len(self), bool) if self.defined is None else np.asarray(self.defined, bool)
        out["reason"] = [None if d else SILENT_REASON for d in ok]
        out["n_undefined"] = int(np.sum(~ok))
        return out


class DeepLocaliser:
    """A trained deep localiser (see :mod:`speakerloc.localiser.train`).

    Build with :meth:`load`. Attributes: ``sr`` (Hz), ``head`` (name), ``mic_distance_m``,
    ``info`` (everything the model file records: training command, dataset hash, hyper-parameters,
    result), ``n_params``.
    """

    def __init__(self, net: LocaliserNet | LocaliserEnsemble, features: FeatureConfig, info: dict, *, path: Path | None = None):
        self.net = net.eval()
        self.features = FeatureExtractor(features)
        self.info = info
        self.path = path
        self.sr = int(info["sr"])
        self.head = str(info["head"])
        self.mic_distance_m = float(info["mic_distance_m"])

    @property
    def n_params(self) -> int:
        return self.net.n_params()

    def __repr__(self) -> str:
        return (f"DeepLocaliser({str(self.path) if self.path else ''!r}, sr={self.sr}, head={self.head!r}, "
                f"params={self.n_params})")

    @classmethod
    def load(cls, path) -> DeepLocaliser:
        """Load a model file written by :func:`speakerloc.localiser.train.train`, or a shipped
        model by name (``"cortex"``, ``"model:icub"``).

        Raises
        ------
        InputError
            The file is missing.
        ModelFileError
            Not a localiser model file: not a zip, truncated, compressed (a deflate bomb is refused
            from the zip's directory before anything is unpacked), a pickle that is not plain
            weights, missing or extra keys, wrong shapes, non-finite weights.
        ModelMismatchError
            The file was written by a newer model format.
        """
        name = str(path)[len("model:"):] if str(path).startswith("model:") else str(path)
        path = default_model_path(name) if name in MODEL_NAMES else Path(name)
        if not path.is_file():
            raise InputError(f"model file {path} does not exist")
        what = "speakerloc localiser model file"
        info, state = load_info_and_state(path, what=what, max_bytes=_MAX_MODEL_BYTES)
        if info.get("format") != MODEL_FORMAT:
            raise ModelFileError(f"{path} is not a speakerloc localiser model (format={info.get('format')!r})")
        if not isinstance(info.get("version"), int):
            raise ModelFileError(f"{path}: model version {info.get('version')!r} is not an integer")
        if info["version"] > MODEL_VERSION:
            raise ModelMismatchError(
                f"{path} has model version {info['version']}; this speakerloc reads up to {MODEL_VERSION}"
            )
        try:
            net = build_net(NetConfig.from_dict(info["net"]))
            feats = FeatureConfig(**info["features"])
        except (KeyError, TypeError, ValueError, InputError) as exc:
            raise ModelFileError(f"{path}: its network or feature configuration is not valid ({exc})") from exc
        check_state_dict(state, net.state_dict(), path=path, what="localiser")
        net.load_state_dict(state)
        return cls(net, feats, info, path=path)

    # ------------------------------------------------------------------------------ checks
    def check_compatible(self, *, sr: int | None = None, head: str | None = None, what: str = "input") -> None:
        """Raise ModelMismatchError when ``sr`` or ``head`` differ from the model's."""
        if sr is not None and int(sr) != self.sr:
            raise ModelMismatchError(
                f"{what} is at {sr} Hz but the model was trained at {self.sr} Hz "
                f"(model {self.path.name if self.path else ''}); use a model trained at {sr} Hz"
            )
        if head is not None and head != self.head:
            raise ModelMismatchError(
                f"{what} comes from head {head!r} but the model was trained on head {self.head!r}; "
                "interaural cues differ between heads: train a model on this head's data"
            )

    # ------------------------------------------------------------------------------ inference
    def _prepare(self, y, sr) -> np.ndarray:
        sr = validate_sr(sr)
        y = validate_audio(y, sr, channels=2, name="binaural audio")
        if sr != self.sr:
            y = resample(y, sr, self.sr)
        return y

    def locate_batch(self, x, sr: int | None = None, *, posterior: bool = False,
                     allow_silent: bool = False, index_offset: int = 0) -> dict:
        """Estimates for chunks ``(N, 2, n)`` (at ``sr``, default the model's rate).

        Parameters
        ----------
        allow_silent : bool
            ``True``: a chunk silent in one ear gets NaN estimates and ``defined`` False instead
            of an :class:`AudioInputError`.
        index_offset : int
            Number of the first chunk in error messages (the caller's count).

        Returns
        -------
        dict of ndarray (N,)
            ``azimuth_deg``, ``elevation_deg``, ``confidence``, ``level_db``, ``defined`` (bool);
            with ``posterior`` also ``posterior`` (N, n_azimuth) over ``self.net.cfg.azimuth_grid``.
        """
        x = np.asarray(x)
        if x.ndim != 3 or x.shape[1] != 2:
            raise AudioInputError(f"chunks must have shape (batch, 2, samples), got {x.shape}")
        sr = self.sr if sr is None else validate_sr(sr)
        if x.shape[0] == 0:
            z = np.zeros(0)
            return {"azimuth_deg": z, "elevation_deg": z, "confidence": z, "level_db": z,
                    "defined": np.zeros(0, bool)}
        if not np.all(np.isfinite(x)):
            raise AudioInputError(f"chunks contain {int(np.sum(~np.isfinite(x)))} NaN or inf sample(s)")
        if sr != self.sr:
            x = resample(x, sr, self.sr)
        az, el, conf, lev, post, ok = [], [], [], [], [], []
        for s in range(0, x.shape[0], 256):
            f = self.features(x[s : s + 256], allow_silent=allow_silent, index_offset=index_offset + s)
            with torch.no_grad():
                o_az, o_el = self.net(torch.from_numpy(f.gcc), torch.from_numpy(f.cues))
            p = torch.softmax(o_az, 1).numpy()
            a, c = decode_azimuth(p, self.net.cfg)
            e = decode_elevation(torch.softmax(o_el, 1).numpy(), self.net.cfg)
            d = np.ones(p.shape[0], bool) if f.defined is None else f.defined
            if not d.all():  # no cue was measured: the network's answer on zeros means nothing
                a, c, e = (np.where(d, v, np.nan) for v in (a, c, e))
                p = np.where(d[:, None], p, np.nan)
            post.append(p)
            az.append(a)
            conf.append(c)
            el.append(e)
            lev.append(f.level_db)
            ok.append(d)
        cat = np.concatenate
        out = {"azimuth_deg": cat(az), "elevation_deg": cat(el), "confidence": cat(conf),
               "level_db": cat(lev), "defined": cat(ok)}
        if posterior:
            out["posterior"] = cat(post)
        return out

    def locate(self, y, sr: int, *, head: str | None = None) -> doa.Estimate:
        """Direction of the sound in one binaural chunk ``y`` (2, n) at ``sr`` (any rate): the
        :class:`speakerloc.audio.doa.Estimate` of every localiser, full-circle (``front_only``
        False), with an elevation and a confidence (posterior mass within 10° of the azimuth).

        ``head`` (optional): the head the audio was recorded with; refused when it is not the model's.
        """
        self.check_compatible(head=head)
        y = self._prepare(y, sr)
        r = self.locate_batch(y[None])
        return doa.Estimate(azimuth_ego_deg=float(r["azimuth_deg"][0]), confidence=float(r["confidence"][0]),
                            elevation_deg=float(r["elevation_deg"][0]), front_only=False)

    def localise(self, y, sr: int, *, hop_s: float = 0.25, win_s: float = 0.5,
                 head: str | None = None) -> Track:
        """Estimates over time for a recording ``y`` (2, n) at ``sr``: one per ``win_s`` window
        every ``hop_s`` seconds (a recording shorter than one window gives one estimate).

        A window silent in one ear (a silent lead-in, a noiseless simulation) has no estimate:
        NaN there and ``Track.defined`` False; the other windows are estimated as usual.
        """
        self.check_compatible(head=head)
        _check_window(win_s, hop_s)
        y = self._prepare(y, sr)
        return self._localise_blocks([y], y.shape[1], hop_s=hop_s, win_s=win_s)

    def localise_file(self, path, *, hop_s: float = 0.25, win_s: float = 0.5, head: str | None = None,
                      progress=None) -> Track:
        """:meth:`localise` of an audio file read block by block: memory does not grow with the
        file's length (beyond the per-window results).

        ``progress``, optional: called as ``progress(samples_done, samples_total)`` at the model's rate.
        """
        self.check_compatible(head=head)
        _check_window(win_s, hop_s)
        info = audio_io.audio_info(path, channels=2)
        n = audio_io.resampled_length(info.frames, info.sr, self.sr)
        blocks = audio_io.iter_audio_blocks(info.path, sr=self.sr, block_s=5.0, info=info)
        return self._localise_blocks(blocks, n, hop_s=hop_s, win_s=win_s, progress=progress)

    def _localise_blocks(self, blocks, n: int, *, hop_s: float, win_s: float, progress=None) -> Track:
        """Windows over consecutive blocks (2, k) at the model's rate, ``n`` samples in all."""
        w = max(1, int(round(win_s * self.sr)))
        h = max(1, int(round(hop_s * self.sr)))
        if n <= w:
            starts = np.array([0])
            w = n
        else:
            starts = np.arange(0, n - w + 1, h)
        parts = []
        buf = np.zeros((2, 0))
        buf0 = 0  # sample index of buf[:, 0]
        k = 0  # next window
        batch = 64  # windows per batch: bounded memory for hour-long recordings
        for blk in blocks:
            buf = np.concatenate([buf, blk], axis=1)
            end = buf0 + buf.shape[1]
            while k < starts.size:
                j = k + int(np.searchsorted(starts[k : k + batch] + w, end, side="right"))
                if j == k:
                    break
                x = np.stack([buf[:, a - buf0 : a - buf0 + w] for a in starts[k:j]])
                parts.append(self.locate_batch(x, allow_silent=True, index_offset=k))
                k = j
            keep = int(starts[k]) if k < starts.size else end
            buf, buf0 = buf[:, keep - buf0 :], keep
            if progress is not None:
                progress(min(end, n), n)
        if k < starts.size:
            raise AudioInputError(f"the audio ended after {buf0 + buf.shape[1]} of {n} samples")
        r = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        return Track((starts + w / 2) / self.sr, r["azimuth_deg"], r["elevation_deg"], r["confidence"],
                     r["level_db"], r["defined"])

    def evaluate(self, dataset, *, use: str = "labels") -> dict:
        """Errors on a dataset (same rate and head as the model, else ModelMismatchError).

        Parameters
        ----------
        dataset : Dataset or path
        use : {"labels", "truth"}
            Compare with the dataset's labels or with its simulator truth.

        Returns
        -------
        dict
            ``n``, ``mae_deg`` (full-circle azimuth), ``mae_front_deg`` (both folded onto the front
            hemifield: ignores front/back confusions), ``median_deg``, ``front_back_share``,
            ``elevation_mae_deg``, ``within_5deg``.
        """
        if use not in ("labels", "truth"):
            raise InputError(f"use must be 'labels' or 'truth', got {use!r}")
        ds = dataset if isinstance(dataset, Dataset) else Dataset.open(dataset, "r")
        self.check_compatible(sr=ds.metadata.sr, head=ds.metadata.head, what=f"dataset {ds.path.name}")
        az_est, el_est, az_ref, el_ref = [], [], [], []
        for blk in ds.iter_batches(256):
            r = self.locate_batch(blk["x"])
            if use == "truth":
                ok = blk["truth"]["present"] & np.isfinite(blk["truth"]["azimuth_deg"])
                ref_az, ref_el = blk["truth"]["azimuth_deg"], blk["truth"]["elevation_deg"]
            else:
                ok = np.ones(blk["x"].shape[0], bool)
                ref_az, ref_el = blk["azimuth_deg"], blk["elevation_deg"]
            az_est.append(r["azimuth_deg"][ok])
            el_est.append(r["elevation_deg"][ok])
            az_ref.append(ref_az[ok])
            el_ref.append(ref_el[ok])
        return direction_errors(np.concatenate(az_est), np.concatenate(az_ref),
                                np.concatenate(el_est), np.concatenate(el_ref))


def _check_window(win_s, hop_s) -> None:
    if not (np.isfinite(win_s) and np.isfinite(hop_s) and win_s > 0 and hop_s > 0):
        raise InputError(f"win_s and hop_s must be > 0 s and finite, got {win_s}, {hop_s}")
    if win_s > MAX_WINDOW_S:
        raise InputError(f"window {win_s:g} s is longer than the {MAX_WINDOW_S:g} s allowed")


#: Longest analysis window (s) :meth:`DeepLocaliser.localise` takes (memory: 256 windows per batch).
MAX_WINDOW_S = 10.0


def direction_errors(az_est, az_ref, el_est=None, el_ref=None) -> dict:
    """Azimuth (and elevation) error summary of estimates against references, in degrees."""
    az_est, az_ref = np.asarray(az_est, float), np.asarray(az_ref, float)
    if az_est.size == 0:
        raise InputError("no samples to evaluate")
    err = np.abs(wrap_deg(az_est - az_ref))
    front = np.abs(mirror_to_front(az_est) - mirror_to_front(az_ref))
    out = {"n": int(err.size), "mae_deg": float(err.mean()), "median_deg": float(np.median(err)),
           "mae_front_deg": float(front.mean()), "within_5deg": float(np.mean(err <= 5.0)),
           "front_back_share": float(np.mean((err > 30.0) & (front <= 15.0)))}
    if el_est is not None and el_ref is not None:
        e = np.abs(np.asarray(el_est, float) - np.asarray(el_ref, float))
        e = e[np.isfinite(e)]
        out["elevation_mae_deg"] = float(e.mean()) if e.size else None
    return out


# --------------------------------------------------------------------------------- doa registry
class ModelMethod(doa.Localiser):
    """A trained model behind the classic-method interface of :mod:`speakerloc.audio.doa`.

    Built by ``doa.make_localiser("model:PATH", head_model=..., sr=...)`` (registered when
    :mod:`speakerloc.localiser` is imported). ``head_model`` is not used for the estimate (the
    network learnt its own head); when it is a measured head from another set than the model's
    training head, a warning says so (the evaluation then measures generalisation to a new head).

    The estimate is full-circle (``front_only=False``); ``spectrum`` is the azimuth posterior
    folded onto the front hemifield on ``doa.SPECTRUM_GRID_DEG``.
    """

    name = "model"
    front_only = False
    min_duration_s = 0.02

    def __init__(self, path, *, head_model=None, sr=None, **options):
        if options:
            raise InputError(f"model:{path} takes no options, got {sorted(options)}")
        self.model = DeepLocaliser.load(path)
        super().__init__(head_model=head_model, sr=self.model.sr if sr is None else sr)
        self.name = f"model:{path}"
        src = getattr(self.head_model, "source", "")
        if src and src != self.model.head:
            warnings.warn(
                f"model {Path(path).name} was trained on head {self.model.head!r} but is evaluated "
                f"with {src!r}: the scores measure generalisation to another head", SpeakerlocWarning, stacklevel=3,
            )
        self._grid = doa.SPECTRUM_GRID_DEG

    def _locate(self, y, sr, pan_deg):
        if sr != self.model.sr:
            y = resample(y, sr, self.model.sr)
        r = self.model.locate_batch(y[None], posterior=True)
        post = r["posterior"][0]
        grid = self.model.net.cfg.azimuth_grid
        front = _fold_front(post, grid, self._grid)
        return doa.Estimate(
            azimuth_ego_deg=float(r["azimuth_deg"][0]), confidence=float(r["confidence"][0]),
            elevation_deg=float(r["elevation_deg"][0]), pan_deg=pan_deg, front_only=False,
            spectrum=front / max(float(front.max()), 1e-12),
        )


def _fold_front(post: np.ndarray, grid: np.ndarray, front_grid: np.ndarray) -> np.ndarray:
    """Posterior over the circle summed with its front/back mirror, sampled on ``front_grid``."""
    folded = mirror_to_front(grid)
    out = np.zeros(front_grid.size)
    idx = np.clip(np.searchsorted(front_grid, folded), 0, front_grid.size - 1)
    np.add.at(out, idx, post)
    return out
