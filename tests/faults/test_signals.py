"""Ctrl-C, SIGTERM and kills of ``bcirl generate``: one line, no orphans, no temps.

The batches run the slow test controller (episodes of about 1.5 s), so that the
signal lands while episodes run; ``descendants`` lists the batch's processes
(forkserver, resource tracker, workers) before the signal, and every one must
be gone soon after.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import pytest

from analysis.cli import EXIT_INTERRUPTED, EXIT_TERMINATED, build_parser
from analysis.cli.generate import config_from_args
from bcirl.driving.dataset import read_dataset
from bcirl.driving.episode_store import EpisodeStore
from demo_gen import batch
from sumo_scenarios import ScenarioParams

from .conftest import (
    CASE_TIMEOUT_S,
    GENERATE,
    SLOW_CONTROLLER,
    TINY,
    descendants,
    hidden_temporaries,
    kill_all,
    one_line,
    parts,
    run_cli,
    start_cli,
    temporaries,
    wait_for,
    wait_gone,
    write_scripted,
)

pytestmark = [
    pytest.mark.sumo,
    pytest.mark.skipif(
        not Path("/proc/self/stat").exists(), reason="lists processes through /proc"
    ),
]


def _slow_batch(out: Path, episodes: int = 6, workers: int = 2) -> list[str]:
    return [
        *GENERATE,
        *TINY,
        *SLOW_CONTROLLER,
        "--episodes",
        str(episodes),
        "--workers",
        str(workers),
        "--out",
        str(out),
    ]


def _start_mid_batch(args: list[str], tmpdir: Path) -> tuple[subprocess.Popen, set]:
    """Start a slow batch; return once an episode finished and two more run."""
    proc = start_cli(args, tmpdir, slow=True)
    out = Path(args[-1])
    try:
        wait_for(lambda: len(parts(out)) >= 1, 60, "a finished episode")
        # main, forkserver and two episode processes (a resource tracker maybe)
        wait_for(lambda: len(descendants(proc.pid)) >= 3, 30, "the workers")
    except BaseException:
        kill_all(descendants(proc.pid) | {proc.pid})
        raise
    return proc, descendants(proc.pid)


def _store_finds(args: list[str], out: Path) -> set[str]:
    """The episodes that resuming ``bcirl generate ARGS`` would keep."""
    config = config_from_args(build_parser().parse_args(args))
    return EpisodeStore(out, config.manifest()).open()


@pytest.mark.parametrize(
    ("sig", "to_group", "status", "line"),
    [
        (signal.SIGINT, True, EXIT_INTERRUPTED, "bcirl: interrupted"),  # Ctrl-C
        (signal.SIGTERM, False, EXIT_TERMINATED, "bcirl: terminated"),  # kill PID
    ],
    ids=["ctrl-c", "sigterm"],
)
def test_a_signal_ends_the_batch_with_one_line_and_keeps_its_episodes(
    tmp_path, sig, to_group, status, line
) -> None:
    out, tmpdir = tmp_path / "data", tmp_path / "tmp"
    args = _slow_batch(out)
    proc, family = _start_mid_batch(args, tmpdir)
    try:
        if to_group:  # a terminal sends Ctrl-C to its whole foreground job
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=CASE_TIMEOUT_S)
        assert proc.returncode == status, stderr
        assert one_line(stderr, prefix=line) == line
        assert stdout == ""
        assert wait_gone(family) == set(), "processes left behind"
    finally:
        kill_all(family | {proc.pid})
    assert temporaries(tmpdir) == []
    assert hidden_temporaries(tmp_path) == []  # no lock, no half-written part
    kept = {p.stem.removeprefix("ep-") for p in parts(out)}
    assert 1 <= len(kept) < 6
    assert not (out / "manifest.json").exists()
    assert _store_finds(args, out) == kept  # the same command resumes them


@pytest.mark.ray
def test_sigterm_ends_a_ray_batch_with_one_line_and_stops_ray(tmp_path) -> None:
    """``ray.init`` replaces the command's SIGTERM handler (with an exit of
    status 15 and a native stack dump on stderr); the session puts it back."""
    pytest.importorskip("ray")
    out, tmpdir = tmp_path / "data", Path(tempfile.mkdtemp(prefix="bcirl-t-"))
    args = [*_slow_batch(out)[:-2], "--executor", "ray", "--out", str(out)]
    try:
        proc, family = _start_mid_batch(args, tmpdir)
        try:
            proc.send_signal(signal.SIGTERM)
            stdout, stderr = proc.communicate(timeout=CASE_TIMEOUT_S)
            assert proc.returncode == EXIT_TERMINATED, stderr
            assert one_line(stderr, prefix="bcirl: terminated") == "bcirl: terminated"
            assert stdout == ""
            # the local Ray instance (GCS, raylet, workers) stopped with it
            assert wait_gone(family) == set(), "processes left behind"
        finally:
            kill_all(family | {proc.pid})
        assert temporaries(tmpdir) == []
        assert 1 <= len(parts(out)) < 6
        assert not (out / "manifest.json").exists()
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


@pytest.mark.parametrize(
    ("sig", "status", "line"),
    [
        (signal.SIGINT, EXIT_INTERRUPTED, "bcirl: interrupted"),
        (signal.SIGTERM, EXIT_TERMINATED, "bcirl: terminated"),
    ],
    ids=["ctrl-c", "sigterm"],
)
def test_a_signal_ends_an_in_process_batch_with_one_line_and_keeps_its_episodes(
    tmp_path, sig, status, line
) -> None:
    out, tmpdir = tmp_path / "data", tmp_path / "tmp"
    args = _slow_batch(out, workers=1)  # the episodes run in the main process
    proc = start_cli(args, tmpdir, slow=True)
    try:
        wait_for(lambda: len(parts(out)) >= 1, 60, "a finished episode")
        assert descendants(proc.pid) == set()  # no worker, no forkserver
        proc.send_signal(sig)  # lands in the middle of the next episode
        stdout, stderr = proc.communicate(timeout=CASE_TIMEOUT_S)
    finally:
        kill_all({proc.pid})
    assert proc.returncode == status, stderr
    assert one_line(stderr, prefix=line) == line
    assert stdout == ""
    # the episode's SUMO files went with its simulation; no lock, no half part
    assert temporaries(tmpdir) == []
    assert hidden_temporaries(tmp_path) == []
    kept = {p.stem.removeprefix("ep-") for p in parts(out)}
    assert 1 <= len(kept) < 6
    assert _store_finds(args, out) == kept


def test_killing_the_main_process_leaves_no_process_and_no_temporary(
    tmp_path,
) -> None:
    out, tmpdir = tmp_path / "data", tmp_path / "tmp"
    args = _slow_batch(out)
    proc, family = _start_mid_batch(args, tmpdir)
    try:
        proc.kill()  # SIGKILL: no cleanup runs in the main process
        _, stderr = proc.communicate(timeout=CASE_TIMEOUT_S)
        assert proc.returncode == -signal.SIGKILL
        assert stderr == ""
        # the workers see their parent gone and exit; forkserver and tracker follow
        assert wait_gone(family) == set(), "orphaned processes"
    finally:
        kill_all(family)
    # the workers removed the batch's temporary folder and the main's pymp-*
    assert temporaries(tmpdir) == []
    # what the kill leaves: the finished parts, the (unheld) lock file, perhaps
    # a part it was writing; resuming removes the last
    assert len(parts(out)) >= 1
    assert _store_finds(args, out) == {p.stem.removeprefix("ep-") for p in parts(out)}
    assert [p.name for p in hidden_temporaries(tmp_path)] == [".data.lock"]


def _orphan_leaves(own: str, gone: str) -> None:
    """Start a worker-like child, then exit: the child leaves ``own`` as done."""
    ctx = multiprocessing.get_context("fork")
    ctx.Process(target=_leave_when_orphaned, args=(own, gone)).start()
    os._exit(0)  # no join: the child outlives this process


def _leave_when_orphaned(own: str, gone: str) -> None:
    parent = multiprocessing.parent_process()
    assert parent is not None
    parent.join()  # its episode done after the main process was killed
    batch._leave_run_temp(Path(own), parent_gone=False)
    Path(gone).touch()


def test_a_worker_that_finishes_after_the_kill_is_the_last_one_out(tmp_path) -> None:
    """Two workers leave a killed batch: the first, seeing its parent gone, finds
    the other's folder and keeps the batch's; the other then finishes its
    episode as usual, finds its parent gone and, being the last, removes the
    batch's folder and the main process's pymp-* folder it records."""
    run_temp, pymp = tmp_path / "bcirl-run.x.tmp", tmp_path / "pymp-test"
    first, second = (run_temp / f"{batch.WORKER_TEMP_PREFIX}{n}" for n in (1, 2))
    for folder in (first, second, pymp):
        folder.mkdir(parents=True)
    (first / "episode.xml").write_text("x")
    (run_temp / batch.MP_TEMP_RECORD).write_text(str(pymp))
    batch._leave_run_temp(first, parent_gone=True)
    assert not first.exists()
    assert sorted(p.name for p in run_temp.iterdir()) == [
        batch.MP_TEMP_RECORD,
        second.name,
    ]
    gone = tmp_path / "gone"
    middle = multiprocessing.get_context("fork").Process(
        target=_orphan_leaves, args=(str(second), str(gone))
    )
    middle.start()
    middle.join()
    wait_for(gone.exists, CASE_TIMEOUT_S, "the second worker to leave")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gone"]


def test_the_next_run_removes_what_a_killed_process_group_left(tmp_path) -> None:
    out, tmpdir = tmp_path / "data", tmp_path / "tmp"
    proc, family = _start_mid_batch(_slow_batch(out), tmpdir)
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # main, forkserver and workers at once
        proc.communicate(timeout=CASE_TIMEOUT_S)
        assert wait_gone(family) == set()
    finally:
        kill_all(family)
    left = temporaries(tmpdir)
    assert any(name.startswith("bcirl-run.") for name in left), left
    assert any(name.startswith("pymp-") for name in left), left
    # any later batch of this host cleans up after the dead one
    other = tmp_path / "other"
    done = run_cli([*GENERATE, *TINY, "--episodes", "1", "--out", other], tmpdir)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert temporaries(tmpdir) == []
    assert read_dataset(other).episodes["status"].tolist() == ["ok"]


def test_a_killed_worker_is_a_failed_episode_and_the_batch_goes_on(tmp_path) -> None:
    out, tmpdir = tmp_path / "data", tmp_path / "tmp"
    proc, family = _start_mid_batch(_slow_batch(out, episodes=4), tmpdir)
    try:
        server = [
            pid
            for pid in family
            if "forkserver" in Path(f"/proc/{pid}/cmdline").read_text(errors="ignore")
            and descendants(pid)
        ]
        assert len(server) == 1, family
        victim = max(descendants(server[0]))  # the youngest: its episode runs on
        os.kill(victim, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=CASE_TIMEOUT_S)
        assert proc.returncode == 0, stderr
        assert wait_gone(family) == set()
    finally:
        kill_all(family | {proc.pid})
    line = one_line(stderr, prefix="WARNING demo_gen.batch: episode ")
    assert line.endswith("failed: worker process died (SIGKILL)")
    ds = read_dataset(out)
    failed = ds.episodes[ds.episodes["status"] == "failed"]
    assert len(ds.episodes) == 4 and len(failed) == 1
    assert failed["failure_reason"].tolist() == ["worker process died (SIGKILL)"]
    assert "4 episodes (1 failed" in stdout
    assert temporaries(tmpdir) == [] and hidden_temporaries(tmp_path) == []


def test_an_episode_that_crashes_its_process_is_recorded_as_failed(tmp_path) -> None:
    config = batch.GenerateConfig(
        styles=("aggressive", "evasive"),
        controller="demo_gen.controllers.testing:crashing",  # evasive: SIGKILL
        episodes=1,
        seed=1,
        workers=2,
        scenario=ScenarioParams(course_length_m=200.0, n_vehicles=2, time_limit_s=30.0),
    )
    summary = batch.generate(config, tmp_path / "data")
    eps = summary.dataset.episodes.set_index("episode_id")
    assert eps.loc["aggressive-0000", "status"] == "ok"
    assert eps.loc["evasive-0000", "status"] == "failed"
    assert eps.loc["evasive-0000", "failure_reason"] == "worker process died (SIGKILL)"
    assert summary.n_failed == 1
    assert hidden_temporaries(tmp_path) == []


def _semaphores(pids: set[int]) -> list[str]:
    """The named semaphores in /dev/shm that these processes made."""
    shm = Path("/dev/shm")
    names = [p.name for p in shm.iterdir()] if shm.is_dir() else []
    return [n for n in names if any(f"-{pid}-" in n for pid in pids)]


def test_ctrl_c_stops_a_fit_and_its_fold_workers_with_one_line(tmp_path) -> None:
    """Ctrl-C while the held-out folds run on 2 worker processes: status 130,
    one line, no run folder, no process and no semaphore left (the workers'
    numba locks, which a plain SIGTERM left to the resource tracker's warning)."""
    # 30 demonstrations on 40 cells: a default fit of them takes about 45 s
    data = write_scripted(tmp_path / "data", 40, 6, 15)
    out, tmpdir = tmp_path / "run", tmp_path / "tmp"
    proc = start_cli(["fit", str(data), "--out", str(out), "--workers", "2"], tmpdir)
    try:
        # main, forkserver, two fold workers (and perhaps a resource tracker)
        wait_for(lambda: len(descendants(proc.pid)) >= 3, 60, "the fold workers")
        family = descendants(proc.pid) | {proc.pid}
        wait_for(lambda: _semaphores(family - {proc.pid}) != [], 30, "busy workers")
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=CASE_TIMEOUT_S)
        assert proc.returncode == EXIT_INTERRUPTED, stderr
        assert one_line(stderr, prefix="bcirl: interrupted") == "bcirl: interrupted"
        assert wait_gone(family) == set(), "orphaned processes"
    finally:
        kill_all(descendants(proc.pid) | {proc.pid})
    assert _semaphores(family) == []
    assert not out.exists() and hidden_temporaries(tmp_path) == []
    assert temporaries(tmpdir) == []


