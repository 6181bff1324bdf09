"""The typer application every command module registers on."""

from __future__ import annotations

import typer

from ._options import Command


class _App(typer.Typer):
    """A Typer whose commands are :class:`~speakerloc.cli._options.Command` (defaults read from
    their dataclasses, renamed options kept as deprecated aliases)."""

    def command(self, *args, cls=None, **kwargs):
        return super().command(*args, cls=cls or Command, **kwargs)


app = _App(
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
