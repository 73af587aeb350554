"""The BCIRL algorithm library: tabular MDP batches, soft value iteration,
MaxEnt IRL, parametric and nonparametric Behavior Clustering IRL.

``bcirl`` never imports a simulator; the driving pipeline reaches it through
dataset files (see ``bcirl.gridding``).
"""

from bcirl.estimators import (
    IterationStats,
    MaxEntIRL,
    NonparametricBCIRL,
    ParametricBCIRL,
)
from bcirl.mdp import (
    Demonstrations,
    Features,
    MDPBatch,
    Transitions,
    check_demonstrations,
)
from bcirl.softvi import (
    PairEvaluation,
    demo_feature_counts,
    discounted_occupancy,
    discounted_soft_value_iteration,
    evaluate_pairs,
    occupancy,
    policy,
    trajectory_loglik,
)

__version__ = "0.1.0"

__all__ = [
    "Demonstrations",
    "Features",
    "IterationStats",
    "MDPBatch",
    "MaxEntIRL",
    "NonparametricBCIRL",
    "PairEvaluation",
    "ParametricBCIRL",
    "Transitions",
    "check_demonstrations",
    "demo_feature_counts",
    "discounted_occupancy",
    "discounted_soft_value_iteration",
    "evaluate_pairs",
    "occupancy",
    "policy",
    "trajectory_loglik",
]
