"""End to end: ``speakerloc demo --quick`` in a fresh working directory, and the run folder it writes.

The quick run (about a minute and a half here) is shared by the tests of this module; it runs
in a subprocess whose working directory is a temporary folder, so ``runs/`` must be relative.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest

from speakerloc.cli import main
from speakerloc.config import ATTENTION, AttentionConfig
from speakerloc.dataset import Dataset
from speakerloc.errors import HeadLimitWarning, InputError, SofaConventionWarning
from speakerloc.pipeline import (
    DemoConfig,
    RunContext,
    find_chromium,
    run_demo,
    screenshot_report,
    stage_sync,
)
from speakerloc.pipeline.run import demo_warnings

FIGURES = (
    "scene.png", "fig1_attention_map.png", "fig2_fuzzy.png", "fig3_annotated_frame.png",
    "fig4_mouth_envelope.png", "fig5_correlation.png", "fig_policy_trajectory.png",
    "fig_learning_curve.png", "fig_label_errors.png", "fig_localiser_error_by_azimuth.png",
    "fig_tracks.png",
)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("demo-cwd")
    proc = subprocess.run(
        [sys.executable, "-c", "import sys; from speakerloc.cli import main; sys.exit(main())",
         "demo", "--quick", "--json"],
        cwd=cwd, capture_output=True, text=True, timeout=600,
    )
    run = cwd / "runs" / "demo-quick"
    return proc, run


@pytest.mark.slow
def test_quick_demo_exits_cleanly_and_writes_every_file(quick_run):
    proc, run = quick_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("report.html", "metrics.json", "config.json", "binaural.wav", "localiser.pt", *FIGURES):
        assert (run / name).is_file(), f"{name} missing from the run folder"
    for name in FIGURES:
        assert (run / name).read_bytes()[:8] == PNG_MAGIC, f"{name} is not a PNG"
    assert not (run / "metrics.partial.json").exists(), "the partial metrics were not replaced"
    assert not list(run.rglob(".*.tmp")), "a half-written file was left behind"
    doc = json.loads((run / "metrics.json").read_text())
    assert doc == json.loads(proc.stdout), "--json must print the metrics.json document"
    assert doc["complete"] is True
    assert {k: v["status"] for k, v in doc["stages"].items()} == dict.fromkeys(
        ("scene", "attention", "sync", "policy", "collect", "localiser", "tracks", "report"), "ok")
    # every figure the stages list exists, and every one of them is inline in the page
    listed = [f for st in doc["stages"].values() for f in st["figures"]]
    assert set(FIGURES) <= set(listed)
    for f in listed:
        assert (run / f).is_file(), f
    html = (run / "report.html").read_text()
    assert html.count('src="data:image/png;base64,') == len(listed)
    assert "QUICK PRESET" in html


@pytest.mark.slow
def test_quick_demo_metrics_are_sane(quick_run):
    proc, run = quick_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    st = json.loads((run / "metrics.json").read_text())["stages"]
    att = st["attention"]["metrics"]
    assert att["single_talker_frames"] >= 20
    assert att["within_10deg"] >= 0.6, att          # measured 0.98 on this scene
    assert att["fuzzy_accuracy"] >= 0.5, att        # chance 0.2
    assert att["attention"] == ATTENTION.to_dict() and att["attention_sr"] == 16_000
    sync = st["sync"]["metrics"]
    # 2 faces, a handful of windows: too few to beat chance reliably (the default scene does, below)
    assert sync["single_talker_windows"] >= 3 and sync["chance"] == 0.5
    pol = st["policy"]["metrics"]["controllers"]
    assert set(pol) == {"policy", "scripted", "random"}
    assert pol["policy"]["episodes"] == 2
    assert pol["policy"]["success_rate"] >= 0.5, pol  # the shipped policy fixates (measured 1.0)
    assert pol["policy"]["success_rate"] >= pol["random"]["success_rate"], pol  # measured 1.0 vs 0.5
    assert st["policy"]["metrics"]["attention"] == ATTENTION.to_dict()
    col = st["collect"]["metrics"]
    assert col["samples"] >= 10, col
    assert col["attention"] == ATTENTION.to_dict()
    q = col["quality"]
    assert q["label_mae_deg"] is not None and q["label_mae_deg"] < 15.0, q  # measured 3°
    assert 0.0 <= q["wrong_person_share"] <= 0.5, q
    loc = st["localiser"]["metrics"]
    methods = loc["evaluation"]["methods"]
    assert {"localiser (this run)", "Bayesian map", "GCC-PHAT"} <= set(methods)
    for name, m in methods.items():
        assert math.isfinite(m["mae_deg"]) and 0.0 <= m["mae_deg"] <= 180.0, (name, m)
        assert m["n"] == methods["GCC-PHAT"]["n"] > 0, "every method scores the same segments"
    # chance: a uniform guess in the front hemifield errs by 60° on average over -90..90°; the
    # classic methods and the shipped localiser must do far better (measured GCC-PHAT 4.9°,
    # Bayesian map 19°, shipped 14°); the run's own toy localiser (~16 labels, 8 s of training) is not held to it
    assert methods["GCC-PHAT"]["mae_deg"] < 35.0, methods
    assert methods["Bayesian map"]["mae_deg"] < 35.0, methods
    if "localiser (shipped, model:icub)" in methods:
        assert methods["localiser (shipped, model:icub)"]["mae_deg"] < 35.0, methods
    assert loc["evaluation"]["bayes_bands"]["n_bands"] == ATTENTION.n_bands
    assert loc["train"]["samples"] == col["samples"]
    byp = loc["bypass"]
    assert byp["bypass"]["episodes"] == 1 and byp["policy"]["episodes"] == 1
    # the bypass fixates as often as the random head does (measured 1.0 vs 0.5)
    assert byp["bypass"]["success_rate"] >= pol["random"]["success_rate"], (byp, pol)


@pytest.mark.slow
def test_sync_stage_beats_chance_on_the_default_scene(tmp_path):
    # the default run's scene (three faces, 20 s): the best-correlated face is the talker more
    # often than a guess (README: 53 % against 33 %)
    r = stage_sync(DemoConfig.full(), tmp_path, RunContext())
    m = r.metrics
    assert m["faces"] == 3 and m["single_talker_windows"] >= 10, m
    assert m["active_speaker_accuracy"] > m["chance"] + 0.1, m


@pytest.mark.slow
def test_the_demo_attention_is_one_setting_recorded_in_config_json(tmp_path):
    att = AttentionConfig(n_bands=16)
    cfg = DemoConfig.quick(name="bands16", attention=att)
    doc = run_demo(cfg, root=tmp_path, stages=["attention", "collect"], progress=False)
    saved = json.loads((tmp_path / "bands16" / "config.json").read_text())
    assert saved["demo"]["attention"] == att.to_dict()
    assert DemoConfig.from_dict(saved["demo"]) == cfg
    a = doc["stages"]["attention"]
    assert a["status"] == "ok" and a["metrics"]["attention"]["n_bands"] == 16
    # the shipped policy was saved with the default attention; the collector still perceives with the run's
    c = doc["stages"]["collect"]
    assert c["status"] == "ok" and c["metrics"]["attention"] == att.to_dict(), c
    assert Dataset.open(tmp_path / "bands16" / "dataset", "r").metadata.config["attention"] == att.to_dict()


def test_demo_warnings_show_the_sofa_correction_once_and_not_the_head_clamp():
    text = f"set {id(object())}: azimuth labels are clockwise; negating them"

    def stage_a():  # two stages load the same set, each from its own line
        warnings.warn(text, SofaConventionWarning, stacklevel=1)
        warnings.warn("head command clamped", HeadLimitWarning, stacklevel=1)

    def stage_b():
        warnings.warn(text, SofaConventionWarning, stacklevel=1)

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with demo_warnings():
            stage_a()
            stage_b()
            warnings.warn("something else", UserWarning, stacklevel=1)
    kinds = [w.category for w in seen]
    assert kinds.count(SofaConventionWarning) == 1, seen
    assert HeadLimitWarning not in kinds and UserWarning in kinds, seen


@pytest.mark.slow
def test_quick_demo_config_reproduces_the_run(quick_run):
    proc, run = quick_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    saved = json.loads((run / "config.json").read_text())
    assert DemoConfig.from_dict(saved["demo"]) == DemoConfig.quick()
    assert saved["demo"]["attention"] == ATTENTION.to_dict()
    assert saved["command"] == "speakerloc demo --quick"


@pytest.mark.slow
def test_quick_demo_report_renders_in_chromium(quick_run, tmp_path):
    proc, run = quick_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    if find_chromium() is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    shot = screenshot_report(run / "report.html", tmp_path / "report.png", height=4000)
    doc = json.loads((run / "metrics.json").read_text())
    n = sum(len(s["figures"]) for s in doc["stages"].values())
    assert shot["images"] == n and shot["decoded"] == n, shot
    assert shot["std"] > 20 and shot["colours"] > 500, shot


def test_a_failing_stage_leaves_an_honest_record(tmp_path, capsys):
    # the localiser alone, without a dataset: it fails, the report and the metrics say so
    code = main(["demo", "--quick", "--runs", str(tmp_path), "--name", "broken", "--stages", "localiser",
                 "--quiet"])
    assert code == 1
    run = tmp_path / "broken"
    doc = json.loads((run / "metrics.json").read_text())
    assert doc["stages"]["localiser"]["status"] == "failed"
    assert "no dataset" in doc["stages"]["localiser"]["error"]
    assert doc["stages"]["report"]["status"] == "ok"
    assert "FAILED" in (run / "report.html").read_text()
    assert "localiser" in capsys.readouterr().err


def test_run_demo_rejects_unknown_stages_before_writing(tmp_path):
    with pytest.raises(InputError, match="unknown stage"):
        run_demo(DemoConfig.quick(), root=tmp_path, stages=["scene", "bogus"], progress=False)
    assert not (tmp_path / "demo-quick").exists()


@pytest.mark.parametrize("kw, message", [
    ({"name": "a/b"}, "plain folder name"),
    ({"n_people": 5}, "n_people must be 2 or 3"),
    ({"preset": "medium"}, "preset must be"),
    ({"collect_samples": 0}, "collect_samples must be a positive integer"),
    ({"scene_s": float("nan")}, "scene_s must be a number > 0"),
    ({"scene_s": 3.0}, "scene_s must be >= 6"),
    ({"localiser_mute_cues": ("pinna",)}, "localiser_mute_cues must name cues"),
    ({"localiser_members": 0}, "localiser_members must be a positive integer"),
])
def test_bad_config_is_refused(kw, message):
    with pytest.raises(InputError, match=message):
        DemoConfig.quick(**kw)


def test_config_round_trip_and_unknown_keys():
    cfg = DemoConfig.full(seed=3)
    assert DemoConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    # a config.json written before the attention was recorded ran the default one
    old = {k: v for k, v in cfg.to_dict().items() if k != "attention"}
    assert DemoConfig.from_dict(old).attention == ATTENTION
    # ... and one written before the localiser's physical prior trained without it
    assert cfg.localiser_itd_prior is True
    old = {k: v for k, v in cfg.to_dict().items() if k != "localiser_itd_prior"}
    assert DemoConfig.from_dict(old).localiser_itd_prior is False
    with pytest.raises(InputError, match="attention config"):
        DemoConfig.from_dict({**cfg.to_dict(), "attention": {"bands": 16}})
    with pytest.raises(InputError, match="unknown demo settings"):
        DemoConfig.from_dict({**cfg.to_dict(), "episodes": 3})


def test_cli_reports_bad_input_in_one_line(tmp_path, capsys):
    assert main(["demo", "--quick", "--runs", str(tmp_path), "--name", "x/y"]) == 2
    assert "plain folder name" in capsys.readouterr().err
    assert main(["demo", "--config", str(tmp_path / "missing.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{not json")
    assert main(["demo", "--config", str(tmp_path / "bad.json")]) == 2
    assert "is not JSON" in capsys.readouterr().err


def test_icub_room_set_delays_match_the_free_field_pair():
    from speakerloc.audio.headmodel import FreeFieldHead
    from speakerloc.world.roomset import icub_room_set

    hr = icub_room_set(azimuths_deg=[-60.0, 0.0, 45.0], sr=16_000, rt60_s=0.0)
    assert {-60.0, 0.0, 45.0} <= set(hr.azimuth_deg.tolist())
    head = FreeFieldHead()
    for a in (-60.0, 0.0, 45.0):
        k = int(np.flatnonzero(hr.azimuth_deg == a)[0])
        # anechoic: the direct path's peak per ear; ITD = t_right - t_left (positive = left)
        itd = (np.argmax(np.abs(hr.ir[k, 1])) - np.argmax(np.abs(hr.ir[k, 0]))) / hr.sr
        assert abs(itd - head.itd(a)) <= 1.5 / hr.sr, (a, itd, head.itd(a))


def test_stale_results_are_removed_before_a_run(tmp_path):
    run = tmp_path / "demo-quick"
    run.mkdir()
    (run / "metrics.json").write_text('{"old": true}')
    code = main(["demo", "--quick", "--runs", str(tmp_path), "--stages", "localiser", "--quiet"])
    assert code == 1
    assert "old" not in json.loads((run / "metrics.json").read_text())
