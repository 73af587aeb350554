"""Classification of new demonstrations under a fitted run (``bcirl classify``).

New demonstrations are gridded the way the run's config says
(:func:`grid_like_run`: its gridding options and its own grid geometry and
decision interval, so that they get the same states and features), then
each gets its posterior over the run's clusters (:func:`cluster_posterior`,
the paper's Eq. 5); :func:`classify` puts both together. See
docs/ARCHITECTURE.md ("analysis/").

Axis conventions: ``n`` new demonstrations, ``m`` clusters of the run.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from scipy.special import logsumexp

from analysis.outcome import FitOutcome
from analysis.progress import Progress, Stages
from analysis.run_folder import Run
from bcirl.driving.gridding import GriddedDataset
from bcirl.driving.mdps import grid_any, grid_from_dict
from bcirl.mdp import Demonstrations, MDPBatch, check_demonstrations
from bcirl.softvi import evaluate_pairs


def cluster_posterior(
    batch: MDPBatch, demos: Demonstrations, run: Run | FitOutcome
) -> np.ndarray:
    """Posterior over a run's clusters for (new) demonstrations (paper Eq. 5).

    Args:
        batch: one MDP per demonstration, gridded like the run's data.
        demos: the demonstrations.
        run: the fitted run (its model's reward weights and cluster prior).

    Returns:
        ``[n, m]``; rows sum to 1.

    Raises:
        ValueError: the batch's feature count differs from the run's; no
            demonstrations.
    """
    outcome = run.outcome if isinstance(run, Run) else run
    model = outcome.model
    if batch.n_features != model.reward_weights.shape[1]:
        raise ValueError(
            f"the demonstrations have {batch.n_features} features, the run "
            f"{model.reward_weights.shape[1]}"
        )
    if demos.n_demos == 0:
        raise ValueError("no demonstrations to classify")
    check_demonstrations(batch, demos)
    ev = evaluate_pairs(batch, model.reward_weights, demos=demos, want_features=False)
    loglik = ev.loglik.reshape(batch.n_mdps, -1)
    with np.errstate(divide="ignore"):
        joint = loglik + np.log(model.cluster_weights)[None, :]
    return np.exp(joint - logsumexp(joint, axis=1, keepdims=True))


def grid_like_run(config: dict, dataset: Any) -> GriddedDataset:
    """Grid a dataset the way a run's config says.

    Uses the gridding options ``config["gridding"]`` and, where the run
    recorded it (``config["gridding_result"]["grid"]``), the run's own grid
    geometry and decision interval.

    Args:
        config: a run's config (``load_run(...).config``).
        dataset: a :class:`bcirl.driving.dataset.Dataset`.

    Returns:
        The :class:`bcirl.driving.gridding.GriddedDataset`.

    Raises:
        ValueError: bad dataset or gridding options, or a malformed grid.
    """
    options = dict(config.get("gridding") or {})
    grid = (config.get("gridding_result") or {}).get("grid")
    if grid is not None and "grid" not in options:
        try:
            options["grid"] = grid_from_dict(grid)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"the run's config has a malformed grid ({exc})") from exc
    return grid_any(dataset, **options)


#: the stages :func:`classify` reports
STAGES = ("grid", "posterior")


def classify(run: Run, dataset: Any, progress: Progress | None = None) -> pd.DataFrame:
    """Posterior over the run's clusters for each demonstration of ``dataset``.

    Args:
        run: the fitted run.
        dataset: a :class:`bcirl.driving.dataset.Dataset` with the new
            demonstrations.
        progress: gets each of :data:`STAGES` as it starts
            (:class:`analysis.progress.Stages`).

    Returns:
        One row per demonstration: ``episode_id``, ``style`` (empty where
        unknown), ``cluster`` (MAP), ``posterior`` (of the MAP cluster), then
        ``p_cluster_j`` per cluster ``j``.

    Raises:
        ValueError: bad dataset, or features that differ from the run's.
    """
    stages = Stages(progress, STAGES)
    stages.start("grid")
    gridded = grid_like_run(run.config, dataset)
    if tuple(gridded.feature_names) != run.outcome.feature_names:
        raise ValueError("the dataset was gridded into other features than the run's")
    stages.start("posterior")
    post = cluster_posterior(gridded.batch, gridded.demos, run)
    stages.finish()
    labels = np.argmax(post, axis=1)
    table = pd.DataFrame(
        {
            "episode_id": list(gridded.episode_ids),
            "style": [s if s is not None else "" for s in gridded.styles],
            "cluster": labels,
            "posterior": post[np.arange(len(labels)), labels],
        }
    )
    for j in range(post.shape[1]):
        table[f"p_cluster_{j}"] = post[:, j]
    return table
