"""analysis.markdown: GitHub Markdown tables from DataFrames; self-contained HTML."""

from __future__ import annotations

import base64
import re

import numpy as np
import pandas as pd
import pytest

from analysis.markdown import to_html, to_markdown


def test_to_markdown_renders_a_table() -> None:
    table = pd.DataFrame(
        {"a": [1.5, np.nan], "b": ["x|y", "z"]}, index=pd.Index([3, 4], name="k")
    )
    lines = to_markdown(table).splitlines()
    assert lines[0] == "| k | a | b |"
    assert lines[1] == "| ---: | ---: | --- |"
    assert lines[2] == "| 3 | 1.5 | x\\|y |"
    assert lines[3] == "| 4 |  | z |"


def test_to_markdown_without_index_and_float_format() -> None:
    table = pd.DataFrame({"p": [0.123456, 1.0]})
    lines = to_markdown(table, index=False, floatfmt=".3f").splitlines()
    assert lines == ["| p |", "| ---: |", "| 0.123 |", "| 1.000 |"]


def test_to_html_embeds_the_images_and_shows_raw_html_as_text(tmp_path) -> None:
    (tmp_path / "figures").mkdir()
    png = b"\x89PNG\r\n\x1a\n not really a picture"
    (tmp_path / "figures" / "a.png").write_bytes(png)
    table = to_markdown(pd.DataFrame({"episode": ["<b>x</b>"], "n": [2]}), index=False)
    text = f"# Report\n\n- id `a<b>`\n\n{table}\n\n![the figure](figures/a.png)\n"
    page = to_html(text, tmp_path, "A & B")
    assert page.startswith("<!DOCTYPE html>") and "<title>A &amp; B</title>" in page
    (src,) = re.findall(r'<img alt="the figure" src="([^"]*)"', page)
    assert base64.b64decode(src.removeprefix("data:image/png;base64,")) == png
    assert "<td>&lt;b&gt;x&lt;/b&gt;</td>" in page and "<b>" not in page
    assert '<td style="text-align: right;">2</td>' in page
    assert "<code>a&lt;b&gt;</code>" in page
    for bad, message in (
        ("figures/missing.png", "no file"),
        ("/etc/x.png", "not a path inside"),
        ("https://example.org/x.png", "not a path inside"),
        ("figures/a.gif", "not one of"),
    ):
        with pytest.raises(ValueError, match=message):
            to_html(f"![x]({bad})\n", tmp_path, "t")
