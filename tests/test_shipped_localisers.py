"""The shipped deep localisers on real measured data they never saw.

``model:cortex`` was trained only on self-labelled evidence from the simulator (the Surrey Cortex
set plus image-source reflections, the GRID voices). Here it meets the real anechoic Surrey
responses and the shared speech recordings (other voices, other languages) in real diffuse noise,
on every measured direction of −90…90°: its error must be small in degrees and no worse than
GCC-PHAT given the measured head map (the best classic method on this set), on the same segments.
"""

from __future__ import annotations

import warnings

import pytest

from speakerloc.errors import SofaConventionWarning
from speakerloc.evaluation import evaluate_localisation
from speakerloc.localiser import DeepLocaliser
from speakerloc.selfsup import collect as C
from speakerloc.selfsup.defaults import default_model_dir


def test_shipped_model_cortex_is_present():
    # a missing shipped model is a broken package, not a reason to skip
    p = default_model_dir() / "cortex.pt"
    assert p.is_file(), f"the shipped model:cortex is missing: {p}"


@pytest.fixture(scope="module")
def surrey_scores(surrey48):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SofaConventionWarning)  # the Surrey sign correction is expected
        res = evaluate_localisation(sofa=surrey48, speech_files=C.test_speech_files(), snr_db=10.0,
                                    segment_s=0.5, methods=["model:cortex", "gcc-phat"],
                                    head_model="measured", max_segments_per_file=2, seed=1)
    return res.to_dict()["methods"]


def test_shipped_cortex_model_on_the_real_surrey_set(surrey_scores):
    net, gcc = surrey_scores["model:cortex"], surrey_scores["gcc-phat"]
    assert net["n"] == gcc["n"] >= 37 * 17
    assert net["mae_deg"] <= 3.0, net
    assert net["within_10"] >= 95.0, net
    # no worse than GCC-PHAT with the measured head map, on the very same segments (2 per
    # recording here, 6 in benchmarks/selfsup.py); a 0.15° allowance for this smaller sample
    assert net["mae_deg"] <= gcc["mae_deg"] + 0.15, (net["mae_deg"], gcc["mae_deg"])


def test_shipped_models_record_their_self_supervised_training():
    for name in ("cortex", "icub"):
        info = DeepLocaliser.load(f"model:{name}").info
        assert info["dataset"]["label_source"] == "self-supervised", name
        assert info["net"]["members"] >= 1
        assert info["sr"] == 16_000
        # the head the model was trained on is the one `check_compatible` enforces
        assert info["head"] == ("icub-free-field" if name == "icub" else "UniS_Anechoic_BRIR_48k.sofa")
