"""Work without bound is refused with one line: a runaway pattern, a huge batch."""

from __future__ import annotations

import time

from analysis.cli import EXIT_BAD_INPUT, main
from demo_gen import batch, importers

from .conftest import GENERATE, TINY, one_line, tree

FCD = """<?xml version="1.0" encoding="UTF-8"?>
<fcd-export>
    <timestep time="0.00">
        <vehicle id="{vid}" x="10.0" y="-1.6" angle="90.0" type="t" speed="20.0"
                 pos="10.0" lane="road_0" slope="0"/>
    </timestep>
</fcd-export>
"""


def test_a_pattern_that_backtracks_without_end_is_stopped(
    tmp_path, monkeypatch, capsys
) -> None:
    monkeypatch.setattr(importers, "DEMONSTRATOR_TIMEOUT_S", 0.5)
    fcd = tmp_path / "run.xml"
    fcd.write_text(FCD.format(vid="a" * 40 + "!"))
    out = tmp_path / "data"
    start = time.monotonic()
    args = ["import", "fcd", str(fcd), "--demonstrators", "^(a|a)+$", "--out"]
    assert main([*args, str(out)]) == EXIT_BAD_INPUT
    assert time.monotonic() - start < 30  # unbounded, it would run for ever
    line = one_line(capsys.readouterr().err)
    assert line.startswith(
        "bcirl: error: --demonstrators: the pattern took too long (over 0.5 s"
    ), line
    assert tree(tmp_path) == ["run.xml"]


def test_a_batch_above_the_documented_limit_is_refused_at_once(tmp_path, capsys):
    out = tmp_path / "data"
    args = [*GENERATE, *TINY, "--episodes", "100000000", "--out", str(out)]
    start = time.monotonic()
    assert main(args) == EXIT_BAD_INPUT
    assert time.monotonic() - start < 10
    captured = capsys.readouterr()
    assert one_line(captured.err) == (
        f"bcirl: error: episodes must be at most {batch.MAX_EPISODES_PER_STYLE} "
        "per style, got 100000000"
    )
    assert captured.out == ""
    assert not out.exists()
