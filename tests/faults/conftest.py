"""Shared tools of the fault-injection suite.

Where a fault needs a process of its own (a signal, a kill, a resource limit, a
second writer, a read-only mount), the case runs the command as a user does:
``python -m analysis.cli ...`` in a subprocess, with a timeout of its own
(:data:`CASE_TIMEOUT_S`) and its own temporary folder (``TMPDIR``), so that what
it leaves there is what it left. Elsewhere it calls ``main([...])`` in-process.
Every case asserts the exit status, the one line on stderr and the files left
behind. Datasets are tiny: a few SUMO episodes of a 200 m road, a table of a
few rows, a toy run folder.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.pipeline import fit_gridded
from analysis.run_folder import save_run

ROOT = Path(__file__).resolve().parents[2]
#: the longest any one case's subprocess may run [s]
CASE_TIMEOUT_S = 90
#: a short SUMO scenario: episodes of about a third of a second
TINY = ["--course-length", "200", "--vehicles", "2", "--time-limit", "30"]
#: the generate arguments of a tiny SUMO batch (add --episodes, --out)
GENERATE = ["generate", "--styles", "aggressive", "--seed", "1", "--no-progress"]
#: runs ``bcirl`` with the slow test controller allowed (the CLI takes only the
#: built-in families); its episodes last seconds, so they can be interrupted
SLOW_CLI = (
    "import sys\n"
    "from demo_gen.controllers import CONTROLLERS\n"
    "from demo_gen.controllers.testing import sleepy\n"
    "CONTROLLERS[SLOW] = sleepy\n"
    "from analysis.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
).replace("SLOW", repr("demo_gen.controllers.testing:sleepy"))
SLOW_CONTROLLER = ["--controller", "demo_gen.controllers.testing:sleepy"]


def one_line(stderr: str, prefix: str = "bcirl: error: ") -> str:
    """The one line on stderr, which starts with ``prefix``."""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith(prefix), stderr
    return lines[0]


def cli_env(tmpdir: Path) -> dict[str, str]:
    """The environment of a CLI subprocess whose temporary folder is ``tmpdir``."""
    tmpdir.mkdir(parents=True, exist_ok=True)
    return dict(
        os.environ, PYTHONPATH=str(ROOT), NUMBA_NUM_THREADS="1", TMPDIR=str(tmpdir)
    )


def cli_command(args: Sequence[str], slow: bool = False) -> list[str]:
    """The command line of ``bcirl --quiet ARGS`` (``slow``: the slow controller).

    ``--quiet``: a fault that strikes after the work started follows the
    progress bars of that work on stderr; the cases check the error line
    alone (that an argument error shows no bar is tested without
    ``--quiet`` in ``tests/test_cli_reproduce.py`` and ``tests/test_fit_cli.py``).
    """
    if slow:
        return [sys.executable, "-c", SLOW_CLI, "--quiet", *map(str, args)]
    return [sys.executable, "-m", "analysis.cli", "--quiet", *map(str, args)]


def run_cli(
    args: Sequence[str],
    tmpdir: Path,
    *,
    prefix: Sequence[str] = (),
    preexec_fn: Callable[[], None] | None = None,
    timeout: float = CASE_TIMEOUT_S,
    slow: bool = False,
) -> subprocess.CompletedProcess:
    """Run ``bcirl ARGS`` to its end (``prefix`` wraps it, e.g. ``unshare``)."""
    return subprocess.run(
        [*prefix, *cli_command(args, slow=slow)],
        env=cli_env(tmpdir),
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=preexec_fn,
        stdin=subprocess.DEVNULL,
    )


def start_cli(
    args: Sequence[str],
    tmpdir: Path,
    slow: bool = False,
    env: dict[str, str] | None = None,
) -> subprocess.Popen:
    """Start ``bcirl ARGS`` in a session of its own (as a terminal's job).

    ``env``: variables set on top of :func:`cli_env`'s.
    """
    return subprocess.Popen(
        cli_command(args, slow=slow),
        env=dict(cli_env(tmpdir), **(env or {})),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
        preexec_fn=_default_sigint,
    )


def _default_sigint() -> None:
    # a shell's background job ignores SIGINT, and the child would inherit that
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# ---------------------------------------------------------------------------
# Processes


def _proc_stat(pid: int) -> tuple[str, int] | None:
    """``(state, ppid)`` of a process, ``None`` if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()
    return fields[0], int(fields[1])


def descendants(pid: int) -> set[int]:
    """The living descendants of ``pid`` (children, their children, ...)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            stat = _proc_stat(int(entry.name))
            if stat is not None and stat[0] != "Z":
                children.setdefault(stat[1], []).append(int(entry.name))
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def alive(pids: set[int]) -> set[int]:
    """The processes of ``pids`` that still run (zombies count as gone)."""
    return {pid for pid in pids if (_proc_stat(pid) or ("Z", 0))[0] != "Z"}


def wait_gone(pids: set[int], timeout: float = 20.0) -> set[int]:
    """Wait until none of ``pids`` runs; returns those that still do."""
    deadline = time.monotonic() + timeout
    while alive(pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return alive(pids)


def kill_all(pids: set[int]) -> None:
    """Clean-up after a failed case: SIGKILL what is left of these processes."""
    for pid in alive(pids):
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass


def wait_for(condition: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``condition`` until it holds; fail the case after ``timeout``."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def parts(out: Path) -> list[Path]:
    """The finished episode parts of an unfinished dataset."""
    folder = out / ".parts"
    return sorted(folder.glob("ep-*.json")) if folder.is_dir() else []


def temporaries(tmpdir: Path) -> list[str]:
    """What bcirl, multiprocessing and Ray left in a temporary folder."""
    if not tmpdir.is_dir():
        return []
    return sorted(
        p.name
        for p in tmpdir.iterdir()
        if p.name.startswith(("bcirl-run", "bcirl-episode", "bcirl-ray", "pymp-"))
        or p.name == "ray"  # Ray's own session folder (TMPDIR/ray)
    )


def hidden_temporaries(folder: Path) -> list[Path]:
    """The atomic-write temporaries and lock files left anywhere under ``folder``."""
    return sorted(p for p in folder.rglob(".*") if p.name.endswith((".tmp", ".lock")))


# ---------------------------------------------------------------------------
# Data


def write_table(path: Path, episode_ids: Sequence[str], n_steps: int = 3) -> Path:
    """A tiny long-format CSV: per episode an ego and one car, ``n_steps`` steps."""
    rows = []
    for e, episode_id in enumerate(episode_ids):
        for k in range(n_steps):
            for v, vehicle in enumerate((episode_id, f"{episode_id}/car")):
                rows.append(
                    {
                        "episode_id": episode_id,
                        "t": round(0.1 * k, 3),
                        "vehicle_id": vehicle,
                        "is_ego": v == 0,
                        "x": 10.0 + 20.0 * v + 2.0 * k,
                        "y": 1.6 + 3.2 * ((e + v) % 3),
                        "lane": (e + v) % 3,
                        "speed": 20.0,
                        "heading": 0.0,
                        "length": 5.0,
                        "width": 1.8,
                    }
                )
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


@pytest.fixture(scope="session")
def toy_run(tmp_path_factory, make_toy_gridded) -> Path:
    """A run folder of a short fit of the toy road (copy it before changing it)."""
    toy = make_toy_gridded(np.random.default_rng(3))
    out = fit_gridded(toy, "nonparametric", seed=1, max_iter=3)
    path = tmp_path_factory.mktemp("faults") / "run"
    save_run(path, out, {"dataset": None, "gridding": {}, "seed": 1})
    return path


@pytest.fixture
def run_copy(toy_run, tmp_path) -> Path:
    """A fresh copy of :func:`toy_run` for this case."""
    return Path(shutil.copytree(toy_run, tmp_path / "run"))


def write_scripted(path: Path, n_cells: int, n_vehicles: int, per_style: int) -> Path:
    """A dataset folder of scripted grid demonstrations (aggressive, evasive)."""
    from bcirl.driving.dataset import make_manifest, write_dataset
    from demo_gen.scripted import (
        ScriptedConfig,
        episodes_to_tables,
        generate_demonstrations,
    )

    world = ScriptedConfig(n_cells=n_cells, n_vehicles=n_vehicles)
    rng = np.random.default_rng(1)
    styles = {"aggressive": per_style, "evasive": per_style}
    traj, eps = episodes_to_tables(
        world, generate_demonstrations(world, styles, rng), seed=1
    )
    manifest = make_manifest(
        scenario={"world": "scripted-grid", "n_cells": n_cells},
        generator={"seed": 1},
    )
    return write_dataset(path, traj, eps, manifest).path


@pytest.fixture(scope="session")
def scripted_dataset(tmp_path_factory) -> Path:
    """A tiny dataset of scripted grid demonstrations that ``bcirl fit`` takes."""
    return write_scripted(tmp_path_factory.mktemp("faults") / "scripted", 12, 3, 3)


@pytest.fixture(scope="session")
def table_dataset(tmp_path_factory) -> Path:
    """A dataset folder imported from a tiny table (two episodes)."""
    from analysis.cli import main

    root = tmp_path_factory.mktemp("faults")
    csv = write_table(root / "tiny.csv", ["e1", "e2"])
    assert main(["import", "table", str(csv), "--out", str(root / "tiny")]) == 0
    return root / "tiny"


# ---------------------------------------------------------------------------
# Operating-system faults without root privileges where possible


def _unshare_works() -> bool:
    if sys.platform != "linux" or shutil.which("unshare") is None:
        return False
    probe = subprocess.run(
        ["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=4k tmpfs /mnt"],
        capture_output=True,
        timeout=30,
    )
    return probe.returncode == 0


@pytest.fixture(scope="session")
def private_mounts() -> bool:
    """Whether a subprocess may mount in a mount namespace of its own (root)."""
    return os.geteuid() == 0 and _unshare_works()


@pytest.fixture
def read_only(private_mounts):
    """``read_only(folder) -> prefix``: the folder is read-only for a command.

    As root (whom permissions do not stop) the command runs in a mount
    namespace of its own where ``folder`` is bind-mounted read-only (EROFS),
    so nothing outside changes; otherwise the folder's write bits are cleared
    (EACCES) until the case ends.
    """
    restore: list[Path] = []

    def make(folder: Path) -> list[str]:
        if os.geteuid() != 0:
            folder.chmod(0o555)
            restore.append(folder)
            return []
        if not private_mounts:
            pytest.skip("root without mount namespaces: no read-only folder")
        script = (
            'mount --bind "$0" "$0" && mount -o remount,ro,bind "$0" "$0" && exec "$@"'
        )
        return ["unshare", "-m", "sh", "-c", script, str(folder)]

    yield make
    for folder in restore:
        folder.chmod(0o755)


#: the largest file a command may write under :func:`limited_file_size` [bytes]
FILE_SIZE_LIMIT = 2048


def limited_file_size() -> None:
    """``preexec_fn``: files may not grow past :data:`FILE_SIZE_LIMIT` (EFBIG).

    SIGXFSZ is ignored, so that a write past the limit fails with EFBIG as a
    write to a full disk fails with ENOSPC, instead of killing the process.
    """
    import resource

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_SIZE_LIMIT, FILE_SIZE_LIMIT))
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def tree(folder: Path) -> list[str]:
    """Every path under ``folder`` (relative), to compare before and after."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))
