"""analysis.runs: fit_gridded on a toy two-style road, the run folder round trip."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace

import numpy as np
import pytest

from analysis.runs import (
    RUN_SCHEMA_VERSION,
    FitOutcome,
    cluster_posterior,
    fit_gridded,
    load_run,
    save_run,
)
from bcirl.mdp import Demonstrations, Features, MDPBatch, Transitions
from bcirl.softvi import policy

N_LANES = 3
N_COLS = 8
HORIZON = 8
#: planted rewards on the action indicators: "left" steers left, "right" right
STYLE_THETA = {"left": np.array([2.0, 0.0, -2.0]), "right": np.array([-2.0, 0.0, 2.0])}


@dataclass(frozen=True)
class ToyGridded:
    """Stand-in for bcirl.driving.gridding.GriddedDataset (the duck-typed fields)."""

    batch: MDPBatch
    demos: Demonstrations
    episode_ids: tuple[str, ...]
    styles: tuple[str | None, ...]
    feature_names: tuple[str, ...]
    feature_set: str = "toy"


def toy_batch(n_mdps: int) -> MDPBatch:
    """A 3-lane road of 8 columns: actions left/forward/right move one column on.

    Each action succeeds w.p. 0.95, else the car stays put (at the road's edge
    a turn towards it goes straight on). Features: one indicator per action
    (shared by every MDP).
    """
    n_states = N_LANES * N_COLS
    p = np.zeros((n_states, 3, n_states))
    for lane in range(N_LANES):
        for col in range(N_COLS):
            s = col * N_LANES + lane
            for a, d_lane in enumerate((1, 0, -1)):
                new_lane = min(max(lane + d_lane, 0), N_LANES - 1)
                new_col = min(col + 1, N_COLS - 1)
                p[s, a, new_col * N_LANES + new_lane] += 0.95
                p[s, a, s] += 0.05
    ind = np.zeros((1, 1, n_states, 3, 1), dtype=np.int32)
    ind[0, 0, :, :, 0] = np.arange(3)[None, :]
    feats = Features(
        ind,
        np.zeros((1, 1, n_states, 3, 0)),
        3,
        ("steer_left", "forward", "steer_right"),
    )
    start = np.full(n_mdps, 1, dtype=np.int64)  # column 0, middle lane
    return MDPBatch(Transitions.from_dense(p), feats, start, np.full(n_mdps, HORIZON))


def toy_gridded(
    rng: np.random.Generator, n_per_style: int = 8, known: bool = True
) -> ToyGridded:
    """Demonstrations sampled from the planted soft-optimal policies."""
    styles = [s for s in STYLE_THETA for _ in range(n_per_style)]
    batch = toy_batch(len(styles))
    succ, prob = batch.transitions.successors, batch.transitions.prob
    state_seqs, action_seqs = [], []
    for b, style in enumerate(styles):
        pi = policy(batch, b, STYLE_THETA[style])
        s = int(batch.start_state[b])
        states, actions = [s], []
        for t in range(HORIZON):
            a = int(rng.choice(3, p=pi[t, s]))
            s = int(rng.choice(succ[s, a], p=prob[s, a]))
            states.append(s)
            actions.append(a)
        state_seqs.append(np.array(states))
        action_seqs.append(np.array(actions))
    demos = Demonstrations.from_lists(state_seqs, action_seqs)
    return ToyGridded(
        batch,
        demos,
        tuple(f"ep{b:03d}" for b in range(len(styles))),
        tuple(styles) if known else tuple(None for _ in styles),
        batch.features.names,
    )


@pytest.fixture
def toy(rng: np.random.Generator) -> ToyGridded:
    return toy_gridded(rng)


def test_nonparametric_finds_the_two_planted_styles(toy: ToyGridded) -> None:
    out = fit_gridded(toy, "nonparametric", seed=3, max_iter=40, learning_rate=1.0)
    assert isinstance(out, FitOutcome)
    labels = out.model.labels
    styles = np.array(toy.styles)
    # each style sits in one cluster of its own
    for style in STYLE_THETA:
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
    assert out.baseline.params["max_iter"] == 40
    assert out.model.params["alpha"] == 3.0


def test_same_seed_same_fit_other_seed_other_draws(toy: ToyGridded) -> None:
    a = fit_gridded(toy, "nonparametric", seed=5, max_iter=12)
    b = fit_gridded(toy, "nonparametric", seed=5, max_iter=12)
    c = fit_gridded(toy, "parametric", k=2, seed=5, max_iter=12)
    d = fit_gridded(toy, "parametric", k=2, seed=6, max_iter=12)
    np.testing.assert_array_equal(a.model.reward_weights, b.model.reward_weights)
    np.testing.assert_array_equal(a.model.labels, b.model.labels)
    assert c.model.n_clusters == 2
    assert not np.allclose(c.model.reward_weights, d.model.reward_weights)
    np.testing.assert_array_equal(c.baseline.reward_weights, d.baseline.reward_weights)


def test_maxent_method_is_its_own_baseline(toy: ToyGridded) -> None:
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
def test_bad_method_arguments(toy: ToyGridded, method, kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        fit_gridded(toy, method, **kwargs)


def test_unknown_styles_become_none(toy: ToyGridded) -> None:
    styles = (None, float("nan"), "") + toy.styles[3:]
    out = fit_gridded(replace(toy, styles=styles), "maxent", max_iter=2)
    assert out.styles[:3] == (None, None, None) and out.styles[3:] == toy.styles[3:]


def test_no_demonstrations_is_refused(toy: ToyGridded) -> None:
    empty = ToyGridded(
        toy.batch,
        toy.demos.subset(np.array([], dtype=np.int64)),
        (),
        (),
        toy.feature_names,
    )
    with pytest.raises(ValueError, match="no demonstrations"):
        fit_gridded(empty, "maxent")


def test_save_load_round_trip(tmp_path, toy: ToyGridded) -> None:
    out = fit_gridded(toy, "nonparametric", seed=1, max_iter=12)
    run_dir = tmp_path / "run"
    save_run(run_dir, out, {"dataset": None, "gridding": {}, "seed": 1})
    assert sorted(p.name for p in run_dir.iterdir()) == [
        "config.json",
        "fit.json",
        "fit.npz",
    ]
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no temp folder left
    run = load_run(run_dir)
    assert run.config["run_schema_version"] == RUN_SCHEMA_VERSION
    assert run.config["seed"] == 1
    got = run.outcome
    assert got.episode_ids == toy.episode_ids and got.styles == toy.styles
    assert got.feature_names == toy.feature_names
    for res_a, res_b in ((out.model, got.model), (out.baseline, got.baseline)):
        np.testing.assert_array_equal(res_a.reward_weights, res_b.reward_weights)
        np.testing.assert_array_equal(res_a.responsibilities, res_b.responsibilities)
        np.testing.assert_array_equal(res_a.labels, res_b.labels)
        np.testing.assert_array_equal(res_a.demo_loglik, res_b.demo_loglik)
        np.testing.assert_array_equal(res_a.history.seconds, res_b.history.seconds)
        assert res_a.history.cluster_sizes == res_b.history.cluster_sizes
    fit = json.loads((run_dir / "fit.json").read_text())
    cl0 = fit["model"]["clusters"][0]
    assert set(cl0["reward_weights"]) == set(toy.feature_names)
    assert cl0["reward_weights"]["steer_left"] == pytest.approx(
        out.model.reward_weights[0, 0]
    )
    assert len(fit["model"]["history"]) == out.model.history.n_iterations
    # the posterior of the training demos under the saved run equals the fit's
    post = cluster_posterior(toy.batch, toy.demos, run)
    np.testing.assert_allclose(post, out.model.responsibilities, atol=1e-9)


def test_save_refuses_to_overwrite(tmp_path, toy: ToyGridded) -> None:
    out = fit_gridded(toy, "maxent", max_iter=5)
    save_run(tmp_path / "run", out, {})
    before = (tmp_path / "run" / "fit.json").read_text()
    with pytest.raises(ValueError, match="already exists"):
        save_run(tmp_path / "run", out, {"other": 1})
    assert (tmp_path / "run" / "fit.json").read_text() == before
    with pytest.raises(ValueError, match="JSON"):
        save_run(tmp_path / "run2", out, {"bad": object()})
    assert not (tmp_path / "run2").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_load_rejects_missing_corrupt_and_other_versions(tmp_path, toy) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        load_run(tmp_path / "nothing")
    out = fit_gridded(toy, "maxent", max_iter=5)
    run_dir = save_run(tmp_path / "run", out, {})
    fit_path = run_dir / "fit.json"
    fit = json.loads(fit_path.read_text())
    fit["schema_version"] = "0"
    fit_path.write_text(json.dumps(fit))
    with pytest.raises(ValueError, match="schema version '0'"):
        load_run(run_dir)
    fit_path.write_text("{not json")
    with pytest.raises(ValueError, match="unreadable JSON"):
        load_run(run_dir)
    run2 = save_run(tmp_path / "run2", out, {})
    (run2 / "fit.npz").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="corrupt"):
        load_run(run2)
    run3 = save_run(tmp_path / "run3", out, {})
    (run3 / "config.json").unlink()
    with pytest.raises(ValueError, match="missing config.json"):
        load_run(run3)
