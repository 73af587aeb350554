"""The estimators: MaxEnt IRL, parametric and nonparametric BCIRL, DPM-BIRL."""

from bcirl.estimators.core import (
    IterationStats,
    MaxEntIRL,
    NonparametricBCIRL,
    ParametricBCIRL,
    RewardFit,
    cluster_evidence,
    fit_reward,
)
from bcirl.estimators.dpm_birl import DPMBIRL

__all__ = [
    "DPMBIRL",
    "IterationStats",
    "MaxEntIRL",
    "NonparametricBCIRL",
    "ParametricBCIRL",
    "RewardFit",
    "cluster_evidence",
    "fit_reward",
]
