"""Ray start, connect and shutdown: the toolkit's one place that does.

Both executors that run work on Ray use :func:`ray_session`: batch generation
(:mod:`demo_gen.batch`) and the independent trials, folds and sweeps of the
analysis (:mod:`analysis.parallel`). It either

- connects to an **existing cluster**, when an address is given (the
  ``address`` argument, ``--ray-address`` on the command line, or else the
  ``RAY_ADDRESS`` environment variable, :data:`ADDRESS_ENV`): then
  ``ray.init(address=...)`` gets no resource arguments (the cluster's nodes
  decide how many CPUs there are) and the tasks run on every node of the
  cluster; or
- starts a **private local instance** with ``workers`` CPUs, and stops it
  at the end. Its session folder (logs, sockets, the object store's
  spill) is a temporary folder of its own, ``bcirl-ray-*`` in the system
  temporary folder (``TMPDIR``), removed after the shutdown, where Ray
  would leave ``ray/session_*`` behind. Ray 2.61 turns token
  authentication on and ``ray.init`` writes a new token to
  ``~/.ray/auth_token``: unless a token is configured already
  (:func:`token_configured`), the instance gets the process's own token
  instead, written into that folder (:func:`_private_token`); or
- uses the instance the caller has already started (``ray.is_initialized()``)
  and leaves it running.

``ray.init`` installs signal handlers of its own in the calling process: a
Python SIGTERM handler that exits with the signal's number, and Ray's core
worker a native one that prints a stack dump; ``ray.shutdown`` leaves the
native handlers at the default. The session puts the caller's SIGTERM and
SIGINT handlers back after each (:func:`signal_handlers_kept`), so that a
command stopped by either, during the session or after it, still prints
its one line, exits with its own status and shuts Ray down on the way out.

An address that cannot be reached is refused with one line
(``ValueError``) before anything else happens, within
:data:`CONNECT_TIMEOUT_S`, instead of Ray's own minutes of retries; a
caller opens the session before it writes anything, so a bad address leaves
nothing behind.

The tasks a cluster runs import the toolkit on its nodes: every node needs
the same toolkit installation (e.g. its nodes started with ``ray start``
from the toolkit's environment).
"""

from __future__ import annotations

import logging
import os
import secrets
import signal
import socket
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import ModuleType

import numpy as np

from bcirl.driving.atomic import remove_tree

logger = logging.getLogger(__name__)

#: the executors of generation and of the analysis' independent tasks
EXECUTORS = ("local", "ray")
#: environment variable naming an existing cluster (Ray's own)
ADDRESS_ENV = "RAY_ADDRESS"
#: how long a cluster's address may take to accept a connection [s]
CONNECT_TIMEOUT_S = 5.0
#: how long the session folder's removal retries while Ray's processes exit [s]
REMOVE_TIMEOUT_S = 10.0
#: addresses Ray resolves itself (no host and port to try first)
SPECIAL_ADDRESSES = ("auto", "local")
#: Ray's token settings: the token itself, or the file that holds it
TOKEN_ENV = ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")
#: where Ray keeps (and, without one, writes) its token by default
DEFAULT_TOKEN_PATH = os.path.join("~", ".ray", "auth_token")
#: the file, in a private instance's session folder, that holds its token
TOKEN_FILE = "auth_token"


def check_executor(executor: str, workers: int, address: str | None) -> None:
    """Raise a one-line ``ValueError`` on a bad executor setting.

    Args:
        executor: one of :data:`EXECUTORS`.
        workers: worker processes (``local``) or the CPUs of a Ray instance
            started here (``ray``); >= 1.
        address: an existing cluster's address (``ray`` only), or ``None``.

    Raises:
        ValueError: unknown executor, workers not a positive integer, an
            address without executor ``ray``, an empty or malformed one.
    """
    if executor not in EXECUTORS:
        raise ValueError(
            f"unknown executor {executor!r} (choose from {', '.join(EXECUTORS)})"
        )
    if (
        isinstance(workers, bool)
        or not isinstance(workers, int | np.integer)
        or workers <= 0
    ):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if address is not None:
        if executor != "ray":
            raise ValueError("a Ray address (--ray-address) needs --executor ray")
        if not str(address).strip():
            raise ValueError("the Ray address (--ray-address) is empty")
        _host_port(str(address).strip())


def import_ray() -> ModuleType:
    """The ``ray`` module; ``ValueError`` without the ray extra."""
    try:
        # imported on use: ray is an optional extra and slow to import
        import ray
    except ImportError as exc:  # pragma: no cover - ray is in the test extra
        raise ValueError(
            "executor 'ray' needs the ray extra (pip install 'bcirl-toolkit[ray]')"
        ) from exc
    return ray


def resolve_address(address: str | None) -> str | None:
    """The cluster to connect to: ``address``, else ``$RAY_ADDRESS``, else none."""
    if address is None:
        address = os.environ.get(ADDRESS_ENV)
    if address is None or not address.strip():
        return None
    return address.strip()


