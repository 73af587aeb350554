"""Independent tasks in parallel (:mod:`analysis.parallel`): same results anywhere.

The gridworld's trials, the held-out folds and the alpha sweep give the same
results, bit for bit, in this process (workers 1), in two local worker
processes and on a real Ray cluster of two nodes (``ray_cluster``).
"""

from __future__ import annotations

import operator
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
import pandas as pd
import pytest

from analysis.cli import main
from analysis.config import FitConfig
from analysis.experiments.driving_grid import alpha_sweep
from analysis.experiments.gridworld.config import GridworldConfig
from analysis.experiments.gridworld.trials import run_trials
from analysis.heldout import heldout_evidence
from analysis.parallel import (
    SERIAL,
    Executor,
    Parallel,
    one_library_thread,
    open_executor,
)
from analysis.pipeline import FoldFit, fit_gridded

ROOT = Path(__file__).resolve().parents[1]
#: the gridworld's columns that measure time, not results
TIMING_COLUMNS = (
    "sec_per_iter",
    "sec_to_true_k",
    "wall_seconds",
    "seconds",
    "prior_scale_seconds",
)


def _without_timing(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=[c for c in TIMING_COLUMNS if c in frame.columns])


def test_results_come_in_item_order_with_progress():
    seen = []
    local = Executor(Parallel(workers=2))
    for executor in (SERIAL, local):
        seen.clear()
        got = executor.map(
            operator.sub, 100, [5, 1, 7, 3], lambda d, t: seen.append((d, t))
        )
        assert got == [95, 99, 93, 97]
        assert seen[0] == (0, 4) and seen[-1] == (4, 4)
        assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def _kernel_threads(shared: None, item: int) -> tuple[int, int]:
    return item, numba.get_num_threads()


