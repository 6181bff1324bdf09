"""One concept, one name and type in every command; renamed options still work (with one
deprecation line); defaults come from the dataclasses; the shipped-model recipes go through the
one CLI (``speakerloc make-models``)."""

import json

import pytest
import typer
from typer.core import TyperGroup
from typer.core import TyperOption as Option
from typer.main import get_command

from speakerloc.cli import app, main
from speakerloc.cli._options import RENAMED, _rename
from speakerloc.config import AttentionConfig


def leaves(group=None, prefix=()):
    """Every command (sub-commands of make-models too) as (name path, click command)."""
    group = group if group is not None else get_command(app)
    for name, cmd in sorted(group.commands.items()):
        if isinstance(cmd, TyperGroup):
            yield from leaves(cmd, (*prefix, name))
        else:
            yield (*prefix, name), cmd


def context(path, cmd, args=()):
    root = get_command(app)
    parent = typer.Context(root, info_name="speakerloc")
    return cmd.make_context(" ".join(path), list(args), parent=parent)


def options():
    for path, cmd in leaves():
        ctx = typer.Context(cmd, info_name=path[-1])
        for p in cmd.get_params(ctx):
            if isinstance(p, Option) and not p.hidden and p.name != "help":
                yield path, p


def kind(p: Option):
    """An option's type as the user meets it: the value's type (None stripped), an Enum's choices,
    flag or value, arity, bounds."""
    import enum
    import types
    import typing

    ann = p.type_descriptor.annotation
    if isinstance(ann, types.UnionType) or typing.get_origin(ann) is typing.Union:
        ann = next(a for a in typing.get_args(ann) if a is not type(None))
    choices = tuple(m.value for m in ann) if isinstance(ann, type) and issubclass(ann, enum.Enum) else ()
    bounds = (p.min, p.max) if (p.min, p.max) != (None, None) else None
    return (getattr(ann, "__name__", str(ann)), choices, p.is_flag, p.nargs, p.multiple, p.count, bounds)


def test_every_command_including_make_models_shows_its_defaults():
    missing = []
    for path, cmd in leaves():
        ctx = typer.Context(cmd, info_name=path[-1])
        cmd.get_help(ctx)
        for p in cmd.get_params(ctx):
            if not isinstance(p, Option) or p.hidden or p.name == "help":
                continue
            if p.is_flag or p.required or p.default is None:
                continue
            record = p.get_help_record(ctx)
            if record is None or "default:" not in record[1] or "(dynamic)" in record[1]:
                missing.append(f"{' '.join(path)} {p.opts[0]}")
    assert not missing, missing
    assert {("make-models", "localiser"), ("make-models", "policy")} <= {p for p, _ in leaves()}


def test_an_option_name_has_one_type_everywhere():
    seen: dict[str, dict] = {}
    for path, p in options():
        for opt in p.opts + p.secondary_opts:
            seen.setdefault(opt, {}).setdefault(kind(p), []).append(" ".join(path))
    clashes = {o: k for o, k in seen.items() if len(k) > 1}
    assert not clashes, clashes
    # the concepts this issue named are spelt one way
    for gone in ("--root", "--no-progress", "--people", "--bypass", "--model", "--bands", "--frame-ms"):
        assert gone not in seen, (gone, seen.get(gone))
    assert {"--runs", "--quiet", "--talkers", "--localiser", "--attention-window"} <= set(seen)


SHARED = ("--quiet", "--runs", "--sync", "--pan-track", "--prefix", "--server", "--transport", "--timeout",
          "--faces", "--audio-port", "--camera-port", "--rpc-port", "--command-port",
          "--attention-rate", "--attention-bands", "--attention-fmin", "--attention-fmax",
          "--attention-frame-ms", "--attention-window", "--attention-head-model")


def test_a_shared_option_means_the_same_everywhere():
    """The shared options come from one definition: the same help and the same default in every
    command that takes them (yarp-probe, the YARP helper's, keeps its own texts)."""
    by_name: dict[str, set] = {}
    users: dict[str, list] = {}
    for path, p in options():
        if path == ("yarp-probe",):
            continue
        for opt in p.opts:
            if opt in SHARED:
                by_name.setdefault(opt, set()).add((p.help, repr(p.default)))
                users.setdefault(opt, []).append(path[-1])
    assert {o: v for o, v in by_name.items() if len(v) > 1} == {}
    for opt in ("--attention-bands", "--attention-rate"):
        assert set(users[opt]) == {"attend", "run", "collect", "evaluate-policy", "demo",
                                  "measure-error-model"}, users[opt]
    assert set(users["--quiet"]) >= {"attend", "collect", "demo", "train-localiser", "train-policy",
                                     "evaluate-policy", "simulate"}


def test_attention_defaults_are_the_loops():
    att = AttentionConfig()
    for _path, p in options():
        if p.name == "attention_bands":
            assert p.default == att.n_bands
        if p.name == "attention_rate":
            assert p.default == att.sr
        if p.name == "attention_head_model":
            assert getattr(p.default, "value", p.default) == att.head_model


def test_defaults_come_from_the_dataclasses():
    from speakerloc.rl.config import TrainConfig
    from speakerloc.selfsup.collect import CollectConfig

    cmds = {path: cmd for path, cmd in leaves()}

    def default(path, name):
        cmd = cmds[path]
        return next(p.default for p in cmd.get_params(typer.Context(cmd)) if p.name == name)

    c = CollectConfig()
    assert default(("collect",), "rt60") == c.rt60_s and default(("collect",), "snr") == c.snr_db
    assert default(("collect",), "sr") == c.sr and default(("collect",), "talkers") == "2,3"
    assert getattr(default(("collect",), "gate"), "value", default(("collect",), "gate")) == c.consistency_mode
    t = TrainConfig()
    assert default(("train-policy",), "steps") == t.total_steps and default(("train-policy",), "bc_steps") == t.bc_steps
    assert default(("render-dataset",), "mic_distance") == 0.145


@pytest.mark.parametrize("command, old, new", [(c, o, n) for c, t in RENAMED.items() for o, n in t.items()])
def test_a_renamed_option_still_works_with_one_deprecation_line(command, old, new, capsys):
    args = _rename(command, ["x", old, "1", old, "2", "--", old])
    assert args == ["x", new, "1", new, "2", "--", old]  # nothing after "--" is touched
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"warning: speakerloc {command} {old} is deprecated; use {new}"]
    if old.startswith("--"):
        assert _rename(command, [f"{old}=3"]) == [f"{new}=3"]
    # the old spelling lands in the new option's value
    cmds = {path: cmd for path, cmd in leaves()}
    cmd = cmds[(command,)]
    p = next(p for p in cmd.get_params(typer.Context(cmd)) if new in p.opts)
    given = [] if p.is_flag else [{"--attention-head-model": "spherical", "--adapt": "default",
                                   "--runs": "elsewhere", "--localiser": "model:icub"}.get(new, "3")]
    positional = {"attend": ["in.wav"], "localise": ["in.wav"], "simulate": ["--out", "x"]}.get(command, [])
    ctx = context((command,), cmd, [*positional, old, *given])
    v = ctx.params[p.name]
    assert (v is True) if p.is_flag else (str(getattr(v, "value", v)) in (given[0], f"{given[0]}.0")), (old, v)
    assert f"{old} is deprecated; use {new}" in capsys.readouterr().err


