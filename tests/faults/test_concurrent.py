"""Two writers of one output: the second gets one line; dead locks never block."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from analysis.cli import EXIT_BAD_INPUT, main
from bcirl.driving.dataset import read_dataset

from .conftest import (
    CASE_TIMEOUT_S,
    GENERATE,
    SLOW_CONTROLLER,
    TINY,
    cli_env,
    descendants,
    hidden_temporaries,
    kill_all,
    one_line,
    run_cli,
    start_cli,
    wait_for,
    wait_gone,
    write_table,
)

#: holds the output lock of argv[1] until its stdin closes
HOLDER = (
    "import sys\n"
    "from bcirl.driving.atomic import output_lock\n"
    "with output_lock(sys.argv[1]):\n"
    "    print('held', flush=True)\n"
    "    sys.stdin.read()\n"
)


@pytest.fixture
def holder(tmp_path):
    """``hold(path) -> pid``: another process holds the lock on ``path``."""
    procs: list[subprocess.Popen] = []

    def hold(path: Path) -> int:
        proc = subprocess.Popen(
            [sys.executable, "-c", HOLDER, str(path)],
            env=cli_env(tmp_path / "tmp"),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        procs.append(proc)
        assert proc.stdout.readline().strip() == "held"
        return proc.pid

    yield hold
    for proc in procs:
        proc.communicate(timeout=CASE_TIMEOUT_S)  # closes stdin: releases


def _command(name: str, tmp_path: Path, out: Path, scripted_dataset: Path) -> list:
    csv = write_table(tmp_path / "in.csv", ["e1"])
    return {
        "generate": [*GENERATE, *TINY, "--episodes", "1", "--out", out],
        "import": ["import", "table", csv, "--out", out],
        "fit": ["fit", scripted_dataset, "--method", "maxent", "--seed", "0"]
        + ["--out", out],
    }[name]


@pytest.mark.parametrize("command", ["generate", "import", "fit"])
def test_a_second_writer_gets_one_line_at_once_and_writes_nothing(
    tmp_path, command, holder, scripted_dataset, capsys
) -> None:
    out = tmp_path / "out"
    pid = holder(out)
    args = _command(command, tmp_path, out, scripted_dataset)
    assert main([str(a) for a in args]) == EXIT_BAD_INPUT
    captured = capsys.readouterr()
    line = one_line(captured.err)
    assert line == f"bcirl: error: {out}: in use by another bcirl process (pid {pid})"
    assert captured.out == ""
    assert not out.exists()


def test_a_lock_left_by_a_dead_process_does_not_block(tmp_path, capsys) -> None:
    out = tmp_path / "out"
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        timeout=CASE_TIMEOUT_S,
    )
    (tmp_path / ".out.lock").write_text(dead.stdout)  # as a SIGKILL leaves it
    csv = write_table(tmp_path / "in.csv", ["e1"])
    assert main(["import", "table", str(csv), "--out", str(out)]) == 0
    assert capsys.readouterr().err == ""
    assert read_dataset(out).episode_ids == ("e1",)
    assert hidden_temporaries(tmp_path) == []  # the lock file went with the run


def test_two_generate_runs_on_one_dataset(tmp_path) -> None:
    out, tmpdir = tmp_path / "data", tmp_path / "tmp"
    args = [*GENERATE, *TINY, *SLOW_CONTROLLER, "--episodes", "6", "--out", out]
    first = start_cli(args, tmpdir, slow=True)
    try:
        lock = tmp_path / ".data.lock"
        wait_for(
            lambda: lock.is_file() and lock.read_text().strip() == str(first.pid),
            60,
            "the first run to hold the dataset",
        )
        second = run_cli(args, tmpdir, slow=True)  # the same command, meanwhile
        stdout, stderr = first.communicate(timeout=CASE_TIMEOUT_S)
    finally:
        kill_all(descendants(first.pid) | {first.pid})
    assert second.returncode == EXIT_BAD_INPUT, second.stderr
    assert one_line(second.stderr) == (
        f"bcirl: error: {out}: in use by another bcirl process (pid {first.pid})"
    )
    assert second.stdout == ""
    assert first.returncode == 0, stderr
    assert len(read_dataset(out).episodes) == 6
    assert not (out / ".parts").exists()  # no stale parts in the finished dataset
    assert hidden_temporaries(tmp_path) == []
    assert wait_gone(descendants(first.pid)) == set()
