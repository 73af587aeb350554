"""Read-only folders and full disks: one line naming the folder or file, exit 2.

Nothing is left behind: no partial output, no temporary file. A full disk is
a small filled file system where a mount namespace can be had (ENOSPC), and
otherwise a file-size limit (EFBIG), which fails a write the same way.
"""

from __future__ import annotations

import errno
import os
import sys

import pytest

from analysis.cli import EXIT_BAD_INPUT

from .conftest import (
    GENERATE,
    TINY,
    hidden_temporaries,
    limited_file_size,
    one_line,
    run_cli,
    temporaries,
    tree,
    write_table,
)

linux_only = pytest.mark.skipif(sys.platform != "linux", reason="Linux limits")
READ_ONLY = (os.strerror(errno.EROFS), os.strerror(errno.EACCES))


def _commands(tmp_path, scripted_dataset, table_dataset, run_copy, out_dir):
    """Each command writing into ``out_dir`` (a tiny job for each)."""
    csv = write_table(tmp_path / "in.csv", ["e1", "e2"])
    return {
        "generate": [*GENERATE, *TINY, "--episodes", "1", "--out", out_dir / "data"],
        "import": ["import", "table", csv, "--out", out_dir / "data"],
        "fit": [
            "fit",
            scripted_dataset,
            "--method",
            "maxent",
            "--seed",
            "0",
            "--max-iter",
            "3",
            "--out",
            out_dir / "run",
        ],
        "export": ["export", "fcd", table_dataset, "--out", out_dir / "out.xml"],
        "classify": [
            "classify",
            run_copy,
            table_dataset,
            "--out",
            out_dir / "posteriors.csv",
        ],
    }


@linux_only
@pytest.mark.parametrize("command", ["generate", "import", "fit", "export"])
def test_a_read_only_folder_is_one_line_before_any_work(
    tmp_path, command, read_only, scripted_dataset, table_dataset, run_copy
) -> None:
    folder = tmp_path / "shared"
    folder.mkdir()
    (folder / "colleague.txt").write_text("theirs")
    before = tree(folder)
    args = _commands(tmp_path, scripted_dataset, table_dataset, run_copy, folder)
    result = run_cli(args[command], tmp_path / "tmp", prefix=read_only(folder))
    assert result.returncode == EXIT_BAD_INPUT, result.stderr
    line = one_line(result.stderr)
    assert str(folder) in line and line.endswith(READ_ONLY), line
    assert result.stdout == ""
    assert tree(folder) == before
    assert temporaries(tmp_path / "tmp") == []


@linux_only
def test_a_read_only_run_folder_leaves_the_run_as_it_was(
    tmp_path, read_only, run_copy
) -> None:
    before = tree(run_copy)
    result = run_cli(["report", run_copy], tmp_path / "tmp", prefix=read_only(run_copy))
    assert result.returncode == EXIT_BAD_INPUT, result.stderr
    assert one_line(result.stderr).endswith(READ_ONLY)
    assert tree(run_copy) == before


@linux_only
@pytest.mark.parametrize("command", ["generate", "import", "fit", "export", "report"])
def test_a_full_disk_is_one_line_and_leaves_no_partial_file(
    tmp_path, command, scripted_dataset, table_dataset, run_copy
) -> None:
    folder = tmp_path / "disk"
    folder.mkdir()
    args = _commands(tmp_path, scripted_dataset, table_dataset, run_copy, folder)
    args["report"] = ["report", run_copy]
    before = tree(run_copy)
    result = run_cli(args[command], tmp_path / "tmp", preexec_fn=limited_file_size)
    assert result.returncode == EXIT_BAD_INPUT, result.stderr
    line = one_line(result.stderr)
    assert line.endswith(os.strerror(errno.EFBIG)), line
    assert hidden_temporaries(tmp_path) == []
    assert temporaries(tmp_path / "tmp") == []
    if command == "report":
        assert tree(run_copy) == before  # no summary, no empty figures/
    elif command == "generate":  # the finished episodes stay for resuming
        assert not (folder / "data" / "manifest.json").exists()
    else:
        assert tree(folder) == []


@linux_only
def test_no_space_left_on_a_small_file_system(tmp_path, private_mounts) -> None:
    if not private_mounts:
        pytest.skip("no mount namespace for a small file system")
    csv = write_table(tmp_path / "in.csv", ["e1", "e2", "e3"], n_steps=40)
    disk = tmp_path / "disk"
    disk.mkdir()
    # a 16 KiB file system over the folder, in the command's own mount namespace;
    # what it leaves there is listed before the namespace (and the mount) ends
    script = (
        'mount -t tmpfs -o size=16k tmpfs "$0" && "$@"; rc=$?; '
        'echo "left: $(ls -A "$0")" >&2; exit $rc'
    )
    args = ["import", "table", csv, "--out", disk / "data"]
    result = run_cli(
        args, tmp_path / "tmp", prefix=["unshare", "-m", "sh", "-c", script, str(disk)]
    )
    assert result.returncode == EXIT_BAD_INPUT, result.stderr
    error, left = result.stderr.strip().splitlines()
    assert one_line(error).endswith(os.strerror(errno.ENOSPC)), error
    assert left == "left:"  # nothing, not even a temporary
