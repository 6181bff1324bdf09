"""The bypass controller: the head turns to the shipped deep localiser's estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from speakerloc.errors import InputError
from speakerloc.selfsup.defaults import MODEL_NAMES, default_model_dir, resolve_model


def test_shipped_model_icub_is_present():
    # a missing shipped model is a broken package, not a reason to skip
    p = default_model_dir() / "icub.pt"
    assert p.is_file(), f"the shipped model:icub is missing: {p}"


def test_shipped_models_resolve_and_are_small():
    for name in MODEL_NAMES:
        p = resolve_model(f"model:{name}")
        assert p.is_file() and p.stat().st_size < 5e6
        assert resolve_model(name) == p


def test_bypass_reaches_a_fixation():
    from speakerloc.rl.bypass import BypassController, evaluate_with_bypass

    ctl = BypassController("model:icub")
    res = evaluate_with_bypass(ctl, episodes=2, seed=0, keep_records=True)
    ttf = [r["time_to_fixation_s"] for r in res["bypass"]["records"]]
    assert any(math.isfinite(t) for t in ttf), ttf
    assert ctl.estimates, "the bypass never asked the localiser"


def test_bypass_needs_the_audio_and_valid_options():
    from speakerloc.rl.bypass import BypassController

    with pytest.raises(InputError, match="chunk_s"):
        BypassController("model:icub", chunk_s=0.0)
    ctl = BypassController("model:icub")

    class P:
        speech_onset = True
        head = (0.0, 0.0)

    with pytest.raises(InputError, match="observe"):
        ctl.act(np.zeros(3), P())


def test_unknown_model_names_are_refused():
    with pytest.raises(InputError, match="model:cortex"):
        resolve_model("model:nosuch")


def test_evaluate_policy_cli_gains_the_bypass(capsys):
    import json

    from speakerloc.cli import main

    rc = main(["evaluate-policy", "--episodes", "2", "--controllers", "policy", "--localiser", "model:icub",
               "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res) == {"policy", "bypass"}
    # same episodes for both; the bypass reaches a fixation on them
    assert res["bypass"]["episodes"] == res["policy"]["episodes"] == 2
    assert res["bypass"]["success_rate"] > 0
    assert main(["evaluate-policy", "--episodes", "1", "--fidelity", "fast", "--localiser", "model:icub"]) == 2
