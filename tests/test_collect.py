"""Self-supervised collection: labels from the senses only, their quality, drops, resume."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from speakerloc.angles import wrap_deg
from speakerloc.config import AttentionConfig, CameraConfig
from speakerloc.dataset import Dataset
from speakerloc.dataset.meta import read_metadata, write_meta
from speakerloc.errors import HeadLimitWarning, InputError
from speakerloc.rl.env import EnvConfig
from speakerloc.robot.sim import SimRobot
from speakerloc.selfsup import collect as C
from speakerloc.selfsup.quality import attach_truth, quality_of_arrays
from speakerloc.world.camera import Camera

#: A short scene; the gate and the exploration as in real collections.
CFG = C.CollectConfig(scene_s=20.0, n_talkers=(2, 2))


def _no_truth(monkeypatch):
    """Make every door to the simulator's truth raise while the collector runs."""

    def boom(*a, **k):
        raise AssertionError("the collector read the ground truth")

    monkeypatch.setattr(SimRobot, "ground_truth", property(boom))
    monkeypatch.setattr(SimRobot, "truth", boom)


def test_box_direction_inverts_the_camera():
    cam = Camera(CameraConfig())
    rng = np.random.default_rng(0)
    err = []
    for az, el in zip(rng.uniform(-30, 30, 50), rng.uniform(-20, 20, 50), strict=True):
        u, v, _ = cam.project_point(az, el, 1.5)
        a2, e2 = C.box_direction((u - 10, v - 12, 20, 24), CameraConfig())
        err.append(max(abs(a2 - az), abs(e2 - el)))
    assert max(err) < 1e-6


def test_relative_direction_is_the_pose_difference_on_the_horizon():
    az, el = C.relative_direction(10.0, 0.0, (20.0, 0.0), (-15.0, 0.0))
    assert abs(az - 45.0) < 1e-9 and abs(el) < 1e-9


@pytest.fixture(scope="module")
def scene_run():
    """One short collection with the scripted controller, truth locked away while it runs."""
    mp = pytest.MonkeyPatch()
    scene, pan0, tilt0 = C.collection_scene(13, CFG)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeadLimitWarning)  # a start pose at a neck limit
        robot = SimRobot(scene, head="icub", pan_deg=pan0, tilt_deg=tilt0)
    ctl, ecfg = C.make_collection_controller("scripted")
    _no_truth(mp)
    try:
        res = C.collect_scene(robot, ctl, config=CFG, env_config=ecfg, rng=0)
    finally:
        mp.undo()
    truth = attach_truth(robot, res.labelled, sr=CFG.sr)  # the quality step may read it
    return res, truth


def test_labels_come_from_the_senses_and_are_accurate(scene_run):
    res, truth = scene_run
    assert len(res.labelled) >= 5, res
    q = quality_of_arrays([e.azimuth_deg for e in res.labelled], [e.elevation_deg for e in res.labelled],
                          truth)
    assert q["label_mae_deg"] <= 5.0, q
    assert q["wrong_person_share"] <= 0.25, q


def test_dropped_evidence_is_counted(scene_run):
    res, _ = scene_run
    after = sum(res.dropped[r] for r in C.DROPPED_AFTER_KEEP)
    assert res.kept == len(res.labelled) + after
    assert res.onsets >= 2 and res.n_dropped > 0
    assert set(res.dropped) == set(C.DROP_REASONS)


def test_collect_resumes_an_interrupted_dataset(tmp_path):
    out = tmp_path / "d"
    cfg = C.CollectConfig(scene_s=8.0, n_talkers=(2, 2), turn_s=(3.0, 5.0), consistency_deg=None)
    calls = {"n": 0}

    def factory(scene, head, pan0, tilt0, config):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt  # killed while the second scene starts
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HeadLimitWarning)  # a start pose at a neck limit
            return SimRobot(scene, head=head, pan_deg=pan0, tilt_deg=tilt0)

    with pytest.raises(KeyboardInterrupt):
        C.collect(out, samples=10_000, head="icub", config=cfg, seed=5, robot_factory=factory)
    first = Dataset.open(out, "r")
    n1 = len(first)
    a1 = first.arrays(fields=("t", "azimuth_deg"))
    assert np.all(a1["t"] < C.SCENE_T_STRIDE)  # only scene 0 was committed
    assert C.read_log(out)["next_scene"] == 1
    r = C.collect(out, samples=10_000, head="icub", seed=5, resume=True, max_scenes=1)
    second = Dataset.open(out, "r")
    a2 = second.arrays(fields=("t", "azimuth_deg"))
    assert len(second) == r["samples"] >= n1
    np.testing.assert_array_equal(a2["t"][:n1], a1["t"])  # the old samples are untouched
    if len(second) > n1:
        assert a2["t"][n1:].min() >= C.SCENE_T_STRIDE  # the new ones come from scene 1
    assert r["scenes"] == 2 and r["quality"]["n_labels"] == len(second)


