"""The paper's "Simple Gridworld Task" (``bcirl reproduce gridworld``), one module
per concept.

* :mod:`~analysis.experiments.gridworld.config`: the settings and the resolved
  configuration (:class:`~analysis.experiments.gridworld.config.GridworldConfig`);
* :mod:`~analysis.experiments.gridworld.methods`: the methods compared, each a
  function ``(problem, rng, config) -> Trace``;
* :mod:`~analysis.experiments.gridworld.trials`: the seeded trials, as tables;
* :mod:`~analysis.experiments.gridworld.planted`: what the planted rewards
  themselves allow (oracle labels, the planted partition's margin);
* :mod:`~analysis.experiments.gridworld.report`: summary table, ``summary.json``,
  CSV tables and ``report.md``;
* :mod:`~analysis.experiments.gridworld.figures`: the per-iteration figures;
* :mod:`~analysis.experiments.gridworld.experiment`: ``run_experiment``, the
  trials and the results folder.

Its options and ``run`` are :mod:`analysis.cli.reproduce.gridworld`.

See ``docs/ARCHITECTURE.md`` for the layers.
"""
