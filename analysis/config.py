"""The fit's configuration: :class:`FitConfig` holds every default in one place.

``bcirl fit`` takes its option defaults from :class:`FitConfig`, and each
``bcirl reproduce`` experiment states its fit as explicit overrides of it
(``dataclasses.replace(FitConfig(), learning_rate=0.3, ...)``); see
docs/ARCHITECTURE.md ("analysis/"). :func:`analysis.pipeline.fit_dataset`
takes one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any

import numpy as np

from bcirl.driving.mdps import check_mdp

#: the methods :func:`analysis.pipeline.fit_gridded` knows.
METHODS = ("nonparametric", "parametric", "maxent")

#: the FitConfig fields each method's estimator takes
METHOD_PARAMS = {
    "nonparametric": (
        "learning_rate",
        "prior_scale",
        "max_iter",
        "split_merge",
        "search",
    ),
    "parametric": ("learning_rate", "max_iter"),
    "maxent": ("prior_scale",),
}

#: ``prior_scale`` value that chooses the scale by evidence
#: (:func:`bcirl.estimators.evidence.evidence_prior_scale`)
PRIOR_SCALE_EVIDENCE = "evidence"


def prior_scale_text(prior_scale: float | str | None) -> str:
    """``prior_scale`` as a report says it (``"by evidence"``, ``"2"``, ``"none"``)."""
    if prior_scale == PRIOR_SCALE_EVIDENCE:
        return "by evidence"
    return "none" if prior_scale is None else f"{float(prior_scale):g}"


#: how reports and figures name each method.
METHOD_LABELS = {
    "nonparametric": "Nonparametric BCIRL",
    "parametric": "Parametric BCIRL",
    "maxent": "MaxEnt IRL",
}


def method_label(method: str) -> str:
    """The display name of ``method`` (the name itself if unknown)."""
    return METHOD_LABELS.get(method, method)


def validate_method(method: str, k: int | None) -> None:
    """Raise ``ValueError`` unless ``method`` and ``k`` go together.

    Raises:
        ValueError: unknown method; ``k`` missing or < 1 for ``parametric``;
            ``k`` given for another method.
    """
    if method not in METHODS:
        raise ValueError(
            f"unknown method {method!r}; choose one of {', '.join(METHODS)}"
        )
    if method == "parametric":
        if k is None:
            raise ValueError("method 'parametric' needs the number of clusters k")
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
    elif k is not None:
        raise ValueError(f"k applies to method 'parametric' only, not {method!r}")


#: ``(setting, accepted types, in words)`` of :meth:`FitConfig.validate`
_SETTING_TYPES: tuple[tuple[str, tuple[type, ...], str], ...] = (
    ("method", (str,), "a name"),
    ("k", (Integral,), "an integer"),
    ("alpha", (Real,), "a number"),
    ("learning_rate", (Real,), "a number"),
    ("prior_scale", (Real, str), f"{PRIOR_SCALE_EVIDENCE!r} or a number"),
    ("max_iter", (Integral,), "an integer"),
    ("mdp", (str,), "a name"),
    ("features", (str,), "a name"),
    ("cell_length_m", (Real,), "a number"),
    ("dt_s", (Real,), "a number"),
    ("split_merge", (bool,), "true or false"),
    ("search", (bool,), "true or false"),
    ("seed", (Integral,), "an integer >= 0"),
    ("heldout_folds", (Integral,), "an integer"),
)
#: the settings that may be None
_MAY_BE_NONE = frozenset(
    (
        "k",
        "learning_rate",
        "prior_scale",
        "max_iter",
        "features",
        "cell_length_m",
        "dt_s",
    )
)


@dataclass(frozen=True)
class FitConfig:
    """How one dataset is gridded and fitted (the model plus its MaxEnt baseline).

    ``None`` leaves a parameter at the estimator's own default (it is then
    not passed, and the baseline does not share it).

    Attributes:
        method: ``nonparametric``, ``parametric`` or ``maxent``.
        k: number of clusters (``parametric`` only).
        alpha: CRP concentration (``nonparametric`` only).
        learning_rate: step on the per-step log-likelihood gradient of the
            EM (nonparametric and parametric BCIRL).
        prior_scale: ``sigma`` of the reward prior ``N(0, sigma^2 I)``: the
            CRP's base measure (fresh clusters, the MAP rewards and the
            Laplace evidence of the final search) and the MaxEnt baseline's
            prior. ``"evidence"`` (the default) chooses it on the data being
            fitted: the scale of largest Laplace evidence of one reward for
            every demonstration, on a grid a factor of sqrt(2) apart
            (:func:`bcirl.estimators.evidence.evidence_prior_scale`). On the
            driving reproductions' SUMO data it picks 1.4 to 2.8 (2 was the
            fixed default, and the clusters found are the same), on the
            paper's gridworld a median 0.25 (planted weights of that size;
            0.3 was that experiment's fixed value).
        max_iter: iteration budget of the EM (the partition search and the
            MaxEnt baseline then run to convergence).
        mdp: the driving MDP, ``kinematic`` (default: it separates the styles
            of both controller families, the paper's grid only the
            potential-field ones) or ``paper`` (:mod:`bcirl.driving.mdps`).
        features: feature set of the gridding; ``None``: the MDP's default
            (``kinematic``; ``paper`` for the paper's MDP, which also has
            ``rich``).
        cell_length_m: kinematic MDP only: cell length [m]; ``None``: one
            car, 5 m (:mod:`bcirl.driving.kinematic`). The speed levels are
            ``cell_length_m / dt_s`` apart.
        dt_s: kinematic MDP only: decision interval [s]; ``None``: 1 s.
        split_merge: nonparametric BCIRL proposes a split and a merge per
            iteration (:class:`bcirl.estimators.NonparametricBCIRL`).
        search: nonparametric BCIRL ends with the partition search on
            converged rewards (:mod:`bcirl.estimators.search`); ``False``
            keeps the EM's partition (its rewards still fitted to
            convergence).
        seed: seed of the fit's ``np.random.default_rng``.
        heldout_folds: folds of the held-out evidence (:mod:`analysis.heldout`:
            model and MaxEnt refitted on every training fold); 0: none.
    """

    method: str = "nonparametric"
    k: int | None = None
    alpha: float = 3.0
    learning_rate: float | None = 0.3
    prior_scale: float | str | None = PRIOR_SCALE_EVIDENCE
    max_iter: int | None = 10
    mdp: str = "kinematic"
    features: str | None = None
    cell_length_m: float | None = None
    dt_s: float | None = None
    split_merge: bool = False
    search: bool = True
    seed: int = 0
    heldout_folds: int = 5

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first impossible setting."""
        self._check_types()
        validate_method(self.method, self.k)
        check_mdp(self.mdp, self.features)
        if isinstance(self.prior_scale, str) and (
            self.prior_scale != PRIOR_SCALE_EVIDENCE
        ):
            raise ValueError(
                f"prior_scale (--prior-scale) must be {PRIOR_SCALE_EVIDENCE!r} or "
                f"a finite number > 0, got {self.prior_scale!r}"
            )
        for name, option in (
            ("alpha", "--alpha"),
            ("learning_rate", "--lr"),
            ("prior_scale", "--prior-scale"),
            ("cell_length_m", "--cell-length"),
            ("dt_s", "--dt"),
        ):
            value = getattr(self, name)
            if name == "prior_scale" and isinstance(value, str):
                continue
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"{name} ({option}) must be a finite number > 0, got {value}"
                )
        if self.max_iter is not None and self.max_iter < 1:
            raise ValueError(f"max_iter (--max-iter) must be >= 1, got {self.max_iter}")
        if self.heldout_folds == 1 or self.heldout_folds < 0:
            raise ValueError(
                "heldout_folds (--heldout-folds) must be 0 (none) or >= 2, "
                f"got {self.heldout_folds}"
            )
        if self.mdp != "kinematic" and (
            self.cell_length_m is not None or self.dt_s is not None
        ):
            raise ValueError("--cell-length and --dt need --mdp kinematic")
        if self.split_merge and self.method != "nonparametric":
            raise ValueError("--split-merge needs --method nonparametric")

    def _check_types(self) -> None:
        """Each setting of the type it must have (a config file may hold any).

        Integers and numbers are not booleans (numpy's count), and the seed
        is an integer >= 0.
        """
        for name, kinds, what in _SETTING_TYPES:
            value = getattr(self, name)
            if value is None and name in _MAY_BE_NONE:
                continue
            is_bool = isinstance(value, bool)
            if not isinstance(value, kinds) or (is_bool and bool not in kinds):
                raise ValueError(f"{name} must be {what}, got {value!r}")
        if self.seed < 0:
            raise ValueError(f"seed (--seed) must be an integer >= 0, got {self.seed}")

    @property
    def feature_set(self) -> str:
        """The feature set the gridding uses (``features`` or the MDP's default)."""
        return check_mdp(self.mdp, self.features)

    def gridding(self) -> dict[str, Any]:
        """Keyword arguments of :func:`bcirl.driving.mdps.grid_any`."""
        options: dict[str, Any] = {"mdp": self.mdp, "feature_set": self.feature_set}
        if self.cell_length_m is not None:
            options["cell_length_m"] = float(self.cell_length_m)
        if self.dt_s is not None:
            options["dt_s"] = float(self.dt_s)
        return options

    def estimator_params(self) -> dict[str, Any]:
        """The estimator arguments that are set (``alpha``/``k`` aside).

        Only those the method takes (:data:`METHOD_PARAMS`): MaxEnt IRL is
        fitted to convergence by L-BFGS (no learning rate, no iteration
        budget of the EM), parametric BCIRL has no reward prior.
        """
        params: dict[str, Any] = {}
        if self.learning_rate is not None:
            params["learning_rate"] = self.learning_rate
        if self.prior_scale is not None:
            params["prior_scale"] = self.prior_scale
        if self.max_iter is not None:
            params["max_iter"] = self.max_iter
        if self.split_merge:
            params["split_merge"] = True
        if not self.search:
            params["search"] = False
        taken = METHOD_PARAMS[self.method]
        return {k: v for k, v in params.items() if k in taken}
