"""analysis.config: FitConfig's defaults, checks and estimator arguments."""

from __future__ import annotations

from dataclasses import replace

import pytest

from analysis.cli.main import build_parser
from analysis.config import FitConfig, method_label, validate_method
from analysis.experiments import cross_sim, driving_grid, driving_sumo


def test_defaults_leave_the_estimators_their_own() -> None:
    config = FitConfig()
    assert config.method == "nonparametric" and config.alpha == 3.0
    assert config.mdp == "paper" and config.features is None
    assert config.seed == 0
    assert config.estimator_params() == {}
    assert config.gridding() == {"mdp": "paper", "feature_set": "paper"}
    kinematic = FitConfig(mdp="kinematic")
    assert kinematic.gridding() == {"mdp": "kinematic", "feature_set": "kinematic"}
    config.validate()


def test_estimator_params_hold_what_is_set() -> None:
    config = FitConfig(learning_rate=0.3, prior_scale=0.5, max_iter=9, split_merge=True)
    assert config.estimator_params() == {
        "learning_rate": 0.3,
        "prior_scale": 0.5,
        "max_iter": 9,
        "split_merge": True,
    }


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"method": "kmeans"}, "unknown method"),
        ({"method": "parametric"}, "needs the number of clusters"),
        ({"k": 2}, "k applies to"),
        ({"features": "fancy"}, "unknown feature set .fancy."),
        ({"mdp": "kinematic", "features": "rich"}, "for the kinematic MDP"),
        ({"mdp": "grid"}, "unknown MDP"),
        ({"alpha": 0.0}, "alpha .--alpha. must be a finite number > 0"),
        ({"alpha": float("inf")}, "alpha .--alpha. must be a finite number > 0"),
        ({"learning_rate": float("nan")}, "learning_rate"),
        ({"prior_scale": float("inf")}, "--prior-scale"),
        ({"learning_rate": -1.0}, "learning_rate"),
        ({"prior_scale": 0.0}, "--prior-scale"),
        ({"max_iter": 0}, "--max-iter"),
        ({"method": "maxent", "split_merge": True}, "--split-merge needs"),
    ],
)
def test_impossible_settings_are_refused(changes, message) -> None:
    with pytest.raises(ValueError, match=message):
        replace(FitConfig(), **changes).validate()


def test_validate_method_and_labels() -> None:
    validate_method("parametric", 3)
    with pytest.raises(ValueError, match="positive integer"):
        validate_method("parametric", True)
    assert method_label("nonparametric") == "Nonparametric BCIRL"
    assert method_label("other") == "other"


def test_bcirl_fit_takes_its_defaults_from_fitconfig() -> None:
    args = build_parser().parse_args(
        ["fit", "data", "--method", "maxent", "--seed", "1", "--out", "run"]
    )
    d = FitConfig()
    assert (args.k, args.alpha, args.features) == (d.k, d.alpha, d.features)
    assert (args.lr, args.prior_scale, args.max_iter) == (
        d.learning_rate,
        d.prior_scale,
        d.max_iter,
    )
    assert args.split_merge is d.split_merge


@pytest.mark.parametrize(
    ("module", "config_cls", "expected"),
    [
        (driving_grid, driving_grid.DrivingGridConfig, ("paper", 1.0)),
        (driving_sumo, driving_sumo.DrivingSumoConfig, ("rich", 0.3)),
        (cross_sim, cross_sim.CrossSimConfig, ("rich", 0.3)),
    ],
)
def test_each_experiment_states_its_fit_as_overrides(
    module, config_cls, expected
) -> None:
    features, lr = expected
    assert module.FIT == replace(
        FitConfig(),
        features=features,
        learning_rate=lr,
        prior_scale=0.5,
        max_iter=60,
    )
    config = config_cls(seed=4, alpha=5.0)
    fit = config.fit_config()
    assert fit == replace(module.FIT, alpha=5.0, seed=5)
    args = build_parser().parse_args(
        ["reproduce", module.__name__.split(".")[-1].replace("_", "-")]
    )
    assert (args.features, args.lr, args.max_iter) == (features, lr, 60)
    assert (args.alpha, args.prior_scale) == (3.0, 0.5)
