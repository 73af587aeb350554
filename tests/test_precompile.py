"""``python -m bcirl.precompile`` covers every kernel type a fit compiles.

``make demo`` and ``make test`` run it at installation, so that a run after
installation compiles nothing (issue 16). The check runs in a fresh
interpreter: after :func:`bcirl.precompile.precompile`, no kernel may gain a
type signature while real datasets are gridded and fitted, whichever MDP,
feature set and method. A type the precompilation missed shows up there as a
new signature (compiled, or loaded from a cache that an earlier process
filled), with its kernel's name.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from bcirl.precompile import INDICATOR_TYPES, main, tiny_problem

ROOT = Path(__file__).resolve().parents[1]

#: in a fresh interpreter: precompile, then record compilations while fitting
_SCRIPT = """
import json, sys
from dataclasses import replace
import numpy as np
from bcirl import _kernels, causal
from bcirl.precompile import precompile
from bcirl.driving.dataset import read_dataset
from bcirl.gridworld import make_problem
from bcirl.estimators import DPMBIRL, MaxEntIRL, NonparametricBCIRL
from analysis.config import FitConfig
from analysis.pipeline import fit_dataset


def signatures():
    found = {}
    for module in (_kernels, causal):
        for name, value in vars(module).items():
            if hasattr(value, "signatures") and hasattr(value, "py_func"):
                found[f"{module.__name__}.{name}"] = {str(s) for s in value.signatures}
    return found


precompile()
before = signatures()
dataset = read_dataset(sys.argv[1])
base = FitConfig(heldout_folds=2, max_iter=2, seed=0)
for mdp, features in (("kinematic", None), ("paper", "paper"), ("paper", "rich")):
    for method, k in (("nonparametric", None), ("parametric", 2), ("maxent", None)):
        config = replace(base, mdp=mdp, features=features, method=method, k=k)
        fit_dataset(dataset, config)
world = make_problem(np.random.default_rng(0), n_per_reward=2)
for estimator in (
    NonparametricBCIRL(max_iter=2, random_state=0),
    DPMBIRL(n_iter=2, burn_in=1, random_state=0),
    MaxEntIRL(),
):
    estimator.fit(world.batch, world.demos)
after = signatures()
new = {k: sorted(v - before.get(k, set())) for k, v in after.items()}
print(json.dumps({k: v for k, v in new.items() if v}))
"""


def test_a_fit_after_precompile_compiles_nothing(scripted_dataset) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(scripted_dataset.path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    compiled = json.loads(done.stdout.strip().splitlines()[-1])
    assert compiled == {}


def test_tiny_problems_hold_each_indicator_type() -> None:
    for indicator_type in INDICATOR_TYPES:
        batch, demos = tiny_problem(indicator_type)
        assert batch.features.indicator.dtype == indicator_type
        assert batch.n_mdps == demos.n_demos == 2


def test_main_reports_its_time_and_shows_a_bar(capsys) -> None:
    assert main([]) == 0
    err = capsys.readouterr().err
    assert "kernels compiled or loaded in" in err
    assert "bcirl: compiling kernels" in err and "3/3" in err  # the bar
    assert main(["-q"]) == 0
    assert capsys.readouterr().err == ""
