"""``python -m analysis.cli``: the ``bcirl`` console script."""

from analysis.cli.main import main

raise SystemExit(main())
