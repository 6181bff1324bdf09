"""The run report: one self-contained HTML page (figures inline as base64 PNG, no server needed).

A report is a list of sections, each with a title, a paragraph, figures and tables; a headline
table leads, each number beside what it is compared against.
"""

from __future__ import annotations

import base64
import html
import json
from dataclasses import dataclass, field
from pathlib import Path

from ..atomic import write_text
from ..errors import InputError


@dataclass
class Section:
    """One part of the report."""

    title: str
    text: str = ""
    figures: list[tuple[str, Path]] = field(default_factory=list)  # (caption, png path)
    tables: list[tuple[str, list[str], list[list]]] = field(default_factory=list)  # (caption, header, rows)


@dataclass
class Headline:
    """One headline number and what it is compared against."""

    stage: str
    metric: str
    value: object
    compared_with: str = ""
    target: str = ""


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.8em;margin-bottom:.2em}h2{border-bottom:1px solid #ddd;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.8em 0;font-size:.92em}
th,td{border:1px solid #ccc;padding:.3em .6em;text-align:left}th{background:#f3f3f3}
figure{margin:1em 0;display:inline-block;max-width:100%;vertical-align:top}
figure img{max-width:100%;border:1px solid #eee}figcaption{font-size:.9em;color:#555}
.meta{color:#666;font-size:.9em}code{background:#f5f5f5;padding:0 .2em}
"""


def _fmt(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def _img(path: Path) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(Path(path).name)}" src="data:image/png;base64,{data}">'


def _table(caption: str, header: list[str], rows: list[list]) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in r) + "</tr>" for r in rows
    )
    cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def write_report(
    path,
    *,
    title: str,
    headlines: list[Headline],
    sections: list[Section],
    config: dict | None = None,
    meta: str = "",
) -> Path:
    """Write the report page atomically and return its path.

    Parameters
    ----------
    path : str or Path
        Output ``.html`` file.
    title : str
    headlines : list of Headline
        The headline table, first on the page.
    sections : list of Section
    config : dict, optional
        Shown at the end, as JSON, so the run can be reproduced.
    meta : str
        A line under the title (machine, date, duration).
    """
    path = Path(path)
    for s in sections:
        for cap, fig in s.figures:
            if not Path(fig).exists():
                raise InputError(f"figure {fig} for '{cap}' does not exist")
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    if meta:
        parts.append(f"<p class='meta'>{html.escape(meta)}</p>")
    parts.append("<h2>Headline numbers</h2>")
    parts.append(
        _table(
            "",
            ["stage", "metric", "value", "compared with", "target"],
            [[h.stage, h.metric, h.value, h.compared_with, h.target] for h in headlines],
        )
    )
    for s in sections:
        parts.append(f"<h2>{html.escape(s.title)}</h2>")
        if s.text:
            parts.append(f"<p>{html.escape(s.text)}</p>")
        for cap, header, rows in s.tables:
            parts.append(_table(cap, header, rows))
        for cap, fig in s.figures:
            parts.append(f"<figure>{_img(fig)}<figcaption>{html.escape(cap)}</figcaption></figure>")
    if config is not None:
        parts.append("<h2>Configuration</h2><pre><code>")
        parts.append(html.escape(json.dumps(config, indent=2, default=str)))
        parts.append("</code></pre>")
    parts.append("</body></html>")
    write_text(path, "\n".join(parts))
    return path
