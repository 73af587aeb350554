"""The estimators: MaxEnt IRL, parametric and nonparametric BCIRL, DPM-BIRL.

One module per estimator (:mod:`~bcirl.estimators.maxent`,
:mod:`~bcirl.estimators.parametric`, :mod:`~bcirl.estimators.nonparametric`,
:mod:`~bcirl.estimators.dpm_birl`), each a thin scikit-learn estimator over
pure-function steps: :mod:`~bcirl.estimators._base` (iteration metrics, the
posterior, prediction), :mod:`~bcirl.estimators.crp` (the CRP E-step),
:mod:`~bcirl.estimators.mstep` (gradient steps, ``fit_reward``),
:mod:`~bcirl.estimators.split_merge` (split and merge moves),
:mod:`~bcirl.estimators.evidence` (their score) and
:mod:`~bcirl.estimators.jain_neal` (DPM-BIRL's split-merge moves).
See ``docs/ARCHITECTURE.md``.
"""

from bcirl.estimators._base import IterationCallback, IterationStats
from bcirl.estimators.dpm_birl import DPMBIRL
from bcirl.estimators.evidence import cluster_evidence
from bcirl.estimators.maxent import MaxEntIRL
from bcirl.estimators.mstep import RewardFit, fit_reward
from bcirl.estimators.nonparametric import NonparametricBCIRL
from bcirl.estimators.parametric import ParametricBCIRL

__all__ = [
    "DPMBIRL",
    "IterationCallback",
    "IterationStats",
    "MaxEntIRL",
    "NonparametricBCIRL",
    "ParametricBCIRL",
    "RewardFit",
    "cluster_evidence",
    "fit_reward",
]
