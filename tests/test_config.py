"""analysis.config: FitConfig's defaults, checks and estimator arguments."""

from __future__ import annotations

from dataclasses import replace

import pytest

from analysis.cli.main import build_parser
from analysis.config import FitConfig, method_label, validate_method
from analysis.experiments import cross_sim, driving_grid, driving_sumo


def test_defaults_are_the_measured_best() -> None:
    config = FitConfig()
    assert config.method == "nonparametric" and config.alpha == 3.0
    assert config.mdp == "kinematic" and config.features is None
    assert config.seed == 0
    assert config.estimator_params() == {
        "learning_rate": 0.3,
        "prior_scale": "evidence",
        "max_iter": 10,
    }
    assert config.gridding() == {"mdp": "kinematic", "feature_set": "kinematic"}
    paper = FitConfig(mdp="paper")
    assert paper.gridding() == {"mdp": "paper", "feature_set": "paper"}
    config.validate()


def test_the_kinematic_resolution_reaches_the_gridding() -> None:
    config = FitConfig(cell_length_m=2.5, dt_s=0.5)
    config.validate()
    assert config.gridding() == {
        "mdp": "kinematic",
        "feature_set": "kinematic",
        "cell_length_m": 2.5,
        "dt_s": 0.5,
    }


def test_each_method_gets_only_what_it_takes() -> None:
    """MaxEnt is fitted to convergence (no learning rate, no EM budget);
    parametric BCIRL has no reward prior."""
    assert FitConfig(method="maxent").estimator_params() == {"prior_scale": "evidence"}
    assert FitConfig(method="parametric", k=2).estimator_params() == {
        "learning_rate": 0.3,
        "max_iter": 10,
    }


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
        ({"prior_scale": "bayes"}, "must be 'evidence' or a finite number"),
        ({"max_iter": 0}, "--max-iter"),
        ({"method": "maxent", "split_merge": True}, "--split-merge needs"),
        ({"cell_length_m": 0.0}, "cell_length_m .--cell-length. must be"),
        ({"dt_s": float("nan")}, "dt_s .--dt. must be"),
        ({"mdp": "paper", "dt_s": 0.5}, "need --mdp kinematic"),
        # a config file may hold anything (bcirl fit --config)
        ({"seed": -5}, r"seed \(--seed\) must be an integer >= 0, got -5"),
        ({"seed": 1.5}, "seed must be an integer >= 0, got 1.5"),
        ({"seed": True}, "seed must be an integer >= 0, got True"),
        ({"max_iter": "ten"}, "max_iter must be an integer, got 'ten'"),
        ({"heldout_folds": 2.0}, "heldout_folds must be an integer"),
        ({"alpha": "3"}, "alpha must be a number, got '3'"),
        ({"alpha": True}, "alpha must be a number, got True"),
        ({"search": 1}, "search must be true or false, got 1"),
        ({"method": 3}, "method must be a name, got 3"),
        ({"prior_scale": [2]}, "prior_scale must be 'evidence' or a number"),
    ],
)
def test_impossible_settings_are_refused(changes, message) -> None:
    with pytest.raises(ValueError, match=message):
        replace(FitConfig(), **changes).validate()


def test_every_setting_has_its_type_checked_and_numpy_scalars_pass() -> None:
    from dataclasses import fields

    import numpy as np

    from analysis.config import _SETTING_TYPES

    assert [name for name, _, _ in _SETTING_TYPES] == [
        f.name for f in fields(FitConfig)
    ]
    replace(FitConfig(), seed=np.int64(3), alpha=np.float64(2.0)).validate()


def test_validate_method_and_labels() -> None:
    validate_method("parametric", 3)
    with pytest.raises(ValueError, match="positive integer"):
        validate_method("parametric", True)
    assert method_label("nonparametric") == "Nonparametric BCIRL"
    assert method_label("other") == "other"


def test_the_prior_scale_option_takes_evidence_or_a_number(capsys) -> None:
    parse = build_parser().parse_args
    assert parse(["fit", "data", "--prior-scale", "evidence"]).prior_scale == "evidence"
    assert parse(["fit", "data", "--prior-scale", "0.5"]).prior_scale == 0.5
    with pytest.raises(SystemExit) as exc:
        parse(["fit", "data", "--prior-scale", "big"])
    assert exc.value.code == 2
    assert "expected 'evidence' or a number, got 'big'" in capsys.readouterr().err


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
    assert (args.cell_length, args.dt) == (d.cell_length_m, d.dt_s)


@pytest.mark.parametrize(
    ("module", "config_cls", "expected"),
    [
        (driving_sumo, driving_sumo.DrivingSumoConfig, FitConfig()),
        (
            cross_sim,
            cross_sim.CrossSimConfig,
            replace(
                FitConfig(),
                mdp="paper",
                features="rich",
                learning_rate=0.3,
                prior_scale=0.5,
                max_iter=60,
                search=False,
            ),
        ),
    ],
)
def test_the_simulator_experiments_fit_with_the_defaults(
    module, config_cls, expected
) -> None:
    """One source of defaults: the simulator reproductions use FitConfig as is."""
    assert module.FIT == expected
    config = config_cls(seed=4, alpha=5.0)
    fit = config.fit_config()
    assert fit == replace(module.FIT, alpha=5.0, seed=5)
    args = build_parser().parse_args(
        ["reproduce", module.__name__.split(".")[-1].replace("_", "-")]
    )
    d = expected
    assert (args.mdp, args.features, args.lr, args.max_iter) == (
        d.mdp,
        d.features,
        d.learning_rate,
        d.max_iter,
    )
    assert (args.alpha, args.prior_scale) == (d.alpha, d.prior_scale)


def test_driving_grid_states_its_fit_as_overrides() -> None:
    """driving-grid is defined on the paper's grid: it says where it departs."""
    fit = driving_grid.FIT
    assert (fit.mdp, fit.features) == ("paper", "paper")
    assert fit == replace(
        FitConfig(),
        mdp="paper",
        features="paper",
        learning_rate=fit.learning_rate,
        prior_scale=fit.prior_scale,
        max_iter=fit.max_iter,
    )
    config = driving_grid.DrivingGridConfig(seed=4, alpha=5.0)
    assert config.fit_config() == replace(fit, alpha=5.0, seed=5)
