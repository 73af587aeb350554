"""analysis.pipeline: fit_gridded on the toy two-style road; fit_dataset end to end."""

from __future__ import annotations

from dataclasses import replace

import numba
import numpy as np
import pytest

from analysis.baseline import demo_statistics
from analysis.config import FitConfig
from analysis.outcome import FitOutcome
from analysis.parallel import Parallel, open_executor
from analysis.pipeline import (
    PRIOR_SCALE_TASK,
    DatasetFit,
    build_estimator,
    fit_dataset,
    fit_gridded,
    save_fit,
)
from analysis.road_figure import road_figure
from analysis.run_folder import load_run
from bcirl.driving.road import N_LANES
from bcirl.estimators import MaxEntIRL, NonparametricBCIRL
from bcirl.estimators.evidence import evidence_prior_scale


def test_nonparametric_finds_the_two_planted_styles(toy) -> None:
    out = fit_gridded(toy, "nonparametric", seed=3, max_iter=40, learning_rate=1.0)
    assert isinstance(out, FitOutcome)
    labels = out.model.labels
    styles = np.array(toy.styles)
    # each style sits in one cluster of its own
    for style in ("left", "right"):
        assert len(set(labels[styles == style])) == 1
    assert labels[styles == "left"][0] != labels[styles == "right"][0]
    # the left cluster's reward prefers steering left, the right one right
    w_left = out.model.reward_weights[labels[styles == "left"][0]]
    w_right = out.model.reward_weights[labels[styles == "right"][0]]
    assert w_left[0] > w_left[2] and w_right[2] > w_right[0]
    # the baseline is one reward, and it explains the data worse than the clusters
    assert out.baseline.method == "maxent" and out.baseline.n_clusters == 1
    assert out.model.map_loglik.mean() > out.baseline.map_loglik.mean() + 1.0
    np.testing.assert_allclose(out.model.responsibilities.sum(axis=1), 1.0)
    assert out.model.history.n_iterations >= 10
    assert np.all(out.model.history.seconds > 0)
    # the baseline is fitted to convergence, not to the model's budget, and
    # under the model's reward prior
    assert out.baseline.params["max_iter"] == MaxEntIRL().max_iter
    assert out.baseline.params["prior_scale"] == out.model.params["prior_scale"]
    assert out.model.params["alpha"] == 3.0


def test_same_seed_same_fit_other_seed_other_draws(toy) -> None:
    a = fit_gridded(toy, "nonparametric", seed=5, max_iter=12)
    b = fit_gridded(toy, "nonparametric", seed=5, max_iter=12)
    c = fit_gridded(toy, "parametric", k=2, seed=5, max_iter=12)
    d = fit_gridded(toy, "parametric", k=2, seed=6, max_iter=12)
    np.testing.assert_array_equal(a.model.reward_weights, b.model.reward_weights)
    np.testing.assert_array_equal(a.model.labels, b.model.labels)
    assert c.model.n_clusters == 2
    assert not np.allclose(c.model.reward_weights, d.model.reward_weights)
    np.testing.assert_array_equal(c.baseline.reward_weights, d.baseline.reward_weights)


def test_prior_scale_by_evidence_is_chosen_once_for_model_and_baseline(toy) -> None:
    """``prior_scale="evidence"``: the scale of largest one-reward evidence on
    the data being fitted, given to the model and to the baseline alike; a
    fixed scale is passed through."""
    chosen = evidence_prior_scale(toy.batch, toy.demos).prior_scale
    reports = []
    out = fit_gridded(
        toy,
        "nonparametric",
        seed=3,
        max_iter=3,
        prior_scale="evidence",
        progress=lambda *r: reports.append(r),
    )
    # the model's iterations: 3 EM iterations and the partition search, the
    # search counted in the budget (a bar is not full while it runs)
    model = [r for r in reports if r[0] == "nonparametric"]
    assert model == [("nonparametric", i, 4) for i in range(5)] + [
        ("nonparametric", 4, 4)
    ]
    # the choice's fits come first, one report each, then its end
    mine = [r for r in reports if r[0] == PRIOR_SCALE_TASK]
    assert reports[: len(mine)] == mine and mine[0] == (PRIOR_SCALE_TASK, 0, 1)
    n_fits = mine[-1][1]
    assert n_fits >= 3 and mine[-1] == (PRIOR_SCALE_TASK, n_fits, n_fits)
    assert [r[1] for r in mine[1:-1]] == list(range(1, n_fits + 1))
    assert out.model.params["prior_scale"] == chosen
    assert out.baseline.params["prior_scale"] == chosen
    # the baseline starts where the choice's fit ended, and ends where a fit
    # from zero does (the same model and stopping rule)
    cold = MaxEntIRL(prior_scale=chosen).fit(toy.batch, toy.demos)
    np.testing.assert_allclose(
        out.baseline.reward_weights, cold.reward_weights_, atol=1e-4
    )
    np.testing.assert_allclose(out.baseline.demo_loglik, cold.demo_loglik_, atol=1e-6)
    assert len(out.baseline.history.seconds) < len(cold.history_)
    fixed = fit_gridded(toy, "nonparametric", seed=3, max_iter=3, prior_scale=0.7)
    assert fixed.model.params["prior_scale"] == 0.7
    # on a training subset the choice is that subset's own
    half = np.arange(0, toy.demos.n_demos, 2)
    sub = replace(
        toy,
        batch=toy.batch.subset(half),
        demos=toy.demos.subset(half),
        episode_ids=tuple(toy.episode_ids[i] for i in half),
        styles=tuple(toy.styles[i] for i in half),
    )
    own = evidence_prior_scale(sub.batch, sub.demos).prior_scale
    assert (
        fit_gridded(sub, "maxent", prior_scale="evidence").model.params["prior_scale"]
        == own
    )


