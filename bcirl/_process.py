"""Child processes that do not outlive the process that started them.

A child started with ``preexec_fn=`` :data:`DIE_WITH_PARENT` is killed by
Linux when its parent dies without cleaning up (``PR_SET_PDEATHSIG``), e.g.
on SIGKILL; elsewhere it is ``None`` and the parent's own cleanup is all
there is. Used for SUMO's runs (:mod:`demo_gen.sumo_runs`) and for the
compilation helper (:mod:`bcirl.precompile`).
"""

from __future__ import annotations

import ctypes
import signal
import sys
from collections.abc import Callable

#: ``prctl``'s option that sets the signal a child gets when its parent dies
_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Ask Linux to kill this (child) process when its parent dies."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


#: ``preexec_fn`` for :class:`subprocess.Popen`: :func:`die_with_parent` on Linux
DIE_WITH_PARENT: Callable[[], None] | None = (
    die_with_parent if sys.platform == "linux" else None
)
