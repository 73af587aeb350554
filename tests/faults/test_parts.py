"""Truncated or corrupt parts of an unfinished batch: detected, redone, one line.

The unfinished batch is made as a killed one leaves it: two of its three
episodes finished in ``.parts`` (written here through the same store), one of
them then broken. Running the same command finishes the dataset.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from analysis.cli import build_parser
from analysis.cli.generate import config_from_args
from bcirl.driving.dataset import read_dataset
from bcirl.driving.episode_store import EpisodeStore
from demo_gen import batch

from .conftest import GENERATE, TINY, hidden_temporaries, one_line, run_cli

pytestmark = pytest.mark.sumo


def _unfinished(out: Path, episodes: int = 3, finished: int = 2) -> list[str]:
    """An unfinished batch in ``out``; returns its command."""
    args = [*GENERATE, *TINY, "--episodes", str(episodes), "--out", str(out)]
    config = config_from_args(build_parser().parse_args(args))
    store = EpisodeStore(out, config.manifest())
    store.open()
    for task in batch.episode_tasks(config)[:finished]:
        row, columns = batch.run_task(task)
        store.write_episode(row, batch.trajectory_frame(task.episode_id, columns))
    return args


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize(
    ("broken", "problem"),
    [(".parquet", "truncated or corrupt"), (".json", "unreadable record")],
)
def test_a_broken_part_is_redone_by_the_same_command(tmp_path, broken, problem):
    out = tmp_path / "data"
    args = _unfinished(out)
    part = out / ".parts" / "ep-aggressive-0000"
    before = pd.read_parquet(part.with_suffix(".parquet"))
    _truncate(part.with_suffix(broken))
    result = run_cli(args, tmp_path / "tmp")
    assert result.returncode == 0, result.stderr
    line = one_line(result.stderr, prefix="WARNING bcirl.driving.episode_store: ")
    assert str(part) in line and problem in line and "is run again" in line, line
    assert "3 episodes (0 failed, 2 run now, 1 resumed)" in result.stdout
    ds = read_dataset(out)
    redone = ds.trajectories[ds.trajectories["episode_id"] == "aggressive-0000"]
    pd.testing.assert_frame_equal(redone.reset_index(drop=True), before)
    assert not (out / ".parts").exists()
    assert hidden_temporaries(tmp_path) == []


def test_leftover_parts_that_agree_with_the_finished_dataset_are_no_error(tmp_path):
    out = tmp_path / "data"
    args = _unfinished(out, episodes=2, finished=2)
    config = config_from_args(build_parser().parse_args(args))
    kept = {p.name: p.read_bytes() for p in (out / ".parts").iterdir()}
    store = EpisodeStore(out, config.manifest())
    store.open()
    store.finalize()
    # a writer that lost a race left one episode's part behind
    (out / ".parts").mkdir()
    for name in (
        "manifest.json",
        "ep-aggressive-0001.json",
        "ep-aggressive-0001.parquet",
    ):
        (out / ".parts" / name).write_bytes(kept[name])
    result = run_cli(args, tmp_path / "tmp")
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert "2 episodes (0 failed, 0 run now, 2 resumed)" in result.stdout
    assert not (out / ".parts").exists()
    assert len(read_dataset(out).episodes) == 2
    assert json.loads((out / "manifest.json").read_text())["n_episodes"] == 2
