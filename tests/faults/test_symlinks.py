"""One rule for symbolic links: bcirl never writes to or through one.

An output given as a link (``--out``, or the run folder of ``bcirl report``)
is refused with one line, whether the link dangles or not, and so is a link
inside a run or dataset where bcirl would write (a linked ``figures/``, a
linked ``.parts``). The link and whatever it points to stay as they were.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis.cli import EXIT_BAD_INPUT, main

from .conftest import GENERATE, TINY, one_line, tree, write_table

LINK_RULE = "is a symbolic link; bcirl does not write through symbolic links"


def _refused(args: list, link: Path, capsys) -> None:
    assert main([str(a) for a in args]) == EXIT_BAD_INPUT
    captured = capsys.readouterr()
    line = one_line(captured.err)
    assert line == f"bcirl: error: {link}: {LINK_RULE} (give the real path)"
    assert captured.out == ""
    assert link.is_symlink()


@pytest.fixture
def elsewhere(tmp_path) -> Path:
    """A folder outside every output, which links point into."""
    folder = tmp_path / "elsewhere"
    folder.mkdir()
    (folder / "keep.txt").write_text("mine")
    return folder


def _link(tmp_path: Path, name: str, target: Path) -> Path:
    link = tmp_path / name
    link.symlink_to(target)
    return link


@pytest.mark.parametrize("dangling", [False, True], ids=["to-a-folder", "dangling"])
@pytest.mark.parametrize("command", ["generate", "import", "fit", "reproduce"])
def test_an_output_folder_given_as_a_link_is_refused(
    tmp_path, command, dangling, elsewhere, scripted_dataset, capsys
) -> None:
    target = elsewhere / "missing" if dangling else elsewhere
    link = _link(tmp_path, "out", target)
    csv = write_table(tmp_path / "in.csv", ["e1"])
    args = {
        "generate": [*GENERATE, *TINY, "--episodes", "1", "--out", link],
        "import": ["import", "table", csv, "--out", link],
        "fit": ["fit", scripted_dataset, "--method", "maxent", "--seed", "0"]
        + ["--out", link],
        "reproduce": ["reproduce", "gridworld", "--trials", "1", "--out", link],
    }[command]
    _refused(args, link, capsys)
    assert tree(elsewhere) == ["keep.txt"]


@pytest.mark.parametrize("command", ["classify", "export"])
def test_an_output_file_given_as_a_dangling_link_is_refused(
    tmp_path, command, elsewhere, run_copy, table_dataset, capsys
) -> None:
    suffix = ".csv" if command == "classify" else ".xml"
    link = _link(tmp_path, f"out{suffix}", elsewhere / f"written{suffix}")
    args = {
        "classify": ["classify", run_copy, table_dataset, "--out", link],
        "export": ["export", "fcd", table_dataset, "--out", link],
    }[command]
    _refused(args, link, capsys)
    assert tree(elsewhere) == ["keep.txt"]


def test_a_linked_figures_folder_in_a_run_is_refused(
    run_copy, elsewhere, capsys
) -> None:
    link = _link(run_copy, "figures", elsewhere)
    before = tree(run_copy)
    _refused(["report", run_copy], link, capsys)
    assert tree(elsewhere) == ["keep.txt"]  # nothing written out of the run
    assert tree(run_copy) == before  # nor in it: no report.md, no tables/


def test_a_run_folder_given_as_a_link_is_refused(tmp_path, run_copy, capsys):
    link = _link(tmp_path, "run-link", run_copy)
    before = tree(run_copy)
    _refused(["report", link], link, capsys)
    assert tree(run_copy) == before


def test_a_linked_parts_folder_in_a_dataset_is_refused(tmp_path, elsewhere, capsys):
    out = tmp_path / "data"
    out.mkdir()
    link = _link(out, ".parts", elsewhere)
    _refused([*GENERATE, *TINY, "--episodes", "1", "--out", out], link, capsys)
    assert tree(elsewhere) == ["keep.txt"]