def _ignores_sigint(pid: int) -> bool:
    """Whether process ``pid`` ignores SIGINT (its ``SigIgn`` mask in /proc)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = next(line for line in status.splitlines() if line.startswith("SigIgn:"))
    return bool(int(mask.split()[1], 16) & (1 << (signal.SIGINT - 1)))


def test_ctrl_c_while_two_processes_compile_leaves_neither(tmp_path) -> None:
    """Ctrl-C during a fit's warm-up on an empty numba cache, while its helper
    process compiles the causal kernels (it ignores Ctrl-C, so the fit must
    stop it): status 130, one line, no run folder, no process left."""
    data = write_scripted(tmp_path / "data", 12, 3, 3)
    out, tmpdir = tmp_path / "run", tmp_path / "tmp"
    args = ["fit", str(data), "--out", str(out), "--heldout-folds", "0"]
    cache = {"NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    proc = start_cli(args, tmpdir, env=cache)
    try:
        # the helper has started and ignores Ctrl-C: it is compiling
        helping = lambda: any(map(_ignores_sigint, descendants(proc.pid)))  # noqa: E731
        wait_for(helping, 120, "the helper")
        family = descendants(proc.pid) | {proc.pid}
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=CASE_TIMEOUT_S)
        assert proc.returncode == EXIT_INTERRUPTED, stderr
        assert one_line(stderr, prefix="bcirl: interrupted") == "bcirl: interrupted"
        # the fit stops its helper before it exits (the helper's compilation
        # alone would take seconds more)
        assert wait_gone(family, timeout=2.0) == set(), "orphaned processes"
    finally:
        kill_all(descendants(proc.pid) | {proc.pid})
    assert len(family) == 2  # the fit and its helper
    assert not out.exists() and hidden_temporaries(tmp_path) == []
    assert temporaries(tmpdir) == []
