"""``python -m bcirl.precompile`` covers every kernel type a fit compiles.

``make demo`` and ``make test`` run it at installation, so that a run after
installation compiles nothing (issue 16). The checks run in fresh
interpreters on a new, empty numba cache (``NUMBA_CACHE_DIR``): after
:func:`bcirl.precompile.precompile`, which compiles half the kernels in a
helper process, no kernel may miss the cache while real datasets are
gridded and fitted, whichever MDP, feature set and method. A type the
precompilation missed shows up there as a cache miss, with its kernel's name.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bcirl.precompile import (
    INDICATOR_TYPES,
    compile_part,
    compiling_beside,
    main,
    tiny_problem,
)

ROOT = Path(__file__).resolve().parents[1]

#: what this process's kernels compiled (cache misses) and loaded (hits)
_COUNTS = """
from bcirl.precompile import _dispatchers


def counts(stat):
    found = {}
    for kernel in _dispatchers():
        n = sum(getattr(kernel.stats, stat).values())
        if n:
            found[f"{kernel.py_func.__module__}.{kernel.__name__}"] = n
    return found
"""

#: precompile, then record the kernels that miss the cache while fitting
_SCRIPT = (
    _COUNTS
    + """
import json, sys
from dataclasses import replace
import numpy as np
from bcirl.precompile import precompile
from bcirl.driving.dataset import read_dataset
from bcirl.gridworld import make_problem
from bcirl.estimators import DPMBIRL, MaxEntIRL, NonparametricBCIRL
from analysis.config import FitConfig
from analysis.pipeline import fit_dataset

precompile()
before = counts("cache_misses")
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
after = counts("cache_misses")
new = {k: n - before.get(k, 0) for k, n in after.items()}
print(json.dumps({k: n for k, n in new.items() if n}))
"""
)

#: on an empty cache: grid a tiny problem, warm up, report misses and hits
_WARM_UP = (
    _COUNTS
    + """
import json, logging, sys
import numpy as np
from bcirl.precompile import tiny_problem, warm_up

logging.basicConfig(level=logging.INFO, stream=sys.stdout, format="%(message)s")

batch, demos = tiny_problem(np.int8)  # its reachable levels compile: a miss
warm_up(batch, demos)
first = {"missed": counts("cache_misses"), "loaded": counts("cache_hits")}
warm_up(batch, demos)  # nothing more to compile or load
print(json.dumps([first, counts("cache_misses"), counts("cache_hits")]))
"""
)


def _run(script: str, *args: str, cache: Path) -> list[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_CACHE_DIR=str(cache))
    done = subprocess.run(
        [sys.executable, "-c", script, *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout.strip().splitlines()


def test_a_fit_after_precompile_compiles_nothing(scripted_dataset, tmp_path) -> None:
    out = _run(_SCRIPT, str(scripted_dataset.path), cache=tmp_path / "cache")
    missed = json.loads(out[-1])
    assert missed == {}


def test_a_warm_up_on_an_empty_cache_loads_the_causal_kernels_a_helper_compiled(
    tmp_path,
) -> None:
    out = _run(_WARM_UP, cache=tmp_path / "cache")
    first, missed, loaded = json.loads(out[-1])
    # said once, for the first warm-up only
    said = "numba's cache missed: compiling int8 kernels in two processes"
    assert out[:-1] == [said]
    causal = {"bcirl.causal._signed_forward_rows", "bcirl.causal._signed_hessian_rows"}
    # this process compiled the softvi part and loaded the causal one
    assert "bcirl._kernels._evaluate_chunk" in first["missed"]
    assert causal <= set(first["loaded"])
    assert not causal & set(first["missed"])
    # the second warm-up compiled and loaded nothing more (no helper either)
    assert missed == first["missed"] and loaded == first["loaded"]


def test_a_helper_is_stopped_when_the_block_fails(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    with pytest.raises(KeyboardInterrupt):
        with compiling_beside([("int8", "causal")]) as helper:
            assert helper is not None and helper.poll() is None
            raise KeyboardInterrupt
    assert helper.returncode is not None  # stopped and reaped
    with compiling_beside([]) as none:
        assert none is None


def test_no_helper_when_no_process_can_start(monkeypatch) -> None:
    """An operating-system error starting the helper leaves the compiling here."""

    def refuse(*args, **kwargs):
        raise OSError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(subprocess, "Popen", refuse)
    with compiling_beside([("int8", "causal")]) as helper:
        assert helper is None


def test_compile_part_refuses_an_unknown_part() -> None:
    with pytest.raises(ValueError, match="part must be one of"):
        compile_part("int8", "forward")


def test_tiny_problems_hold_each_indicator_type() -> None:
    for indicator_type in INDICATOR_TYPES:
        batch, demos = tiny_problem(indicator_type)
        assert batch.features.indicator.dtype == indicator_type
        assert batch.n_mdps == demos.n_demos == 2


def test_main_reports_its_time_and_shows_a_bar(capsys) -> None:
    assert main([]) == 0
    err = capsys.readouterr().err
    assert "kernels compiled or loaded in" in err
    assert "bcirl: compiling kernels" in err and "6/6" in err  # the bar
    assert main(["-q"]) == 0
    assert capsys.readouterr().err == ""
