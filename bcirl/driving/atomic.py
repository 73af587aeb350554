"""The toolkit's one atomic-write helper: files and folders appear whole or not at all.

Every file or folder the toolkit writes goes through here: a temporary sibling
(same folder, so the final ``os.replace`` is a rename on one file system),
then the rename. A failure or Ctrl-C removes the temporary and leaves the
target as it was. :mod:`tempfile` creates its files ``0600`` and its folders
``0700``; here they get the modes an ordinary ``open``/``mkdir`` would give
under the process's umask (``0666 & ~umask``, ``0777 & ~umask``).

Temporaries are named ``<stem>.<host>-<pid>.<random>.tmp``, so that those a
killed run left behind (SIGKILL runs no cleanup) are recognised and removed by
the next run (:func:`remove_stale_temporaries`): only this host's, and only
those whose process is gone.

The rules every writer follows, here in one place:

* bcirl never writes to or through a symbolic link: an output path that is a
  link, or a link where a file or folder is written inside a run or dataset,
  is refused (:func:`refuse_symlink`); the folders above an output may be
  links.
* An output is checked for writability before the work that fills it
  (:func:`check_writable`).
* A new output (the ``--out`` of every command) is free where nothing is,
  the folders above it being created by the write, or, for a folder, where an
  empty folder is; anything else there is refused before the work
  (:func:`check_new_output`), and again just before the rename.
* One writer per output at a time (:func:`output_lock`): a second one is
  refused at once, naming the process that holds the output.

It lives in the road domain's package because that is the lowest layer that
writes files (the algorithm core in :mod:`bcirl` never does); the simulators,
the scenario files and :mod:`analysis` all write through it.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

try:  # POSIX; elsewhere outputs are not locked
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "OutputInUse",
    "atomic_files",
    "atomic_folder",
    "check_new_output",
    "check_writable",
    "current_umask",
    "output_lock",
    "process_alive",
    "refuse_symlink",
    "remove_stale_folders",
    "remove_stale_temporaries",
    "temp_name_prefix",
    "write_atomic",
]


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
        ValueError: ``path`` is a symbolic link.
        OSError: the write failed (nothing is left behind).
    """
    path = Path(path)
    refuse_symlink(path)
    if not overwrite and os.path.lexists(path):  # a dangling link counts too
        raise FileExistsError(f"{str(path)!r} exists; not overwriting it")
    try:
        fd, tmp_name = tempfile.mkstemp(
            dir=path.parent, prefix=temp_name_prefix(f".{path.name}"), suffix=".tmp"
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
        ValueError: ``path`` is a symbolic link.
    """
    path = Path(path)
    refuse_symlink(path)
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
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        renamed = _naming(exc, str(tmp), str(path))
        if renamed is exc:
            raise
        raise renamed from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _naming(exc: OSError, tmp: str, path: str) -> OSError:
    """``exc`` naming the file the user asked for instead of its temporary."""
    if exc.errno is not None and exc.filename and tmp in str(exc.filename):
        return type(exc)(exc.errno, exc.strerror, str(exc.filename).replace(tmp, path))
    text = str(exc)
    if exc.errno is None and tmp in text:  # e.g. pyarrow's errors: a message only
        return type(exc)(text.replace(tmp, path))
    return exc


def _check_free(path: Path) -> None:
    taken = _taken(path, folder=True)
    if taken is not None:
        raise FileExistsError(taken)


def _taken(path: Path, folder: bool) -> str | None:
    """Why a new output cannot be made at ``path`` (``None``: it is free).

    Args:
        path: the output.
        folder: the output is a folder (an empty folder there is free).
    """
    if not os.path.lexists(path):
        return None
    if not folder:
        what = ""
    elif path.is_symlink() or not path.is_dir():
        what = " and is not a folder"
    elif any(path.iterdir()):
        what = " and is not empty"
    else:
        return None  # an empty folder
    return f"output {path} already exists{what}; not overwriting it"


def _folder_prefix(path: Path) -> str:
    return temp_name_prefix(f".{path.name}")


def temp_name_prefix(stem: str) -> str:
    """``"<stem>.<host>-<pid>."``: how this process's temporaries begin.

    A temporary is named ``temp_name_prefix(stem) + <random> + ".tmp"``, so
    that :func:`remove_stale_temporaries` can tell a dead run's from a live
    one's.
    """
    return f"{stem}.{socket.gethostname()}-{os.getpid()}."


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
    return remove_stale_temporaries(path.parent, stem=f".{path.name}")


def remove_stale_temporaries(
    folder: str | os.PathLike,
    stem: str | None = None,
    before_removal: Callable[[Path], object] | None = None,
) -> list[Path]:
    """Remove the temporaries in ``folder`` whose run no longer lives.

    A temporary is a file or folder named by :func:`temp_name_prefix`
    (``<stem>.<host>-<pid>.<random>.tmp``). Only this host's are considered,
    and only those whose process is gone; links are never followed.

    Args:
        folder: where to look (not recursively).
        stem: only temporaries of this stem; ``None``: those of any hidden
            stem (a name beginning with ``.``).
        before_removal: called with each stale temporary before it is
            removed (e.g. to remove what it records); its ``OSError`` is ignored.

    Returns:
        The temporaries removed.
    """
    host = re.escape(socket.gethostname())
    stem_pattern = r"\..+" if stem is None else re.escape(stem)
    pattern = re.compile(rf"^{stem_pattern}\.{host}-(\d+)\.[^.]+\.tmp$")
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return []
    removed = []
    for entry in entries:
        match = pattern.match(entry.name)
        if match is None or process_alive(int(match.group(1))):
            continue
        if before_removal is not None:
            with suppress(OSError):
                before_removal(entry)
        try:
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
        except OSError:  # another user's, or removed meanwhile
            continue
        removed.append(entry)
    return removed


def remove_tree(folder: str | os.PathLike, timeout_s: float = 10.0) -> bool:
    """Remove ``folder`` and everything in it, retrying while others still write.

    Processes that are stopping (a pool's or Ray's workers) may write their
    last files into it while it goes: the removal is retried every 0.1 s
    for up to ``timeout_s``.

    Returns:
        Whether it is gone.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        shutil.rmtree(folder, ignore_errors=True)
        if not os.path.lexists(folder):
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host lives (this process counts as alive)."""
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


# ---------------------------------------------------------------------------
# The rules every writer follows: no symbolic links, writable, one writer


def refuse_symlink(path: str | os.PathLike) -> None:
    """Refuse to write to or through ``path`` if it is a symbolic link.

    Raises:
        ValueError: ``path`` is a symbolic link (dangling or not).
    """
    if os.path.islink(path):
        raise ValueError(
            f"{os.fspath(path)}: is a symbolic link; bcirl does not write through "
            "symbolic links (give the real path)"
        )


def check_new_output(path: str | os.PathLike, *, folder: bool) -> Path:
    """Check, before any work, that a new output can be made at ``path``.

    The one rule of every output (the ``--out`` of every command): the path
    must not be a symbolic link; nothing may be there, or, for a folder, only
    an empty folder; the nearest existing folder above it must take new
    files (the folders between are created by the write).

    Args:
        path: the output file or folder.
        folder: the output is a folder.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: ``path`` is a symbolic link, or something is there (a
            file, or a folder that is not empty; for a file output, anything).
        OSError: no file can be created where it goes (naming that folder).
    """
    path = Path(path)
    refuse_symlink(path)
    check_writable(path.parent)
    taken = _taken(path, folder)
    if taken is not None:
        raise ValueError(taken)
    return path


def check_writable(folder: str | os.PathLike) -> Path:
    """Check, before any work, that files can be created in ``folder``.

    ``folder`` or, where it does not exist yet, its nearest existing ancestor
    (the folders between are created by the write) must take a new file: a
    probe file is created and removed there, so that permissions, read-only
    file systems and full disks that refuse new files are all caught.

    Args:
        folder: where the output will be written.

    Returns:
        The folder that was probed.

    Raises:
        OSError: no file can be created there (naming that folder).
        ValueError: the nearest existing path is a file, not a folder.
    """
    probe_dir = Path(folder)
    while not os.path.lexists(probe_dir) and probe_dir != probe_dir.parent:
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        raise ValueError(f"{probe_dir}: is not a folder")
    try:
        fd, name = tempfile.mkstemp(
            dir=probe_dir, prefix=temp_name_prefix(".probe"), suffix=".tmp"
        )
    except OSError as exc:
        if exc.errno is None:
            raise
        raise type(exc)(exc.errno, exc.strerror, str(probe_dir)) from exc
    os.close(fd)
    os.unlink(name)
    return probe_dir


class OutputInUse(ValueError):
    """Another bcirl process is writing the same output."""


def _lock_path(path: Path) -> Path:
    return path.parent / f".{path.name}.lock"


@contextmanager
def output_lock(path: str | os.PathLike) -> Iterator[None]:
    """Hold the output ``path`` for this process while the body writes it.

    The lock is an exclusive ``flock`` on the hidden sibling file
    ``.<name>.lock``, which holds the owner's process id and is removed on
    release. The operating system releases the lock of a process that dies,
    so a file left by a killed run never blocks the next one. Where the
    folder takes no new file (read-only, no permission) nothing can be
    written there either, and the output is not locked; nor where ``flock``
    does not exist (Windows).

    Args:
        path: the output (dataset or run folder, file).

    Raises:
        OutputInUse: another process holds ``path`` (one line naming its pid).
    """
    path = Path(path)
    fd = _acquire(path) if fcntl is not None else None
    if fd is None:
        yield
        return
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        yield
    finally:
        try:
            os.unlink(_lock_path(path))  # while still holding it (see _acquire)
        except OSError:
            pass
        os.close(fd)


def _acquire(path: Path) -> int | None:
    """The locked descriptor of ``path``'s lock file; ``None`` if none can be made."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = _lock_path(path)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
        except OSError as exc:
            if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
                return None  # the write will say what is wrong, naming its file
            if exc.errno == errno.ELOOP:
                refuse_symlink(lock)
            raise
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.read(fd, 32).decode("ascii", "replace").strip()
            os.close(fd)
            who = f" (pid {owner})" if owner.isdigit() else ""
            raise OutputInUse(f"{path}: in use by another bcirl process{who}") from None
        except BaseException:
            os.close(fd)
            raise
        # the holder before us may have removed the file after we opened it:
        # then our lock is on a file nobody else will open; try again
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(lock, follow_symlinks=False))
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


