"""The deep localiser: binaural features, a compact torch network, training and inference.

Trained on a :class:`speakerloc.dataset.Dataset` (self-supervised or ground-truth labels),
it bypasses the RL policy: audio alone → azimuth over the full circle and elevation.

Importing this package imports torch and registers the ``"model:PATH"`` method family in :mod:`speakerloc.audio.doa`, so a trained model
can be compared with the classic baselines (``speakerloc evaluate --methods model:runs/x.pt``).

Public API::

    from speakerloc.localiser import LocaliserTrainConfig, train, DeepLocaliser
    result = train(LocaliserTrainConfig(dataset="runs/d", out="runs/m.pt", epochs=30))
    loc = DeepLocaliser.load("runs/m.pt")
    est = loc.locate(y, sr)             # doa.Estimate(azimuth_ego_deg, confidence, elevation_deg, ...)
    track = loc.localise(y, sr, hop_s=0.25, win_s=0.5)

Renamed (the old names still import, with a :class:`DeprecationWarning`): ``Localiser`` is
:class:`DeepLocaliser` (:class:`speakerloc.audio.doa.Localiser` is the classic methods' base
class), ``TrainConfig`` is :class:`LocaliserTrainConfig` (:class:`speakerloc.rl.config.TrainConfig`
trains the policy), and ``Estimate`` is :class:`speakerloc.audio.doa.Estimate`, the one estimate
type of every localiser (``azimuth_deg`` became ``azimuth_ego_deg``).
"""

from __future__ import annotations

import warnings

from ..audio import doa
from .features import FeatureConfig, FeatureExtractor, Features
from .infer import DeepLocaliser, ModelMethod, Track, direction_errors
from .model import LocaliserNet, NetConfig
from .train import LocaliserTrainConfig, TrainResult, augment, train

__all__ = [
    "FeatureConfig", "FeatureExtractor", "Features", "LocaliserNet", "NetConfig", "LocaliserTrainConfig",
    "TrainResult", "train", "augment", "DeepLocaliser", "Track", "ModelMethod", "direction_errors",
]

#: Old names of this package: (new object, the name to use now).
_RENAMED = {
    "Localiser": (DeepLocaliser, "speakerloc.localiser.DeepLocaliser"),
    "TrainConfig": (LocaliserTrainConfig, "speakerloc.localiser.LocaliserTrainConfig"),
    "Estimate": (doa.Estimate, "speakerloc.audio.doa.Estimate"),
}


def __getattr__(name: str):
    if name in _RENAMED:
        obj, new = _RENAMED[name]
        warnings.warn(f"speakerloc.localiser.{name} is deprecated: use {new}", DeprecationWarning, stacklevel=2)
        return obj
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _register_doa() -> None:
    """Register ``model:PATH`` in the classic-method registry."""

    def factory(path: str, *, head_model=None, sr=None, **options):
        return ModelMethod(path, head_model=head_model, sr=sr, **options)

    doa.register_method("model:", factory)


_register_doa()