def test_the_state_machine_goes_through_its_named_states(scene_run):
    """The run's state changes on real data: every onset is captured from IDLE (none while a
    glance is under way), evidence is kept after a full capture, and each label follows a
    fixation held CONFIRM for confirm_s, whose labels point at the talker."""
    res, truth = scene_run
    S = C.CollectorState
    states = [s for _, s in res.states]
    assert states[0] is S.IDLE and all(isinstance(s, S) for s in states)
    allowed = {S.IDLE: {S.CAPTURE}, S.CAPTURE: {S.SEEK, S.EXPLORE, S.IDLE}, S.SEEK: {S.CONFIRM, S.EXPLORE, S.IDLE},
               S.CONFIRM: {S.SEEK, S.EXPLORE, S.IDLE}, S.EXPLORE: {S.IDLE}}
    for a, b in zip(states, states[1:], strict=False):
        assert b in allowed[a], (a, b)
    assert states.count(S.CAPTURE) == res.onsets >= 2           # onsets are heard in IDLE only
    assert {S.SEEK, S.CONFIRM, S.EXPLORE} <= set(states)
    step_s = C.make_collection_controller("scripted")[1].step_s
    confirm_steps = math.ceil(CFG.confirm_s / step_s - 1e-9)
    labelled_at = []
    for (t0, a), (t1, b) in zip(res.states, res.states[1:], strict=False):
        if a is S.CAPTURE and b is S.SEEK:                       # the head was held for the whole capture
            assert t1 - t0 >= CFG.capture_s - step_s - 1e-6, (t0, t1)
        if a is S.CONFIRM and b is S.EXPLORE:                    # a fixation confirmed: held confirm_s
            assert t1 - t0 >= (confirm_steps - 1) * step_s - 1e-6, (t0, t1)
            labelled_at.append(t1)
    assert len(labelled_at) >= len({e.onset for e in res.labelled}) >= 2
    # every labelled chunk was recorded before the fixation that labelled it, within seek_timeout_s
    for e in res.labelled:
        t_label = min(t for t in labelled_at if t >= e.t)
        assert t_label - e.t <= CFG.seek_timeout_s + CFG.capture_s + 1e-6
    err = np.abs(wrap_deg(np.array([e.azimuth_deg for e in res.labelled]) - truth["azimuth_deg"]))
    assert np.nanmedian(err) <= 5.0, err                         # the fixations point at the talker


