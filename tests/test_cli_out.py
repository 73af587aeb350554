"""One ``--out`` rule for every command (bcirl.driving.atomic.check_new_output).

A folder output may be absent (its folders are created) or an empty folder;
a file output must be absent (its folders are created). Anything else there
is refused before the work, with the same one line, and left as it was.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from analysis.cli import main
from bcirl.driving.dataset import write_dataset

#: a tiny SUMO batch: one episode on a short road
GENERATE = ["generate", "--styles", "aggressive", "--episodes", "1", "-q"]
GENERATE += ["--course-length", "150", "--vehicles", "2", "--time-limit", "20"]
#: a tiny gridworld reproduction: one trial of the paper's algorithm
GRIDWORLD = ["reproduce", "gridworld", "-q", "--trials", "1", "--max-iter", "1"]
GRIDWORLD += ["--methods", "bcirl-paper", "--settings", "paper", "--horizon", "5"]


@pytest.fixture
def inputs(tmp_path, road_dataset, road_manifest):
    """A dataset folder of four 3 s episodes and the same data as a CSV table."""
    traj, eps = road_dataset(np.random.default_rng(0), n_episodes=4, n_steps=30)
    dataset = write_dataset(tmp_path / "in" / "ds", traj, eps, road_manifest).path
    table = traj.merge(eps[["episode_id", "style"]], on="episode_id")
    table.to_csv(tmp_path / "in" / "table.csv", index=False)
    return {"dataset": dataset, "table": tmp_path / "in" / "table.csv"}


#: command -> argv before ``--out`` given the inputs; what marks a finished output
FOLDER_COMMANDS: dict[str, tuple[Callable[[dict], list[str]], str]] = {
    "import table": (lambda i: ["import", "table", str(i["table"])], "manifest.json"),
    "fit": (
        lambda i: [
            "fit",
            str(i["dataset"]),
            "--method",
            "maxent",
            "--max-iter",
            "2",
            "--heldout-folds",
            "0",
            "-q",
        ],
        "fit.json",
    ),
    "generate": (lambda i: GENERATE, "manifest.json"),
    "reproduce gridworld": (lambda i: GRIDWORLD, "summary.json"),
}


@pytest.mark.parametrize("command", list(FOLDER_COMMANDS))
def test_a_folder_output_is_refused_when_it_holds_something(
    command, inputs, tmp_path, capsys
) -> None:
    argv, _ = FOLDER_COMMANDS[command]
    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("mine")
    a_file = tmp_path / "file"
    a_file.write_text("mine")
    assert main([*argv(inputs), "--out", str(full)]) == 2
    assert capsys.readouterr().err == (
        f"bcirl: error: output {full} already exists and is not empty; "
        "not overwriting it\n"
    )
    assert main([*argv(inputs), "--out", str(a_file)]) == 2
    assert capsys.readouterr().err == (
        f"bcirl: error: output {a_file} already exists and is not a folder; "
        "not overwriting it\n"
    )
    assert [p.name for p in full.iterdir()] == ["notes.txt"]
    assert a_file.read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "full", "in"]


@pytest.mark.parametrize("command", list(FOLDER_COMMANDS))
def test_a_folder_output_may_be_an_empty_folder(command, inputs, tmp_path) -> None:
    argv, marker = FOLDER_COMMANDS[command]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([*argv(inputs), "--out", str(empty)]) == 0
    assert (empty / marker).is_file()
    nested = tmp_path / "a" / "b" / "new"  # and an absent one, folders and all
    if command in ("import table", "fit"):  # the fast ones
        assert main([*argv(inputs), "--out", str(nested)]) == 0
        assert (nested / marker).is_file()


def test_import_refuses_its_output_before_reading_its_input(tmp_path, capsys) -> None:
    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("mine")
    missing = tmp_path / "missing.csv"
    assert main(["import", "table", str(missing), "--out", str(full)]) == 2
    assert f"output {full} already exists" in capsys.readouterr().err


def test_export_fcd_creates_its_folders_and_refuses_an_existing_file(
    inputs, tmp_path, capsys
) -> None:
    out = tmp_path / "replays" / "today" / "all.xml"
    types = tmp_path / "types" / "types.xml"
    argv = ["export", "fcd", str(inputs["dataset"]), "--out", str(out)]
    assert main([*argv, "--vtypes-out", str(types)]) == 0
    assert out.read_text().startswith("<?xml") and types.is_file()
    assert f"wrote {out}" in capsys.readouterr().out
    before = out.read_bytes()
    assert main(argv) == 2
    assert capsys.readouterr().err == (
        f"bcirl: error: output {out} already exists; not overwriting it\n"
    )
    assert out.read_bytes() == before
    empty = tmp_path / "empty.xml"
    empty.mkdir()  # a file output: even an empty folder is taken
    assert main(["export", "fcd", str(inputs["dataset"]), "--out", str(empty)]) == 2
    assert "already exists" in capsys.readouterr().err
