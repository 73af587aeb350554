"""Provenance: what made a dataset or a run folder, recorded beside it.

Every dataset manifest (:mod:`bcirl.driving.dataset`) and every run folder's
``config.json`` (:mod:`analysis.run_folder`) holds a ``provenance`` block,
the dict :func:`provenance` returns (docs/ARCHITECTURE.md, "File formats"):

* ``toolkit``: the toolkit's version (:data:`bcirl.__version__`);
* ``python``: the Python version; ``platform``: the operating system and
  machine (:func:`platform.platform`);
* ``versions``: distribution name -> installed version (``None`` where it is
  not installed) of every distribution in :data:`RECORDED_DISTRIBUTIONS`;
* ``git_commit``: the commit of the git checkout the toolkit runs from, and
  ``git_dirty``: whether tracked files differ from it; both ``None`` where
  the toolkit is an installed copy, git is missing or fails;
* ``argv``: the command line (the ``bcirl`` command's own arguments where
  :func:`command_line` says so, else :data:`sys.argv`);
* ``date``: when the record was made, UTC, ISO 8601;
* for a run folder only, ``dataset_sha256``: :func:`files_sha256` of the
  input dataset's files (``None`` for a fit without a dataset folder).

Versions come from :mod:`importlib.metadata`: nothing here imports a
simulator. Older manifests and run folders have no block; readers must not
require it.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import hashlib
import os
import platform
import subprocess
import sys
from collections.abc import Iterator, Sequence
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from bcirl import __version__

#: the distributions whose versions a provenance block records: the
#: simulators and the numerical libraries a result depends on.
RECORDED_DISTRIBUTIONS = (
    "eclipse-sumo",
    "libsumo",
    "sumolib",
    "highway-env",
    "gymnasium",
    "numpy",
    "numba",
    "scipy",
    "scikit-learn",
    "pandas",
    "pyarrow",
)

#: the folder that holds the toolkit's packages (a git checkout's top, or
#: site-packages for an installed copy)
TOOLKIT_ROOT = Path(__file__).resolve().parents[2]

#: seconds one git call may take before the commit is recorded as unknown
GIT_TIMEOUT_S = 5.0

#: read by :func:`provenance`; set by :func:`command_line`
_ARGV: contextvars.ContextVar[tuple[str, ...] | None] = contextvars.ContextVar(
    "bcirl_argv", default=None
)

_CHUNK_BYTES = 1 << 20


@contextlib.contextmanager
def command_line(argv: Sequence[str]) -> Iterator[None]:
    """Record ``argv`` as the command line of what is written inside the block.

    The ``bcirl`` command line sets it, so that a command run in-process
    (``analysis.cli.main(["fit", ...])``) records its own arguments rather
    than the host program's :data:`sys.argv`.

    Args:
        argv: the command line, program name first.
    """
    token = _ARGV.set(tuple(str(a) for a in argv))
    try:
        yield
    finally:
        _ARGV.reset(token)


def distribution_versions() -> dict[str, str | None]:
    """The version of each of :data:`RECORDED_DISTRIBUTIONS` (``None``: absent).

    Looked up once per process: the code that runs is what was imported.
    """
    return dict(_installed_versions())


@functools.cache
def _installed_versions() -> tuple[tuple[str, str | None], ...]:
    versions = []
    for name in RECORDED_DISTRIBUTIONS:
        try:
            versions.append((name, version(name)))
        except PackageNotFoundError:
            versions.append((name, None))
    return tuple(versions)


def git_state(root: str | os.PathLike) -> tuple[str | None, bool | None]:
    """The commit of the git checkout whose top is ``root``, and whether it is dirty.

    Only a folder that is itself the top of a checkout (it holds ``.git``)
    counts, so that an installed copy inside some other repository (a
    virtual environment in a project folder) records no commit.

    Args:
        root: the folder that holds the toolkit's packages.

    Returns:
        ``(commit, dirty)``: the full hash of ``HEAD`` and whether tracked
        files differ from it; ``(None, None)`` when ``root`` is no checkout,
        git is not installed, fails or takes longer than
        :data:`GIT_TIMEOUT_S`. Never raises for want of git.
    """
    folder = Path(root)
    if not (folder / ".git").exists():
        return None, None
    # git's own variables would point it at another repository; no optional
    # locks: git status must not take the index lock from the user's own git
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    env["GIT_OPTIONAL_LOCKS"] = "0"

    def git(*args: str) -> str:
        done = subprocess.run(
            ["git", "-C", str(folder), *args],
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT_S,
            check=True,
            env=env,
            stdin=subprocess.DEVNULL,
        )
        return done.stdout.strip()

    try:
        commit = git("rev-parse", "--verify", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError, UnicodeDecodeError):
        return None, None
    if not commit or any(c not in "0123456789abcdef" for c in commit):
        return None, None
    return commit, dirty


@functools.cache
def _toolkit_git_state() -> tuple[str | None, bool | None]:
    # once per process: the code that runs is the code that was imported
    return git_state(TOOLKIT_ROOT)


def files_sha256(folder: str | os.PathLike, names: Sequence[str]) -> str:
    """A content hash of the files ``names`` in ``folder``, in that order.

    The SHA-256 of, for each file, its name, a NUL byte, its size in bytes
    in decimal, a NUL byte and its bytes: a file renamed, moved between the
    names or changed by one byte changes the hash.

    Args:
        folder: the folder.
        names: the file names in it.

    Returns:
        The hexadecimal digest (64 characters).

    Raises:
        OSError: a file cannot be read (naming it).
    """
    digest = hashlib.sha256()
    for name in names:
        path = Path(folder) / name
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            digest.update(f"{name}\0{size}\0".encode())
            for chunk in iter(lambda fh=fh: fh.read(_CHUNK_BYTES), b""):
                digest.update(chunk)
    return digest.hexdigest()


def provenance(**extra: Any) -> dict[str, Any]:
    """The provenance block of a dataset manifest or a run's ``config.json``.

    Args:
        **extra: further entries (a run's ``dataset_sha256``).

    Returns:
        The JSON-ready dict described in this module's docstring.
    """
    commit, dirty = _toolkit_git_state()
    argv = _ARGV.get()
    return {
        "toolkit": __version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": distribution_versions(),
        "git_commit": commit,
        "git_dirty": dirty,
        "argv": list(sys.argv if argv is None else argv),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        **extra,
    }