def test_the_attention_is_recorded_and_a_resume_with_another_is_refused(tmp_path, monkeypatch):
    out = tmp_path / "d"
    cfg = C.CollectConfig(scene_s=8.0, n_talkers=(2, 2), turn_s=(3.0, 5.0), consistency_deg=None)
    r = C.collect(out, samples=10_000, head="icub", config=cfg, seed=5, max_scenes=1)
    att = EnvConfig().attention.to_dict()
    assert r["attention"] == att == C.read_log(out)["attention"]
    assert Dataset.open(out, "r").metadata.config["attention"] == att
    other = AttentionConfig(n_bands=16)
    real = C.make_collection_controller
    monkeypatch.setattr(C, "make_collection_controller", lambda spec, seed=0: (real(spec, seed=seed)[0], EnvConfig(attention=other)))
    with pytest.raises(InputError, match="collected with the attention") as e:
        C.collect(out, samples=10_000, seed=5, resume=True, max_scenes=1)
    assert "'n_bands': 32" in str(e.value) and "'n_bands': 16" in str(e.value)   # names both
    monkeypatch.undo()
    # a dataset from before the attention was recorded is not continued with today's
    meta = read_metadata(out)
    write_meta(out, replace(meta, config={k: v for k, v in meta.config.items() if k != "attention"}), fsync=False)
    with pytest.raises(InputError, match="does not record its attention"):
        C.collect(out, samples=10_000, seed=5, resume=True, max_scenes=1)
    assert len(Dataset.open(out, "r")) == r["samples"]          # refused before anything was added
    # an attention given to the run (collect --attention-*) is the one it runs, records and resumes with
    out2 = tmp_path / "d16"
    r16 = C.collect(out2, samples=10_000, head="icub", config=cfg, seed=5, max_scenes=1, attention=other)
    assert r16["attention"] == other.to_dict() == Dataset.open(out2, "r").metadata.config["attention"]
    C.collect(out2, samples=10_000, seed=5, resume=True, max_scenes=1, attention=other)
    with pytest.raises(InputError, match="collected with the attention"):
        C.collect(out2, samples=10_000, seed=5, resume=True, max_scenes=1)


def test_the_sync_measure_is_recorded_and_a_resume_with_another_is_refused(tmp_path):
    out = tmp_path / "d"
    cfg = C.CollectConfig(scene_s=8.0, n_talkers=(2, 2), turn_s=(3.0, 5.0), consistency_deg=None)
    r = C.collect(out, samples=10_000, head="icub", config=cfg, seed=5, max_scenes=1, sync="cca")
    assert r["sync"] == "cca" == C.read_log(out)["sync"] == Dataset.open(out, "r").metadata.config["sync"]
    with pytest.raises(InputError, match="--sync cca, not lagged"):
        C.collect(out, samples=10_000, seed=5, resume=True, max_scenes=1, sync="lagged")
    # without one, a resume goes on with the stored measure
    assert C.collect(out, samples=10_000, seed=5, resume=True, max_scenes=1)["sync"] == "cca"
    with pytest.raises(InputError, match="--sync 'x'"):
        C.collect(tmp_path / "x", samples=10_000, head="icub", config=cfg, seed=5, max_scenes=1, sync="x")


@pytest.fixture(scope="module")
def gated_runs():
    """The same collection scenes (scripted head, truth locked away) gated by the paper's lagged
    R_corr test and by the cca decision."""
    mp = pytest.MonkeyPatch()
    out = {}
    try:
        _no_truth(mp)
        for sync in ("lagged", "cca"):
            labelled, wrong = 0, 0
            for seed in (21, 22, 23):
                scene, pan0, tilt0 = C.collection_scene(seed, CFG)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", HeadLimitWarning)
                    robot = SimRobot(scene, head="icub", pan_deg=pan0, tilt_deg=tilt0)
                ctl, ecfg = C.make_collection_controller("scripted")
                res = C.collect_scene(robot, ctl, config=CFG, env_config=replace(ecfg, sync=sync), rng=0)
                mp.undo()
                truth = attach_truth(robot, res.labelled, sr=CFG.sr)
                _no_truth(mp)
                labelled += len(res.labelled)
                if res.labelled:
                    wrong += int(np.sum(np.asarray(truth["speaker_id"]) != np.asarray(truth["labelled_id"])))
            out[sync] = (labelled, wrong)
    finally:
        mp.undo()
    return out


def test_the_cca_decision_gates_more_fixations_without_more_wrong_people(gated_runs):
    """The collector's fixation gate with ``sync="cca"`` is the decision naming the centred face:
    on the same three 20 s scenes it confirms far more fixations than the lagged R_corr test
    (measured 19 labels against 5), none of the wrong person (``benchmarks/teacher_downstream.py``
    over 30 scenes of 40 s: wrong person 3.9 % against 14.7 %)."""
    (n_lag, w_lag), (n_cca, w_cca) = gated_runs["lagged"], gated_runs["cca"]
    assert n_cca >= 2 * max(n_lag, 1), gated_runs
    assert w_cca <= 0.1 * n_cca and w_cca / n_cca <= w_lag / max(n_lag, 1) + 0.05, gated_runs


# ------------------------------------------------------------------------------- bad input


