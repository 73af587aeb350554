"""The toolkit's one atomic-write helper: files and folders appear whole or not at all.

Every file or folder the toolkit writes goes through here: a temporary sibling
(same folder, so the final ``os.replace`` is a rename on one file system),
then the rename. A failure or Ctrl-C removes the temporary and leaves the
target as it was. :mod:`tempfile` creates its files ``0600`` and its folders
``0700``; here they get the modes an ordinary ``open``/``mkdir`` would give
under the process's umask (``0666 & ~umask``, ``0777 & ~umask``).

It lives in the road domain's package because that is the lowest layer that
writes files (the algorithm core in :mod:`bcirl` never does); the simulators,
the scenario files and :mod:`analysis` all write through it.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_folder", "current_umask", "remove_stale_folders", "write_atomic"]


def current_umask() -> int:
    """The process's umask (read without changing it where the OS allows)."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)  # no race-free read elsewhere: set it back at once
    os.umask(mask)
    return mask


def write_atomic(
    path: str | os.PathLike,
    content: str | bytes | Callable[[Path], object],
    *,
    overwrite: bool = True,
) -> Path:
    """Write one file atomically, with the umask's permissions.

    Args:
        path: the file to write; its folder must exist.
        content: text (written as UTF-8), bytes, or a function that writes the
            temporary file whose path it is given (e.g. ``frame.to_parquet``).
        overwrite: replace an existing ``path``; ``False`` raises
            ``FileExistsError`` instead (checked again just before the rename).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        FileExistsError: ``overwrite=False`` and ``path`` exists.
        OSError: the write failed (nothing is left behind).
    """
    path = Path(path)
    if not overwrite and os.path.lexists(path):  # a dangling link counts too
        raise FileExistsError(f"{str(path)!r} exists; not overwriting it")
    try:
        fd, tmp_name = tempfile.mkstemp(
            dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"
        )
    except OSError as exc:  # a missing, read-only or full folder: name the file
        if exc.errno is None:
            raise
        raise type(exc)(exc.errno, exc.strerror, str(path)) from exc
    tmp = Path(tmp_name)
    try:
        if callable(content):
            os.close(fd)
            content(tmp)
        else:
            data = content.encode("utf-8") if isinstance(content, str) else content
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
        os.chmod(tmp, 0o666 & ~current_umask())
        if not overwrite and os.path.lexists(path):
            raise FileExistsError(
                f"{str(path)!r} appeared meanwhile; not overwriting it"
            )
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if exc.errno is None or exc.filename not in (None, tmp_name, str(tmp)):
            raise
        # name the file the user asked for, not its temporary sibling
        raise type(exc)(exc.errno, exc.strerror, str(path)) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


@contextmanager
def atomic_folder(path: str | os.PathLike) -> Iterator[Path]:
    """Build a folder in a temporary sibling and rename it into place on success.

    ``path`` must not exist, or be an empty folder (which is replaced). The
    body writes into the yielded temporary folder; if it raises, the
    temporary folder is removed and ``path`` is untouched. The temporary's
    name carries this host and process id, so that the temporaries a killed
    run left behind (SIGKILL runs no cleanup) are removed by the next one
    (:func:`remove_stale_folders`).

    Args:
        path: the folder to create.

    Yields:
        The temporary folder to fill.

    Raises:
        FileExistsError: ``path`` exists and is not an empty folder (before
            the body runs, or when it appeared meanwhile).
    """
    path = Path(path)
    _check_free(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_folders(path)
    tmp = Path(
        tempfile.mkdtemp(dir=path.parent, prefix=_folder_prefix(path), suffix=".tmp")
    )
    try:
        os.chmod(tmp, 0o777 & ~current_umask())
        yield tmp
        _check_free(path)
        os.replace(tmp, path)  # atomic; replaces an empty folder
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _check_free(path: Path) -> None:
    if path.is_dir():
        if any(path.iterdir()):
            raise FileExistsError(f"{str(path)!r} exists and is not empty")
    elif path.exists() or path.is_symlink():
        raise FileExistsError(f"{str(path)!r} exists and is not a folder")


def _folder_prefix(path: Path) -> str:
    return f".{path.name}.{socket.gethostname()}-{os.getpid()}."


def remove_stale_folders(path: str | os.PathLike) -> list[Path]:
    """Remove the temporary folders of ``path`` left by runs that no longer live.

    Only temporaries of this host are considered, and only those whose process
    is gone: a live run's temporary is never touched.

    Args:
        path: the folder whose temporary siblings to look for.

    Returns:
        The temporaries removed.
    """
    path = Path(path)
    pattern = re.compile(
        rf"^\.{re.escape(path.name)}\.{re.escape(socket.gethostname())}-(\d+)\..+\.tmp$"
    )
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return []
    removed = []
    for entry in entries:
        match = pattern.match(entry.name)
        if match is None or _process_alive(int(match.group(1))):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OverflowError:  # no such process can exist
        return False
    except PermissionError:  # alive, another user's
        return True
    return True
