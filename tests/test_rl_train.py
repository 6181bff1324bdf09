"""Training: tiny PPO/DQN runs in the fast world, checkpoints, resuming, the error model file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from speakerloc.errors import DataNotFoundError, InputError, ModelMismatchError
from speakerloc.rl.env import EnvConfig
from speakerloc.rl.errormodel import ErrorModel, load_default
from speakerloc.rl.policy import PolicyController
from speakerloc.rl.train import TrainConfig, learning_curve, make_fast_env, train

TINY = dict(n_envs=2, n_steps=64, batch_size=64, n_epochs=1, net_arch=(32, 32), checkpoint_every=512, bc_steps=0)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("policy_run")
    info = train(out, TrainConfig(total_steps=1024, **TINY))
    return out, info


def test_tiny_training_writes_a_complete_run(tiny_run):
    out, info = tiny_run
    assert info["steps"] >= 1024
    for name in ("model.pt", "config.json", "errormodel.json", "train.json"):
        assert (out / name).exists(), name
    assert not (out / "learning_curve.png").exists()  # learning draws no figures: the command does
    assert list((out / "checkpoints").glob("model_*_steps.pt"))
    cfg = json.loads((out / "config.json").read_text())["train"]
    assert TrainConfig.from_dict(cfg) == TrainConfig(total_steps=1024, **TINY)
    curve = learning_curve(out)
    assert curve["steps"].size >= 8 and np.all(np.diff(curve["steps"]) > 0)
    assert np.all(np.isfinite(curve["return"]))
    assert not list(out.rglob(".*.tmp"))


def test_resume_continues_from_the_checkpoint(tiny_run, tmp_path):
    out, _ = tiny_run
    import shutil

    run = tmp_path / "run"
    shutil.copytree(out, run)
    # the same settings but more steps is a different config: refused, so that a run folder
    # always holds one reproducible configuration
    with pytest.raises(ModelMismatchError, match="another configuration"):
        train(run, TrainConfig(total_steps=1536, **TINY))
    info = train(run, TrainConfig(total_steps=1024, **TINY))
    assert info["resumed_from"] >= 512 and info["steps"] >= 1024


def test_policy_controller_loads_and_acts(tiny_run):
    out, _ = tiny_run
    pc = PolicyController(out)
    env = make_fast_env(pc.train_config)
    obs, _ = env.reset(seed=1)
    acts = set()
    for _ in range(20):
        a = pc.act(obs, env.unwrapped.percept)
        assert 0 <= a < 5
        acts.add(a)
        obs, *_ = env.step(a)
    with pytest.raises(ModelMismatchError, match="was trained with"):
        PolicyController(out, env_config=EnvConfig(stack=2))
    with pytest.raises(DataNotFoundError, match="does not exist"):
        PolicyController(out / "nope")


def test_dqn_option_trains(tmp_path):
    info = train(tmp_path, TrainConfig(algo="dqn", total_steps=600, learning_starts=100, buffer_size=1000,
                                       **{k: v for k, v in TINY.items() if k != "n_epochs"}))
    assert info["steps"] >= 600 and (tmp_path / "model.pt").exists()
    assert 0 <= PolicyController(tmp_path).act(np.zeros(EnvConfig().stack * EnvConfig().obs_size, np.float32), None) < 5


def test_error_model_roundtrip_and_bad_files(tmp_path):
    em = load_default()
    p = em.save(tmp_path / "em.json")
    back = ErrorModel.load(p)
    assert np.array_equal(back.counts, em.counts)
    assert np.allclose(back.label_probs().sum(axis=-1), 1.0)
    rng = np.random.default_rng(0)
    # sampling follows the stored distribution: the talking class's R_corr median is the table's
    rs = [em.sample_corr(rng, 1.0) for _ in range(3000)]
    r_def = [r for r, d in rs if d]
    assert abs(np.median(r_def) - em.corr_quantiles[2, 25]) < 0.05
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ModelMismatchError, match="not valid JSON"):
        ErrorModel.load(tmp_path / "bad.json")
    (tmp_path / "old.json").write_text(json.dumps({"version": 0}))
    with pytest.raises(ModelMismatchError, match="version"):
        ErrorModel.load(tmp_path / "old.json")
    with pytest.raises(DataNotFoundError, match="does not exist"):
        ErrorModel.load(tmp_path / "missing.json")


def test_bad_train_config():
    with pytest.raises(InputError, match="algo must be"):
        TrainConfig(algo="a2c")
    with pytest.raises(InputError, match="total_steps must be a positive integer"):
        TrainConfig(total_steps=0)
    with pytest.raises(ModelMismatchError, match="unknown training options"):
        TrainConfig.from_dict({"bogus": 1})


def test_behaviour_cloning_warm_start_copies_the_scripted_rule(tmp_path):
    import torch

    from speakerloc.rl.baselines import ScriptedController
    from speakerloc.rl.train import behaviour_clone

    torch.set_num_threads(1)
    cfg = TrainConfig(**{**TINY, "total_steps": 128, "bc_steps": 3000, "bc_epochs": 15})
    from stable_baselines3 import PPO

    env = make_fast_env(cfg)
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [64, 64]}, seed=0, device="cpu")
    behaviour_clone(model, cfg, load_default(cfg.env.sync))
    # agreement with the rule on fresh episodes, against always answering the rule's commonest action
    ctl = ScriptedController()
    obs, _ = env.reset(seed=999)
    same, acts = 0, []
    for k in range(600):
        a = ctl.act(obs, env.unwrapped.percept)
        b, _ = model.predict(obs, deterministic=True)
        same += int(a == int(b))
        acts.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            obs, _ = env.reset(seed=1000 + k)
    base = np.max(np.bincount(acts)) / len(acts)
    assert same / len(acts) > base + 0.1, (same / len(acts), base)
