"""The reward prior's scale chosen by evidence (empirical Bayes)."""

from __future__ import annotations

import numpy as np
import pytest

from bcirl.estimators.evidence import (
    PRIOR_SCALE_GRID,
    evidence_prior_scale,
    fisher_information,
    laplace_evidence,
)
from bcirl.estimators.mstep import fit_reward
from bcirl.gridworld import gridworld_transitions, macro_cell_features


def _planted(rng, sample_demos, scale: float, n: int = 12, horizon: int = 25):
    """Demonstrations of one reward whose 9 weights are ``scale * N(0, 1)``."""
    tr = gridworld_transitions(6, 0.1)
    reward = scale * rng.normal(size=(1, 9))
    return sample_demos(
        rng, tr, macro_cell_features(6, 2), reward, np.zeros(n, dtype=int), horizon
    )


def _whole_grid(batch, demos, grid) -> np.ndarray:
    """The one-reward evidence at every scale of ``grid``, each fitted from zero."""
    members = np.arange(demos.n_demos)
    out = []
    for sigma in grid:
        fit = fit_reward(batch, demos, members, sigma, gtol=1e-6)
        f = fisher_information(batch, demos, members, fit.theta)
        out.append(laplace_evidence(float(fit.demo_loglik.sum()), fit.theta, f, sigma))
    return np.array(out)


@pytest.mark.parametrize("scale", [0.2, 3.0])
def test_the_walk_finds_the_largest_evidence_of_the_whole_grid(
    rng, sample_demos, scale
):
    """Brute force: the evidence at every grid scale; the walk's choice is its
    argmax, and the evidence it reports is the grid's there."""
    batch, demos = _planted(rng, sample_demos, scale)
    grid = PRIOR_SCALE_GRID[::2]  # a factor of 2 apart: fewer fits
    brute = _whole_grid(batch, demos, grid)
    choice = evidence_prior_scale(batch, demos, grid=grid)
    # its fits stop at a looser tolerance (PRIOR_SCALE_GTOL): each evidence it
    # measured is the brute force's within a fifth of a nat, and its choice
    # is the grid's best up to that (the best two may be closer than that)
    for sigma, value in choice.evidence.items():
        assert value == pytest.approx(brute[grid.index(sigma)], abs=0.2)
    assert brute[grid.index(choice.prior_scale)] >= brute.max() - 0.4
    # and well away from the grid's ends, where a broken walk would stop
    assert grid[0] < choice.prior_scale < grid[-1]
    # it walked, rather than fitting every scale
    assert len(choice.evidence) < len(grid)


def test_the_scale_follows_the_rewards(rng, sample_demos):
    """Rewards ten times larger give a larger scale, and each scale is
    within a factor of 4 of the planted weights' spread."""
    chosen = {}
    for scale in (0.3, 3.0):
        batch, demos = _planted(rng, sample_demos, scale, n=20)
        chosen[scale] = evidence_prior_scale(batch, demos).prior_scale
        assert scale / 4 <= chosen[scale] <= scale * 4
    assert chosen[3.0] > 2 * chosen[0.3]


def test_a_walk_from_either_end_ends_at_the_same_scale(rng, sample_demos):
    batch, demos = _planted(rng, sample_demos, 1.0)
    grid = PRIOR_SCALE_GRID[::2]
    ends = {
        evidence_prior_scale(batch, demos, grid=grid, start=s).prior_scale
        for s in (grid[0], grid[-1])
    }
    assert len(ends) == 1


@pytest.mark.parametrize("grid", [(), (1.0, 0.5), (0.0, 1.0)])
def test_a_bad_grid_is_refused(rng, sample_demos, grid):
    batch, demos = _planted(rng, sample_demos, 1.0, n=2, horizon=5)
    with pytest.raises(ValueError, match="grid"):
        evidence_prior_scale(batch, demos, grid=grid)