def test_bad_config_is_refused():
    with pytest.raises(InputError, match="alpha"):
        C.CollectConfig(alpha=1.5)
    with pytest.raises(InputError, match="chunks_per_onset"):
        C.CollectConfig(chunks_per_onset=0)
    with pytest.raises(InputError, match="n_talkers"):
        C.CollectConfig(n_talkers=(3, 2))
    with pytest.raises(InputError, match="scene_s"):
        C.CollectConfig(scene_s=2.0)
    with pytest.raises(InputError, match="explore_mode must be 'away', 'random' or 'edges'"):
        C.CollectConfig(explore_mode="sideways")


def test_bad_collect_arguments(tmp_path):
    with pytest.raises(InputError, match="samples"):
        C.collect(tmp_path / "x", samples=0)
    with pytest.raises(InputError, match="resume"):
        C.collect(tmp_path / "missing", samples=5, resume=True)
    (tmp_path / "exists").mkdir()
    with pytest.raises(InputError, match="already exists"):
        C.collect(tmp_path / "exists", samples=5)
    with pytest.raises(InputError, match="policy"):
        C.make_collection_controller("no/such/policy.zip")


def test_held_out_voices_never_enter_a_collection_scene():
    assert not set(C.TRAIN_CLIPS) & set(C.TEST_CLIPS)
    with pytest.raises(InputError, match="held-out"):
        C.check_training_voices([C.test_clips()[0]])
    scene, _, _ = C.collection_scene(3, CFG)
    names = {p.talker.source for p in scene.people if p.talker is not None}
    C.check_training_voices(names)  # does not raise
    assert all(not math.isnan(p.azimuth_deg) and abs(p.azimuth_deg) <= CFG.span_deg for p in scene.people)


def test_cli_collect_errors(tmp_path, capsys):
    from speakerloc.cli import main

    # a body whose name server does not answer: a clear error, exit 2, no dataset left behind
    out = tmp_path / "yarp"
    assert main(["collect", "--out", str(out), "--robot", "yarp", "--server", "127.0.0.1:9",
                 "--timeout", "0.5", "--quiet"]) == 2
    assert "cannot reach the YARP name server at 127.0.0.1:9" in capsys.readouterr().err
    assert not out.exists()
    assert main(["collect", "--out", str(tmp_path / "h"), "--head", "nohead"]) == 2
    assert "nohead" in capsys.readouterr().err


def test_unreachable_rt60_is_refused_before_the_dataset_is_created(tmp_path):
    # a 6 x 5 x 3 m room cannot reverberate as briefly as 0.1 s even with absorbing walls
    out = tmp_path / "short"
    with pytest.raises(InputError, match="RT60 0.1 s cannot be reached"):
        C.collect(out, samples=5, head="icub", config=C.CollectConfig(rt60_s=0.1))
    assert not out.exists()


def test_merge_with_mirror_and_truth_labels(tmp_path):
    from speakerloc.selfsup.defaults import merge_datasets, truth_labelled

    cfg = C.CollectConfig(scene_s=20.0, n_talkers=(2, 2))
    src = tmp_path / "src"
    C.collect(src, samples=5, head="icub", config=cfg, seed=2, max_scenes=3)
    a = Dataset.open(src).arrays()
    assert len(a["t"]) >= 1
    m = merge_datasets([src], tmp_path / "m", mirror=True).arrays()
    n = len(a["t"])
    assert len(m["t"]) == 2 * n
    # every original has its mirror: ears swapped, azimuth negated
    for i in range(min(n, 5)):
        j = np.flatnonzero(np.all(m["x"] == a["x"][i][::-1], axis=(1, 2)))
        assert j.size and np.allclose(m["azimuth_deg"][j], -a["azimuth_deg"][i])
    g = truth_labelled(tmp_path / "m", tmp_path / "g")
    b = g.arrays(fields=("azimuth_deg", "truth"))
    np.testing.assert_allclose(b["azimuth_deg"], b["truth"]["azimuth_deg"])
    assert g.metadata.label_source == "ground-truth"
    with pytest.raises(InputError, match="cannot merge"):
        merge_datasets([src, tmp_path / "g"], tmp_path / "bad")
