"""The report's document: blocks (:class:`Heading`, :class:`Paragraph`, :class:`Table`,
:class:`Image`) built once per page and rendered twice, to one self-contained HTML file
(:func:`render_html`: figures embedded as ``data:`` URIs, inline CSS, no scripts, readable on
a narrow screen) and to Markdown (:func:`render_markdown`). Nothing about a run is computed
here.
"""

from __future__ import annotations

import base64
import html
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Union

import numpy as np

MAX_TABLE_ROWS = 200
"""Longer tables (events, voltage knots, runs) are cut here, with a note saying how many
rows were left out."""

MIN_IMAGE_SCALE = 0.71
"""The narrowest a figure is shown, as a fraction of its pixel width. The smallest text of
the figures is matplotlib's ``small`` (8.33 pt, legends) at 110 dpi, 12.7 px in the PNG;
at 0.71 of the PNG's width it is still 9 CSS px. A screen narrower than that scrolls the
figure sideways in its frame instead of shrinking its text to 5 px."""

_MIME = {".png": "image/png", ".gif": "image/gif"}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
"""The first 8 bytes of every PNG file."""


@dataclass(frozen=True)
class Heading:
    """A heading of ``level`` 1 (the page's title) to 3, with an HTML ``id`` if ``anchor``."""

    text: str
    level: int = 2
    anchor: str = ""


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of plain text (escaped for HTML)."""

    text: str


@dataclass(frozen=True)
class Table:
    """A table of text cells. ``numeric`` marks the columns to right-align; ``row_data``
    (one mapping per row, optional) becomes ``data-*`` attributes of the HTML rows, so
    that programs can read exact values (``repr`` of floats) out of the page."""

    anchor: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    numeric: tuple[int, ...] = ()
    row_data: tuple[Mapping[str, str], ...] = ()
    note: str = ""


@dataclass(frozen=True)
class Image:
    """A figure of the folder, embedded in the HTML page and linked from the Markdown."""

    file: str
    """File name in the run folder."""
    alt: str
    """The alternative text."""
    caption: str = ""
    """The caption shown under the figure."""


Block = Union[Heading, Paragraph, Table, Image]


@dataclass(frozen=True)
class Page:
    """What a page builder (:data:`REPORT_KINDS`) makes of a folder."""

    blocks: tuple[Block, ...]
    figures: tuple[Path, ...] = ()
    """The figures it drew into the folder."""


def fmt(value: Any) -> str:
    """A cell: floats with 6 significant digits, None as 'n/a'."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return "n/a" if not math.isfinite(value) else f"{float(value):.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(fmt(v) for v in value) + "]"
    return str(value)


def cut_rows(rows: list[tuple[str, ...]], what: str) -> tuple[tuple[tuple[str, ...], ...], str]:
    """The first :data:`MAX_TABLE_ROWS` rows, and the note that says so.

    Parameters
    ----------
    rows : list of tuple of str
        A table's rows.
    what : str
        What a row is, plural (``"events"``), for the note.

    Returns
    -------
    (tuple, str)
        The rows kept, and ``""`` when all are kept, else ``"First N of M <what> shown."``.
    """
    if len(rows) <= MAX_TABLE_ROWS:
        return tuple(rows), ""
    return tuple(rows[:MAX_TABLE_ROWS]), f"First {MAX_TABLE_ROWS} of {len(rows)} {what} shown."


def figure_blocks(figures: Sequence[tuple[str, str, str]], have: set[str]) -> list[Block]:
    """The "Figures" section: a heading, then each figure that the folder has, under its
    title.

    Parameters
    ----------
    figures : sequence of (file, title, caption)
        The figures a page can show, in order.
    have : set of str
        The files present in the folder.

    Returns
    -------
    list
        A :class:`Heading`, then a :class:`Heading` and an :class:`Image` per figure shown.
    """
    blocks: list[Block] = [Heading("Figures", anchor="figures-section")]
    for name, title, caption in figures:
        if name in have:
            blocks += [Heading(title, level=3), Image(name, title, caption)]
    return blocks


def is_png(path: Path) -> bool:
    """Whether ``path`` is a readable file that starts as a PNG does (:data:`PNG_MAGIC`)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == PNG_MAGIC
    except OSError:
        return False


# ---- HTML ---------------------------------------------------------------------------

NARROW_SCREEN_PX = 640
"""Below this viewport width [CSS px] the page tightens its margins, cells and fonts."""

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif;
       max-width: 980px; margin: 2em auto; padding: 0 1em; color: #1b1b1b; line-height: 1.45; }
h1 { font-size: 1.6em; border-bottom: 2px solid #888; padding-bottom: .2em; }
h2 { font-size: 1.3em; margin-top: 1.8em; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.05em; margin-top: 1.3em; }
nav { font-size: .92em; }
nav a { margin-right: .9em; display: inline-block; }
div.scroll { max-width: 100%; overflow-x: auto; }
table { border-collapse: collapse; margin: .6em 0 1em 0; font-size: .92em; }
th, td { border: 1px solid #c8c8c8; padding: .25em .6em; text-align: left; vertical-align: top; }
td { overflow-wrap: anywhere; }
th { background: #eef0f3; }
tr:nth-child(even) td { background: #fafafa; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; overflow-wrap: normal; }
p.note { font-size: .88em; color: #555; margin-top: -.6em; }
figure { margin: .5em 0 1.5em 0; max-width: 100%; overflow-x: auto; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: .9em; color: #444; }
code { font-family: ui-monospace, Menlo, Consolas, monospace; }
@media (max-width: %(narrow)dpx) {
  body { margin: .8em auto; padding: 0 .5em; }
  h1 { font-size: 1.3em; }
  h2 { font-size: 1.15em; }
  table { font-size: .84em; }
  th, td { padding: .2em .35em; }
}
""".replace("%(narrow)d", str(NARROW_SCREEN_PX))


def image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) [px] of a PNG (its IHDR) or a GIF (its screen descriptor), else None."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(26)
    except OSError:
        return None
    if head[:8] == PNG_MAGIC and head[12:16] == b"IHDR":
        return struct.unpack(">II", head[16:24])
    if head[:6] in (b"GIF87a", b"GIF89a"):
        return struct.unpack("<HH", head[6:10])
    return None


