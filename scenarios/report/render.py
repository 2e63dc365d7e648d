"""A report document (sections of paragraphs, tables, images) and its two renderings: Markdown and one
self-contained HTML file (PNGs embedded as base64 data URIs, inline CSS, no external resource)."""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Table:
    """A table; ``bold[r][c]`` marks the best cells (data cells only, no header)."""

    header: list[str]
    rows: list[list[str]]
    bold: list[list[bool]] | None = None


@dataclass
class Image:
    """A PNG beside the report (``file`` is its name in the output directory)."""

    file: str
    alt: str


@dataclass
class Video:
    """An MP4 beside the report (``file`` relative to the output directory), embedded in the HTML or linked
    (``to_html``'s ``inline_video_bytes``)."""

    file: str
    alt: str


@dataclass
class Code:
    """Preformatted text (a JSON protocol, a command)."""

    text: str
    language: str = ""


@dataclass
class Section:
    title: str
    blocks: list = field(default_factory=list)


def _md_cell(text: str, bold: bool) -> str:
    text = text.replace("|", "\\|")
    return f"**{text}**" if bold and text.strip() else text


def to_markdown(title: str, sections: list[Section]) -> str:
    """Markdown with pipe tables and images linked by file name."""
    out = [f"# {title}", ""]
    for section in sections:
        out += [f"## {section.title}", ""]
        for block in section.blocks:
            if isinstance(block, str):
                out += [block, ""]
            elif isinstance(block, Table):
                bold = block.bold or [[False] * len(r) for r in block.rows]
                out.append("| " + " | ".join(block.header) + " |")
                out.append("|" + "|".join([":---"] + ["---:"] * (len(block.header) - 1)) + "|")
                for row, marks in zip(block.rows, bold):
                    out.append("| " + " | ".join(_md_cell(c, b) for c, b in zip(row, marks)) + " |")
                out.append("")
            elif isinstance(block, Image):
                out += [f"![{block.alt}]({block.file})", ""]
            elif isinstance(block, Video):
                out += [f"[▶ {block.alt}]({block.file})", ""]
            elif isinstance(block, Code):
                out += [f"```{block.language}", block.text.rstrip("\n"), "```", ""]
    return "\n".join(out).rstrip() + "\n"


def _inline(text: str) -> str:
    """Escape, then render the two inline marks the report uses: `code` and **bold**."""
    text = html.escape(text)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", text)


CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1120px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.45}
h1{font-size:1.5em;border-bottom:2px solid #ddd;padding-bottom:.3em}h2{font-size:1.2em;margin-top:1.8em}
table{border-collapse:collapse;margin:.6em 0 1.2em;font-size:.88em}
th,td{border:1px solid #ccc;padding:.3em .6em;text-align:right}th{background:#f2f2f2}
td:first-child,th:first-child{text-align:left}img{max-width:100%;border:1px solid #eee}
code{background:#f5f5f5;padding:0 .25em;border-radius:3px}pre{background:#f7f7f7;padding:.8em;overflow:auto;
font-size:.85em}blockquote{border-left:4px solid #e0a000;background:#fff8e6;margin:1em 0;padding:.5em 1em}
"""


INLINE_VIDEO_BYTES = 4 * 2 ** 20  # videos embedded in the HTML up to this total; the others are linked files


def to_html(title: str, sections: list[Section], image_dir: Path, inline_video_bytes: int = INLINE_VIDEO_BYTES) -> str:
    """One HTML file with every image embedded (``image_dir`` holds the PNGs and videos).

    Videos are embedded in order while their total stays within ``inline_video_bytes`` (the report stays one
    file for a few videos); later ones play from their file beside the report (``src`` relative to it), so a sweep
    with many long videos does not make a report of tens of megabytes that repeats them.
    """
    inlined = 0
    out = ["<!DOCTYPE html>", "<html lang=\"en\"><head><meta charset=\"utf-8\">",
           f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>", f"<h1>{html.escape(title)}</h1>"]
    for section in sections:
        out.append(f"<h2>{html.escape(section.title)}</h2>")
        for block in section.blocks:
            if isinstance(block, str):
                if block.startswith("> "):
                    out.append(f"<blockquote>{_inline(block[2:])}</blockquote>")
                elif block.startswith("- "):
                    items = [line[2:] for line in block.splitlines() if line.startswith("- ")]
                    out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in items) + "</ul>")
                else:
                    out.append(f"<p>{_inline(block)}</p>")
            elif isinstance(block, Table):
                bold = block.bold or [[False] * len(r) for r in block.rows]
                head = "".join(f"<th>{_inline(h)}</th>" for h in block.header)
                body = "".join("<tr>" + "".join(f"<td>{'<b>' if b else ''}{_inline(c)}{'</b>' if b else ''}</td>"
                                                for c, b in zip(row, marks)) + "</tr>"
                               for row, marks in zip(block.rows, bold))
                out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
            elif isinstance(block, Image):
                data = base64.b64encode((image_dir / block.file).read_bytes()).decode("ascii")
                out.append(f"<figure><img alt=\"{html.escape(block.alt)}\" src=\"data:image/png;base64,{data}\">"
                           f"<figcaption>{_inline(block.alt)}</figcaption></figure>")
            elif isinstance(block, Video):
                raw = (image_dir / block.file).read_bytes()
                if inlined + len(raw) <= inline_video_bytes:
                    inlined += len(raw)
                    src = "data:video/mp4;base64," + base64.b64encode(raw).decode("ascii")
                else:
                    src = html.escape(block.file)
                out.append(f"<figure><video controls muted playsinline width=\"960\" src=\"{src}\"></video>"
                           f"<figcaption>{_inline(block.alt)} (<a href=\"{html.escape(block.file)}\">file</a>)"
                           "</figcaption></figure>")
            elif isinstance(block, Code):
                out.append(f"<pre>{html.escape(block.text)}</pre>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
