import subprocess
import sys

from speakerloc.cli import main


def test_unknown_command_is_a_usage_error(capsys):
    assert main(["no-such-command"]) == 2
    assert "No such command" in capsys.readouterr().err


def test_typed_error_is_one_line_and_status_2(tmp_path, capsys):
    missing = tmp_path / "missing.wav"
    assert main(["attend", str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "missing.wav" in err[0]


def test_every_command_has_help(capsys):
    from typer.main import get_command

    from speakerloc.cli import app

    names = sorted(get_command(app).commands)
    assert {"attend", "correlate", "simulate"} <= set(names)
    for name in names:
        assert main([name, "--help"]) == 0, name
        assert "Usage" in capsys.readouterr().out, name


def test_python_dash_m_runs_the_cli():
    out = subprocess.run([sys.executable, "-m", "speakerloc", "--help"], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0 and "attend" in out.stdout


def test_every_option_shows_its_default_and_bracketed_text_survives():
    """Each option with a default shows it in --help; text in [brackets] is printed, not eaten
    as markup (the first version's help lost 'host:port' and the default-90° rule this way).

    typer runs its own copy of click: its classes are typer's (``typer.core.TyperOption``), not
    ``click.Option`` (against which this test once checked nothing)."""
    import typer
    from typer.core import TyperGroup, TyperOption
    from typer.main import get_command

    from speakerloc.cli import app

    group = get_command(app)
    commands = []
    for name, cmd in sorted(group.commands.items()):
        if isinstance(cmd, TyperGroup):  # make-models
            commands += [(f"{name} {sub}", c, cmd) for sub, c in sorted(cmd.commands.items())]
        else:
            commands.append((name, cmd, group))
    missing, checked = [], 0
    for name, cmd, parent in commands:
        ctx = typer.Context(cmd, info_name=name, parent=typer.Context(parent, info_name="speakerloc"))
        page = cmd.get_help(ctx)
        for p in cmd.params:
            if not isinstance(p, TyperOption) or p.hidden or p.name == "help":
                continue
            if p.is_flag or p.required or p.default is None:
                continue
            record = p.get_help_record(ctx)
            checked += 1
            if record is None or "default:" not in record[1] or "(dynamic)" in record[1]:
                missing.append(f"{name} {p.opts[0]}")
        assert "<bool>" not in page, f"{name}: a flag shows a <bool> value"
        for p in cmd.params:
            if isinstance(p, TyperOption) and p.help and "[" in p.help:
                frag = p.help[p.help.index("["):][:12]
                assert " ".join(frag.split()) in " ".join(page.split()), (name, p.opts[0], frag)
    assert checked > 100, checked  # the options were looked at
    assert not missing, "options whose default is not shown: " + ", ".join(missing)
