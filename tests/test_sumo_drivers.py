"""``bcirl reproduce sumo-drivers``: driver types, streams, real SUMO runs, the report.

The SUMO tests run the real ``sumo`` binary on small sizes (a 300 m road, 20
vehicles per episode); only the quick reproduction shrinks the fit's budget.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import re
import signal
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.cli import main
from analysis.experiments.sumo_drivers import (
    TYPES_TABLE,
    SumoDriversConfig,
    partial_dir,
    run_experiment,
)
from bcirl.driving.dataset import read_dataset
from demo_gen.drivers import DriversConfig, generate_drivers
from demo_gen.importers import read_fcd
from demo_gen.sumo_runs import SumoRun, run_sumo
from sumo_scenarios.drivers import (
    DRIVER_TYPES,
    EDGE_SHARE,
    FCD_FILE,
    TRAFFIC_TYPE,
    DriversScenario,
    DriverType,
    demonstrator_pattern,
    driver_types,
    place_stream,
    type_set,
    write_drivers_episode,
)
from sumo_scenarios.network import strip_comments

SMALL_ROAD = DriversScenario(course_length_m=300.0, n_vehicles=20)
SMALL = dict(
    course_length_m=300.0,
    n_vehicles=20,
    n_per_type=4,
    episodes=2,
    max_iter=10,
    heldout_folds=2,
)


def small_config(**changes) -> DriversConfig:
    """Two types, two episodes of 20 vehicles on 300 m, 4 demonstrators per type."""
    config = DriversConfig(
        types=type_set(2), scenario=SMALL_ROAD, n_per_type=4, episodes=2, workers=2
    )
    return replace(config, **changes)


def fcd_text(path: Path) -> str:
    """The FCD's XML without SUMO's header comment (it holds the date)."""
    with gzip.open(path, "rt", encoding="utf-8") as stream:
        return strip_comments(stream.read())


# ---------------------------------------------------------------------------
# Driver types and streams (no SUMO)


def test_the_built_in_types_differ_as_real_drivers_do():
    assert [t.name for t in type_set(2)] == ["assertive", "cautious"]
    assert [t.name for t in type_set(3)] == ["assertive", "moderate", "cautious"]
    assertive, cautious = DRIVER_TYPES["assertive"], DRIVER_TYPES["cautious"]
    expected = {
        "tau": ("1.0", "1.6"),
        "accel": ("2.6", "1.8"),
        "speedFactor": ("1.1", "0.95"),
        "lcAssertive": ("1.5", "0.7"),
    }
    for key, values in expected.items():
        assert (assertive.get(key), cautious.get(key)) == values, key
    for driver in DRIVER_TYPES.values():  # SUMO's spread within a type stays
        assert driver.get("sigma") is None and driver.get("speedDev") is None
    moderate = DRIVER_TYPES["moderate"]
    for key in ("tau", "accel", "speedFactor", "lcAssertive"):
        low, high = sorted(float(t.get(key)) for t in (assertive, cautious))
        assert low <= float(moderate.get(key)) <= high, key


def test_types_option_takes_a_number_names_or_a_file(tmp_path):
    assert driver_types("3") == type_set(3)
    assert [t.name for t in driver_types(" cautious, assertive ")] == [
        "cautious",
        "assertive",
    ]
    path = tmp_path / "mine.xml"
    path.write_text(
        '<additional><vType id="calm" tau="2.0" sigma="0.2"/>'
        '<vType id="rushed" tau="0.8"/></additional>'
    )
    calm, rushed = driver_types(str(path))
    assert calm == DriverType("calm", (("tau", "2.0"), ("sigma", "0.2")))
    assert rushed.name == "rushed"
    for bad in ("4", "sleepy", "", "assertive,assertive", str(tmp_path / "no.xml")):
        with pytest.raises(ValueError):
            driver_types(bad)
    with pytest.raises(ValueError, match="traffic"):
        DriverType(TRAFFIC_TYPE)
    with pytest.raises(ValueError):
        DriverType("with.dot")


def test_the_demonstrator_pattern_selects_the_types_vehicles_only():
    pattern = re.compile(demonstrator_pattern(type_set(2)))
    assert pattern.search("assertive.000.017") and pattern.search("cautious.002.000")
    for other in ("traffic.000.003", "xassertive.000.001", "assertive2.000.001"):
        assert not pattern.search(other), other


def test_the_stream_places_each_type_away_from_its_ends():
    names = ("assertive", "cautious")
    stream = place_stream(SMALL_ROAD, names, (3, 2), 7, np.random.default_rng(5))
    again = place_stream(SMALL_ROAD, names, (3, 2), 7, np.random.default_rng(5))
    assert stream.vehicle_ids == again.vehicle_ids
    assert np.array_equal(stream.depart_s, again.depart_s)
    assert len(stream.vehicle_ids) == SMALL_ROAD.n_vehicles
    assert sorted(stream.demonstrators.values()) == ["assertive"] * 3 + ["cautious"] * 2
    edge = int(EDGE_SHARE * SMALL_ROAD.n_vehicles)
    places = [i for i, t in enumerate(stream.types) if t != TRAFFIC_TYPE]
    assert min(places) >= edge and max(places) < SMALL_ROAD.n_vehicles - edge
    assert all(v.split(".")[:2] == [t, "007"] for v, t in stream.demonstrators.items())
    steps = stream.depart_s / SMALL_ROAD.step_length_s
    assert np.all(np.diff(stream.depart_s) >= 0) and np.allclose(steps, steps.round())
    with pytest.raises(ValueError, match="do not fit"):
        place_stream(SMALL_ROAD, names, (9, 8), 0, np.random.default_rng(0))


def test_the_demonstrations_are_split_evenly_over_the_episodes():
    config = small_config(n_per_type=5, episodes=3)
    assert config.per_episode() == [(2, 2), (2, 2), (1, 1)]
    with pytest.raises(ValueError, match="do not fit"):
        small_config(n_per_type=20, episodes=1).validate()


# ---------------------------------------------------------------------------
# Real SUMO runs


@pytest.mark.sumo
def test_quick_sumo_drivers_reproduction(tmp_path):
    out = tmp_path / "q"
    summary = run_experiment(SumoDriversConfig(out=str(out), seed=0, **SMALL))
    assert summary["n_demos"] == 8
    assert summary["styles"] == ["assertive", "cautious"]
    assert summary["exact_step_share"] >= 0.9
    assert summary["iterations"] <= 11  # 10 EM iterations and the final step
    assert summary["seconds_generation"] > 0 and summary["seconds_fit"] > 0
    saved = json.loads((out / "summary.json").read_text())
    for key in ("purity", "ari", "nmi"):
        assert saved[key] is not None and saved[key] == pytest.approx(summary[key])
    assert 0.5 <= saved["purity"] <= 1 and -1 <= saved["ari"] <= 1
    assert saved["heldout_folds"] == 2 and math.isfinite(saved["heldout_gain"])
    for name in ("report.md", "clusters.csv", "config.json", "fit.json", "fit.npz"):
        assert (out / name).is_file(), name
    assert TYPES_TABLE in (out / "report.md").read_text()
    clusters = pd.read_csv(out / "clusters.csv")
    assert sorted(clusters["style"]) == ["assertive"] * 4 + ["cautious"] * 4
    # every demonstrator is labelled with its own vType, four of each type
    data = read_dataset(out / "dataset")
    ok = data.ok_episodes()
    assert len(ok) == 8
    assert (ok["style"] == ok["episode_id"].str.split(".").str[0]).all()
    assert ok["style"].value_counts().to_dict() == {"assertive": 4, "cautious": 4}
    config = json.loads((out / "config.json").read_text())
    assert config["dataset"] == "dataset" and config["experiment"] == "sumo-drivers"
    assert config["demonstrators"] == demonstrator_pattern(type_set(2))
    for k in range(2):
        assert (out / "sumo" / f"episode-{k:03d}" / FCD_FILE).is_file()
    assert not partial_dir(out).exists()
    assert [p.name for p in tmp_path.iterdir()] == ["q"]


@pytest.mark.sumo
def test_the_same_seed_gives_the_same_fcd_and_dataset(tmp_path):
    one = generate_drivers(small_config(workers=1), tmp_path / "a", tmp_path / "sa")
    two = generate_drivers(small_config(workers=2), tmp_path / "b", tmp_path / "sb")
    other = generate_drivers(small_config(seed=1), tmp_path / "c", tmp_path / "sc")
    assert one.n_run == 2 and one.n_failed == 0
    pd.testing.assert_frame_equal(one.dataset.trajectories, two.dataset.trajectories)
    pd.testing.assert_frame_equal(one.dataset.episodes, two.dataset.episodes)
    # the same manifest but for its provenance (the date, the command line)
    one_manifest, two_manifest = (
        {key: v for key, v in run.dataset.manifest.items() if key != "provenance"}
        for run in (one, two)
    )
    assert one_manifest == two_manifest
    for k in range(2):
        name = f"episode-{k:03d}/{FCD_FILE}"
        assert fcd_text(tmp_path / "sa" / name) == fcd_text(tmp_path / "sb" / name)
    assert not one.dataset.trajectories.equals(other.dataset.trajectories)
    # each demonstration drove the whole course, its traffic around it
    traj = one.dataset.trajectories
    ego = traj[traj["is_ego"]].groupby("episode_id")["x"].agg(["min", "max"])
    assert (ego["min"] < 5.0).all() and (ego["max"] > 290.0).all()
    assert (traj.groupby("episode_id")["vehicle_id"].nunique() > 5).all()


@pytest.mark.sumo
def test_a_killed_generation_resumes_without_duplicates(tmp_path):
    config = small_config(workers=1)

    def stop_after_one(done: int, total: int) -> None:
        if done == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate_drivers(
            config, tmp_path / "d", tmp_path / "s", progress=stop_after_one
        )
    assert not any(p.name.startswith(".part-") for p in (tmp_path / "s").rglob("*"))
    resumed = generate_drivers(config, tmp_path / "d", tmp_path / "s")
    assert (resumed.n_resumed, resumed.n_run) == (1, 1)
    fresh = generate_drivers(config, tmp_path / "f", tmp_path / "sf")
    pd.testing.assert_frame_equal(
        resumed.dataset.trajectories, fresh.dataset.trajectories
    )
    again = generate_drivers(config, tmp_path / "d", tmp_path / "s")
    assert (again.n_resumed, again.n_run) == (2, 0)
    with pytest.raises(ValueError, match="another dataset"):
        generate_drivers(replace(config, seed=3), tmp_path / "d", tmp_path / "s")


@pytest.mark.sumo
def test_the_vtype_parameters_reach_sumo(tmp_path):
    types_file = tmp_path / "types.xml"
    types_file.write_text(
        '<additional><vType id="slow" speedFactor="0.5" speedDev="0"/>'
        '<vType id="capped" maxSpeed="12"/></additional>'
    )
    types = driver_types(str(types_file))
    summary = generate_drivers(
        small_config(types=types), tmp_path / "d", tmp_path / "s"
    )
    fcd = pd.concat(
        read_fcd(tmp_path / "s" / f"episode-{k:03d}" / FCD_FILE) for k in range(2)
    )
    assert set(fcd["type"]) == {"slow", "capped", TRAFFIC_TYPE}
    assert (fcd["type"] == fcd["vehicle_id"].str.split(".").str[0]).all()
    top = fcd.groupby("type")["speed"].max()
    limit = SMALL_ROAD.speed_limit_mps
    assert top["slow"] <= 0.5 * limit + 0.01 and top["capped"] <= 12.0 + 0.01
    assert top[TRAFFIC_TYPE] > 0.8 * limit
    episodes = summary.dataset.ok_episodes()
    assert episodes["style"].value_counts().to_dict() == {"slow": 4, "capped": 4}
    vtypes = (tmp_path / "s" / "episode-000" / "drivers.vtypes.xml").read_text()
    assert 'id="slow"' in vtypes and 'laneChangeModel="LC2013"' in vtypes


def _sumo_children() -> list[int]:
    """Pids of this process's children that run sumo (Linux ``/proc``)."""
    children = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        ppid = int(stat[stat.rindex(")") + 2 :].split()[1])
        if ppid == os.getpid() and name.startswith("sumo"):
            children.append(int(entry.name))
    return children


