"""Markdown for every report the toolkit writes: tables in, self-contained HTML out.

:func:`to_markdown` renders a DataFrame as a GitHub Markdown table (no extra
dependency). :func:`to_html` is the one Markdown -> HTML path: a report's
``report.md`` text becomes ``report.html`` with Python-Markdown (its
``tables`` extension) and every image it shows embedded as a base64
``data:`` URI, so the HTML file stands alone. Raw HTML in the Markdown is not
passed through (an episode id such as ``<b>`` shows as text).
"""

from __future__ import annotations

import base64
import html
import math
import os
import re
from pathlib import Path
from typing import Any

import markdown
import numpy as np
import pandas as pd

__all__ = ["to_html", "to_markdown"]

#: media types of the images :func:`to_html` embeds, by file suffix
IMAGE_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".svg": "image/svg+xml"}

_SRC = re.compile(r'(<img\b[^>]*?\bsrc=")([^"]*)(")')

_STYLE = """
body { font-family: sans-serif; max-width: 72rem; margin: 2rem auto;
       padding: 0 1rem; line-height: 1.45; color: #222; }
table { border-collapse: collapse; margin: 0.5rem 0 1.5rem; font-size: 0.9rem; }
th, td { border: 1px solid #ccc; padding: 0.2rem 0.5rem; }
th { background: #f2f2f2; }
img { max-width: 100%; }
code { background: #f4f4f4; padding: 0 0.2rem; }
"""


def _cell(value: Any, floatfmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float | np.floating):
        return format(float(value), floatfmt)
    return str(value).replace("|", "\\|").replace("\n", " ")


def to_markdown(table: pd.DataFrame, index: bool = True, floatfmt: str = ".4g") -> str:
    """Render a DataFrame as a GitHub Markdown table (no extra dependency).

    Args:
        table: the table; a named index becomes the first column.
        index: include the index.
        floatfmt: format of floating-point cells.
    """
    cols = [str(c) for c in table.columns]
    rows = [[_cell(v, floatfmt) for v in row] for row in table.itertuples(index=False)]
    if index:
        name = table.index.name if table.index.name is not None else ""
        cols = [str(name)] + cols
        rows = [
            [_cell(i, floatfmt)] + r for i, r in zip(table.index, rows, strict=True)
        ]
    numeric = [
        bool(len(rows)) and all(_is_number(r[k]) or r[k] == "" for r in rows)
        for k in range(len(cols))
    ]
    head = "| " + " | ".join(cols) + " |"
    rule = "| " + " | ".join("---:" if n else "---" for n in numeric) + " |"
    body = ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join([head, rule, *body])


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _embedded(src: str, folder: Path) -> str:
    """``src`` (a path relative to ``folder``) as a base64 ``data:`` URI."""
    path = html.unescape(src)
    if re.match(r"^[a-z][a-z0-9+.-]*:", path, flags=re.IGNORECASE) or os.path.isabs(
        path
    ):
        raise ValueError(f"report image {path!r} is not a path inside the report")
    file = folder / path
    kind = IMAGE_TYPES.get(file.suffix.lower())
    if kind is None:
        raise ValueError(f"report image {path!r}: not one of {', '.join(IMAGE_TYPES)}")
    if not file.is_file():
        raise ValueError(f"report image {path!r}: no file {file}")
    data = base64.b64encode(file.read_bytes()).decode("ascii")
    return f"data:{kind};base64,{data}"


def to_html(text: str, folder: str | os.PathLike, title: str) -> str:
    """A Markdown report as one self-contained HTML page.

    Args:
        text: the report's Markdown (e.g. ``report.md``'s text).
        folder: the folder its image paths are relative to.
        title: the page title.

    Returns:
        The HTML page: the rendered Markdown, tables as ``<table>``, every
        ``<img>`` with its file embedded.

    Raises:
        ValueError: an image that is not a file of :data:`IMAGE_TYPES` under
            ``folder``.
    """
    md = markdown.Markdown(extensions=["tables"], output_format="html")
    md.preprocessors.deregister("html_block")  # raw HTML shows as text
    md.inlinePatterns.deregister("html")
    body = md.convert(text)
    base = Path(folder)
    body = _SRC.sub(
        lambda m: m.group(1) + _embedded(m.group(2), base) + m.group(3), body
    )
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_STYLE}</style>\n</head>\n"
        f"<body>\n{body}\n</body>\n</html>\n"
    )
