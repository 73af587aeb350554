"""The road domain: geometry, the dataset schema and IO, gridding and features.

Simulator-independent. Rooms, lowest first:

* :mod:`~bcirl.driving.road`: lanes, lane width, vehicle size, frames, actions;
* :mod:`~bcirl.driving.atomic`: the one atomic-write helper;
* :mod:`~bcirl.driving.dataset`: the dataset schema, validation and IO
  (pandas and pyarrow are allowed here, and only here in :mod:`bcirl`);
* :mod:`~bcirl.driving.grid`: the paper's driving grid MDP (cells, actions,
  transitions, rollouts);
* :mod:`~bcirl.driving.features`: the grid's feature sets;
* :mod:`~bcirl.driving.gridding`: continuous trajectories -> MDP batch.

:mod:`sumo_scenarios` and :mod:`demo_gen` take the road geometry from
:mod:`bcirl.driving.road`, so the data flows one way (``docs/ARCHITECTURE.md``).
Submodules load on first use, so ``import bcirl.driving.road`` stays light.
"""
