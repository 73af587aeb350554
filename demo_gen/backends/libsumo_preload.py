"""Importing this module loads libsumo (:func:`demo_gen.backends.sumo.load_libsumo`).

The batch's forkserver imports it once (:data:`demo_gen.batch.SIMULATOR_PRELOAD`),
so that each episode's process starts with libsumo loaded.
"""

from demo_gen.backends.sumo import load_libsumo

load_libsumo()
