"""Sharded fits (:mod:`bcirl.sharded`): the batch's figures, bit for bit.

Every computation an estimator makes of a batch is checked against the
unsharded batch with exact equality, on the paper-style toy and on a windowed
kinematic batch, for views (``subset``) and for pairs in any order; whole fits
(the prior scale's choice, BCIRL and the MaxEnt baseline) are checked the same
way, in this process and on a real two-node Ray cluster (``ray_cluster``).
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from analysis.parallel import Parallel, open_executor
from analysis.pipeline import fit_gridded
from bcirl import causal, softvi
from bcirl.driving.kinematic_gridding import grid_kinematic
from bcirl.sharded import in_process, plan_shards
from tests.test_kinematic import synthetic_dataset


@pytest.fixture(scope="module")
def windowed():
    data, _ = synthetic_dataset(np.random.default_rng(4), n_demos=7, steps=23)
    g = grid_kinematic(data)
    assert g.batch.segments is not None  # windows: the case with most bookkeeping
    return g.batch, g.demos


@pytest.fixture(scope="module")
def toy_data(make_toy_gridded):
    g = make_toy_gridded(np.random.default_rng(11), n_per_style=6)
    return g.batch, g.demos


def test_the_plan_partitions_the_demonstrations_by_work(windowed):
    batch, _ = windowed
    work = batch.reachable_counts()
    for n_shards in (1, 2, 3, batch.n_mdps):
        plan = plan_shards(batch, n_shards)
        assert len(plan) == n_shards
        np.testing.assert_array_equal(
            np.sort(np.concatenate(plan)), np.arange(batch.n_mdps)
        )
        loads = [work[idx].sum() for idx in plan]
        # greedy by work: no shard exceeds the mean by more than one demonstration
        assert max(loads) <= work.sum() / n_shards + work.max()
    with pytest.raises(ValueError, match="shards"):
        plan_shards(batch, batch.n_mdps + 1)


def _pairs(rng, n_mdps, n_clusters):
    """Pairs in a shuffled order, some repeated."""
    mdp = np.repeat(np.arange(n_mdps), n_clusters)
    cluster = np.tile(np.arange(n_clusters), n_mdps)
    pick = rng.permutation(mdp.size)
    pick = np.concatenate([pick, pick[:3]])
    return mdp[pick], cluster[pick]


@pytest.mark.parametrize("data", ["toy_data", "windowed"])
@pytest.mark.parametrize("n_shards", [2, 3])
def test_every_computation_is_the_batchs_bit_for_bit(request, data, n_shards):
    batch, demos = request.getfixturevalue(data)
    sharded = in_process(batch, demos, n_shards)
    rng = np.random.default_rng(n_shards)
    thetas = rng.normal(size=(3, batch.n_features))
    view_idx = np.array([4, 0, 2, 5, 1])
    for b, s in ((batch, sharded), (batch.subset(view_idx), sharded.subset(view_idx))):
        d = demos if b is batch else demos.subset(view_idx)
        assert s.n_mdps == b.n_mdps and s.n_features == b.n_features
        np.testing.assert_array_equal(s.reachable_counts(), b.reachable_counts())
        pm, pc = _pairs(rng, b.n_mdps, thetas.shape[0])
        want = softvi.evaluate_pairs(b, thetas, pm, pc, d, keep_policies=True)
        got = softvi.evaluate_pairs(s, thetas, pm, pc, d, keep_policies=True)
        for name in ("loglik", "log_z", "feature_expectation"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
        assert got.actual_updates == want.actual_updates
        which = rng.permutation(pm.size)[:7]
        np.testing.assert_array_equal(
            softvi.stored_feature_expectations(s, got.policies, which),
            softvi.stored_feature_expectations(b, want.policies, which),
        )
        np.testing.assert_array_equal(
            causal.stored_causal_terms(s, d, got.policies, which),
            causal.stored_causal_terms(b, d, want.policies, which),
        )
        ct_s, ct_b = (
            causal.causal_terms(s, d, thetas, pm, pc),
            causal.causal_terms(b, d, thetas, pm, pc),
        )
        np.testing.assert_array_equal(ct_s.loglik, ct_b.loglik)
        np.testing.assert_array_equal(ct_s.grad, ct_b.grad)
        np.testing.assert_array_equal(
            causal.causal_hessian(s, d, thetas[1]),
            causal.causal_hessian(b, d, thetas[1]),
        )
        np.testing.assert_array_equal(
            softvi.demo_feature_counts(s, d), softvi.demo_feature_counts(b, d)
        )


def test_overwritten_policies_and_foreign_demonstrations_are_refused(windowed):
    batch, demos = windowed
    sharded = in_process(batch, demos, 2)
    thetas = np.zeros((1, batch.n_features))
    buffer = softvi.PolicyBuffer()
    first = softvi.evaluate_pairs(
        sharded, thetas, keep_policies=True, policy_buffer=buffer
    )
    softvi.evaluate_pairs(sharded, thetas, keep_policies=True, policy_buffer=buffer)
    with pytest.raises(RuntimeError, match="overwritten"):
        softvi.stored_feature_expectations(sharded, first.policies, np.array([0]))
    other = demos.subset(np.arange(1, batch.n_mdps)[::-1])
    with pytest.raises(ValueError, match="its own demonstrations"):
        softvi.evaluate_pairs(
            sharded.subset(np.arange(batch.n_mdps - 1)), thetas, demos=other
        )


class _Gridded:
    """``gridded`` with its batch replaced (the fields :func:`fit_gridded` reads)."""

    def __init__(self, gridded, batch):
        self.__dict__.update(vars(gridded))
        self.batch = batch


def _assert_same_fit(got, want):
    for est in ("model", "baseline"):
        a, b = getattr(got, est), getattr(want, est)
        for name in ("reward_weights", "cluster_weights", "labels", "demo_loglik"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        np.testing.assert_array_equal(a.history.loglik, b.history.loglik)
        assert a.params == b.params


@pytest.fixture(scope="module")
def styles_gridded(make_toy_gridded):
    return make_toy_gridded(np.random.default_rng(5), n_per_style=6)


@pytest.fixture(scope="module")
def local_fit(styles_gridded):
    fit = fit_gridded(styles_gridded, "nonparametric", seed=2, prior_scale="evidence")
    assert fit.model.reward_weights.shape[0] == 2  # both planted styles found
    return fit


def test_a_fit_of_three_shards_is_the_fit_of_the_batch(styles_gridded, local_fit):
    g = styles_gridded
    sharded = _Gridded(g, in_process(g.batch, g.demos, 3))
    got = fit_gridded(sharded, "nonparametric", seed=2, prior_scale="evidence")
    _assert_same_fit(got, local_fit)
    assert sharded.batch.n_shards == 3 and sharded.batch.stats.calls > 0


@pytest.mark.ray
def test_a_fit_on_two_ray_workers_is_the_local_fit(
    ray_cluster, styles_gridded, local_fit, caplog
):
    cluster = Parallel(executor="ray", ray_address=ray_cluster.address)
    with open_executor(cluster) as executor, caplog.at_level(logging.INFO):
        assert executor.n_shards == 2
        got = fit_gridded(
            styles_gridded,
            "nonparametric",
            seed=2,
            prior_scale="evidence",
            executor=executor,
        )
    _assert_same_fit(got, local_fit)
    assert "sharded over 2 Ray workers" in caplog.text
