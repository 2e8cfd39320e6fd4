"""A self-contained HTML report: sections of text, tables and embedded PNG figures."""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; color: #222; }
h1 { border-bottom: 2px solid #446; } h2 { color: #335; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 3px 8px; text-align: left; }
th { background: #eef; } img { max-width: 100%; border: 1px solid #ddd; margin: 0.4em 0; }
.note { color: #555; font-size: 0.9em; } code { background: #f4f4f4; padding: 0 3px; }
"""


@dataclass
class Section:
    """One report section: a title, paragraphs, tables and figures, in that order."""

    title: str
    paragraphs: list[str] = field(default_factory=list)
    tables: list[tuple[Sequence[str], Sequence[Sequence[object]]]] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)


def _cell(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def render(title: str, sections: Sequence[Section]) -> str:
    """The HTML text of a report; figures are embedded as base64 PNG."""
    out = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
        f"</title><style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"
    ]
    for s in sections:
        out.append(f"<h2>{html.escape(s.title)}</h2>")
        out += [f"<p>{html.escape(p)}</p>" for p in s.paragraphs]
        for headers, rows in s.tables:
            out.append(
                "<table><tr>"
                + "".join(f"<th>{html.escape(str(h))}</th>" for h in headers)
                + "</tr>"
            )
            out += ["<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in r) + "</tr>" for r in rows]
            out.append("</table>")
        for fig in s.figures:
            if fig.is_file():
                data = base64.b64encode(fig.read_bytes()).decode("ascii")
                out.append(
                    f"<div><img alt='{html.escape(fig.name)}' "
                    f"src='data:image/png;base64,{data}'></div>"
                )
    out.append("</body></html>")
    return "\n".join(out)
