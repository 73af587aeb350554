"""Progress reports (analysis.progress) and their bars (analysis.cli._progress)."""

from __future__ import annotations

import pytest

from analysis.cli._progress import Bars
from analysis.progress import GRIDDED, Stages


def test_stages_report_the_stage_now_running_and_the_end() -> None:
    seen: list[tuple[str, int, int]] = []
    stages = Stages(lambda *report: seen.append(report), ("generate", "fit", "report"))
    stages.start("generate")
    fit = stages.fit_progress()
    fit("nonparametric", 3, 10)  # before the gridding's end: not reported
    fit(GRIDDED, 1, 1)  # the pipeline's gridding is done: the fit runs
    fit("nonparametric", 4, 10)  # the fit's own reports label its stage
    fit("held-out folds", 5, 5)
    stages.start("report")
    stages.finish()
    assert seen == [
        ("generate", 0, 3),
        ("fit", 1, 3),
        ("fit (nonparametric 4/10)", 1, 3),
        ("fit (held-out folds 5/5)", 1, 3),
        ("report", 2, 3),
        ("report", 3, 3),
    ]


def test_stages_check_their_names_even_without_a_listener() -> None:
    with pytest.raises(ValueError):
        Stages(None, ("grid", "fit")).start("report")
    with pytest.raises(ValueError, match="distinct"):
        Stages(None, ("fit", "fit"))


def _lines(err: str) -> list[str]:
    return [line for line in err.replace("\r", "\n").splitlines() if line.strip()]


def test_bars_one_per_task_each_closed_when_done(capsys) -> None:
    with Bars("fit", "iteration", quiet=False) as bars:
        for it in range(4):
            bars("nonparametric", it, 10)
        bars("nonparametric", 3, 3)  # stopped early: full at 3 of 3
        bars("nonparametric", 3, 3)  # a finished task's repeat draws nothing
        bars("maxent", 0, 2)
        bars("maxent", 2, 2)
    captured = capsys.readouterr()
    lines = _lines(captured.err)
    assert captured.out == ""
    assert lines[0].startswith("fit: nonparametric:   0%") and "0/10" in lines[0]
    model = [line for line in lines if line.startswith("fit: nonparametric")]
    assert "100%" in model[-1] and "3/3" in model[-1]
    assert lines[-1].startswith("fit: maxent: 100%") and "2/2" in lines[-1]
    # drawn at its last update and at its close, no second bar for the repeat
    assert sum("fit: nonparametric: 100%" in line for line in lines) <= 2


def test_one_bar_is_relabelled_with_each_stage(capsys) -> None:
    with Bars("reproduce x", "stage", quiet=False, one_bar=True) as bars:
        bars("generate", 0, 3)
        bars("fit", 1, 3)
        bars("report", 2, 3)
    lines = _lines(capsys.readouterr().err)
    assert lines[0].startswith("reproduce x: generate:   0%")
    assert any(line.startswith("reproduce x: fit:") and "1/3" in line for line in lines)
    assert lines[-1].startswith("reproduce x: report:") and "2/3" in lines[-1]


def test_quiet_bars_and_bars_without_reports_draw_nothing(capsys) -> None:
    with Bars("fit", "iteration", quiet=True) as bars:
        bars("maxent", 1, 2)
    with Bars("fit", "iteration", quiet=False):
        pass
    assert capsys.readouterr().err == ""
