"""One module (or package) per ``bcirl reproduce NAME`` experiment.

Each experiment defines its frozen config dataclass, its defaults and
``run_experiment(config)``; its options and the printing of its results are
in :mod:`analysis.cli.reproduce`. The gridworld experiment is a package whose
``run_experiment`` is in :mod:`analysis.experiments.gridworld.experiment`.
"""
