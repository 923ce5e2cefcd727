"""The reproduction report's document model (headings, paragraphs, bullets, tables, images of
inline text, links, code and bold) and its rendering as Markdown and as a standalone HTML page."""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Link:
    """An inline link."""

    text: str
    href: str


@dataclass(frozen=True)
class Code:
    """Inline code."""

    text: str


@dataclass(frozen=True)
class Strong:
    """Bold text; ``cls`` is the HTML class (verdict colours)."""

    text: str
    cls: str = ""


Inline = str | Link | Code | Strong
Cell = Inline | list[Inline]


@dataclass(frozen=True)
class Heading:
    """A heading of ``level`` 1-3."""

    level: int
    text: str


@dataclass(frozen=True)
class Para:
    """A paragraph."""

    parts: list[Inline]


@dataclass(frozen=True)
class Bullets:
    """A bullet list; each item is a list of inlines."""

    items: list[list[Inline]]


@dataclass(frozen=True)
class Table:
    """A table of inline cells."""

    header: list[str]
    rows: list[list[Cell]]


@dataclass(frozen=True)
class Image:
    """A figure with its caption."""

    src: str
    caption: str


Block = Heading | Para | Bullets | Table | Image


def _parts(cell: Cell) -> list[Inline]:
    return cell if isinstance(cell, list) else [cell]


def _md_inline(parts: Sequence[Inline]) -> str:
    out = []
    for p in parts:
        if isinstance(p, Link):
            out.append(f"[{p.text}]({p.href})")
        elif isinstance(p, Code):
            out.append(f"`{p.text}`")
        elif isinstance(p, Strong):
            out.append(f"**{p.text}**")
        else:
            out.append(p)
    return "".join(out)


def to_markdown(blocks: Sequence[Block]) -> str:
    """The report as Markdown."""
    lines: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            lines += ["#" * b.level + " " + b.text, ""]
        elif isinstance(b, Para):
            lines += [_md_inline(b.parts), ""]
        elif isinstance(b, Bullets):
            lines += [f"- {_md_inline(item)}" for item in b.items] + [""]
        elif isinstance(b, Table):
            lines.append("| " + " | ".join(b.header) + " |")
            lines.append("| " + " | ".join("---" for _ in b.header) + " |")
            for row in b.rows:
                lines.append("| " + " | ".join(_md_inline(_parts(c)).replace("|", "\\|") for c in row) + " |")
            lines.append("")
        elif isinstance(b, Image):
            lines += [f"![{b.caption}]({b.src})", "", f"*{b.caption}*", ""]
    return "\n".join(lines)


def _html_inline(parts: Sequence[Inline]) -> str:
    out = []
    for p in parts:
        if isinstance(p, Link):
            out.append(f'<a href="{html.escape(p.href)}">{html.escape(p.text)}</a>')
        elif isinstance(p, Code):
            out.append(f"<code>{html.escape(p.text)}</code>")
        elif isinstance(p, Strong):
            cls = f' class="{html.escape(p.cls)}"' if p.cls else ""
            out.append(f"<strong{cls}>{html.escape(p.text)}</strong>")
        else:
            out.append(html.escape(p))
    return "".join(out)


CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; line-height: 1.45; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; }
img { max-width: 100%; border: 1px solid #ddd; }
figure { margin: 1.5em 0; }
figcaption { font-style: italic; color: #444; }
.reproduced { color: #116611; } .partly { color: #aa6600; } .not-reproduced { color: #b00020; } .not-checked { color: #666; }
code { background: #f5f5f5; padding: 0 0.2em; }
"""


def to_html(blocks: Sequence[Block], title: str) -> str:
    """The report as a standalone HTML page (figures linked, not embedded)."""
    body: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            body.append(f"<h{b.level}>{html.escape(b.text)}</h{b.level}>")
        elif isinstance(b, Para):
            body.append(f"<p>{_html_inline(b.parts)}</p>")
        elif isinstance(b, Bullets):
            body.append("<ul>" + "".join(f"<li>{_html_inline(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            head = "".join(f"<th>{html.escape(h)}</th>" for h in b.header)
            rows = "".join(
                "<tr>" + "".join(f"<td>{_html_inline(_parts(c))}</td>" for c in row) + "</tr>" for row in b.rows
            )
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif isinstance(b, Image):
            src = html.escape(b.src)
            body.append(
                f'<figure><a href="{src}"><img src="{src}" alt="{html.escape(b.caption)}"></a>'
                f"<figcaption>{html.escape(b.caption)}</figcaption></figure>"
            )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )
