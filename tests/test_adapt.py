"""Domain adaptation: a saved PPO policy continued on a body (``train-policy --adapt PATH --robot``).

The plain suite runs the code path of ``--robot yarp`` on the simulator (``--robot sim``: the
same RobotWorld, SpeakerEnv, PPO.load and checkpointing): the loaded weights are continued, not
re-initialised, the run folder is a policy folder, and an interrupted run resumes from its
checkpoint. tests/yarp/test_live_yarp.py runs it against a real YARP peer.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from typer.testing import CliRunner

from speakerloc.cli import app
from speakerloc.errors import InputError, ModelMismatchError
from speakerloc.live import RobotWorld, make_robot
from speakerloc.rl.env import EnvConfig, SpeakerEnv
from speakerloc.rl.policy import PolicyController, default_model_dir, load_config
from speakerloc.rl.policyfile import load_algo
from speakerloc.rl.train import adapt

SRC = default_model_dir()


def _probs(policy, obs) -> np.ndarray:
    with torch.no_grad():
        d = policy.get_distribution(torch.as_tensor(np.asarray(obs, dtype=np.float32)))
    return d.distribution.probs.numpy()


class Record(BaseCallback):
    """The policy's action distribution on the first observation it acts on; stop after k rollouts."""

    def __init__(self, stop_after: int | None = None):
        super().__init__()
        self.stop_after, self.rollouts = stop_after, 0
        self.first_obs = self.first_probs = None

    def _on_training_start(self):
        self.first_obs = np.array(self.model._last_obs, copy=True)
        self.first_probs = _probs(self.model.policy, self.first_obs)

    def _on_rollout_end(self):
        self.rollouts += 1

    def _on_step(self):
        return self.stop_after is None or self.rollouts < self.stop_after


def sim_env(cfg: EnvConfig, *, seed=0, duration_s=80.0):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        body = make_robot("sim", seed=seed, duration_s=duration_s)
    return SpeakerEnv(RobotWorld(body, config=cfg), scenario=load_config(SRC).scenario, config=cfg)


def test_adapt_continues_the_loaded_weights_on_a_robot_world(tmp_path):
    cfg = load_config(SRC)
    src = load_algo(SRC / "model.pt")[0]
    rec = Record()
    info = adapt(tmp_path / "ad", SRC, sim_env(cfg.env), steps=200, n_steps=100, callback=rec)
    # the first decision is the saved policy's own, not a fresh network's
    np.testing.assert_allclose(rec.first_probs, _probs(src.policy, rec.first_obs), atol=1e-6)
    fresh = PPO("MlpPolicy", src.env or _dummy_env(cfg.env), policy_kwargs={"net_arch": list(cfg.net_arch)},
                seed=1, device="cpu")
    assert np.max(np.abs(_probs(fresh.policy, rec.first_obs) - rec.first_probs)) > 0.05
    # and it kept learning from there: step count continued, weights moved by the updates
    assert info["steps"] == int(src.num_timesteps) + 200 and info["adapted_steps"] == 200
    out = load_algo(tmp_path / "ad" / "model.pt")[0]
    assert out.num_timesteps == src.num_timesteps + 200 and out.n_steps == 100
    moved = max(float(torch.max(torch.abs(a.detach() - b.detach())))
                for a, b in zip(out.policy.parameters(), src.policy.parameters(), strict=True))
    assert moved > 1e-5
    # a policy folder like train()'s
    for f in ("model.pt", "config.json", "train.json", "errormodel.json"):
        assert (tmp_path / "ad" / f).exists(), f
    assert not list((tmp_path / "ad").rglob(".*.tmp"))
    saved = json.loads((tmp_path / "ad" / "config.json").read_text())
    assert saved["adapt"]["source_steps"] == src.num_timesteps and saved["adapt"]["steps"] == 200
    pc = PolicyController(tmp_path / "ad")
    assert pc.env_config == cfg.env
    assert sorted(p.name for p in (tmp_path / "ad" / "checkpoints").glob("*.pt")) == [
        f"model_{src.num_timesteps + 100}_steps.pt", f"model_{src.num_timesteps + 200}_steps.pt"]


def _dummy_env(cfg):
    from speakerloc.rl.fast import FastWorld

    return SpeakerEnv(FastWorld(None, config=cfg), config=cfg)


def test_cli_resume_on_the_sim_body_is_resumable_after_an_interruption(tmp_path, monkeypatch):
    """An interrupted adaptation (here: stopped after its first rollout) continues from the
    checkpoint when the same command is run again."""
    import speakerloc.rl.train as T

    src_steps = int(load_algo(SRC / "model.pt")[0].num_timesteps)
    real = T.adapt
    first = {}

    def stop_early(*a, **kw):
        if not first:
            first["cb"] = kw["callback"] = Record(stop_after=1)
        return real(*a, **kw)

    monkeypatch.setattr(T, "adapt", stop_early)
    args = ["train-policy", "--adapt", "default", "--robot", "sim", "--steps", "160", "--n-steps", "80",
            "--out", str(tmp_path / "ad"), "--json"]
    r1 = CliRunner().invoke(app, args)
    assert r1.exit_code == 0, r1.output
    info1 = json.loads(r1.stdout)
    assert info1["adapted_steps"] == 80
    r2 = CliRunner().invoke(app, args)
    assert r2.exit_code == 0, r2.output
    info2 = json.loads(r2.stdout)
    assert info2["resumed_from"] == src_steps + 80 and info2["adapted_steps"] == 160
    assert len(list((tmp_path / "ad" / "monitor").glob("*.monitor.csv"))) == 2
    # the same folder with other settings is refused, not silently mixed
    r3 = CliRunner().invoke(app, args[:-3] + ["--out", str(tmp_path / "ad"), "--n-steps", "40"])
    assert isinstance(r3.exception, ModelMismatchError) and "other settings" in str(r3.exception)


def test_adapt_rejects_a_mismatched_environment_and_bad_steps(tmp_path):
    cfg = load_config(SRC)
    other = EnvConfig.from_dict({**cfg.env.to_dict(), "stack": cfg.env.stack + 1})
    env = sim_env(other, duration_s=10.0)
    with pytest.raises(ModelMismatchError, match="trained with"):
        adapt(tmp_path / "x", SRC, env, steps=10)
    env.close()
    env = sim_env(cfg.env, duration_s=10.0)
    with pytest.raises(InputError, match="steps must be an integer >= 1"):
        adapt(tmp_path / "x", SRC, env, steps=0)
    with pytest.raises(InputError, match="n_steps must be an integer >= 2"):
        adapt(tmp_path / "x", SRC, env, steps=10, n_steps=1)
    env.close()


@pytest.mark.parametrize("argv, msg", [
    (["--robot", "sim"], "go with --adapt"),
    (["--adapt", "default", "--robot", "nao"], "'nao' is not one of"),
    (["--adapt", "default", "--robot", "yarp", "--server", "nohost"], "--server must be host:port"),
])
def test_cli_resume_rejects_bad_options(tmp_path, argv, msg):
    r = CliRunner().invoke(app, ["train-policy", "--steps", "10", "--out", str(tmp_path / "o"), *argv])
    if isinstance(r.exception, InputError):
        assert msg in str(r.exception), r.output
    else:  # a choice outside the Enum is click's usage error
        assert r.exit_code == 2 and msg in r.output, r.output


def test_cli_resume_refuses_to_overwrite_its_source(tmp_path):
    r = CliRunner().invoke(app, ["train-policy", "--adapt", str(SRC), "--out", str(SRC), "--steps", "10"])
    assert isinstance(r.exception, InputError) and "is the --adapt folder" in str(r.exception)
