"""Simulator backends: one episode of the highway scenario with a scripted ego.

* :mod:`~demo_gen.backends.base`: the :class:`~demo_gen.backends.base.SimulatorBackend`
  protocol and what every backend shares (the episode result, the ego's limits,
  the recorder, the controller's observation);
* :mod:`~demo_gen.backends.sumo`: libsumo (``--sim sumo``, the reference);
* :mod:`~demo_gen.backends.highway`: highway-env (``--sim highway-env``), with
  its environment classes in :mod:`~demo_gen.backends.highway_course`.

:data:`demo_gen.batch.SIMULATORS` maps the simulator names to these modules.
"""