@contextmanager
def atomic_files(folder: str | os.PathLike) -> Iterator[Path]:
    """Write a set of files (and subfolders) into ``folder`` as one step.

    The body writes into the yielded staging folder (a hidden temporary inside
    ``folder``). On success each file is moved into place with
    ``os.replace`` (replacing an earlier copy), the subfolders being created
    as needed; on failure the staging folder is removed and ``folder`` is as
    it was. Every target is checked before the first move: none may be a
    symbolic link (nor lie in a linked subfolder) or a folder where a file
    goes.

    Args:
        folder: an existing folder (e.g. a run folder).

    Yields:
        The staging folder to fill.

    Raises:
        ValueError: a target is a symbolic link or a folder (nothing moved).
    """
    folder = Path(folder)
    refuse_symlink(folder)
    remove_stale_temporaries(folder, stem=".staging")
    staging = Path(
        tempfile.mkdtemp(dir=folder, prefix=temp_name_prefix(".staging"), suffix=".tmp")
    )
    try:
        os.chmod(staging, 0o777 & ~current_umask())
        yield staging
        moves: list[tuple[Path, Path]] = []
        for root, dirs, files in os.walk(staging):
            rel = Path(root).relative_to(staging)
            for name in sorted(dirs):
                target = folder / rel / name
                refuse_symlink(target)
                if target.exists() and not target.is_dir():
                    raise ValueError(f"{target}: exists and is not a folder")
            for name in sorted(files):
                target = folder / rel / name
                refuse_symlink(target)
                if target.is_dir():
                    raise ValueError(f"{target}: is a folder, not a file")
                moves.append((Path(root) / name, target))
        for source, target in moves:
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(source, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
