"""The deep localiser: binaural features, a compact torch network, training and inference.

Trained on a :class:`speakerloc.dataset.Dataset` (self-supervised or ground-truth labels),
it bypasses the RL policy: audio alone → azimuth over the full circle and elevation.

Importing this package imports torch and registers the ``"model:PATH"`` method family in :mod:`speakerloc.audio.doa`, so a trained model
can be compared with the classic baselines (``speakerloc evaluate --methods model:runs/x.pt``).

Public API::

    from speakerloc.localiser import TrainConfig, train, Localiser
    result = train(TrainConfig(dataset="runs/d", out="runs/m.pt", epochs=30))
    loc = Localiser.load("runs/m.pt")
    est = loc.locate(y, sr)             # Estimate(azimuth_deg, elevation_deg, confidence)
    track = loc.localise(y, sr, hop_s=0.25, win_s=0.5)
"""

from __future__ import annotations

from ..audio import doa
from .features import FeatureConfig, FeatureExtractor, Features
from .infer import Estimate, Localiser, ModelMethod, Track, direction_errors
from .model import LocaliserNet, NetConfig
from .train import TrainConfig, TrainResult, augment, train

__all__ = [
    "FeatureConfig", "FeatureExtractor", "Features", "LocaliserNet", "NetConfig", "TrainConfig",
    "TrainResult", "train", "augment", "Localiser", "Estimate", "Track", "ModelMethod",
    "direction_errors",
]


def _register_doa() -> None:
    """Register ``model:PATH`` in the classic-method registry."""

    def factory(path: str, *, head_model=None, sr=None, **options):
        return ModelMethod(path, head_model=head_model, sr=sr, **options)

    doa.register_method("model:", factory)


_register_doa()
