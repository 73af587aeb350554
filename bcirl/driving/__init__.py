"""The road domain: geometry, the dataset schema and IO, gridding and features.

Simulator-independent. pandas (and pyarrow, through it) is used by the dataset
modules (schema, dataset, episode_store) and by the gridding, which reads their
tables; nothing else in :mod:`bcirl` imports it. Rooms, lowest first:

* :mod:`~bcirl.driving.road`: lanes, lane width, vehicle size, frames, actions;
* :mod:`~bcirl.driving.atomic`: the one atomic-write helper;
* :mod:`~bcirl.driving.schema`: the dataset's columns, coercion and invariants;
* :mod:`~bcirl.driving.dataset`: the :class:`~bcirl.driving.dataset.Dataset`
  container, its manifest, reading and writing;
* :mod:`~bcirl.driving.episode_store`: the resumable incremental writer of
  batch generation;
* :mod:`~bcirl.driving.grid`: the paper's driving grid MDP (cells, actions,
  transitions, rollouts);
* :mod:`~bcirl.driving.features`: the grid's feature sets;
* :mod:`~bcirl.driving.gridding`: continuous trajectories -> MDP batch.

:mod:`sumo_scenarios` and :mod:`demo_gen` take the road geometry from
:mod:`bcirl.driving.road`, so the data flows one way (``docs/ARCHITECTURE.md``).
Submodules load on first use, so ``import bcirl.driving.road`` stays light.
"""
