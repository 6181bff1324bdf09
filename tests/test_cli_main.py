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
