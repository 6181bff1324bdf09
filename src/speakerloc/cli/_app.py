"""The typer application every command module registers on."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="speakerloc",
    help="Self-supervised speaker localisation for a robot head (iCub defaults).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"show_default": True, "max_content_width": 100},
)


@app.callback()
def _root() -> None:
    """Self-supervised speaker localisation for a robot head (iCub defaults)."""
