"""The atomic-write helper: whole files and folders, the umask, no leftovers."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from bcirl.driving.atomic import (
    OutputInUse,
    atomic_files,
    atomic_folder,
    check_new_output,
    check_writable,
    current_umask,
    output_lock,
    remove_stale_folders,
    remove_stale_temporaries,
    temp_name_prefix,
    write_atomic,
)


@pytest.fixture
def umask_027() -> Iterator[None]:
    """Run the test under umask 027 (restored afterwards)."""
    old = os.umask(0o027)
    try:
        yield
    finally:
        os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_current_umask_reads_without_changing(umask_027) -> None:
    assert current_umask() == 0o027
    assert current_umask() == 0o027
    assert os.umask(0o027) == 0o027  # it was left as it was


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_files_get_the_umask_permissions(tmp_path: Path, umask: int) -> None:
    old = os.umask(umask)
    try:
        text = write_atomic(tmp_path / "a.txt", "x")
        data = write_atomic(tmp_path / "b.bin", b"x")
        called = write_atomic(tmp_path / "c.txt", lambda tmp: tmp.write_text("x"))
        with atomic_folder(tmp_path / "folder") as folder:
            write_atomic(folder / "inner.txt", "x")
    finally:
        os.umask(old)
    for path in (text, data, called, tmp_path / "folder" / "inner.txt"):
        assert _mode(path) == 0o666 & ~umask, path.name
    assert _mode(tmp_path / "folder") == 0o777 & ~umask


def test_str_bytes_and_callable_content(tmp_path: Path) -> None:
    assert write_atomic(tmp_path / "s.txt", "évasif\n") == tmp_path / "s.txt"
    assert (tmp_path / "s.txt").read_bytes() == "évasif\n".encode()
    payload = bytes(range(256))
    write_atomic(str(tmp_path / "b.bin"), payload)  # a str path works too
    assert (tmp_path / "b.bin").read_bytes() == payload
    seen = []

    def write(tmp: Path) -> None:
        seen.append(tmp)
        tmp.write_text("via callable")

    write_atomic(tmp_path / "c.txt", write)
    assert (tmp_path / "c.txt").read_text() == "via callable"
    # the callable wrote a hidden temporary sibling, renamed into place
    assert seen[0].parent == tmp_path and seen[0].name.startswith(".c.txt.")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.bin", "c.txt", "s.txt"]


def test_overwrite(tmp_path: Path) -> None:
    target = tmp_path / "t.txt"
    write_atomic(target, "old")
    write_atomic(target, "new")
    assert target.read_text() == "new"
    with pytest.raises(FileExistsError, match="not overwriting"):
        write_atomic(target, "newer", overwrite=False)
    assert target.read_text() == "new"
    dangling = tmp_path / "link.txt"
    dangling.symlink_to(tmp_path / "nowhere")
    for overwrite in (False, True):  # never written to or through, nor replaced
        with pytest.raises(ValueError, match="symbolic link"):
            write_atomic(dangling, "x", overwrite=overwrite)
    assert dangling.is_symlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.txt", "t.txt"]


def test_overwrite_false_refuses_a_file_that_appears_meanwhile(tmp_path: Path) -> None:
    target = tmp_path / "t.txt"

    def write(tmp: Path) -> None:
        tmp.write_text("mine")
        target.write_text("theirs")  # another process got there first

    with pytest.raises(FileExistsError, match="appeared meanwhile"):
        write_atomic(target, write, overwrite=False)
    assert target.read_text() == "theirs"
    assert [p.name for p in tmp_path.iterdir()] == ["t.txt"]


def test_a_failed_write_leaves_the_target_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "t.txt"
    target.write_text("keep")

    def fail(tmp: Path) -> None:
        tmp.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_atomic(target, fail)
    with pytest.raises(TypeError):
        write_atomic(target, 42)  # neither text, bytes nor a callable
    assert target.read_text() == "keep"
    assert [p.name for p in tmp_path.iterdir()] == ["t.txt"]
    with pytest.raises(FileNotFoundError):
        write_atomic(tmp_path / "missing" / "t.txt", "x")  # its folder must exist


def test_atomic_folder_appears_whole(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "out"  # missing parents are made
    with atomic_folder(target) as tmp:
        assert tmp.parent == target.parent and tmp.name.startswith(".out.")
        (tmp / "a.txt").write_text("a")
        assert not target.exists()  # nothing at the target until the end
    assert [p.name for p in target.iterdir()] == ["a.txt"]
    assert [p.name for p in target.parent.iterdir()] == ["out"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with atomic_folder(empty) as tmp:  # an empty folder is replaced
        (tmp / "b.txt").write_text("b")
    assert [p.name for p in empty.iterdir()] == ["b.txt"]


def test_atomic_folder_refuses_a_non_empty_target(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "theirs.txt").write_text("keep")
    ran = []
    with pytest.raises(FileExistsError, match="not empty"), atomic_folder(target):
        ran.append(True)
    assert not ran  # refused before the body
    (tmp_path / "file").write_text("keep")
    with pytest.raises(FileExistsError, match="not a folder"):
        with atomic_folder(tmp_path / "file"):
            ran.append(True)
    assert not ran
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "out"]
    assert [p.name for p in target.iterdir()] == ["theirs.txt"]


def test_a_new_output_is_an_absent_path_or_an_empty_folder(tmp_path: Path) -> None:
    nested = tmp_path / "a" / "b" / "out"
    assert check_new_output(nested, folder=True) == nested
    assert check_new_output(nested, folder=False) == nested
    assert not (tmp_path / "a").exists()  # checked only: nothing is created
    empty = tmp_path / "empty"
    empty.mkdir()
    assert check_new_output(empty, folder=True) == empty
    with pytest.raises(ValueError, match=r"empty already exists; not overwriting"):
        check_new_output(empty, folder=False)  # a file output: a folder is there
    (empty / "theirs.txt").write_text("keep")
    with pytest.raises(ValueError, match="already exists and is not empty"):
        check_new_output(empty, folder=True)
    with pytest.raises(ValueError, match="already exists and is not a folder"):
        check_new_output(empty / "theirs.txt", folder=True)
    with pytest.raises(ValueError, match=r"theirs.txt already exists; not"):
        check_new_output(empty / "theirs.txt", folder=False)
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "nowhere")
    for folder in (True, False):
        with pytest.raises(ValueError, match="symbolic link"):
            check_new_output(link, folder=folder)
    assert [p.name for p in empty.iterdir()] == ["theirs.txt"]


def test_atomic_folder_refuses_a_target_filled_meanwhile(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with pytest.raises(FileExistsError, match="not empty"):
        with atomic_folder(target) as tmp:
            (tmp / "mine.txt").write_text("mine")
            target.mkdir()
            (target / "theirs.txt").write_text("theirs")
    assert [p.name for p in target.iterdir()] == ["theirs.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_atomic_folder_removes_everything_on_an_exception(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        with atomic_folder(target) as tmp:
            (tmp / "half.txt").write_text("half")
            (tmp / "deep").mkdir()
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_a_killed_runs_temporary_folder_is_removed_by_the_next_run(tmp_path):
    out = tmp_path / "results"
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\n"
            "from bcirl.driving.atomic import atomic_folder\n"
            "with atomic_folder(sys.argv[1]) as tmp:\n"
            "    (tmp / 'half.txt').write_text('x')\n"
            "    print('ready', flush=True)\n"
            "    time.sleep(60)\n",
            str(out),
        ],
        env=dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1])),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout.readline().strip() == "ready"
        left = [p for p in tmp_path.iterdir() if p.name.startswith(".results.")]
        assert len(left) == 1 and (left[0] / "half.txt").exists()
        # a live run's temporary is never touched
        assert remove_stale_folders(out) == []
        assert left[0].exists()
    finally:
        child.send_signal(signal.SIGKILL)  # no cleanup runs
        child.wait()
    assert left[0].exists()  # SIGKILL left it behind
    with atomic_folder(out) as tmp:
        (tmp / "done.txt").write_text("y")
    assert not left[0].exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


def test_other_hosts_and_unrelated_folders_are_kept(tmp_path):
    out = tmp_path / "results"
    other_host = tmp_path / ".results.some-other-host-1.abc.tmp"
    unrelated = tmp_path / ".resultsx.1.abc.tmp"
    for folder in (other_host, unrelated):
        folder.mkdir()
    with atomic_folder(out):
        pass
    assert other_host.exists() and unrelated.exists()


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_file_temporaries_of_dead_runs_are_removed(tmp_path) -> None:
    dead = temp_name_prefix(".a.parquet").replace(
        f"-{os.getpid()}.", f"-{_dead_pid()}."
    )
    stale = tmp_path / f"{dead}abc123.tmp"
    stale.write_text("half")
    live = tmp_path / f"{temp_name_prefix('.b.parquet')}xyz.tmp"
    live.write_text("mine")
    kept = tmp_path / ".c.parquet.other-host-1.abc.tmp"
    kept.write_text("theirs")
    assert remove_stale_temporaries(tmp_path) == [stale]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, kept.name])


def test_output_lock_refuses_a_second_holder_and_names_the_first(tmp_path) -> None:
    out = tmp_path / "data"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys\n"
            "from bcirl.driving.atomic import output_lock\n"
            "with output_lock(sys.argv[1]):\n"
            "    print('held', flush=True)\n"
            "    sys.stdin.read()\n",
            str(out),
        ],
        env=dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1])),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputInUse, match=rf"in use by .* \(pid {holder.pid}\)"):
            with output_lock(out):
                pass
    finally:
        holder.communicate(timeout=60)
    with output_lock(out):  # released with its process
        assert (tmp_path / ".data.lock").read_text().strip() == str(os.getpid())
    assert list(tmp_path.iterdir()) == []  # the lock file goes with the holder


def test_atomic_files_moves_everything_or_nothing(tmp_path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "fit.json").write_text("{}")
    with atomic_files(run) as staging:
        (staging / "figures").mkdir()
        (staging / "figures" / "a.png").write_bytes(b"png")
        (staging / "report.md").write_text("report")
    assert sorted(p.name for p in run.iterdir()) == ["figures", "fit.json", "report.md"]
    with pytest.raises(RuntimeError):
        with atomic_files(run) as staging:
            (staging / "report.md").write_text("half")
            raise RuntimeError("failed half-way")
    assert (run / "report.md").read_text() == "report"
    assert sorted(p.name for p in run.iterdir()) == ["figures", "fit.json", "report.md"]


def test_check_writable_probes_the_nearest_existing_folder(tmp_path) -> None:
    assert check_writable(tmp_path / "a" / "b") == tmp_path
    assert list(tmp_path.iterdir()) == []  # the probe is gone
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is not a folder"):
        check_writable(tmp_path / "file" / "sub")
