"""Evaluation: baselines on the same episodes, ground-truth metrics, the shipped policy, the CLI,
and a proof that the policy path never reads the simulator's ground truth."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from speakerloc.cli import main
from speakerloc.errors import InputError
from speakerloc.rl.baselines import NOTHING, RandomController, ScriptedController
from speakerloc.rl.env import EnvConfig, SpeakerEnv
from speakerloc.rl.errormodel import load_default
from speakerloc.rl.evaluate import evaluate, merge, run_episode
from speakerloc.rl.fast import FastWorld
from speakerloc.rl.full import FullWorld
from speakerloc.rl.policy import PolicyController, default_model_dir
from speakerloc.rl.scenario import EpisodeSpec, PersonSpec
from speakerloc.robot.base import ProtocolOnly
from speakerloc.robot.sim import SimRobot


@pytest.fixture(scope="module")
def fast_results():
    pc = PolicyController()
    ctl = {"policy": pc, "scripted": ScriptedController(), "random": RandomController(0)}
    return evaluate(ctl, episodes=30, seed=500, fidelity="fast", env_config=pc.env_config, keep_records=True)


def test_scripted_and_policy_beat_random_in_the_fast_world(fast_results):
    r = fast_results
    rnd = r["random"]["median_time_to_fixation_s"]
    for name in ("scripted", "policy"):
        assert r[name]["success_rate"] >= r["random"]["success_rate"] + 0.2, (name, r)
        ttf = r[name]["median_time_to_fixation_s"]
        assert ttf is not None and ttf < 3.0 and (rnd is None or ttf < rnd - 2.0), (name, r)
    for v in r.values():
        assert v["episodes"] == 30
        assert set(v) >= {"success_rate", "median_time_to_fixation_s", "frac_time_speaker_in_view",
                          "median_refixation_s", "episodes"}


def test_merge_of_shards_equals_one_run(fast_results):
    recs = fast_results["scripted"]["records"]
    a = {"scripted": {"records": recs[:12], "fidelity": "fast"}}
    b = {"scripted": {"records": recs[12:], "fidelity": "fast"}}
    m = merge([a, b])["scripted"]
    for k in ("success_rate", "median_time_to_fixation_s", "frac_time_speaker_in_view", "median_refixation_s"):
        assert m[k] == fast_results["scripted"][k]
    with pytest.raises(InputError, match="appear twice"):
        merge([a, a])


def _spec(pan0: float) -> EpisodeSpec:
    people = (PersonSpec(30.0, 0.0, 1.5, "turns", True), PersonSpec(-30.0, 0.0, 1.5, "turns", True))
    return EpisodeSpec(seed=11, duration_s=8.0, people=people, turns=((0, 0.3, 4.0), (1, 4.4, 8.0)), pan0_deg=pan0)


def test_metrics_from_the_truth():
    env = SpeakerEnv(FastWorld(load_default(EnvConfig().sync)), scenario="eval")

    class Hold:
        name = "hold"

        def reset(self):
            pass

        def act(self, obs, percept):
            return NOTHING

    # looking at talker 0 from the start: fixation right at the onset, no re-fixation of talker 1
    rec = _run_spec(env, Hold(), _spec(30.0))
    assert rec["success"] and rec["time_to_fixation_s"] <= 0.21
    assert rec["refixation_s"] == [math.inf]
    # looking away (pan -45°: talker 0 at ego 75°, out of view): never fixates
    rec = _run_spec(env, Hold(), _spec(-45.0))
    assert not rec["success"] and math.isinf(rec["time_to_fixation_s"])
    assert rec["in_view_steps"] < rec["speaking_steps"]


def _run_spec(env, ctl, spec):
    return run_episode(env, ctl, 0, spec=spec)


def test_policy_never_reads_the_ground_truth(monkeypatch):
    def forbidden(*a, **k):
        raise AssertionError("the policy path read the simulator's ground truth")

    monkeypatch.setattr(SimRobot, "ground_truth", property(forbidden))
    monkeypatch.setattr(SimRobot, "truth", forbidden)

    def factory(scene, spec, renderer):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return ProtocolOnly(SimRobot(scene, head=renderer, pan_deg=spec.pan0_deg))

    pc = PolicyController()
    env = SpeakerEnv(FullWorld(config=pc.env_config, robot_factory=factory), config=pc.env_config)
    spec = EpisodeSpec(seed=4, duration_s=3.0, people=_spec(0.0).people, turns=((0, 0.3, 3.0),), pan0_deg=-20.0)
    for ctl in (pc, ScriptedController()):
        obs, _ = env.reset(options={"spec": spec})
        ctl.reset()
        done, n = False, 0
        while not done:
            obs, r, term, trunc, info = env.step(ctl.act(obs, env.percept))
            done = term or trunc
            n += 1
        assert n == 14 and np.isfinite(r)
    env.close()


def test_shipped_policy_files():
    d = default_model_dir()
    for name in ("model.pt", "config.json", "errormodel.json", "learning_curve.png", "train.json"):
        assert (d / name).exists(), name
    size = sum(p.stat().st_size for p in d.iterdir())
    assert size < 5e6
    em = json.loads((d / "errormodel.json").read_text())
    assert em["meta"]["measured"] and em["meta"]["steps"] > 500


def test_cli_evaluate_fast_json(capsys):
    code = main(["evaluate-policy", "--episodes", "3", "--seed", "7", "--fidelity", "fast", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"policy", "scripted", "random"}
    for v in out.values():
        assert v["episodes"] == 3
        assert 0.0 <= v["success_rate"] <= 1.0 and 0.0 <= v["frac_time_speaker_in_view"] <= 1.0


def test_cli_bad_inputs(capsys, tmp_path):
    assert main(["evaluate-policy", "--episodes", "0"]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err
    assert main(["evaluate-policy", "--fidelity", "medium"]) == 2
    assert "'medium' is not one of 'full', 'fast'" in capsys.readouterr().err  # an Enum: click's usage error
    assert main(["evaluate-policy", str(tmp_path / "none"), "--fidelity", "fast", "--episodes", "1"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["train-policy", "--steps", "0"]) == 2
    assert "--steps must be >= 1" in capsys.readouterr().err
    assert main(["evaluate-policy", "--controllers", "bypass", "--fidelity", "fast"]) == 2
    assert "expected a comma list" in capsys.readouterr().err
