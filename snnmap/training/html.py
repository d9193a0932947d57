"""One self-contained HTML page of tables and figures (the sweep summary's ``summary.html``).

The page needs nothing but itself: the style is inline, every figure is a PNG inlined as a
``data:`` URI, there is no script and no reference to any other file or to the network, so
it opens the same from a mail attachment, a CI artefact or a laptop offline. Tables are
:meth:`pandas.DataFrame.to_html` with escaped cells, numbers to four significant digits
(large ones with thousands separators), missing values blank.
"""

from __future__ import annotations

import base64
import html
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd

from snnmap.atomic import atomic_write

STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto; max-width: 1400px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 2em; border-bottom: 1px solid #ccc; }
p.note { color: #555; font-size: 0.9em; max-width: 70em; }
table { border-collapse: collapse; font-size: 0.8em; margin: 0.5em 0; display: block; overflow-x: auto; }
th, td { border: 1px solid #ddd; padding: 2px 6px; text-align: right; white-space: nowrap; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
figure { margin: 1em 0; } figcaption { color: #555; font-size: 0.9em; }
img { max-width: 100%; height: auto; border: 1px solid #eee; }
"""


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        if value.is_integer() and abs(value) < 2**53:
            return f"{int(value):,}"
        return f"{value:,.0f}" if abs(value) >= 1e4 else f"{value:.4g}"
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}"
    return str(value)


def table_html(frame: pd.DataFrame) -> str:
    """``frame`` as an escaped HTML table with numbers formatted for reading."""
    shown = frame.astype(object).map(_cell)
    return shown.to_html(index=False, escape=True, border=0, na_rep="")


def image_html(path: str | os.PathLike, caption: str) -> str:
    """A PNG file as an ``<img>`` with the image inlined (base64 ``data:`` URI) and a caption."""
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    alt = html.escape(caption, quote=True)
    return f'<figure><img alt="{alt}" src="data:image/png;base64,{data}"><figcaption>{html.escape(caption)}</figcaption></figure>'


def page(title: str, sections: Sequence[tuple[str, str, pd.DataFrame]], figures: Mapping[str, str | os.PathLike]) -> str:
    """The HTML text: ``title``, each ``(heading, note, table)`` section, then every figure (caption: its name)."""
    body = [f"<h1>{html.escape(title)}</h1>"]
    for heading, note, frame in sections:
        body.append(f"<h2>{html.escape(heading)}</h2>")
        if note:
            body.append(f'<p class="note">{html.escape(note)}</p>')
        body.append(table_html(frame) if len(frame) else "<p>(none)</p>")
    if figures:
        body.append("<h2>Figures</h2>")
        body.extend(image_html(path, name.replace("_", " ")) for name, path in figures.items())
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n" + "\n".join(body) + "\n</body>\n</html>\n")


def write_page(path: str | os.PathLike, title: str, sections: Sequence[tuple[str, str, pd.DataFrame]],
               figures: Mapping[str, str | os.PathLike]) -> Path:
    """Write :func:`page` to ``path`` atomically; return ``path``."""
    text = page(title, sections, figures)
    atomic_write(path, lambda h: h.write(text), mode="w")
    return Path(path)
