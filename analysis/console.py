"""The ``bcirl`` console script: Ctrl-C while the toolkit loads is one line too.

Loading :mod:`analysis.cli` (numpy, numba, pandas, scikit-learn, the kernels)
takes seconds; a Ctrl-C in that time ends with the same line and exit status
as one during a command (:mod:`analysis.cli.main`), not with a traceback.
"""

from __future__ import annotations

import sys

#: exit status after Ctrl-C (128 + SIGINT), as shells report it; known here,
#: before the command line loads (:mod:`analysis.cli.main` uses this one)
EXIT_INTERRUPTED = 130


def main() -> int:
    """Load the command line and run it; returns the exit status."""
    try:
        from analysis.cli import main as run
    except KeyboardInterrupt:
        sys.stderr.write("bcirl: interrupted\n")
        return EXIT_INTERRUPTED
    return run()
