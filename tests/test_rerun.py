"""bcirl rerun RUN (analysis.cli.rerun): a fit repeated from its own record.

Also what every run's config.json records for it: the whole FitConfig and
the provenance block with the dataset's content hash.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from analysis.cli import main
from analysis.config import FitConfig
from bcirl.driving.dataset import dataset_sha256, make_manifest, write_dataset
from demo_gen.scripted import (
    ScriptedConfig,
    episodes_to_tables,
    generate_demonstrations,
)

WORLD = ScriptedConfig(n_cells=12, n_vehicles=3)
#: a budget that keeps one fit a few seconds, held-out folds included
FIT_ARGS = ["--max-iter", "8", "--heldout-folds", "2", "--seed", "3", "-q"]


def _timing(key: str) -> bool:
    return "seconds" in key or key.startswith("sec_per_iter")


def _without_timings(value: Any) -> Any:
    """``value`` (parsed JSON) with every timing entry left out."""
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if not _timing(k)}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


def _read(path: Path) -> Any:
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> tuple[Path, Path]:
    """``(dataset, run)``: a scripted dataset and its run ``data-runs/run-001``."""
    root = tmp_path_factory.mktemp("rerun")
    episodes = generate_demonstrations(
        WORLD, {"aggressive": 4, "evasive": 4}, np.random.default_rng(1)
    )
    traj, eps = episodes_to_tables(WORLD, episodes, seed=1)
    manifest = make_manifest(scenario={"n_cells": 12}, generator={"seed": 1})
    data = write_dataset(root / "data", traj, eps, manifest).path
    assert main(["fit", str(data), *FIT_ARGS]) == 0
    return data, root / "data-runs" / "run-001"


@pytest.fixture
def copied(fitted, tmp_path) -> tuple[Path, Path]:
    """A copy of ``fitted`` (dataset and run, same layout) that a test may change."""
    data, run = fitted
    shutil.copytree(data, tmp_path / "data")
    shutil.copytree(run, tmp_path / "data-runs" / run.name)
    return tmp_path / "data", tmp_path / "data-runs" / run.name


def test_a_run_records_its_fit_and_provenance(fitted) -> None:
    data, run = fitted
    config = _read(run / "config.json")
    assert config["fit_config"] == {
        "method": "nonparametric",
        "k": None,
        "alpha": 3.0,
        "learning_rate": FitConfig().learning_rate,
        "prior_scale": FitConfig().prior_scale,
        "max_iter": 8,
        "mdp": FitConfig().mdp,
        "features": None,
        "cell_length_m": None,
        "dt_s": None,
        "split_merge": False,
        "search": True,
        "seed": 3,
        "heldout_folds": 2,
    }
    block = config["provenance"]
    assert block["dataset_sha256"] == dataset_sha256(data)
    assert block["argv"] == ["bcirl", "fit", str(data), *FIT_ARGS]
    assert {"toolkit", "python", "versions", "git_commit", "date"} <= set(block)
    assert block["versions"]["highway-env"] is not None


def test_rerun_gives_the_same_result(fitted, capsys) -> None:
    data, run = fitted
    capsys.readouterr()
    assert main(["rerun", str(run), "-q"]) == 0
    again = run.parent / "run-002"  # the next free run beside it
    out = capsys.readouterr()
    assert out.err == "" and out.out.startswith(f"{again}: nonparametric, 8 demos")
    with np.load(run / "fit.npz") as a, np.load(again / "fit.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for name in a.files:
            if "seconds" in name:
                continue
            # to the bit: the same dtype, shape and bytes
            assert a[name].dtype == b[name].dtype, name
            assert a[name].shape == b[name].shape, name
            assert a[name].tobytes() == b[name].tobytes(), name
        assert len(set(a["model_labels"].tolist())) >= 1
    fit_a, fit_b = _read(run / "fit.json"), _read(again / "fit.json")
    assert _without_timings(fit_a) == _without_timings(fit_b)
    for folder in (run, again):
        assert main(["report", str(folder), "-q"]) == 0
    summary_a = _read(run / "summary.json")
    summary_b = _read(again / "summary.json")
    assert "ari" in summary_a and "heldout_gain" in summary_a
    assert _without_timings(summary_a) == _without_timings(summary_b)
    config_a, config_b = _read(run / "config.json"), _read(again / "config.json")
    assert config_b["command"] == "rerun" and config_b["rerun_of"] == str(run)
    assert config_b["provenance"]["argv"] == ["bcirl", "rerun", str(run), "-q"]
    assert config_b["provenance"]["dataset_sha256"] == dataset_sha256(data)
    for key in ("command", "rerun_of", "out", "provenance"):
        config_a.pop(key, None)
        config_b.pop(key, None)
    assert config_a == config_b


def test_rerun_refuses_a_changed_dataset_unless_forced(copied, capsys) -> None:
    data, run = copied
    manifest = _read(data / "manifest.json")
    manifest["note"] = "edited by hand"
    (data / "manifest.json").write_text(json.dumps(manifest))
    capsys.readouterr()
    assert main(["rerun", str(run), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"bcirl: error: {data} changed since {run}")
    assert "--force" in err and err.count("\n") == 1
    assert sorted(p.name for p in run.parent.iterdir()) == ["run-001"]
    out = run.parent / "again"
    assert main(["rerun", str(run), "--force", "--out", str(out), "-q"]) == 0
    err = capsys.readouterr().err
    assert err.startswith(f"bcirl: warning: {data} changed since {run}")
    assert err.count("\n") == 1
    config = _read(out / "config.json")
    assert config["provenance"]["dataset_sha256"] == dataset_sha256(data)
    assert (
        config["provenance"]["dataset_sha256"]
        != (_read(run / "config.json")["provenance"]["dataset_sha256"])
    )


def test_rerun_of_an_older_run_warns_and_repeats_it(copied, capsys) -> None:
    # a run of bcirl fit from before provenance: its fit at the top level only
    data, run = copied
    config = _read(run / "config.json")
    del config["provenance"], config["fit_config"]
    (run / "config.json").write_text(json.dumps(config))
    capsys.readouterr()
    assert main(["rerun", str(run), "-q"]) == 0
    err = capsys.readouterr().err
    assert err == (
        f"bcirl: warning: {run} records no content hash of its dataset (an older "
        f"run); {data} is fitted unchecked\n"
    )
    with np.load(run / "fit.npz") as a, np.load(run.parent / "run-002/fit.npz") as b:
        for name in ("model_labels", "model_reward_weights", "heldout_model"):
            assert a[name].tobytes() == b[name].tobytes(), name


def _edit_config(run: Path, **changes: Any) -> None:
    config = _read(run / "config.json")
    for key, value in changes.items():
        if value is None and key != "dataset":
            config.pop(key)
            config.get("fit_config", {}).pop(key, None)
        else:
            config[key] = value
    (run / "config.json").write_text(json.dumps(config))


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        ("not a run", "does not exist"),
        ("no seed", "records no 'seed'"),
        ("no dataset", "records no dataset folder"),
        ("dataset gone", "does not exist"),
        ("out taken", "already exists"),
        ("out a link", "symbolic link"),
    ],
)
def test_rerun_bad_input_is_one_line_and_writes_nothing(
    copied, capsys, setup, message
) -> None:
    data, run = copied
    argv = ["rerun", str(run), "-q"]
    if setup == "not a run":
        argv[1] = str(run.parent / "run-009")
    elif setup == "no seed":
        _edit_config(run, seed=None)
    elif setup == "no dataset":
        _edit_config(run, dataset=None)
    elif setup == "dataset gone":
        shutil.rmtree(data)
    elif setup == "out taken":
        argv += ["--out", str(run)]
    elif setup == "out a link":
        (run.parent / "link").symlink_to(run.parent / "elsewhere")
        argv += ["--out", str(run.parent / "link")]
    before = sorted(p.name for p in run.parent.iterdir())
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("bcirl: error:") and message in err, err
    assert err.count("\n") == 1
    assert sorted(p.name for p in run.parent.iterdir()) == before


def test_fit_config_takes_a_runs_fit_and_given_options_win(fitted, tmp_path) -> None:
    data, run = fitted
    same = tmp_path / "same"
    assert main(["fit", str(data), "--config", str(run), "--out", str(same), "-q"]) == 0
    config = _read(same / "config.json")
    assert config["fit_config"] == _read(run / "config.json")["fit_config"]
    assert config["config_from"] == str(run)
    with np.load(run / "fit.npz") as a, np.load(same / "fit.npz") as b:
        for name in ("model_labels", "model_reward_weights", "heldout_model"):
            assert a[name].tobytes() == b[name].tobytes(), name
    # options given override the file, before or after it, even at their default
    other = tmp_path / "other"
    argv = ["fit", str(data), "--seed", "0", "--config", str(run / "config.json")]
    argv += ["--heldout-folds", "0", "--out", str(other), "-q"]
    assert main(argv) == 0
    want = {**config["fit_config"], "seed": 0, "heldout_folds": 0}
    assert _read(other / "config.json")["fit_config"] == want


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "No such file or directory"),
        ("{not json", "not a JSON file"),
        ('{"seed": 1}', "records no 'method'"),
    ],
)
def test_fit_config_bad_file_is_one_line(
    fitted, tmp_path, capsys, content, message
) -> None:
    data, _ = fitted
    file = tmp_path / "config.json"
    if content is not None:
        file.write_text(content)
    out = tmp_path / "run"
    capsys.readouterr()
    assert main(["fit", str(data), "--config", str(file), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bcirl: error: --config:") and message in err, err
    assert err.count("\n") == 1 and not out.exists()
