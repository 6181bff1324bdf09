"""The fast world's error model per who-is-talking measure (issue 12: the policy's R_corr is the
decision's): which model a sync loads, how a face's value persists, and the seen-talking key."""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.errors import SpeakerlocWarning
from speakerloc.rl.env import EnvConfig
from speakerloc.rl.errormodel import N_QUANTILES, SeenTalk, load_default, step_persistence
from speakerloc.rl.fast import FastWorld


def test_each_measure_loads_its_own_shipped_model_and_a_mismatch_warns():
    lagged, cca = load_default("lagged"), load_default("cca")
    assert lagged.sync == "lagged" and cca.sync == "cca"
    assert cca.meta["corr_kind"] == "posterior" and cca.meta["corr_key"] == "seen"
    # the decision's posterior of a face seen talking is above a face seen silent (measured
    # medians 0.06 silent, 0.18 talking); a silent face is about never named (p >= 0.9)
    q = np.asarray(cca.corr_quantiles)
    assert q[2, N_QUANTILES // 2] > q[0, N_QUANTILES // 2] + 0.05, q[:, N_QUANTILES // 2]
    assert np.mean(q[0] >= cca.meta["confidence"]) < 0.03
    assert FastWorld(config=EnvConfig(sync="cca")).error_model.sync == "cca"
    with pytest.warns(SpeakerlocWarning, match="measured with sync='lagged'"):
        FastWorld(lagged, config=EnvConfig(sync="cca"))
    # no model is shipped for the paper's R_corr: the fallback to 'lagged' says so once
    with pytest.warns(SpeakerlocWarning) as record:
        FastWorld(config=EnvConfig(sync="paper"))
    said = [str(w.message) for w in record if issubclass(w.category, SpeakerlocWarning)]
    assert len(said) == 1 and "no error model measured with sync='paper'" in said[0], said


def test_step_persistence_recovers_a_lasting_share_and_an_ar1_remainder():
    """Trails drawn with a known face share (0.3) and AR(1) remainder (0.8) give them back."""
    rng = np.random.default_rng(0)
    qs = np.linspace(0, 1, N_QUANTILES)
    from scipy.special import ndtri

    quant = np.tile(ndtri(np.clip(qs, 1e-4, 1 - 1e-4)), (3, 1))  # values are normal scores
    share, rho = 0.3, 0.8
    trails = {}
    for f in range(300):
        face, e = rng.standard_normal(), rng.standard_normal()
        rows = []
        for k in range(40):
            e = rho * e + np.sqrt(1 - rho**2) * rng.standard_normal()
            rows.append((k, 2, float(np.sqrt(share) * face + np.sqrt(1 - share) * e)))
        trails[(f, 0)] = rows
    got_rho, got_share = step_persistence(trails, quant)
    assert got_share == pytest.approx(share, abs=0.06), got_share
    assert got_rho == pytest.approx(rho, abs=0.06), got_rho
    assert step_persistence({(0, 0): [(0, 2, 0.1)]}, quant) == (None, None)


def test_seen_talk_counts_only_time_in_view_while_talking():
    st = SeenTalk({0: [(1.0, 3.0)], 1: []}, [False, False], window_s=4.0, step_s=0.2)
    t = 0.0
    for _ in range(20):  # 0.2 .. 4.0 s; face 0 in view only from 2.0 s on
        t = round(t + 0.2, 10)
        st.update(t, [0, 1] if t > 2.0 + 1e-9 else [1])
    # face 0 talked 1..3 s but was seen only in the steps ending 2.2..3.0 s: 1.0 s of 4 s
    assert st.fraction(0, t) == pytest.approx(1.0 / 4.0)
    assert st.fraction(1, t) == 0.0
    for _ in range(25):  # 5 s later nothing seen talking is left in the window
        t = round(t + 0.2, 10)
        st.update(t, [0])
    assert st.fraction(0, t) == 0.0


def test_train_policy_refuses_sync_with_adapt(tmp_path, capsys):
    from speakerloc.cli import main

    assert main(["train-policy", "--adapt", "default", "--sync", "cca", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "--sync does not go with --adapt" in err and err.count("\n") == 1, err
    assert not (tmp_path / "a").exists()