def test_an_alias_runs_the_command(tmp_path, capsys):
    """simulate --people (now --talkers) renders the scene, saying once what to write instead."""
    out = tmp_path / "s"
    assert main(["simulate", "--people", "1", "--seconds", "1", "--no-noise", "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.count("deprecated") == 1 and "use --talkers" in err
    assert len(json.loads((out / "truth.json").read_text())["people"]) == 1


def test_choices_are_enums_checked_by_click(capsys):
    assert main(["evaluate-localisation", "--sofa", "x.sofa", "--head-model", "cylinder"]) == 2
    assert "'cylinder' is not one of" in capsys.readouterr().err
    assert main(["collect", "--out", "x", "--gate", "sideways"]) == 2
    assert "'sideways' is not one of" in capsys.readouterr().err


def test_talkers_is_a_count_or_a_range(capsys):
    from speakerloc.cli._options import draw_count, talker_range

    assert talker_range("3") == (3, 3) and talker_range("2,4") == (2, 4)
    for bad in ("0", "3,2", "a", "1,2,3"):
        with pytest.raises(Exception, match="--talkers"):
            talker_range(bad)
    drawn = {draw_count(s, 2, 4) for s in range(40)}
    assert drawn == {2, 3, 4} and draw_count(7, 2, 2) == 2


def test_run_writes_the_attention_it_ran_into_config_json(tmp_path, capsys):
    rc = main(["run", "--robot", "sim", "--seconds", "1", "--policy", "scripted", "--no-attended", "--json",
               "--runs", str(tmp_path), "--name", "r", "--attention-bands", "16", "--attention-window", "8"])
    assert rc == 0, capsys.readouterr().err
    cfg = json.loads((tmp_path / "r" / "config.json").read_text())
    assert cfg["env"]["attention"] == {**AttentionConfig().to_dict(), "n_bands": 16, "window_frames": 8}
    assert main(["run", "--robot", "sim", "--seconds", "1", "--attention-bands", "999"]) == 2
    assert "--attention-bands must be an integer in [1, 256]" in capsys.readouterr().err


def test_make_models_localiser_dry_run_is_the_shipped_recipe(capsys):
    """The one CLI would make the shipped localisers: its commands are recipe.json's (whose
    sessions were continued with --resume after interruptions)."""
    from speakerloc.selfsup.defaults import default_model_dir

    recipe = json.loads((default_model_dir() / "recipe.json").read_text())
    for name in ("cortex", "icub"):
        assert main(["make-models", "localiser", name, "--out", "runs/defaults", "--dry-run", "--json"]) == 0
        out = capsys.readouterr()
        got = json.loads(out.out)["commands"]
        shipped = [c.replace(" --resume", "") for c in recipe[name]["commands"]]
        assert got == shipped
        assert out.err.count("$ speakerloc ") == len(got)
    # each step is a command of this CLI that parses
    cmds = {path: cmd for path, cmd in leaves()}
    for line in got:
        words = line.split()[1:]
        path = tuple(words[:2]) if words[0] == "make-models" else (words[0],)
        context(path, cmds[path], words[len(path):])


def test_make_models_multi_localiser_dry_run_is_the_shipped_recipe(capsys):
    """The shipped multi-source model's recorded training command and datasets are what the
    recipe runs (its collections are REPRODUCE.md's)."""
    from speakerloc.selfsup.defaults import default_model_dir

    shipped = json.loads((default_model_dir() / "multi-icub.json").read_text())
    assert main(["make-models", "multi-localiser", "--out", "runs/multi", "--dry-run", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)["commands"]
    assert [c.split("--out ")[1].split()[0] for c in got[:-1]] == [d["path"] for d in shipped["datasets"]]
    recorded = shipped["train"]["command"].replace("src/speakerloc/models/localiser/", "runs/multi/")
    assert got[-1] == recorded
    reproduce = (default_model_dir() / "REPRODUCE.md").read_text()
    for line in got[:-1]:
        assert " ".join(line.split()) in " ".join(reproduce.split()), line
    cmds = {path: cmd for path, cmd in leaves()}
    for line in got:
        words = line.split()[1:]
        context((words[0],), cmds[(words[0],)], words[1:])


def test_make_models_sync_reproduces_the_shipped_model(tmp_path, capsys):
    """The shipped who-is-talking model is what `make-models sync` fits (GRID clips, own lags)."""
    import numpy as np

    from speakerloc.sync.model import SyncModel, default_model

    assert main(["make-models", "sync", "--out", str(tmp_path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    made, shipped = SyncModel.load(tmp_path / "cca.json"), default_model()
    assert info["fitted_on"] == list(shipped.fitted_on) == ["grid"]
    for k in ("wx", "wy", "wx_area", "wy_area"):
        assert np.allclose(getattr(made, k), getattr(shipped, k), rtol=0, atol=1e-9), k
    assert abs(made.rho - shipped.rho) < 1e-9 and 0.5 < made.rho < 0.9
    assert main(["make-models", "sync", "--families", "grid,nosuch", "--out", str(tmp_path)]) == 2
    assert "clip families must be some of ['grid', 'lrs2', 'retalking', 'voxceleb2']" in capsys.readouterr().err
    assert main(["make-models", "sync", "--flow", "--install", "--out", str(tmp_path)]) == 2


def test_make_models_policy_dry_run_is_the_shipped_recipe(tmp_path, capsys):
    from speakerloc.rl.config import TrainConfig
    from speakerloc.rl.errormodel import ErrorModel
    from speakerloc.rl.policy import default_model_dir

    assert main(["make-models", "policy", "--out", str(tmp_path), "--dry-run", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)["commands"]
    assert got[0].startswith("speakerloc measure-error-model --scenes 30 --seed 1000 --epsilon 0.3")
    assert got[1].startswith("speakerloc train-policy --out") and not list(tmp_path.iterdir())
    # the shipped policy was trained with train-policy's defaults, on an error model measured so
    shipped = json.loads((default_model_dir() / "config.json").read_text())["train"]
    assert TrainConfig.from_dict(shipped).to_dict() == {**TrainConfig().to_dict(), "env": TrainConfig.from_dict(shipped).env.to_dict()}
    meta = ErrorModel.load(default_model_dir() / "errormodel.json").meta
    assert "measure-error-model --scenes 30 --seed 1000 --epsilon 0.3" in meta.get("command", "")


def test_defaults_read_from_source_are_the_imported_ones():
    """A literal default is read from the module's source (so --help loads no torch); it must be
    what the imported dataclass or function has, for every option that takes one."""
    from speakerloc.cli._options import source_default

    targets = set()
    for _path, cmd in leaves():
        for p in cmd.get_params(typer.Context(cmd)):
            if getattr(p, "default_from", None) is not None:
                targets.add(p.default_from)
    assert len(targets) > 30
    from_source = 0
    for f in targets:
        try:
            v = source_default(f.target)
        except LookupError:
            continue
        from_source += 1
        assert v == f.imported(), f.target
    assert from_source > 25, from_source
