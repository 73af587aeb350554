"""analysis.cli.main: every error a user can fix is one line and exit 2; Ctrl-C 130."""

from __future__ import annotations

import errno
import os
import resource
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from analysis.cli import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_TERMINATED, main
from analysis.cli import report as report_cli
from analysis.cli.main import Terminated, _keeping_signals, _raising, describe_error
from analysis.pipeline import fit_gridded
from analysis.run_folder import save_run
from bcirl.driving.dataset import write_dataset

ROOT = Path(__file__).resolve().parents[1]


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("bcirl: error: "), err
    return lines[0]


@pytest.fixture
def run_dir(tmp_path, make_toy_gridded) -> Path:
    """A saved run folder of a short nonparametric fit of the toy road."""
    toy = make_toy_gridded(np.random.default_rng(3))
    out = fit_gridded(toy, "nonparametric", seed=1, max_iter=3)
    path = tmp_path / "run"
    save_run(path, out, {"dataset": None, "gridding": {}, "seed": 1})
    return path


def test_describe_error_names_the_file_and_the_problem() -> None:
    err = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "/data/fit.npz")
    assert describe_error(err) == f"/data/fit.npz: {os.strerror(errno.ENOSPC)}"
    assert describe_error(PermissionError(errno.EACCES, "Permission denied")) == (
        "Permission denied"
    )
    assert describe_error(ValueError("bad\nsecond line")) == "bad"
    assert describe_error(MemoryError()).startswith("out of memory")
    assert describe_error(EOFError()) == "corrupt or truncated file: EOFError"


def test_truncated_fit_npz_is_one_line_and_exit_2(run_dir, capsys) -> None:
    npz = run_dir / "fit.npz"
    data = npz.read_bytes()
    npz.write_bytes(data[: len(data) // 3])
    with pytest.raises((zipfile.BadZipFile, EOFError, OSError, ValueError)):
        np.load(npz)["model_labels"]  # the file really is unreadable
    assert main(["report", str(run_dir)]) == EXIT_BAD_INPUT
    line = _one_error_line(capsys.readouterr().err)
    assert "file" in line or "fit.npz" in line
    assert not (run_dir / "summary.json").exists()  # nothing partial written


def test_missing_file_names_it(tmp_path, capsys) -> None:
    missing = tmp_path / "nowhere"
    assert main(["report", str(missing)]) == EXIT_BAD_INPUT
    assert str(missing) in _one_error_line(capsys.readouterr().err)


def _limited_fsize() -> None:  # runs in the child before exec
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_FSIZE/SIGXFSZ on Linux")
def test_full_disk_is_one_line_without_summary_or_temporaries(
    tmp_path, run_dir
) -> None:
    # a file-size limit makes every large write fail with EFBIG, as a full disk
    # fails with ENOSPC; the report's figures and fit arrays are larger than 4 KiB
    result = subprocess.run(
        [sys.executable, "-m", "analysis.cli", "report", str(run_dir)],
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_limited_fsize,
    )
    assert result.returncode == EXIT_BAD_INPUT, result.stderr
    line = _one_error_line(result.stderr)
    assert os.strerror(errno.EFBIG) in line and str(run_dir) in line
    assert not (run_dir / "summary.json").exists()
    assert not [p for p in run_dir.rglob(".*.tmp")]  # no temporary left behind


def test_ctrl_c_is_one_line_and_exit_130(tmp_path, capsys) -> None:
    # compile the benchmark's kernels into numba's cache first, so that the
    # signal below lands in the benchmark's work, not in a cold compilation
    tiny = ["bench", "--n-mdps", "2", "--iterations", "1", "--reference-pairs", "1"]
    assert main([*tiny, "--quiet"]) == 0
    capsys.readouterr()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "analysis.cli",
            "bench",
            "--n-mdps",
            "400",
            "--iterations",
            "500",
            "--quiet",  # no bar: stderr holds the one line alone
        ],
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a user's shell starts it with Ctrl-C at its default, whatever an
        # earlier test left in this process
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        time.sleep(8)  # past start-up, inside the benchmark's work
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == EXIT_INTERRUPTED, err
    assert err.strip().splitlines() == ["bcirl: interrupted"]
    assert out == ""


class _SignalWhileUnpickled:
    """Unpickles by sending SIGINT to this process and letting it be handled."""

    handled_inside = False

    def __reduce__(self):
        return (_SignalWhileUnpickled._deliver, ())

    @staticmethod
    def _deliver():
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):  # bytecodes: the handler runs at one of them
            pass
        _SignalWhileUnpickled.handled_inside = True
        return "unpickled"


def test_a_signal_inside_numbas_callback_is_raised_after_it_returns() -> None:
    # numba's compiled code calls _numba_unpickle while it boxes a returned
    # array and ignores an exception raised there (a segfault or SystemError):
    # the handler lets the callback finish and raises the signal just after
    import cloudpickle
    from numba.core import serialize

    data = cloudpickle.dumps(_SignalWhileUnpickled())
    previous = signal.signal(signal.SIGINT, _raising(KeyboardInterrupt))
    try:
        with pytest.raises(KeyboardInterrupt):
            try:
                value = serialize._numba_unpickle(0, data, os.urandom(8))
            except KeyboardInterrupt:
                pytest.fail("the signal was raised inside numba's callback")
            assert value == "unpickled"
            assert _SignalWhileUnpickled.handled_inside
            time.sleep(5)  # the retry raises here, not inside the callback
        # anywhere else it is raised where it lands
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):
                pass
            pytest.fail("the signal was not raised")
    finally:
        signal.signal(signal.SIGINT, previous)


