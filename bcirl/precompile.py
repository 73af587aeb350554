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
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from tqdm import tqdm

from bcirl import _kernels, causal, softvi
from bcirl.mdp import Demonstrations, Features, MDPBatch, Transitions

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


def precompile(progress: bool = False) -> float:
    """Compile (or load) every kernel for every indicator type; returns seconds.

    Args:
        progress: show a bar on stderr, one step per indicator type.
    """
    t0 = time.perf_counter()
    types = tqdm(
        INDICATOR_TYPES,
        desc="bcirl: compiling kernels",
        unit="type",
        disable=not progress,
        file=sys.stderr,
    )
    for indicator_type in types:
        batch, demos = tiny_problem(indicator_type)
        softvi.compile_kernels(batch, demos)
        softvi.compile_kernels(batch)
        causal.compile_kernels(batch, demos)
        _kernels.subset_levels(*batch.reach, np.array([1, 0], dtype=np.int64))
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
