"""What the driving experiments share: their fit and records.

Each driving experiment's config is flat (its fields are what
``summary.json`` and ``config.json`` record) and takes the defaults of its
fit fields (:data:`FIT_FIELDS`) from a module-level
:class:`analysis.config.FitConfig`, its explicit overrides of the toolkit's
defaults (docs/ARCHITECTURE.md, "analysis/"). :func:`experiment_fit` turns
such a config back into the :class:`~analysis.config.FitConfig` that
:func:`analysis.pipeline.fit_dataset` takes. Their shared options are in
:mod:`analysis.cli.reproduce._options`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from analysis.config import FitConfig

#: the fields an experiment's config shares with :class:`FitConfig`
FIT_FIELDS = (
    "mdp",
    "features",
    "alpha",
    "learning_rate",
    "prior_scale",
    "max_iter",
    "heldout_folds",
)
#: the kinematic MDP's resolution, in the configs of the simulator experiments
RESOLUTION_FIELDS = ("cell_length_m", "dt_s")


def experiment_fit(defaults: FitConfig, config: Any) -> FitConfig:
    """The fit of an experiment: ``defaults`` with ``config``'s fit fields.

    Args:
        defaults: the experiment's :class:`FitConfig`.
        config: its resolved config (the :data:`FIT_FIELDS`, those of
            :data:`RESOLUTION_FIELDS` it has, and ``seed``).

    Returns:
        The fit, seeded with ``config.seed + 1`` (the data take ``seed``).
    """
    values = {name: getattr(config, name) for name in FIT_FIELDS}
    values |= {n: getattr(config, n) for n in RESOLUTION_FIELDS if hasattr(config, n)}
    return replace(defaults, seed=config.seed + 1, **values)


def plain(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with tuple values as lists (as JSON writes them)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in record.items()}
