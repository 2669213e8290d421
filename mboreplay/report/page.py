"""The HTML page: one self-contained file (inline CSS, no script, no external URL).

Fragments are built by small functions that escape every text they are given; `render` puts
the sections in one document with a table of contents. Figures are linked relative to the
page (figures/NAME.png), each with links to its other formats and to the CSV behind it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from html import escape
from typing import TYPE_CHECKING, Any

from mboreplay.numbers import cell

if TYPE_CHECKING:
    from collections.abc import Sequence

CSS = """
:root { color-scheme: light; }
body { font-family: "DejaVu Sans", "Helvetica Neue", Arial, sans-serif; font-size: 15px;
  line-height: 1.45; color: #1d1d1f; background: #fff; margin: 0; }
main { max-width: 1060px; margin: 0 auto; padding: 1.2rem 1.5rem 3rem; }
h1 { font-size: 1.7rem; margin: 0.6rem 0 0.3rem; }
h2 { font-size: 1.3rem; margin: 2.2rem 0 0.6rem; padding-bottom: 0.2rem;
  border-bottom: 2px solid #d8dde6; }
h3 { font-size: 1.05rem; margin: 1.2rem 0 0.4rem; }
p, li { max-width: 62rem; }
nav ol { columns: 2; padding-left: 1.4rem; }
table { border-collapse: collapse; margin: 0.6rem 0 0.4rem; font-size: 0.88rem; }
caption { caption-side: top; text-align: left; font-weight: 600; padding: 0.2rem 0; }
th, td { border: 1px solid #cfd5de; padding: 0.25rem 0.5rem; vertical-align: top; }
th { background: #eef1f6; text-align: left; }
td.mono { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.72rem;
  word-break: break-all; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr.paper td { background: #f7f4ea; color: #5a5140; font-style: italic; }
tr.total td { font-weight: 600; }
.scroll { overflow-x: auto; }
figure { margin: 1rem 0 1.4rem; }
figure img { width: 100%; height: auto; border: 1px solid #e1e5ec; }
figcaption { font-size: 0.9rem; color: #3a3f47; }
.files { font-size: 0.85rem; color: #4b5360; }
.note { font-size: 0.88rem; color: #4b5360; }
.error { color: #8a1c1c; }
.ok { color: #1f6b35; }
code, pre { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.85rem; }
pre { background: #f5f7fa; border: 1px solid #e1e5ec; padding: 0.6rem; overflow-x: auto; }
dl { display: grid; grid-template-columns: max-content 1fr; gap: 0.2rem 1rem; }
dt { font-weight: 600; }
dd { margin: 0; }
"""


@dataclass
class Section:
    """One section of the page: an anchor, a heading and its HTML fragments."""

    anchor: str
    title: str
    parts: list[str] = field(default_factory=list)


def text(value: Any, unit: str = "text") -> str:
    """Escaped text of a value at its unit's precision (mboreplay.numbers.cell).

    None is an em dash, a bool yes or no.
    """
    return escape(cell(value, unit))


def para(content: str, cls: str | None = None) -> str:
    """A paragraph of plain text."""
    return f'<p{_cls(cls)}>{escape(content)}</p>'


def _cls(cls: str | None) -> str:
    return f' class="{cls}"' if cls else ""


def bullets(items: Sequence[str], cls: str | None = None) -> str:
    """A list of plain-text items."""
    inner = "".join(f"<li>{escape(i)}</li>" for i in items)
    return f"<ul{_cls(cls)}>{inner}</ul>"


def definitions(items: Sequence[tuple[str, str]]) -> str:
    """A definition list of (term, plain-text description)."""
    inner = "".join(f"<dt>{escape(k)}</dt><dd>{escape(v)}</dd>" for k, v in items)
    return f"<dl>{inner}</dl>"


def link(href: str, label: str) -> str:
    """A link relative to the page."""
    return f'<a href="{escape(href)}">{escape(label)}</a>'


def files_line(links: Sequence[tuple[str, str]]) -> str:
    """A line of links to the files behind a figure or table."""
    return ('<p class="files">Files: ' + ", ".join(link(h, lab) for h, lab in links)
            + "</p>")


def table(columns: Sequence[str], rows: Sequence[Sequence[Any]], *, caption: str | None = None,
          numeric: Sequence[int] = (), row_classes: Sequence[str | None] | None = None,
          mono: Sequence[int] = (), units: Sequence[str] | None = None) -> str:
    """A table of plain values (escaped).

    `numeric` columns are right-aligned, `mono` ones (hashes) small and monospaced; `units`
    (one per column, mboreplay.numbers.FORMATS) fixes each column's precision.
    """
    head = "".join(f'<th scope="col">{escape(c)}</th>' for c in columns)
    body = []
    for k, row in enumerate(rows):
        cls = row_classes[k] if row_classes else None
        cells = "".join(
            f'<td{_cls("num" if i in numeric else "mono" if i in mono else None)}>'
            f'{text(v, units[i] if units and i < len(units) else "text")}</td>'
            for i, v in enumerate(row))
        body.append(f"<tr{_cls(cls)}>{cells}</tr>")
    cap = f"<caption>{escape(caption)}</caption>" if caption else ""
    return (f'<div class="scroll"><table>{cap}<thead><tr>{head}</tr></thead>'
            f'<tbody>{"".join(body)}</tbody></table></div>')


def figure(src: str, alt: str, caption: str, panels: Sequence[str] = ()) -> str:
    """An image linked relative to the page, with its caption (and one line per panel)."""
    sub = "".join(f"<br>{escape(p)}" for p in panels)
    return (f'<figure><img src="{escape(src)}" alt="{escape(alt)}">'
            f"<figcaption>{escape(caption)}{sub}</figcaption></figure>")


def preformatted(content: str) -> str:
    """A block of preformatted text."""
    return f"<pre>{escape(content)}</pre>"


def render(title: str, subtitle: str, sections: Sequence[Section], intro: str = "") -> str:
    """The whole page: a header (title, subtitle, `intro` HTML), contents, the sections."""
    toc = "".join(f'<li><a href="#{escape(s.anchor)}">{escape(s.title)}</a></li>'
                  for s in sections)
    body = "".join(
        f'<section id="{escape(s.anchor)}"><h2>{escape(s.title)}</h2>{"".join(s.parts)}'
        "</section>" for s in sections)
    return ("<!DOCTYPE html>\n"
            '<html lang="en"><head><meta charset="utf-8">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{escape(title)}</title><style>{CSS}</style></head>"
            f"<body><main><header><h1>{escape(title)}</h1>{para(subtitle, 'note')}{intro}</header>"
            f"<nav><ol>{toc}</ol></nav>{body}</main></body></html>\n")
