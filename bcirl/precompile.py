"""Compile every numba kernel ahead of the first fit (``python -m bcirl.precompile``).

The kernels of :mod:`bcirl._kernels` and :mod:`bcirl.causal` are compiled
with ``cache=True``: numba keeps the machine code of each (kernel, argument
types) pair in its cache (``__pycache__`` beside the sources, or
``NUMBA_CACHE_DIR``) and a later process loads it instead of compiling.
:func:`precompile` fills that cache for every argument type a fit, a
gridding or a benchmark passes, so that the first run after installation
compiles nothing. ``make demo`` and ``make test`` run it once per install
(docs/ARCHITECTURE.md, "Compiled kernels").

The argument types differ only in the integer type of the indicator features
(int8 for the driving MDPs, int32 for dense or gridworld features, int16 in
between, :class:`bcirl.mdp.Features`); every other array is converted to one
type at construction. Each is compiled on a tiny MDP of two states; windowed
batches take the same kernels through :meth:`bcirl.mdp.MDPBatch.flat`.

The kernels fall in two parts (:data:`PARTS`) that compile apart, and two
processes compile them at once: :func:`precompile` at installation, and
:func:`warm_up` before a fit in a process that meets an empty or stale cache.
"""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
from numba.core.registry import CPUDispatcher as Dispatcher
from tqdm import tqdm

from bcirl import _kernels, causal, softvi
from bcirl._process import DIE_WITH_PARENT
from bcirl.mdp import Demonstrations, Features, MDPBatch, RemoteBatch, Transitions

log = logging.getLogger(__name__)

#: the integer types :class:`bcirl.mdp.Features` keeps for its indicators
INDICATOR_TYPES = (np.int8, np.int16, np.int32)


def tiny_problem(indicator_type: type) -> tuple[MDPBatch, Demonstrations]:
    """Two MDPs of two states and two actions, with indicators of that type.

    Action 0 stays, action 1 moves to the other state; each (state, action)
    has one indicator feature and one dense feature, over a horizon of 3.
    """
    p = np.zeros((2, 2, 2))
    p[0, 0, 0] = p[1, 0, 1] = 1.0
    p[0, 1, 1] = p[1, 1, 0] = 1.0
    n_t = 3
    ind = np.arange(4, dtype=indicator_type).reshape(1, 1, 2, 2, 1)
    ind = np.broadcast_to(ind, (2, n_t, 2, 2, 1)).astype(indicator_type)
    dense = np.linspace(0.0, 1.0, 2 * n_t * 4).reshape(2, n_t, 2, 2, 1)
    features = Features(ind, dense, n_indicator=4)
    batch = MDPBatch(
        Transitions.from_dense(p), features, np.array([0, 1]), np.array([n_t, n_t])
    )
    demos = Demonstrations.from_lists(
        [[0, 1, 1, 0], [1, 0, 0, 1]], [[1, 0, 1], [1, 0, 1]]
    )
    return batch, demos


#: the two halves of the kernels, which compile apart: ``softvi`` the
#: backward and forward passes (:func:`bcirl.softvi.compile_kernels`), ``causal``
#: the signed passes and the Hessian's rows (:func:`bcirl.causal.compile_kernels`)
PARTS = ("softvi", "causal")

#: what a helper process runs: the parts named on its command line, each
#: ``TYPE:PART``; Ctrl-C is its parent's to handle (it is stopped by it)
_HELPER = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "from bcirl.precompile import compile_part; "
    "[compile_part(*task.split(':')) for task in sys.argv[1:]]"
)


def compile_part(indicator_type: str, part: str) -> None:
    """Compile (or load) one part of the kernels for one indicator type.

    Args:
        indicator_type: a name in :data:`INDICATOR_TYPES` (``"int8"``, ...).
        part: one of :data:`PARTS`.
    """
    batch, demos = tiny_problem(np.dtype(indicator_type).type)
    if part == "softvi":
        softvi.compile_kernels(batch, demos)
        softvi.compile_kernels(batch)
    elif part == "causal":
        causal.compile_kernels(batch, demos)
    else:
        raise ValueError(f"part must be one of {PARTS}, got {part!r}")