def test_maxent_method_is_its_own_baseline(toy) -> None:
    out = fit_gridded(toy, "maxent", max_iter=15)
    assert out.model is out.baseline
    assert out.model.n_clusters == 1
    assert np.all(out.model.labels == 0)


@pytest.mark.parametrize(
    ("method", "kwargs", "message"),
    [
        ("kmeans", {}, "unknown method"),
        ("parametric", {}, "needs the number of clusters"),
        ("parametric", {"k": 0}, "positive integer"),
        ("nonparametric", {"k": 2}, "k applies to"),
        ("maxent", {"n_bootstrap": 2}, "unknown parameter"),
    ],
)
def test_bad_method_arguments(toy, method, kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        fit_gridded(toy, method, **kwargs)


def test_build_estimator_constructs_and_checks_the_parameters() -> None:
    est = build_estimator("nonparametric", {"alpha": 4.0, "max_iter": 7})
    assert isinstance(est, NonparametricBCIRL)
    assert est.alpha == 4.0 and est.max_iter == 7
    assert isinstance(build_estimator("maxent", {}), MaxEntIRL)
    with pytest.raises(ValueError, match="unknown parameter.*alpha"):
        build_estimator("maxent", {"alpha": 3.0})


def test_unknown_styles_become_none(toy) -> None:
    styles = (None, float("nan"), "") + toy.styles[3:]
    out = fit_gridded(replace(toy, styles=styles), "maxent", max_iter=2)
    assert out.styles[:3] == (None, None, None) and out.styles[3:] == toy.styles[3:]


def test_no_demonstrations_is_refused(toy) -> None:
    empty = replace(
        toy,
        demos=toy.demos.subset(np.array([], dtype=np.int64)),
        episode_ids=(),
        styles=(),
    )
    with pytest.raises(ValueError, match="no demonstrations"):
        fit_gridded(empty, "maxent")


def test_no_road_figure_without_a_grid(toy) -> None:
    out = fit_gridded(toy, "maxent", max_iter=2)
    assert road_figure(out, toy, seed=0) is None


def test_fit_dataset_grids_fits_and_draws_the_road(scripted_dataset) -> None:
    config = FitConfig(mdp="paper", max_iter=8, seed=4)  # grid data
    fit = fit_dataset(scripted_dataset, config)
    assert isinstance(fit, DatasetFit) and fit.config == config
    assert fit.gridded.n_demos == 6 and fit.outcome.n_demos == 6
    assert fit.outcome.seed == 4 and fit.outcome.feature_set == "paper"
    assert fit.outcome.episode_ids == fit.gridded.episode_ids
    # the same fit as gridding and fitting by hand
    by_hand = fit_gridded(
        fit.gridded, "nonparametric", seed=4, **config.estimator_params()
    )
    np.testing.assert_array_equal(
        by_hand.model.reward_weights, fit.outcome.model.reward_weights
    )
    # plus the statistics baseline of the same demonstrations (fit_gridded: none)
    assert by_hand.gmm_baseline is None
    gmm = fit.outcome.gmm_baseline
    stats = demo_statistics(scripted_dataset.trajectories, fit.outcome.episode_ids)
    assert gmm is not None and gmm.seed == 4 and gmm.n_demos == 6
    np.testing.assert_array_equal(gmm.statistics, stats.to_numpy())
    road = fit.road
    assert road is not None
    assert (road.n_lanes, road.n_cells) == (N_LANES, fit.gridded.grid.n_cells)
    # one demonstration per style, one rollout per cluster, the MaxEnt rollout
    n_used = len(set(fit.outcome.model.labels.tolist()))
    assert len(road.panels) == 2 + n_used + 1
    assert road.panels[0].title.endswith("(aggressive)")
    assert road.panels[-1].title.startswith("single learned behaviour (MaxEnt IRL)")
    b = fit.outcome.styles.index("aggressive")
    demo = fit.gridded.demos.states[b, : fit.gridded.demos.lengths[b] + 1]
    lane, x = np.divmod(demo, road.n_cells)
    np.testing.assert_array_equal(road.panels[0].cells, np.stack([lane, x], axis=1))
    for panel in road.panels:
        assert panel.cells.shape[1] == 2 and panel.traffic is not None
        assert panel.traffic.shape[1:] == (N_LANES, road.n_cells)
    # the rollouts are the seed's: the same again, other ones for another seed
    again = road_figure(fit.outcome, fit.gridded, seed=4)
    other = road_figure(fit.outcome, fit.gridded, seed=5)
    assert all(
        np.array_equal(p.cells, q.cells)
        for p, q in zip(road.panels, again.panels, strict=True)
    )
    assert not all(
        np.array_equal(p.cells, q.cells)
        for p, q in zip(road.panels, other.panels, strict=True)
    )


def test_fit_dataset_beside_its_folds_is_the_fit_in_one_process(
    scripted_dataset,
) -> None:
    """With local workers the held-out refits run beside the fit of every
    demonstration: the same fit, the same evidence, bit for bit, and this
    process's kernel threads as they were."""
    config = FitConfig(mdp="paper", max_iter=3, seed=2, heldout_folds=3)
    threads = numba.get_num_threads()
    serial = fit_dataset(scripted_dataset, config).outcome
    with open_executor(Parallel(workers=2)) as executor:
        beside = fit_dataset(scripted_dataset, config, executor=executor).outcome
    assert numba.get_num_threads() == threads
    for got, want in ((beside.model, serial.model), (beside.baseline, serial.baseline)):
        np.testing.assert_array_equal(got.reward_weights, want.reward_weights)
        np.testing.assert_array_equal(got.labels, want.labels)
    assert serial.heldout is not None and beside.heldout is not None
    for name in ("fold", "model", "maxent"):
        np.testing.assert_array_equal(
            getattr(beside.heldout, name), getattr(serial.heldout, name)
        )


def test_only_a_fit_beside_folds_gives_its_threads_to_the_workers(
    scripted_dataset,
) -> None:
    """The fit of every demonstration runs a worker's share of the kernel
    threads while fold workers run beside it, and all of them without folds."""
    here = numba.get_num_threads()
    seen: dict[int, set[int]] = {}

    def recorder(folds: int):
        def progress(task: str, *_: int) -> None:
            if task == "nonparametric":
                seen.setdefault(folds, set()).add(numba.get_num_threads())

        return progress

    with open_executor(Parallel(workers=2)) as executor:
        for folds in (0, 3):
            config = FitConfig(mdp="paper", max_iter=2, heldout_folds=folds)
            fit_dataset(
                scripted_dataset, config, progress=recorder(folds), executor=executor
            )
    assert seen == {0: {here}, 3: {max(1, here // 2)}}
    assert numba.get_num_threads() == here


def test_fit_dataset_validates_first(scripted_dataset) -> None:
    with pytest.raises(ValueError, match="unknown feature set"):
        fit_dataset(scripted_dataset, FitConfig(features="fancy"))
    with pytest.raises(ValueError, match="--split-merge needs"):
        fit_dataset(scripted_dataset, FitConfig(method="maxent", split_merge=True))


def test_save_fit_records_the_dataset_relative_to_the_run(
    scripted_dataset, tmp_path
) -> None:
    fit = fit_dataset(scripted_dataset, FitConfig(method="maxent", max_iter=3))
    run_dir = save_fit(tmp_path / "runs" / "a", fit, scripted_dataset.path, note=1)
    run = load_run(run_dir)
    rel = run.config["dataset"]
    assert not rel.startswith("/")
    assert (run_dir / rel).resolve() == scripted_dataset.path.resolve()
    assert run.config["note"] == 1 and run.config["gridding"] == fit.config.gridding()
    assert run.config["gridding_result"]["grid"] == fit.gridded.grid.to_dict()
    assert run.road is not None and len(run.road.panels) == len(fit.road.panels)
    assert run.outcome.gmm_baseline is not None
    np.testing.assert_array_equal(
        run.outcome.gmm_baseline.labels, fit.outcome.gmm_baseline.labels
    )
