"""The ``bcirl`` console script: one parser, one module per command.

* :mod:`analysis.cli.generate`: ``generate``
* :mod:`analysis.cli.imports`: ``import``, ``export``
* :mod:`analysis.cli.fit`: ``fit``
* :mod:`analysis.cli.classify`: ``classify``
* :mod:`analysis.cli.bench`: ``bench``
* :mod:`analysis.cli.report`: ``report``
* :mod:`analysis.cli.rerun`: ``rerun``
* :mod:`analysis.cli.reproduce`: ``reproduce``

Every handler takes the parsed ``argparse.Namespace`` and returns an exit
status. Every command takes ``-q``/``--quiet`` (no progress bars,
:mod:`analysis.cli._progress`) and ``-v``/``--verbose`` (log INFO), before or
after its name; every ``--help`` shows the defaults
(:mod:`analysis.cli._parser`); ``bcirl --version`` prints the toolkit's
version (from the package metadata). :func:`main` turns what a user can fix
into one line on stderr and exit status 2: bad input (``ValueError`` and its
subclasses), operating-system errors (a missing file, permissions, a
read-only folder, a full disk: any ``OSError``), corrupt files (``EOFError``,
``zipfile.BadZipFile``) and a problem too large for memory. A fit that finds
no maximum of its log posterior (:class:`bcirl.estimators.evidence.NoMaximum`:
the data are not at fault) is one line and exit status 3. Ctrl-C ends with
one line and exit status 130, SIGTERM (``kill``) with one line and exit status
143; both run the cleanup that an error runs (worker processes stopped,
temporaries removed) (docs/ARCHITECTURE.md, "Conventions").

Both signals are raised as exceptions by handlers of :func:`main` that first
look where the signal landed. Numba's compiled code calls back into Python
while it converts an array it returns (``numba.core.serialize._numba_unpickle``)
and ignores an exception raised there: the process then dies of a segmentation
fault or raises ``SystemError``. A signal that lands in that callback is asked
for again a moment later, once the callback has returned. One whose exception
the interpreter swallows (raised in a finaliser such as ``__del__``: it goes
to ``sys.unraisablehook``) is asked for again too, so that no Ctrl-C is lost.
"""

from __future__ import annotations

import _thread
import argparse
import logging
import signal
import sys
import threading
import zipfile
from collections.abc import Callable, Sequence
from types import FrameType

from numba.core import serialize as _numba_serialize

from analysis.cli import (
    bench,
    classify,
    fit,
    generate,
    imports,
    report,
    reproduce,
    rerun,
)
from analysis.cli._parser import HelpFormatter, add_verbose, is_verbose
from analysis.cli._progress import add_quiet
from analysis.console import EXIT_INTERRUPTED
from bcirl import __version__
from bcirl.driving.provenance import command_line
from bcirl.estimators.evidence import NoMaximum

EXIT_BAD_INPUT = 2
#: exit status of a fit that found no maximum of its log posterior
EXIT_FIT_FAILED = 3
#: exit status after SIGTERM (128 + SIGTERM), as shells report it
EXIT_TERMINATED = 143

#: errors a user can fix: one line and :data:`EXIT_BAD_INPUT`
USER_ERRORS = (ValueError, OSError, EOFError, zipfile.BadZipFile, MemoryError)


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the cleanup runs."""


#: Python functions that numba's compiled code calls and whose exceptions it
#: drops (module docstring); a signal is never raised inside them
_UNRAISABLE = frozenset(
    f.__code__
    for f in (getattr(_numba_serialize, "_numba_unpickle", None),)
    if f is not None
)
#: seconds before a signal whose exception could not be raised is asked for again
_RETRY_S = 0.01
#: the exception each handled signal raises
_RAISES = {signal.SIGINT: KeyboardInterrupt, signal.SIGTERM: Terminated}


def _ask_again(signum: int) -> None:
    """Deliver ``signum`` to the main thread's handler again, shortly."""
    retry = threading.Timer(_RETRY_S, _thread.interrupt_main, (signum,))
    retry.daemon = True
    retry.start()


