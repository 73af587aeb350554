"""The BCIRL algorithm library: tabular MDP batches, soft value iteration,
MaxEnt IRL, parametric and nonparametric Behavior Clustering IRL.

Arrays in, arrays out: the core never reads files, never imports pandas, a
simulator or Ray. The road domain (geometry, dataset schema and IO, gridding,
features) lives in :mod:`bcirl.driving`. See ``docs/ARCHITECTURE.md``.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("bcirl-toolkit")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

#: public name -> module that defines it; loaded on first use (PEP 562), so that
#: ``import bcirl.driving`` (dataset IO) does not compile the numba kernels
_EXPORTS = {
    "Demonstrations": "bcirl.mdp",
    "Features": "bcirl.mdp",
    "IterationStats": "bcirl.estimators._base",
    "MDPBatch": "bcirl.mdp",
    "MaxEntIRL": "bcirl.estimators.maxent",
    "NonparametricBCIRL": "bcirl.estimators.nonparametric",
    "PairEvaluation": "bcirl.softvi",
    "ParametricBCIRL": "bcirl.estimators.parametric",
    "Transitions": "bcirl.mdp",
    "check_demonstrations": "bcirl.mdp",
    "demo_feature_counts": "bcirl.softvi",
    "discounted_occupancy": "bcirl.softvi",
    "discounted_soft_value_iteration": "bcirl.softvi",
    "evaluate_pairs": "bcirl.softvi",
    "occupancy": "bcirl.softvi",
    "policy": "bcirl.softvi",
    "trajectory_loglik": "bcirl.softvi",
}


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'bcirl' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


__all__ = [  # noqa: F822 (loaded lazily by __getattr__)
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
