"""analysis.classify: posteriors under a run, new data gridded on the run's grid."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.classify import classify, cluster_posterior, grid_like_run
from analysis.config import FitConfig
from analysis.pipeline import fit_dataset, fit_gridded, save_fit
from analysis.run_folder import load_run, save_run
from bcirl.driving.dataset import make_manifest, write_dataset
from bcirl.driving.road import N_LANES
from demo_gen.scripted import (
    ScriptedConfig,
    episodes_to_tables,
    generate_demonstrations,
)

WORLD = ScriptedConfig(n_cells=12, n_vehicles=3)


def _scripted(path, world: ScriptedConfig, styles: dict[str, int], seed: int):
    rng = np.random.default_rng(seed)
    traj, eps = episodes_to_tables(
        world, generate_demonstrations(world, styles, rng), seed=seed
    )
    return write_dataset(path, traj, eps, make_manifest(scenario={}, generator={}))


def test_posterior_of_the_training_demos_is_the_fits(tmp_path, toy) -> None:
    out = fit_gridded(toy, "nonparametric", seed=1, max_iter=12)
    run = load_run(save_run(tmp_path / "run", out, {}))
    post = cluster_posterior(toy.batch, toy.demos, run)
    np.testing.assert_allclose(post, out.model.responsibilities, atol=1e-9)
    np.testing.assert_allclose(
        cluster_posterior(toy.batch, toy.demos, out), post, rtol=0, atol=0
    )
    empty = toy.demos.subset(np.array([], dtype=np.int64))
    with pytest.raises(ValueError, match="no demonstrations"):
        cluster_posterior(toy.batch, empty, out)


@pytest.fixture(scope="module")
def scripted_run(tmp_path_factory):
    """A nonparametric run of six scripted demonstrations, and its dataset."""
    root = tmp_path_factory.mktemp("classify")
    train = _scripted(root / "train", WORLD, {"aggressive": 3, "evasive": 3}, 1)
    fit = fit_dataset(train, FitConfig(mdp="paper", max_iter=10, seed=0))
    return load_run(save_fit(root / "run", fit, train.path)), train


def test_classify_the_training_data_gives_the_runs_clusters(scripted_run) -> None:
    run, train = scripted_run
    table = classify(run, train)
    assert list(table.columns[:4]) == ["episode_id", "style", "cluster", "posterior"]
    assert table["episode_id"].tolist() == list(run.outcome.episode_ids)
    assert table["cluster"].tolist() == run.outcome.model.labels.tolist()
    probs = table.filter(like="p_cluster_").to_numpy()
    assert probs.shape[1] == run.outcome.model.n_clusters
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(table["posterior"], probs.max(axis=1))


def test_new_data_is_gridded_on_the_runs_grid(scripted_run, tmp_path) -> None:
    run, _ = scripted_run
    longer = ScriptedConfig(n_cells=16, n_vehicles=3)
    data = _scripted(tmp_path / "long", longer, {"aggressive": 2}, 3)
    gridded = grid_like_run(run.config, data)
    assert gridded.grid.to_dict() == run.config["gridding_result"]["grid"]
    assert gridded.grid.n_cells == 12 and gridded.batch.n_states == 12 * N_LANES
    table = classify(run, data)
    assert len(table) == 2 and set(table["style"]) == {"aggressive"}


def test_other_features_or_a_bad_grid_are_refused(scripted_run) -> None:
    run, train = scripted_run
    rich = {**run.config, "gridding": {"feature_set": "rich"}}
    with pytest.raises(ValueError, match="other features"):
        classify(type(run)(run.path, run.outcome, rich), train)
    bad = {**run.config, "gridding_result": {"grid": {"n_cells": 3}}}
    with pytest.raises(ValueError, match="malformed grid"):
        grid_like_run(bad, train)
