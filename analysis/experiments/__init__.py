"""One module (or package) per ``bcirl reproduce NAME`` experiment.

Each experiment's entry module defines ``add_arguments(parser)`` and
``run(args) -> int``; :mod:`analysis.cli.reproduce` lists them in
``EXPERIMENTS``. The gridworld experiment is a package whose entry module is
:mod:`analysis.experiments.gridworld.cli`.
"""
