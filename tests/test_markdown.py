"""analysis.markdown: GitHub Markdown tables from DataFrames."""

from __future__ import annotations

import numpy as np
import pandas as pd

from analysis.markdown import to_markdown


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