def _data_uri(path: Path) -> str:
    """The file as a ``data:`` URI (base64), for an image embedded in the HTML page."""
    mime = _MIME[path.suffix.lower()]
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def render_html(blocks: Sequence[Block], folder: Path) -> str:
    """One self-contained HTML page; the images are read from ``folder`` and embedded."""
    esc = html.escape
    title = next((b.text for b in blocks if isinstance(b, Heading) and b.level == 1), "gaussopt report")
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(title)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
    ]
    nav = [b for b in blocks if isinstance(b, Heading) and b.level == 2 and b.anchor]
    for b in blocks:
        if isinstance(b, Heading):
            anchor = f' id="{esc(b.anchor)}"' if b.anchor else ""
            out.append(f"<h{b.level}{anchor}>{esc(b.text)}</h{b.level}>")
            if b.level == 1 and nav:
                links = " ".join(f'<a href="#{esc(h.anchor)}">{esc(h.text)}</a>' for h in nav)
                out.append(f"<nav>{links}</nav>")
        elif isinstance(b, Paragraph):
            out.append(f"<p>{esc(b.text)}</p>")
        elif isinstance(b, Table):
            out.append(f'<div class="scroll"><table id="{esc(b.anchor)}">')
            out.append("<thead><tr>" + "".join(f"<th>{esc(h)}</th>" for h in b.header) + "</tr></thead>")
            out.append("<tbody>")
            for k, row in enumerate(b.rows):
                attrs = ""
                if k < len(b.row_data):
                    attrs = "".join(f' data-{esc(n)}="{esc(v)}"' for n, v in b.row_data[k].items())
                cells = "".join(
                    f'<td class="num">{esc(c)}</td>' if j in b.numeric else f"<td>{esc(c)}</td>"
                    for j, c in enumerate(row)
                )
                out.append(f"<tr{attrs}>{cells}</tr>")
            out.append("</tbody></table></div>")
            if b.note:
                out.append(f'<p class="note">{esc(b.note)}</p>')
        elif isinstance(b, Image):
            size = image_size(folder / b.file)
            style = f' style="min-width: {math.ceil(MIN_IMAGE_SCALE * size[0])}px"' if size else ""
            dims = f' width="{size[0]}" height="{size[1]}"' if size else ""
            out.append("<figure>")
            out.append(f'<img src="{_data_uri(folder / b.file)}" alt="{esc(b.alt)}"{dims}{style}>')
            if b.caption:
                out.append(f"<figcaption>{esc(b.caption)} ({esc(b.file)})</figcaption>")
            out.append("</figure>")
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


# ---- Markdown -----------------------------------------------------------------------


def _md_cell(text: str) -> str:
    """``text`` escaped for a Markdown table cell, on one line."""
    return (text.replace("\\", "\\\\").replace("|", "\\|").replace("<", "&lt;")
            .replace("*", "\\*").replace("\n", " "))


def render_markdown(blocks: Sequence[Block]) -> str:
    """The page as Markdown; images are referred to by their relative file names."""
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out += ["#" * b.level + " " + _md_cell(b.text), ""]
        elif isinstance(b, Paragraph):
            out += [_md_cell(b.text), ""]
        elif isinstance(b, Table):
            align = ["---:" if j in b.numeric else "---" for j in range(len(b.header))]
            out.append("| " + " | ".join(_md_cell(h) for h in b.header) + " |")
            out.append("| " + " | ".join(align) + " |")
            out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in b.rows]
            out.append("")
            if b.note:
                out += [f"*{_md_cell(b.note)}*", ""]
        elif isinstance(b, Image):
            out += [f"![{_md_cell(b.alt)}]({b.file})", ""]
            if b.caption:
                out += [_md_cell(b.caption), ""]
    return "\n".join(out).rstrip("\n") + "\n"
