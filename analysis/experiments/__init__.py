"""One module per ``bcirl reproduce NAME`` experiment.

Each module defines ``add_arguments(parser)`` and ``run(args) -> int``;
:mod:`analysis.cli.reproduce` lists them in ``EXPERIMENTS``.
"""