def test_local_workers_share_the_kernel_threads_out():
    """Each of n local workers runs this process's numba threads / n (at least
    one), not as many as this process: n workers would run n times the threads."""
    here = numba.get_num_threads()
    for workers in (2, 3):
        got = Executor(Parallel(workers=workers)).map(
            _kernel_threads, None, list(range(workers))
        )
        assert got == [(i, max(1, here // workers)) for i in range(workers)]
    assert numba.get_num_threads() == here


def _library_threads(shared: None = None, item: int = 0) -> dict[str, int]:
    """The most threads of each numerical library's pool in this process."""
    from threadpoolctl import threadpool_info

    most: dict[str, int] = {}
    for pool in threadpool_info():
        api = pool["user_api"]
        most[api] = max(most.get(api, 0), int(pool["num_threads"]))
    return most


def test_the_libraries_pools_hold_one_thread_in_fits_and_workers(small_toy):
    """BLAS and OpenMP run one thread where the kernels have the cores: in
    one_library_thread (restored after), during fit_gridded (seen from its
    progress reports) and in a local worker for its whole life."""
    import sklearn.cluster  # noqa: F401  (its OpenMP pool counts too)

    before = _library_threads()
    assert {"blas", "openmp"} <= before.keys()
    if max(before.values()) == 1:
        pytest.skip("this machine's libraries run one thread already")
    with one_library_thread():
        assert set(_library_threads().values()) == {1}
    assert _library_threads() == before
    seen = []
    fit_gridded(
        small_toy,
        "nonparametric",
        max_iter=2,
        progress=lambda *report: seen.append(_library_threads()),
    )
    assert seen and all(set(s.values()) == {1} for s in seen)
    assert _library_threads() == before
    got = Executor(Parallel(workers=2)).map(_library_threads, None, [0, 1])
    assert all(set(g.values()) == {1} for g in got)
    assert _library_threads() == before


def _mark_and_sleep(folder: str, item: float) -> int:
    """Write ``folder/<pid>-<item>``, sleep ``item`` seconds; the worker's pid."""
    Path(folder, f"{os.getpid()}-{item}").write_text("started")
    time.sleep(item)
    return os.getpid()


def _started_marks(folder: Path, count: int, timeout_s: float = 60.0) -> list[Path]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        marks = sorted(folder.iterdir())
        if len(marks) >= count:
            return marks
        time.sleep(0.05)
    return sorted(folder.iterdir())


def test_started_tasks_run_in_workers_before_their_results_are_asked(tmp_path):
    """With local workers the tasks start when the block starts (this process
    works meanwhile), and results come in item order; in this process they
    run only when asked for."""
    local = Executor(Parallel(workers=2))
    assert local.runs_beside and not SERIAL.runs_beside
    with local.started(_mark_and_sleep, str(tmp_path), [0.2, 0.1]) as results:
        marks = _started_marks(tmp_path, 2)
        assert len(marks) == 2  # both began before results() was called
        pids = results(None)
    assert os.getpid() not in pids and {m.name.split("-")[0] for m in marks} == {
        str(p) for p in pids
    }
    here = tmp_path / "here"
    here.mkdir()
    with SERIAL.started(_mark_and_sleep, str(here), [0.0, 0.0]) as results:
        time.sleep(0.2)
        assert not any(here.iterdir())
        assert results(None) == [os.getpid()] * 2


def test_leaving_a_started_block_early_stops_its_workers(tmp_path):
    """An error (or Ctrl-C) in the block ends the workers and their tasks."""
    local = Executor(Parallel(workers=2))
    with pytest.raises(RuntimeError, match="in the block"):
        with local.started(_mark_and_sleep, str(tmp_path), [600.0, 600.0]):
            marks = _started_marks(tmp_path, 2)
            raise RuntimeError("in the block")
    pids = {int(m.name.split("-")[0]) for m in marks}
    assert len(pids) == 2
    for pid in pids:  # terminated and reaped by the pool's shutdown
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_work_beside_started_workers_takes_a_workers_share_of_the_threads():
    here = numba.get_num_threads()
    local = Executor(Parallel(workers=2))
    with local.started(_kernel_threads, None, [0, 1]) as results:
        assert numba.get_num_threads() == max(1, here // 2)
        got = results(None)
    assert got == [(i, max(1, here // 2)) for i in range(2)]
    assert numba.get_num_threads() == here
    with SERIAL.started(_kernel_threads, None, [0, 1]) as results:
        assert numba.get_num_threads() == here
        results(None)


def test_joining_in_runs_the_tasks_no_worker_started_here_once_each(tmp_path):
    """``join_in``: the workers get one task each at first and one more as each
    ends; once ``results`` is asked for, this process runs the tasks no worker
    has started. Every task runs once, the results come in item order, and
    the progress counts every one. Without it every task runs in a worker."""
    items = [1.0, 1.01, 0.1, 0.11, 0.12, 0.13]
    local = Executor(Parallel(workers=2))
    seen: list[tuple[int, int]] = []
    with local.started(_mark_and_sleep, str(tmp_path), items, join_in=True) as results:
        # one task per worker, nothing queued ahead in the pool
        assert len(_started_marks(tmp_path, 2)) == 2
        pids = results(lambda done, total: seen.append((done, total)))
    ran = {
        float(m.name.split("-", 1)[1]): int(m.name.split("-")[0])
        for m in tmp_path.iterdir()
    }
    assert len(list(tmp_path.iterdir())) == len(items) and set(ran) == set(items)
    assert pids == [ran[item] for item in items]  # in item order
    assert os.getpid() not in pids[:2] and os.getpid() in pids[2:]
    assert seen[0] == (0, 6) and seen[-1] == (6, 6) and len(seen) == 7
    other = tmp_path / "workers"
    other.mkdir()
    with local.started(_mark_and_sleep, str(other), [0.1] * 4) as results:
        assert os.getpid() not in results(None)


def test_joining_in_a_task_error_reaches_the_caller():
    local = Executor(Parallel(workers=2))
    with pytest.raises(ZeroDivisionError):
        with local.started(operator.truediv, 1.0, [1.0] * 3 + [0.0], True) as res:
            res(None)


def test_a_task_error_reaches_the_caller():
    with pytest.raises(ZeroDivisionError):
        Executor(Parallel(workers=2)).map(operator.truediv, 1.0, [1.0, 0.0, 2.0])


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (dict(executor="dask"), "unknown executor"),
        (dict(workers=0), "workers must be a positive integer"),
        (dict(ray_address="127.0.0.1:1"), "needs --executor ray"),
        (dict(executor="ray", ray_address=" "), "empty"),
    ],
)
def test_bad_settings_are_refused_in_one_line(settings, message):
    with pytest.raises(ValueError, match=message):
        with open_executor(Parallel(**settings)):
            pass


def _workloads(executor: Executor, toy) -> dict:
    """The three kinds of independent tasks, small, run by ``executor``."""
    cfg = GridworldConfig(
        trials=2, settings=("paper",), methods=("bcirl",), horizon=20, max_iter=3
    )
    trials, iterations = run_trials(cfg, executor=executor)
    held = heldout_evidence(
        toy, FoldFit(FitConfig(max_iter=4)), n_folds=3, seed=5, executor=executor
    )
    sweep = alpha_sweep(
        toy, (0.5, 3.0, 8.0), FitConfig(max_iter=4, seed=3), executor=executor
    )
    return {
        "trials": _without_timing(trials),
        "iterations": _without_timing(iterations),
        "held": held,
        "sweep": sweep,
    }


@pytest.fixture(scope="module")
def small_toy(make_toy_gridded):
    return make_toy_gridded(np.random.default_rng(7))


@pytest.fixture(scope="module")
def serial_results(small_toy) -> dict:
    results = _workloads(SERIAL, small_toy)
    assert list(results["trials"]["trial"]) == [0, 1]
    assert np.isfinite(results["held"].model).all()
    assert list(results["sweep"]["alpha"]) == [0.5, 3.0, 8.0]
    return results


def _assert_same(got: dict, want: dict) -> None:
    for name in ("trials", "iterations", "sweep"):
        pd.testing.assert_frame_equal(got[name], want[name], check_exact=True)
    for name in ("fold", "model", "maxent"):
        np.testing.assert_array_equal(
            getattr(got["held"], name), getattr(want["held"], name)
        )


def test_two_local_workers_give_the_results_of_one(serial_results, small_toy):
    with open_executor(Parallel(workers=2)) as executor:
        _assert_same(_workloads(executor, small_toy), serial_results)


@pytest.mark.ray
def test_a_ray_cluster_gives_the_results_of_one_worker(
    ray_cluster, serial_results, small_toy
):
    cluster = Parallel(executor="ray", ray_address=ray_cluster.address)
    with open_executor(cluster) as executor:
        _assert_same(_workloads(executor, small_toy), serial_results)


@pytest.mark.ray
def test_ray_started_here_has_the_workers_cpus_and_stops_after(monkeypatch):
    ray = pytest.importorskip("ray")
    # a short folder: Ray's socket paths must stay under the system's limit
    tmp = Path(tempfile.mkdtemp(prefix="bcirl-t-"))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.setenv("TMPDIR", str(tmp))  # where Ray's own default would go
    try:
        with open_executor(Parallel(workers=2, executor="ray")) as executor:
            assert ray.cluster_resources()["CPU"] == 2
            assert executor.map(operator.mul, 3, [1, 2, 3]) == [3, 6, 9]
            (session,) = tmp.iterdir()  # the session's folder, of its own
            assert session.name.startswith("bcirl-ray-")
            assert any(session.glob("session_*/logs"))
        assert not ray.is_initialized()
        assert list(tmp.iterdir()) == []  # no ray/session_* left behind
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


#: a process that meets SIGTERM within a Ray session and after it
_SIGNALS_AROUND_RAY = """
import os, signal, time
from demo_gen.ray_cluster import ray_session

def handler(signum, frame):
    raise KeyboardInterrupt

def term(where):
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
    except KeyboardInterrupt:
        print("handled", where, flush=True)

signal.signal(signal.SIGTERM, handler)
with ray_session(1):
    term("during")
term("after")
"""


@pytest.mark.ray
def test_sigterm_meets_the_callers_handler_during_and_after_a_ray_session():
    """``ray.init`` replaces the handler, ``ray.shutdown`` resets the native one
    to the default (the process would die at the second signal, unhandled)."""
    pytest.importorskip("ray")
    done = subprocess.run(
        [sys.executable, "-c", _SIGNALS_AROUND_RAY],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:2] == ["handled during", "handled after"]


#: two private instances in one process, then what they left in the environment
_TWO_SESSIONS = """
import os
from demo_gen.ray_cluster import ray_session

for k in range(2):
    with ray_session(1) as ray:
        print(ray.get(ray.remote(lambda k: k + 1).remote(k)), flush=True)
print(os.environ.get("RAY_AUTH_TOKEN_PATH"), flush=True)
"""


@pytest.mark.ray
def test_ray_started_here_writes_no_token_at_home(tmp_path):
    """Ray 2.61's ``ray.init`` writes a new token to ``~/.ray/auth_token`` when
    none is configured (the tests' own fixture configures one, so the process
    runs without it); the session's token goes in its own folder instead."""
    pytest.importorskip("ray")
    home = tmp_path / "home"
    home.mkdir()
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "RAY_AUTH_MODE")
    }
    done = subprocess.run(
        [sys.executable, "-c", _TWO_SESSIONS],
        capture_output=True,
        text=True,
        timeout=180,
        env=dict(env, HOME=str(home), PYTHONPATH=str(ROOT)),
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:3] == ["1", "2", "None"]
    assert list(home.iterdir()) == []


@pytest.mark.parametrize(
    "argv",
    [
        ["fit", "DATASET", "--out", "OUT"],
        ["reproduce", "gridworld", "--trials", "1", "--out", "OUT"],
        ["reproduce", "driving-grid", "--out", "OUT"],
    ],
)
def test_commands_refuse_an_unreachable_cluster_before_writing(argv, tmp_path, capsys):
    pytest.importorskip("ray")
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{s.getsockname()[1]}"
    folder = tmp_path / "work"
    folder.mkdir()
    names = {"DATASET": str(tmp_path / "data"), "OUT": str(folder / "out")}
    argv = [names.get(a, a) for a in argv]
    ray_args = ["--executor", "ray", "--ray-address", address, "-q"]
    assert main([*argv, *ray_args]) == 2
    err = capsys.readouterr().err
    want = f"bcirl: error: cannot reach the Ray cluster at {address}: "
    assert err.startswith(want)
    assert err.count("\n") == 1 and list(folder.iterdir()) == []