@contextmanager
def compiling_beside(
    tasks: Sequence[tuple[str, str]],
) -> Iterator[subprocess.Popen | None]:
    """Compile ``tasks`` (``(indicator type, part)``) in a helper process meanwhile.

    The block runs while a child process compiles the tasks into numba's
    cache (the same ``NUMBA_CACHE_DIR``), on one thread; the block's end
    waits for it, so that this process then loads what it compiled. The
    helper prints nothing: where it fails (say, a cache it cannot write),
    this process compiles those kernels itself when it first uses them. It
    is stopped if the block raises (Ctrl-C included), and dies with this
    process (:data:`bcirl._process.DIE_WITH_PARENT`). The block gets
    the helper's :class:`subprocess.Popen`; no tasks, or no process to be
    had (an operating-system error starting it): no helper, ``None``.
    """
    helper = None
    if tasks:
        try:
            helper = subprocess.Popen(
                [sys.executable, "-c", _HELPER, *(f"{t}:{p}" for t, p in tasks)],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env=dict(os.environ, NUMBA_NUM_THREADS="1"),
                preexec_fn=DIE_WITH_PARENT,
            )
        except OSError:  # no process to be had: this one compiles everything
            pass
    if helper is None:
        yield None
        return
    try:
        yield helper
        helper.wait()
    finally:
        if helper.poll() is None:
            helper.kill()
            helper.wait()


def kernels_missed() -> bool:
    """Whether this process compiled a kernel that numba's cache did not hold."""
    return any(sum(kernel.stats.cache_misses.values()) for kernel in _dispatchers())


def _dispatchers() -> Iterator[Any]:
    """Every numba kernel of :mod:`bcirl._kernels` and :mod:`bcirl.causal`."""
    for module in (_kernels, causal):
        for value in vars(module).values():
            if isinstance(value, Dispatcher):
                yield value


#: the indicator types :func:`warm_up` has compiled or loaded in this process
_WARM: set[str] = set()


def warm_up(batch: MDPBatch, demos: Demonstrations) -> None:
    """Compile or load every kernel a fit of ``batch`` runs, before it runs.

    Where numba's cache was found wanting in this process (the gridding's
    kernels were compiled: a new ``NUMBA_CACHE_DIR``, edited sources), a
    helper process compiles the causal part while this one compiles the
    softvi part (:func:`compiling_beside`), and this process loads the
    helper's. With the cache filled, both are loaded here. Once a type is
    warm in this process, a later call returns at once.
    """
    if isinstance(batch, RemoteBatch):  # its shards compiled theirs
        return
    kind = batch.features.indicator.dtype.name
    if kind in _WARM:
        return
    beside = [(kind, "causal")] if kernels_missed() else []
    if beside:
        log.info("numba's cache missed: compiling %s kernels in two processes", kind)
    with compiling_beside(beside):
        softvi.compile_kernels(batch, demos)
    causal.compile_kernels(batch, demos)
    _WARM.add(kind)


def precompile(progress: bool = False) -> float:
    """Compile (or load) every kernel for every indicator type; returns seconds.

    A helper process compiles the causal parts (:func:`compiling_beside`)
    while this one compiles the softvi parts, then this one loads the
    helper's (each part once in this process, so that its kernels are
    loaded here).

    Args:
        progress: show a bar on stderr, one step per (indicator type, part).
    """
    t0 = time.perf_counter()
    kinds = [np.dtype(t).name for t in INDICATOR_TYPES]
    with tqdm(
        total=len(kinds) * len(PARTS),
        desc="bcirl: compiling kernels",
        unit="part",
        disable=not progress,
        file=sys.stderr,
    ) as bar:
        with compiling_beside([(kind, "causal") for kind in kinds]):
            for kind in kinds:
                compile_part(kind, "softvi")
                bar.update()
        for kind in kinds:
            compile_part(kind, "causal")
            bar.update()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    """``python -m bcirl.precompile [-q]``: fill numba's cache, print the time."""
    parser = argparse.ArgumentParser(
        prog="python -m bcirl.precompile", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bar, print nothing"
    )
    args = parser.parse_args(argv)
    seconds = precompile(progress=not args.quiet)
    if not args.quiet:
        print(f"bcirl: kernels compiled or loaded in {seconds:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
