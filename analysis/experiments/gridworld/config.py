"""The gridworld experiment's settings and its resolved configuration.

A *setting* is how many demonstrations each planted reward gets: the paper's
(one) and ten. :class:`GridworldConfig` holds every option of ``bcirl
reproduce gridworld`` once validated (see
:mod:`analysis.cli.reproduce.gridworld`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from analysis.config import FitConfig

#: the gridworld's fit, as explicit overrides of the toolkit's defaults (the
#: reward prior's scale is the toolkit's: chosen by evidence on each trial's
#: demonstrations: a median 0.25 here, where the planted weights are that small)
FIT = replace(
    FitConfig(),
    alpha=3.0,
    learning_rate=1.0,
    max_iter=30,
    split_merge=True,
)

#: setting name -> demonstrations per planted reward
SETTINGS: dict[str, int] = {"paper": 1, "ten": 10}


@dataclass(frozen=True)
class GridworldConfig:
    """Resolved configuration of ``bcirl reproduce gridworld``.

    Attributes:
        out: results folder.
        seed: master seed; trial ``k`` of setting ``s`` uses ``[seed, s, k]``,
            ``s`` the setting's index in :data:`SETTINGS` (paper 0, ten 1).
        trials: trials per setting.
        settings: names from :data:`SETTINGS`.
        methods: names from :data:`analysis.experiments.gridworld.methods.METHODS`.
        n_rewards: planted rewards.
        horizon: decisions per demonstration.
        max_iter: iteration budget per fit.
        alpha: CRP concentration.
        learning_rate: BCIRL step on the per-step gradient.
        prior_scale: ``sigma`` of the reward prior ``N(0, sigma^2 I)`` (fresh
            clusters, MAP rewards, Laplace evidence; DPM-BIRL's prior too);
            ``"evidence"``: chosen on each trial's demonstrations, once for
            every method (:func:`bcirl.estimators.evidence.
            evidence_prior_scale`).
        n_steps: BCIRL gradient steps per cluster and iteration.
        map_prior: BCIRL uses the reward prior in its M-step.
        reseat: BCIRL's CRP prior when reseating (``paper`` or ``sequential``).
        n_fresh: BCIRL fresh clusters drawn from the prior per iteration.
        split_merge: method ``bcirl`` proposes a split and a merge per
            iteration (``bcirl-paper`` never does: it is Algorithm 1).
        split_criterion: ``aic`` or ``bic`` penalty of those moves.
        converged_moves: method ``bcirl`` checks each accepted split or merge
            with converged fits (``NonparametricBCIRL(converged_moves=True)``).
        dpm_iterations: DPM-BIRL sweeps; ``None``: ``max_iter``.
        dpm_proposal_scale: DPM-BIRL Langevin proposal scale per decision.
        search: method ``bcirl`` ends with the partition search on converged
            rewards (``NonparametricBCIRL(search=True)``); ``bcirl-paper``
            never does.
        dpm_mh_steps: DPM-BIRL MH steps per cluster and sweep.
        dpm_split_merge: DPM-BIRL proposes one Jain–Neal split or merge per
            sweep (``DPMBIRL(split_merge=True)``).
        dpm_prior_scale: std of DPM-BIRL's Gaussian reward prior; ``None``:
            ``prior_scale`` (BCIRL's fresh-cluster prior).
    """

    out: str = "results/gridworld"
    seed: int = 0
    trials: int = 20
    settings: tuple[str, ...] = ("paper", "ten")
    methods: tuple[str, ...] = ("bcirl", "bcirl-paper")
    n_rewards: int = 3
    horizon: int = 200
    max_iter: int = FIT.max_iter  # type: ignore[assignment]
    alpha: float = FIT.alpha
    learning_rate: float = FIT.learning_rate  # type: ignore[assignment]
    prior_scale: float | str = FIT.prior_scale  # type: ignore[assignment]
    n_steps: int = 3
    map_prior: bool = True
    reseat: str = "sequential"
    n_fresh: int = 4
    split_merge: bool = FIT.split_merge
    split_criterion: str = "aic"
    converged_moves: bool = True
    search: bool = True
    dpm_iterations: int | None = None
    dpm_proposal_scale: float = 1.0
    dpm_mh_steps: int = 3
    dpm_split_merge: bool = True
    dpm_prior_scale: float | None = None
