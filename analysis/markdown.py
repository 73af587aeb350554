"""GitHub Markdown tables from DataFrames, for every report the toolkit writes."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["to_markdown"]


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
