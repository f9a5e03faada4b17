"""A tiny document model rendered both as Markdown and as one self-contained HTML page.

The report is a list of blocks (headings, paragraphs, tables, figures, code); :func:`to_markdown`
and :func:`to_html` render the same blocks, so the two files always say the same thing. In the
HTML the PNG figures are embedded as data URIs (the page shows every figure on its own); links to
other files (SVG, CSV, the animation) are relative to the report folder.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Heading:
    """A section title (``level`` 1-3)."""

    text: str
    level: int = 2


@dataclass(frozen=True)
class Paragraph:
    """Text with inline ``code`` and ``[label](relative/link)`` markup only."""

    text: str


@dataclass(frozen=True)
class Bullets:
    """A bullet list of inline-markup items."""

    items: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    """A table of already formatted cells; ``link`` is an optional CSV with the full numbers."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    link: str = ""


@dataclass(frozen=True)
class Image:
    """A figure (PNG, or a GIF animation) shown, other formats linked."""

    title: str
    caption: str
    png: str
    others: tuple[str, ...] = ()


@dataclass(frozen=True)
class Code:
    """A verbatim block (e.g. the study spec)."""

    text: str
    language: str = ""


Block = Heading | Paragraph | Bullets | Table | Image | Code

_LINK = re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)")
_CODE = re.compile(r"`([^`]+)`")


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def to_markdown(blocks: Sequence[Block]) -> str:
    """The blocks as GitHub-flavoured Markdown."""
    out: list[str] = []
    for block in blocks:
        if isinstance(block, Heading):
            out.append(f"{'#' * block.level} {block.text}")
        elif isinstance(block, Paragraph):
            out.append(block.text)
        elif isinstance(block, Bullets):
            out.append("\n".join(f"- {item}" for item in block.items))
        elif isinstance(block, Table):
            lines = ["| " + " | ".join(_md_cell(h) for h in block.header) + " |"]
            lines.append("|" + "|".join("---" for _ in block.header) + "|")
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in block.rows]
            if block.link:
                lines.append(f"\n[CSV]({block.link})")
            out.append("\n".join(lines))
        elif isinstance(block, Image):
            links = " ".join(f"[{Path(o).suffix[1:].upper()}]({o})" for o in block.others)
            out.append(f"![{block.title}]({block.png})\n\n*{block.caption}* {links}".rstrip())
        elif isinstance(block, Code):
            out.append(f"```{block.language}\n{block.text.rstrip()}\n```")
    return "\n\n".join(out) + "\n"


def _inline_html(text: str) -> str:
    parts: list[str] = []
    pos = 0
    for m in _LINK.finditer(text):
        parts.append(_code_html(text[pos : m.start()]))
        parts.append(f'<a href="{html.escape(m.group(2), quote=True)}">{_code_html(m.group(1))}</a>')
        pos = m.end()
    parts.append(_code_html(text[pos:]))
    return "".join(parts)


def _code_html(text: str) -> str:
    out, pos = [], 0
    for m in _CODE.finditer(text):
        out.append(html.escape(text[pos : m.start()]))
        out.append(f"<code>{html.escape(m.group(1))}</code>")
        pos = m.end()
    out.append(html.escape(text[pos:]))
    return "".join(out).replace("**", "")


_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; }
img { max-width: 100%; }
figure { margin: 1.5em 0; }
figcaption { font-size: 0.9em; color: #444; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
"""


def to_html(blocks: Sequence[Block], title: str, base: Path) -> str:
    """The blocks as one HTML page; PNGs under ``base`` are embedded, other links stay relative."""
    body: list[str] = []
    for block in blocks:
        if isinstance(block, Heading):
            body.append(f"<h{block.level}>{html.escape(block.text)}</h{block.level}>")
        elif isinstance(block, Paragraph):
            body.append(f"<p>{_inline_html(block.text)}</p>")
        elif isinstance(block, Bullets):
            body.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in block.items) + "</ul>")
        elif isinstance(block, Table):
            head = "".join(f"<th>{html.escape(h)}</th>" for h in block.header)
            rows = "".join(
                "<tr>" + "".join(f"<td>{_inline_html(c)}</td>" for c in r) + "</tr>" for r in block.rows
            )
            link = f'<p><a href="{html.escape(block.link, quote=True)}">CSV</a></p>' if block.link else ""
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>{link}")
        elif isinstance(block, Image):
            if block.png.endswith(".png"):
                data = base64.b64encode((base / block.png).read_bytes()).decode("ascii")
                src = f"data:image/png;base64,{data}"
            else:  # animations stay files next to the page (too large to embed)
                src = html.escape(block.png, quote=True)
            links = " ".join(
                f'<a href="{html.escape(o, quote=True)}">{Path(o).suffix[1:].upper()}</a>'
                for o in block.others
            )
            body.append(
                f'<figure><img alt="{html.escape(block.title, quote=True)}" src="{src}">'
                f"<figcaption><b>{html.escape(block.title)}.</b> {_inline_html(block.caption)} {links}"
                "</figcaption></figure>"
            )
        elif isinstance(block, Code):
            body.append(f"<pre><code>{html.escape(block.text)}</code></pre>")
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )


def referenced_files(page: str) -> list[str]:
    """Relative ``href``/``src`` targets of an HTML page (data URIs and absolute URLs excluded)."""
    targets = re.findall(r'(?:href|src)="([^"]+)"', page)
    return [html.unescape(t) for t in targets if not re.match(r"^(data:|[a-z]+://|#|mailto:)", t)]
