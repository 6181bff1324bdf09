"""One AttentionConfig for the loop: validated, carried by EnvConfig into saved policies, and the map it builds."""

import numpy as np
import pytest

from speakerloc.audio.attention import BayesianAzimuthMap
from speakerloc.config import ATTENTION, AttentionConfig
from speakerloc.errors import InputError
from speakerloc.perception import Perception
from speakerloc.rl.config import TrainConfig
from speakerloc.rl.env import EnvConfig


def test_rates_follow_the_input():
    assert ATTENTION.rate_for(48_000) == 16_000
    assert ATTENTION.rate_for(44_100) == 22_050
    assert ATTENTION.rate_for(16_000) == 16_000
    assert AttentionConfig(sr=24_000).rate_for(48_000) == 24_000
    with pytest.raises(InputError, match="at least 16000 Hz"):
        ATTENTION.rate_for(8_000)


@pytest.mark.parametrize("kw, match", [
    ({"n_bands": 0}, "n_bands"), ({"n_bands": 1000}, "n_bands"), ({"n_bands": 3.0}, "n_bands"),
    ({"sr": True}, "sr"), ({"fmax_hz": 9000.0}, "sr/2"), ({"fmin_hz": float("nan")}, "fmin_hz"),
    ({"frame_ms": 2.0}, "frame_ms"), ({"window_frames": 0}, "window_frames"), ({"head_model": "ears"}, "head_model"),
])
def test_bad_settings_are_named(kw, match):
    with pytest.raises(InputError, match=match):
        AttentionConfig(**kw)


def test_round_trip_and_unknown_keys():
    cfg = AttentionConfig(n_bands=64, sr=24_000)
    assert AttentionConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(InputError, match="unknown key"):
        AttentionConfig.from_dict({"bands": 64})


def test_env_config_carries_it_into_saved_training_configs():
    env = EnvConfig(attention=AttentionConfig(n_bands=16))
    d = TrainConfig(env=env).to_dict()
    assert d["env"]["attention"]["n_bands"] == 16
    assert TrainConfig.from_dict(d).env.attention == AttentionConfig(n_bands=16)
    old = {k: v for k, v in EnvConfig().to_dict().items() if k != "attention"}
    assert EnvConfig.from_dict(old).attention == ATTENTION  # policies saved before it was recorded


def test_perception_builds_its_map_from_it():
    cfg = AttentionConfig(n_bands=20, window_frames=5, frame_ms=60.0)
    perc = Perception.for_body(48_000, env_config=EnvConfig(attention=cfg))
    m = perc._attention.map
    assert perc.attention is cfg and perc._attention.attention_sr == 16_000 and m.sr == 16_000
    assert m.filterbank.n_bands == 20 and m.window_frames == 5
    assert abs(m.frame_ms - 60.0) < 5.0
    ref = BayesianAzimuthMap.from_config(cfg)
    assert np.allclose(ref.filterbank.centre_hz, m.filterbank.centre_hz)
