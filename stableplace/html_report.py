"""Self-contained HTML reports: one file, every image embedded as a data URI.

A report is a title and a list of sections; a section holds paragraphs, tables and
figures. Nothing is fetched when the file is opened (no scripts, no style sheets, no
external images), so it can be mailed or archived as it is.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path

from stableplace.io import write_text_atomic

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 70em; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
figure { display: inline-block; margin: 0.4em; text-align: center; vertical-align: top; }
figure img { max-width: 360px; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; max-width: 360px; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
td, th { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th { background: #f3f3f3; } td:first-child, th:first-child { text-align: left; }
.ok { color: #186a1e; font-weight: bold; } .bad { color: #a31515; font-weight: bold; }
"""


#: Image types a report embeds, by file suffix (an animated GIF or WebP plays as it is).
IMAGE_TYPES = {".png": "image/png", ".gif": "image/gif", ".webp": "image/webp",
               ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}


def image_data_uri(path: Path) -> str:
    """The file as a ``data:`` URI, its MIME type from its suffix (:data:`IMAGE_TYPES`)."""
    path = Path(path)
    mime = IMAGE_TYPES.get(path.suffix.lower())
    if mime is None:
        raise ValueError(f"{path.name}: not an image type a report embeds "
                         f"({', '.join(IMAGE_TYPES)})")
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f"data:{mime};base64,{data}"


@dataclass
class Section:
    title: str
    parts: list[str] = field(default_factory=list)
    section_id: str = ""

    def paragraph(self, text: str, css: str = "") -> Section:
        klass = f' class="{css}"' if css else ""
        self.parts.append(f"<p{klass}>{html.escape(text)}</p>")
        return self

    def table(self, header: list[str], rows: list[list]) -> Section:
        head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
        body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) +
                       "</tr>" for row in rows)
        self.parts.append(f"<table><tr>{head}</tr>{body}</table>")
        return self

    def figure(self, image: Path, caption: str, alt: str = "") -> Section:
        self.parts.append(f'<figure><img src="{image_data_uri(image)}" '
                          f'alt="{html.escape(alt or caption)}">'
                          f"<figcaption>{html.escape(caption)}</figcaption></figure>")
        return self


@dataclass
class HtmlReport:
    title: str
    sections: list[Section] = field(default_factory=list)

    def section(self, title: str, section_id: str = "") -> Section:
        section = Section(title, section_id=section_id or title.lower().replace(" ", "-"))
        self.sections.append(section)
        return section

    def render(self) -> str:
        body = "".join(f'<section id="{html.escape(s.section_id)}"><h2>{html.escape(s.title)}'
                       f"</h2>{''.join(s.parts)}</section>" for s in self.sections)
        return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
                f"<title>{html.escape(self.title)}</title><style>{_STYLE}</style></head>"
                f"<body><h1>{html.escape(self.title)}</h1>{body}</body></html>\n")

    def write(self, path: Path) -> Path:
        """Write atomically (a reader never sees half a report)."""
        path = Path(path)
        write_text_atomic(path, self.render())
        return path
