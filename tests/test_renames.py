"""One concept, one name (issue 15): the renamed public names still import, with a DeprecationWarning."""

import pytest


@pytest.mark.parametrize(("old", "new"), [
    ("Localiser", "speakerloc.localiser:DeepLocaliser"),
    ("TrainConfig", "speakerloc.localiser:LocaliserTrainConfig"),
    ("Estimate", "speakerloc.audio.doa:Estimate"),
])
def test_old_localiser_names_are_deprecated_aliases(old, new):
    import importlib

    import speakerloc.localiser as L

    mod, _, name = new.partition(":")
    with pytest.warns(DeprecationWarning, match=f"speakerloc.localiser.{old} is deprecated"):
        obj = getattr(L, old)
    assert obj is getattr(importlib.import_module(mod), name)


def test_one_estimate_type_and_one_name_each():
    import speakerloc.live as live
    import speakerloc.localiser.infer as infer
    import speakerloc.selfsup.controllers as controllers

    assert not hasattr(infer, "Estimate") and not hasattr(infer, "Localiser")
    assert not hasattr(controllers, "make_controller") and hasattr(live, "make_controller")