@pytest.mark.sumo
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_ctrl_c_kills_the_runs_and_leaves_no_part_file(tmp_path):
    long_road = DriversScenario(course_length_m=20000.0, n_vehicles=400)
    runs = []
    for k in range(2):
        files = write_drivers_episode(
            tmp_path / f"e{k}", long_road, type_set(2), (1, 1), k, seed=k
        )
        runs.append(SumoRun(files.sumocfg, files.fcd))
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            run_sumo(runs, workers=2)
    finally:
        timer.cancel()
    assert _sumo_children() == []
    leftovers = [p.name for p in tmp_path.rglob("*") if "fcd" in p.name]
    assert leftovers == []


@pytest.mark.sumo
def test_a_bad_vtype_attribute_is_one_error_line(tmp_path):
    types_file = tmp_path / "bad.xml"
    types_file.write_text('<additional><vType id="odd" tau="soon"/></additional>')
    config = small_config(types=driver_types(str(types_file)))
    with pytest.raises(ValueError, match="tau"):
        generate_drivers(config, tmp_path / "d", tmp_path / "s")
    assert list(tmp_path.iterdir()) == [types_file]  # nothing written
    assert _sumo_children() == []


def test_cli_bad_input_writes_nothing(tmp_path, capsys):
    out = tmp_path / "bad"
    base = ["reproduce", "sumo-drivers", "--out", str(out)]
    for extra, word in (
        (["--types", "4"], "4"),
        (["--types", "assertive,sleepy"], "sleepy"),
        (["--n-per-type", "90", "--episodes", "1"], "do not fit"),
        (["--lanes", "0"], "lanes"),
        (["--course-length", "-5"], "course_length_m"),
        (["--heldout-folds", "1"], "--heldout-folds"),
    ):
        assert main([*base, *extra]) == 2, extra
        assert word in capsys.readouterr().err
    assert not out.exists() and not partial_dir(out).exists()


@pytest.mark.sumo
def test_a_failed_run_raises_and_leaves_no_output(tmp_path):
    files = write_drivers_episode(tmp_path, SMALL_ROAD, type_set(2), (1, 1), 0, 0)
    text = files.routes.read_text().replace('type="traffic"', 'type="nobody"', 1)
    files.routes.write_text(text)
    with pytest.raises(ValueError, match="sumo failed .*nobody"):
        run_sumo([SumoRun(files.sumocfg, files.fcd)])
    assert not [p.name for p in tmp_path.iterdir() if "fcd" in p.name]
    assert _sumo_children() == []