def _host_port(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of ``[ray://]host:port``; ``None`` for ``auto``/``local``."""
    if address in SPECIAL_ADDRESSES:
        return None
    text = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(
            f"Ray address {address!r} is not HOST:PORT (or ray://HOST:PORT, auto)"
        )
    return host.strip("[]"), int(port)


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Raise a one-line ``ValueError`` unless ``address`` accepts a connection.

    Raises:
        ValueError: a malformed address, or nothing answers at it within
            ``timeout_s``.
    """
    target = _host_port(address)
    if target is None:
        return
    try:
        with socket.create_connection(target, timeout=timeout_s):
            pass
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__  # e.g. timed out
        raise ValueError(
            f"cannot reach the Ray cluster at {address}: {reason.lower()}"
        ) from None


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0] if lines else type(exc).__name__


#: the signals whose handlers :func:`signal_handlers_kept` keeps
_KEPT_SIGNALS = (signal.SIGTERM, signal.SIGINT)


@contextmanager
def signal_handlers_kept() -> Iterator[Callable[[], None]]:
    """Keep the caller's SIGTERM and SIGINT handlers through Ray's start and stop.

    ``ray.init`` sets its own handlers, and ``ray.shutdown`` leaves the
    signals' native handlers at the default (the process dies without its
    cleanup) while Python still lists the caller's. The handlers are put
    back by the function this yields (call it after ``ray.init``) and at
    the end of the block (after ``ray.shutdown``). Handlers belong to the
    main thread: elsewhere nothing is kept.
    """
    kept = {}
    if threading.current_thread() is threading.main_thread():
        kept = {sig: signal.getsignal(sig) for sig in _KEPT_SIGNALS}

    def restore() -> None:
        for sig, handler in kept.items():
            if handler is not None:  # None: set outside Python, not ours to set
                signal.signal(sig, handler)

    try:
        yield restore
    finally:
        restore()


@contextmanager
def ray_session(workers: int, address: str | None = None) -> Iterator[ModuleType]:
    """Ray, connected or started (module docstring); shut down at the end.

    Args:
        workers: CPUs of a local instance started here (ignored otherwise).
        address: an existing cluster (``None``: ``$RAY_ADDRESS``, and
            without it a local instance).

    Yields:
        The initialised ``ray`` module.

    Raises:
        ValueError: no ray extra; the address cannot be reached or refused
            the connection (one line, before any task runs).
    """
    ray = import_ray()
    if ray.is_initialized():  # the caller's own instance: used and kept
        yield ray
        return
    address = resolve_address(address)
    if address is not None:
        check_reachable(address)
    with (
        signal_handlers_kept() as restore,
        _session_folder(address) as folder,
        _private_token(folder),
    ):
        if address is None:
            try:
                ray.init(
                    num_cpus=workers,
                    include_dashboard=False,
                    log_to_driver=False,
                    logging_level=logging.WARNING,  # stderr is the command's
                    _temp_dir=folder,
                )
            finally:
                restore()
        else:
            try:
                # resources are the cluster's: num_cpus is refused when connecting
                ray.init(
                    address=address,
                    log_to_driver=False,
                    logging_level=logging.WARNING,
                )
            except Exception as exc:  # Ray's errors: ConnectionError, RuntimeError
                ray.shutdown()
                raise ValueError(
                    f"cannot connect to the Ray cluster at {address}: "
                    f"{_first_line(exc)}"
                ) from exc
            finally:
                restore()
            logger.info(
                "connected to the Ray cluster at %s (%g CPUs)",
                address,
                ray.cluster_resources().get("CPU", 0),
            )
        try:
            yield ray
        finally:
            ray.shutdown()


def token_configured() -> bool:
    """Whether Ray has a token of the user's: set in the environment or at home."""
    return any(os.environ.get(name) for name in TOKEN_ENV) or os.path.exists(
        os.path.expanduser(DEFAULT_TOKEN_PATH)
    )


#: the token of this process's private instances (Ray's driver keeps the
#: first one it reads for the rest of the process, so every instance of the
#: process must have the same)
_TOKEN: list[str] = []


@contextmanager
def _private_token(folder: str | None) -> Iterator[None]:
    """A private instance's token in its session ``folder``, for the session.

    Without a token of the user's (:func:`token_configured`), ``ray.init``
    would write a new one to ``~/.ray/auth_token`` and leave it there. The
    process's own token (:data:`_TOKEN`) goes instead into ``folder`` (owner
    only), which the session removes, and ``RAY_AUTH_TOKEN_PATH`` names it
    for the session (the processes Ray starts inherit it). ``None`` (a
    cluster's session) or a token of the user's: nothing changes.
    """
    if folder is None or token_configured():
        yield
        return
    if not _TOKEN:
        _TOKEN.append(secrets.token_hex(32))
    path = os.path.join(folder, TOKEN_FILE)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as out:
        out.write(_TOKEN[0])
    os.environ[TOKEN_ENV[1]] = path
    try:
        yield
    finally:
        os.environ.pop(TOKEN_ENV[1], None)


@contextmanager
def _session_folder(address: str | None) -> Iterator[str | None]:
    """A private instance's session folder, removed at the end (``None``: a cluster's).

    The folder is made before ``ray.init`` and removed after
    ``ray.shutdown`` (the caller's block ends inside this one). The removal
    retries for up to :data:`REMOVE_TIMEOUT_S` while exiting Ray processes may
    still write their last logs into it.
    """
    if address is not None:
        yield None
        return
    folder = tempfile.mkdtemp(prefix="bcirl-ray-")
    try:
        yield folder
    finally:
        remove_tree(folder, REMOVE_TIMEOUT_S)