def _raising(exc: type[BaseException]) -> Callable[[int, FrameType | None], None]:
    """A signal handler raising ``exc`` where the interpreter can unwind it."""

    def handler(signum: int, frame: FrameType | None) -> None:
        while frame is not None:
            if frame.f_code in _UNRAISABLE:
                _ask_again(signum)
                return
            frame = frame.f_back
        raise exc

    return handler


def _keeping_signals(
    hook: Callable[[sys.UnraisableHookArgs], object], handled: Sequence[int]
) -> Callable[[sys.UnraisableHookArgs], None]:
    """An unraisable hook that asks again for a signal whose exception it gets."""

    def keep(unraisable: sys.UnraisableHookArgs) -> None:
        for signum in handled:
            if isinstance(unraisable.exc_value, _RAISES[signum]):
                _ask_again(signum)
                return
        hook(unraisable)

    return keep


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit with status 2.

    Every parser of ``bcirl`` (each command's is made by ``add_parser`` as this
    class) shows its defaults in ``--help`` and takes ``-v``/``--verbose``.
    """

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        add_verbose(self)

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"bcirl: error: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


def build_parser() -> argparse.ArgumentParser:
    """Build the full ``bcirl`` parser with every package's subcommands."""
    parser = _Parser(
        prog="bcirl",
        description="Driving demonstrations, behaviour-clustering IRL and reports.",
    )
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {__version__}"
    )
    add_quiet(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for command in (generate, imports, fit, classify, bench, report, rerun, reproduce):
        command.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``bcirl`` command line; returns the exit status.

    Args:
        argv: arguments without the program name; ``None`` reads ``sys.argv``.

    Returns:
        0 on success; 2 on an error the user can fix (:data:`USER_ERRORS`),
        3 on a fit that found no maximum (:class:`NoMaximum`), 130 on Ctrl-C
        and 143 on SIGTERM, each with one line on stderr.
    """
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits on --help and on errors
        return int(exc.code or 0)
    logging.basicConfig(
        level=logging.INFO if is_verbose(args) else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for signum, exc in _RAISES.items():
            # a Ctrl-C that the caller ignores (a background job) stays ignored
            if signum == signal.SIGINT and (
                signal.getsignal(signum) is not signal.default_int_handler
            ):
                continue
            previous[signum] = signal.signal(signum, _raising(exc))
    unraisable_hook = sys.unraisablehook
    if previous:
        sys.unraisablehook = _keeping_signals(unraisable_hook, tuple(previous))
    try:
        with command_line(["bcirl", *argv]):  # the provenance of what it writes
            try:
                return int(args.func(args))
            except SystemError as exc:
                behind = _signal_behind(exc)
                if behind is exc:
                    raise
                raise behind from None
    except Terminated:
        sys.stderr.write("bcirl: terminated\n")
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        sys.stderr.write("bcirl: interrupted\n")
        return EXIT_INTERRUPTED
    except USER_ERRORS as exc:
        sys.stderr.write(f"bcirl: error: {describe_error(exc)}\n")
        return EXIT_BAD_INPUT
    except NoMaximum as exc:
        sys.stderr.write(f"bcirl: error: the fit failed: {describe_error(exc)}\n")
        return EXIT_FIT_FAILED
    finally:
        sys.unraisablehook = unraisable_hook
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _signal_behind(exc: SystemError) -> BaseException:
    """The signal's exception behind ``exc``, or ``exc`` itself.

    A signal handler's exception raised while a compiled extension waits
    (Ray's ``ray.wait`` checks for signals) comes back as a ``SystemError``
    ("returned a result with an exception set") caused by it.
    """
    cause: BaseException | None = exc
    while cause is not None:
        if isinstance(cause, tuple(_RAISES.values())):
            return cause
        cause = cause.__cause__ or cause.__context__
    return exc


def describe_error(exc: BaseException) -> str:
    """One line naming the problem (and the file, for an operating-system error).

    Args:
        exc: the exception a command raised.

    Returns:
        The message without the ``bcirl: error:`` prefix.
    """
    if isinstance(exc, MemoryError):
        return "out of memory: the problem is too large for this machine"
    if isinstance(exc, OSError) and exc.strerror and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror}"
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    text = str(exc).strip()
    if isinstance(exc, EOFError | zipfile.BadZipFile):
        return f"corrupt or truncated file: {text or type(exc).__name__}"
    return text.splitlines()[0] if text else type(exc).__name__
