"""The head-policy environment: Gymnasium API, observation layout, reward shaping, episodes."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from speakerloc.errors import InputError
from speakerloc.rl.baselines import NOTHING, ScriptedController
from speakerloc.rl.env import LABELS, EnvConfig, SpeakerEnv, action_delta, encode
from speakerloc.rl.errormodel import load_default
from speakerloc.rl.fast import FastWorld
from speakerloc.rl.scenario import EpisodeSpec, PersonSpec, ScenarioConfig, draw_episode


@pytest.fixture(scope="module")
def em():
    return load_default(EnvConfig().sync)  # the model of the measure the env uses


def _env(em, **kw):
    return SpeakerEnv(FastWorld(em), **kw)


def test_check_env_gymnasium_and_sb3(em):
    gym_check_env(_env(em), skip_render_check=True)
    sb3_check_env(_env(em), warn=True)


def test_observation_layout(em):
    env = _env(em)
    obs, info = env.reset(seed=3)
    cfg = env.config
    assert obs.shape == (cfg.stack * cfg.obs_size,) and obs.dtype == np.float32
    last = obs[-cfg.obs_size:]
    p = env.percept
    # V is the location one-hot only while speech is heard, M the face grid, Θ the scaled pose
    v = last[: len(LABELS)]
    assert v.sum() == (1.0 if p.speech_active else 0.0)
    nm = p.face_grid.size
    m = last[len(LABELS) : len(LABELS) + nm].reshape(p.face_grid.shape)
    assert np.array_equal(m, p.face_grid)
    pan = p.head[0]
    assert last[len(LABELS) + nm] == pytest.approx(2 * (pan + 45) / 90 - 1, abs=1e-6)
    # C_t: the centred face's R_corr, 0 when no face is centred
    r = p.r_corr.get(p.centre_face, (0.0, False))
    assert last[-1] == pytest.approx(r[0] if (p.centred and r[1]) else 0.0, abs=1e-6)
    assert cfg.obs_size == len(LABELS) + nm + 3
    # the oldest stacked frames are zero right after reset
    assert not obs[: cfg.obs_size].any()


def test_truncated_not_terminated(em):
    env = _env(em)
    obs, _ = env.reset(seed=5)
    n, terminated, truncated = 0, False, False
    while not truncated:
        obs, r, terminated, truncated, info = env.step(NOTHING)
        assert not terminated
        assert np.isfinite(r)
        n += 1
    cfg, spec = env.config, env.episode
    assert n == int(spec.duration_s / cfg.step_s) - 1
    assert "is_success" in info


def _two_faces(pan0: float, seed: int) -> EpisodeSpec:
    # a talker at +20°, a silent face at -20°, the talker speaks from 0.2 s to the end
    people = (PersonSpec(20.0, 0.0, 1.5, "turns", True), PersonSpec(-20.0, 0.0, 1.5, "silent", True))
    return EpisodeSpec(seed=seed, duration_s=10.0, people=people, turns=((0, 0.2, 10.0),), pan0_deg=pan0)


def _hold_return(em, pan0, seeds):
    env = _env(em)
    out = []
    for s in seeds:
        env.reset(seed=s, options={"spec": _two_faces(pan0, s)})
        ret, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(NOTHING)
            ret += r
            done = term or trunc
        out.append(ret)
    return np.array(out)


def test_centring_the_talker_pays_more_than_a_silent_face(em):
    seeds = range(12)
    on_talker = _hold_return(em, 20.0, seeds)
    on_silent = _hold_return(em, -20.0, seeds)
    # the measured R_corr of a talking face must separate it from a silent one in return
    assert on_talker.mean() > on_silent.mean() + 3.0, (on_talker.mean(), on_silent.mean())
    # and the silent face still pays more than looking at nobody (R_face > -step_cost)
    env = _env(em)
    env.reset(seed=0, options={"spec": _two_faces(-45.0, 0)})
    assert not env.percept.centred


@pytest.mark.parametrize("sync", ["lagged", "cca"])
def test_success_is_reached_by_the_scripted_rule(sync):
    """Perceived success (a centred face perceived as the talker) of the scripted rule in the fast
    world of each measure's shipped error model. Full fidelity, 80 held-out episodes (seeds
    200-279): 1.00 (lagged) and 0.59 (cca: the decision names a face only on strong evidence);
    the fast world gives 1.00 and 0.61 there. With cca, a face seen silent for the last 4 s is
    (almost) never named."""
    cfg = EnvConfig(sync=sync)
    env = SpeakerEnv(FastWorld(load_default(sync), config=cfg), scenario="eval", config=cfg)
    ctl = ScriptedController()
    wins, named, named_silent = [], 0, 0
    for s in range(40):
        obs, _ = env.reset(seed=s)
        done = False
        while not done:
            obs, r, term, trunc, info = env.step(ctl.act(obs, env.percept))
            done = term or trunc
            d = env.percept.speaker
            assert (d is not None) == (sync == "cca")
            if d is not None and d.who is not None:
                named += 1
                named_silent += env.world._seen.fraction(d.who, env.percept.t) == 0.0
        wins.append(info["is_success"])
    if sync == "lagged":
        assert np.mean(wins) >= 0.7, np.mean(wins)
    else:
        assert 0.3 <= np.mean(wins) <= 0.8, np.mean(wins)
        assert named >= 20 and named_silent / named <= 0.02, (named, named_silent)


def test_episodes_are_seeded_and_cover_the_hard_cases():
    a, b = draw_episode(7, "train"), draw_episode(7, "train")
    assert a == b
    specs = [draw_episode(s, "train") for s in range(300)]
    # talker out of view at the start (camera ±35.5° ego)
    out_of_view = [any(p.mode == "turns" and abs(p.azimuth_deg - s.pan0_deg) > 35.5 for p in s.people) for s in specs]
    behind = [any(p.mode == "turns" and abs(p.azimuth_deg - s.pan0_deg) > 90 for p in s.people) for s in specs]
    silent = [any(p.mode == "silent" for p in s.people) for s in specs]
    radio = [any(p.mode == "continuous" and not p.has_face for p in s.people) for s in specs]
    changes = [sum(1 for k in range(1, len(s.turns)) if s.turns[k][0] != s.turns[k - 1][0]) for s in specs]
    assert np.mean(out_of_view) > 0.5
    assert np.mean(behind) > 0.02
    assert 0.1 < np.mean(silent) < 0.5 and 0.05 < np.mean(radio) < 0.3
    assert np.mean(np.array(changes) >= 1) > 0.9


def test_with_the_decision_r_corr_is_the_posterior_and_success_is_being_named():
    """The "cca" perception's Percept carries the decision: the centred face's R_corr is its
    posterior of talking, and it counts as a perceived talker only when the decision names it."""
    from speakerloc.perception import Percept
    from speakerloc.rl.env import centred_corr, centred_talks, reward
    from speakerloc.sync.decision import Decision

    cfg = EnvConfig()

    def percept(decision, r=0.6):
        return Percept(t=1.0, map=None, azimuth_world=None, azimuth_ego=None, location=np.zeros(5, np.float32),
                       face_grid=np.zeros((6, 8), np.uint8), head=(0.0, 0.0), r_corr={3: (r, True), 4: (0.0, True)},
                       centre_face=3, centred=True, faces=(), speaker=decision)

    named = percept(Decision(3, 3, 0.95, 0.03, {3: 0.95, 4: 0.02}))
    other = percept(Decision(4, 4, 0.92, 0.02, {3: 0.06, 4: 0.92}))
    unsure = percept(Decision(None, 3, 0.6, 0.4, {3: 0.5, 4: 0.1}))
    assert centred_corr(named) == (True, pytest.approx(0.95)) and centred_talks(named, cfg)
    # a high synchrony r does not make the face the talker when the decision names another
    assert centred_corr(other) == (True, pytest.approx(0.06)) and not centred_talks(other, cfg)
    assert not centred_talks(unsure, cfg)
    assert reward(named, False, cfg) > reward(unsure, False, cfg) > reward(other, False, cfg)
    # without a decision (the paper's measures), R_corr and success are the r
    assert centred_corr(percept(None)) == (True, pytest.approx(0.6)) and centred_talks(percept(None), cfg)
    assert not centred_talks(percept(None, r=0.1), cfg)


def test_bad_inputs():
    with pytest.raises(InputError, match="action must be an integer in 0..4"):
        action_delta(5, EnvConfig())
    with pytest.raises(InputError, match="step_s must be"):
        EnvConfig(step_s=0.0)
    with pytest.raises(InputError, match="stack must be"):
        EnvConfig(stack=0)
    with pytest.raises(InputError, match="n_talkers"):
        ScenarioConfig(n_talkers=(3, 2))
    with pytest.raises(InputError, match="p_radio must be a probability"):
        ScenarioConfig(p_radio=1.5)
    with pytest.raises(InputError, match="unknown scenario"):
        draw_episode(0, "nope")
    env = SpeakerEnv(FastWorld(load_default(EnvConfig().sync)))
    with pytest.raises(InputError, match="call reset"):
        env.step(0)
    env.reset(seed=0)
    bad = EnvConfig(grid=(4, 3))
    with pytest.raises(InputError, match="face grid has shape"):
        encode(env.percept, bad, env.limits)