def _wrapped(signal_exc: BaseException | None):
    """A command that fails as Ray's ``ray.wait`` does when a signal's handler
    raised inside it: a ``SystemError`` caused by the handler's exception."""

    def command(args) -> int:
        try:
            raise signal_exc if signal_exc is not None else RuntimeError("inner")
        except BaseException as exc:
            raise SystemError("returned a result with an exception set") from exc

    return command


@pytest.mark.parametrize(
    ("signal_exc", "status", "line"),
    [
        (Terminated(), EXIT_TERMINATED, "bcirl: terminated"),
        (KeyboardInterrupt(), EXIT_INTERRUPTED, "bcirl: interrupted"),
    ],
    ids=["sigterm", "ctrl-c"],
)
def test_a_signal_wrapped_by_an_extension_is_one_line(
    monkeypatch, run_dir, capsys, signal_exc, status, line
) -> None:
    monkeypatch.setattr(report_cli, "run_report", _wrapped(signal_exc))
    assert main(["report", str(run_dir)]) == status
    assert capsys.readouterr().err == line + "\n"


def test_a_system_error_of_no_signal_is_not_taken_for_one(monkeypatch, run_dir):
    monkeypatch.setattr(report_cli, "run_report", _wrapped(None))
    with pytest.raises(SystemError) as caught:
        main(["report", str(run_dir)])
    assert isinstance(caught.value.__cause__, RuntimeError)


class _SignalWhileFinalised:
    """Sends SIGINT to this process from its finaliser and lets it be handled."""

    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):  # bytecodes: the handler runs at one of them
            pass


def test_a_signal_swallowed_in_a_finaliser_is_asked_for_again() -> None:
    # an exception raised in __del__ goes to sys.unraisablehook and is lost
    seen = []
    previous = signal.signal(signal.SIGINT, _raising(KeyboardInterrupt))
    hook = sys.unraisablehook
    sys.unraisablehook = _keeping_signals(seen.append, (signal.SIGINT,))
    try:
        with pytest.raises(KeyboardInterrupt):
            probe = _SignalWhileFinalised()
            del probe  # the handler raises inside __del__: swallowed
            time.sleep(5)  # asked for again: raised here
        assert seen == []  # a signal's exception is not passed on
        other = type("Unraisable", (), {"exc_value": ZeroDivisionError()})()
        sys.unraisablehook(other)  # anything else is
        assert seen == [other]
    finally:
        sys.unraisablehook = hook
        signal.signal(signal.SIGINT, previous)


_CTRL_C_HOOK = """
import sys


class CtrlC:  # the user presses Ctrl-C while numba loads
    def find_spec(self, name, path=None, target=None):
        if name == "numba":
            raise KeyboardInterrupt


sys.meta_path.insert(0, CtrlC())
"""


_INTERRUPTED_WHILE_LOADING = (
    _CTRL_C_HOOK + "from analysis.console import main\n\nsys.exit(main())\n"
)


def _run_while_loading(argv: list[str], *path: Path) -> subprocess.CompletedProcess:
    """``python argv`` with ``path`` (and the repository) on ``PYTHONPATH``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([*map(str, path), str(ROOT)]))
    return subprocess.run(
        [sys.executable, *argv], env=env, capture_output=True, text=True, timeout=120
    )


def _is_one_interrupted_line(proc: subprocess.CompletedProcess) -> bool:
    return (
        proc.returncode == EXIT_INTERRUPTED
        and proc.stderr.strip().splitlines() == ["bcirl: interrupted"]
        and proc.stdout == ""
    )


def test_ctrl_c_while_the_toolkit_loads_is_one_line_and_exit_130() -> None:
    proc = _run_while_loading(["-c", _INTERRUPTED_WHILE_LOADING, "bench"])
    assert _is_one_interrupted_line(proc), proc.stderr


def test_ctrl_c_while_python_m_loads_the_toolkit_is_one_line_and_exit_130(
    tmp_path,
) -> None:
    # sitecustomize runs before ``python -m analysis.cli`` locates the package
    (tmp_path / "sitecustomize.py").write_text(_CTRL_C_HOOK)
    proc = _run_while_loading(["-m", "analysis.cli", "bench"], tmp_path)
    assert _is_one_interrupted_line(proc), proc.stderr
    # the same hook in a program that imports the package: its own Ctrl-C
    proc = _run_while_loading(["-c", "import analysis.cli"], tmp_path)
    assert proc.returncode != EXIT_INTERRUPTED
    assert "KeyboardInterrupt" in proc.stderr


def test_generate_into_another_dataset_prints_only_the_error(
    tmp_path, capsys, dataset_tables, dataset_manifest
) -> None:
    out = tmp_path / "taken"
    trajectories, episodes = dataset_tables(np.random.default_rng(0))
    write_dataset(out, trajectories, episodes, dataset_manifest)
    before = sorted(p.name for p in out.iterdir())
    # progress on (no --quiet): the bar must not appear before the error
    args = ["generate", "--episodes", "1", "--seed", "0", "--out", str(out)]
    assert main(args) == EXIT_BAD_INPUT
    captured = capsys.readouterr()
    assert "holds another dataset" in _one_error_line(captured.err)
    assert captured.out == ""
    assert sorted(p.name for p in out.iterdir()) == before
