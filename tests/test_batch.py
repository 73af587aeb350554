"""Batch generation with the real SUMO: recording, determinism, faults, resume, CLI."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.cli import build_parser, main
from analysis.cli.generate import config_from_args
from bcirl.driving.dataset import read_dataset
from bcirl.driving.road import LANE_WIDTH_M, N_LANES, VEHICLE_LENGTH_M
from demo_gen import batch
from demo_gen.controllers import testing
from demo_gen.controllers.metrics import episode_metrics
from sumo_scenarios import ScenarioParams, sumo_binary, write_episode_files

pytestmark = pytest.mark.sumo

#: A short course keeps the episodes short (about 15 simulated seconds).
SMALL = ScenarioParams(course_length_m=400.0, n_vehicles=6, time_limit_s=40.0)
ROOT = Path(__file__).resolve().parents[1]
SMALL_ARGS = ["--course-length", "400", "--vehicles", "6", "--time-limit", "40"]


def _config(**changes) -> batch.GenerateConfig:
    values = dict(
        styles=("aggressive", "evasive"),
        controller="rule",
        episodes=2,
        seed=11,
        scenario=SMALL,
        workers=2,
    )
    values.update(changes)
    return batch.GenerateConfig(**values)


@pytest.fixture(scope="module")
def local_two_workers(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "local2"
    summary = batch.generate(_config(workers=2), out)
    return summary.dataset


def test_every_step_of_every_vehicle_is_recorded(local_two_workers):
    ds = read_dataset(local_two_workers.path)
    eps, traj = ds.episodes, ds.trajectories
    assert list(eps["episode_id"]) == [
        "aggressive-0000",
        "aggressive-0001",
        "evasive-0000",
        "evasive-0001",
    ]
    assert (eps["status"] == "ok").all()
    assert set(eps["style"]) == {"aggressive", "evasive"}
    assert (eps["controller"] == "rule").all() and (eps["simulator"] == "sumo").all()
    # the styles meet the same traffic: episode k has one seed for every style
    assert (
        eps.set_index("episode_id")["seed"]["aggressive-0001"]
        == eps.set_index("episode_id")["seed"]["evasive-0001"]
    )
    for _, row in eps.iterrows():
        rows = traj[traj["episode_id"] == row["episode_id"]]
        ego = rows[rows["is_ego"]]
        assert len(ego) == row["n_steps"]
        np.testing.assert_allclose(np.diff(ego["t"].to_numpy()), 0.1, atol=1e-9)
        first = rows[rows["t"] == 0.0]
        assert len(first) == SMALL.n_vehicles + 1
        ego_x0 = first.loc[first["is_ego"], "x"].item()
        assert ego_x0 == pytest.approx(VEHICLE_LENGTH_M / 2)
        # the ego reached the far end (SUMO removes it on arrival)
        assert ego["x"].iloc[-1] > SMALL.course_length_m - 10.0
    assert traj["y"].between(0.0, N_LANES * LANE_WIDTH_M).all()
    lane_of_y = np.floor(traj["y"] / LANE_WIDTH_M).clip(0, N_LANES - 1).astype(int)
    assert (lane_of_y == traj["lane"]).mean() > 0.99
    assert traj["heading"].abs().max() < 0.3
    np.testing.assert_allclose(traj.loc[~traj["is_ego"], "speed"], 20.0)


def test_same_seed_same_data_whatever_the_workers(
    local_two_workers, tmp_path, same_data
):
    one = batch.generate(_config(workers=1), tmp_path / "one").dataset
    same_data(one, local_two_workers)
    other_seed = batch.generate(
        _config(workers=2, seed=12, styles=("aggressive",), episodes=1),
        tmp_path / "s12",
    ).dataset
    assert not other_seed.trajectories["x"].equals(
        local_two_workers.trajectories["x"].iloc[: len(other_seed.trajectories)]
    )


#: the generate arguments of the batch of ``local_two_workers`` (add --out)
CLI_BATCH = [
    "generate",
    "--styles",
    "aggressive,evasive",
    "--controller",
    "rule",
    "--episodes",
    "2",
    "--seed",
    "11",
    "--workers",
    "2",
    "--quiet",
    *SMALL_ARGS,
]


@pytest.mark.ray
def test_ray_executor_on_an_existing_cluster_gives_the_same_data(
    local_two_workers, ray_cluster, tmp_path, monkeypatch, same_data
):
    ray = pytest.importorskip("ray")
    # as a cluster's user has it: RAY_ADDRESS set (ray.init was given num_cpus)
    monkeypatch.setenv("RAY_ADDRESS", ray_cluster.address)
    out = tmp_path / "ray"
    assert main([*CLI_BATCH, "--executor", "ray", "--out", str(out)]) == 0
    same_data(read_dataset(out), local_two_workers)
    assert not ray.is_initialized()  # disconnected, the cluster left running


@pytest.mark.parametrize("how", ["option", "environment"])
def test_an_unreachable_ray_cluster_is_one_line_and_writes_nothing(
    how, tmp_path, monkeypatch, capsys
):
    pytest.importorskip("ray")
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{s.getsockname()[1]}"
    if how == "option":
        extra = ["--ray-address", address]
    else:
        monkeypatch.setenv("RAY_ADDRESS", address)
        extra = []
    folder = tmp_path / "data"
    folder.mkdir()
    out = folder / "ray"
    t0 = time.monotonic()
    argv = [*CLI_BATCH, "--executor", "ray", *extra, "--out", str(out)]
    assert main(argv) == 2
    assert time.monotonic() - t0 < 30  # not Ray's minutes of retries
    err = capsys.readouterr().err
    assert err.startswith("bcirl: error: cannot reach the Ray cluster at " + address)
    assert err.count("\n") == 1
    assert list(folder.iterdir()) == []  # no dataset, no .parts, no lock


def test_failed_episodes_are_recorded_and_the_batch_goes_on(tmp_path):
    config = _config(controller="demo_gen.controllers.testing:flaky")
    summary = batch.generate(config, tmp_path / "flaky")
    eps = summary.dataset.episodes.set_index("episode_id")
    failed = eps[eps["status"] == "failed"]
    assert list(failed.index) == ["evasive-0000", "evasive-0001"]
    assert (failed["failure_reason"] == "InjectedFault: injected fault at step 5").all()
    assert (eps.loc[["aggressive-0000", "aggressive-0001"], "status"] == "ok").all()
    traj = summary.dataset.trajectories
    assert set(traj["episode_id"]) == {"aggressive-0000", "aggressive-0001"}
    assert summary.n_failed == 2


def test_time_limit_ends_an_episode_as_failed_with_its_trajectory(tmp_path):
    scenario = ScenarioParams(course_length_m=400.0, n_vehicles=6, time_limit_s=3.0)
    ds = batch.generate(
        _config(styles=("passive",), episodes=1, scenario=scenario, workers=1),
        tmp_path / "short",
    ).dataset
    row = ds.episodes.iloc[0]
    assert row["status"] == "failed"
    assert row["failure_reason"].startswith("time limit: ego at x=")
    assert row["n_steps"] == 31  # t = 0 .. 3 s
    assert (ds.trajectories["is_ego"].sum()) == 31


def test_resume_after_kill_keeps_finished_episodes_without_duplicates(
    tmp_path, same_data, finished_parts
):
    out = tmp_path / "killed"
    base = [
        "generate",
        "--styles",
        "aggressive,evasive,passive",
        "--episodes",
        "4",
        "--seed",
        "5",
        "--no-progress",
        "--out",
        str(out),
    ]
    args = [*base, "--workers", "1"]
    code = "import sys; from analysis.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *args],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while len(finished_parts(out)) < 3 and time.monotonic() < deadline:
            assert proc.poll() is None, "the batch ended before it could be killed"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the batch and its worker processes
        proc.wait()
    assert not (out / "manifest.json").exists(), "killed before it finished"
    before = {
        p.stem: p.with_suffix(".parquet").read_bytes() for p in finished_parts(out)
    }
    assert len(before) >= 3
    assert main([*base, "--workers", "2"]) == 0  # resume on other workers
    ds = read_dataset(out)
    assert sorted(ds.episodes["episode_id"]) == sorted(
        f"{s}-{k:04d}" for s in ("aggressive", "evasive", "passive") for k in range(4)
    )
    assert not ds.trajectories.duplicated(["episode_id", "t", "vehicle_id"]).any()
    assert not (out / ".parts").exists()
    # the episodes finished before the kill are kept as they were
    for stem in before:
        episode_id = stem.removeprefix("ep-")
        assert episode_id in set(ds.episodes["episode_id"])
    fresh = batch.generate(
        batch.GenerateConfig(
            styles=("aggressive", "evasive", "passive"), episodes=4, seed=5, workers=2
        ),
        tmp_path / "fresh",
    ).dataset
    same_data(ds, fresh)


def test_generate_cli_writes_a_dataset_and_resumes_a_finished_one(tmp_path, capsys):
    out = tmp_path / "cli"
    args = [
        "generate",
        "--sim",
        "sumo",
        "--styles",
        "passive",
        "--controller",
        "potential",
        "--episodes",
        "2",
        "--seed",
        "3",
        "--workers",
        "2",
        *SMALL_ARGS,
        "--out",
        str(out),
    ]
    assert main(args) == 0
    ds = read_dataset(out)
    assert set(ds.episodes["controller"]) == {"potential"}
    assert ds.manifest["scenario"]["course_length_m"] == 400.0
    assert ds.manifest["generator"]["styles"] == ["passive"]
    assert "2 episodes" in capsys.readouterr().out
    mtime = (out / "trajectories.parquet").stat().st_mtime_ns
    assert main(args) == 0  # the same command on a finished dataset: nothing to do
    assert "2 resumed" in capsys.readouterr().out
    assert (out / "trajectories.parquet").stat().st_mtime_ns == mtime


def test_cli_defaults_are_those_of_the_config():
    parser = build_parser()
    args = parser.parse_args(["generate", "--out", "unused"])
    assert config_from_args(args) == batch.GenerateConfig()
    assert batch.GenerateConfig().episodes == 25


@pytest.mark.parametrize(
    "changes, message",
    [
        (["--styles", "aggressive,reckless"], "unknown style 'reckless'"),
        (["--styles", ""], "no styles"),
        (["--controller", "neural"], "unknown controller 'neural'"),
        (["--controller", "nothing.here:factory"], "cannot import controller"),
        (["--controller", "missing.py:Factory"], "cannot import controller"),
        (["--controller", "demo_gen.controllers:STYLES"], "is not callable"),
        (["--styles", "cruiser"], "unknown style 'cruiser' for controller 'rule'"),
        (["--sim", "carla"], "invalid choice: 'carla'"),
        (["--executor", "dask"], "invalid choice: 'dask'"),
        (["--episodes", "0"], "episodes must be a positive integer"),
        (["--workers", "-1"], "workers must be a positive integer"),
        (["--ray-address", "127.0.0.1:1"], "needs --executor ray"),
        (["--executor", "ray", "--ray-address", "nowhere"], "is not HOST:PORT"),
        (["--seed", "-4"], "argument --seed: expected an integer >= 0"),
        (["--vehicles", "900"], "do not fit"),
        (["--lane-width", "1.0"], "must exceed vehicle_width_m"),
        (["--course-length", "-10"], "course_length_m must be positive"),
        (["--vehicle-speed", "40"], "must be below ego_max_speed_mps"),
        (["--traffic", "chaos"], "invalid choice: 'chaos'"),
        (["--episodes", "many"], "invalid int value"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(changes, message, tmp_path, capsys):
    out = tmp_path / "bad"
    assert main(["generate", "--out", str(out), "--no-progress", *changes]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1
    assert not out.exists()


def test_output_holding_another_dataset_is_refused_and_left_alone(tmp_path, capsys):
    out = tmp_path / "taken"
    base = [
        "generate",
        "--styles",
        "aggressive",
        "--episodes",
        "1",
        "--workers",
        "1",
        "--no-progress",
        *SMALL_ARGS,
        "--out",
        str(out),
    ]
    assert main([*base, "--seed", "1"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    assert main([*base, "--seed", "2"]) == 2
    assert "holds another dataset" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert main([*base[:-1], str(other)]) == 2
    assert [p.name for p in other.iterdir()] == ["notes.txt"]


def test_aggressive_and_evasive_demonstrations_differ_measurably(tmp_path):
    tables = []
    for family in ("rule", "potential"):
        config = batch.GenerateConfig(
            styles=("aggressive", "evasive"),
            controller=family,
            episodes=3,
            seed=21,
            workers=2,
        )
        ds = batch.generate(config, tmp_path / family).dataset
        assert (ds.episodes["status"] == "ok").all()
        m = episode_metrics(ds.trajectories).merge(
            ds.episodes[["episode_id", "style", "n_collisions"]], on="episode_id"
        )
        m["controller"] = family
        tables.append(m)
    metrics = pd.concat(tables, ignore_index=True)
    summary = metrics.groupby(["controller", "style"]).agg(
        min_distance_m=("min_distance_m", "mean"),
        mean_nearest_m=("mean_nearest_distance_m", "mean"),
        min_same_lane_gap_m=("min_same_lane_gap_m", "mean"),
        close_share=("close_share", "mean"),
        cut_ins=("n_cut_ins", "sum"),
        min_cut_in_gap_m=("min_cut_in_gap_m", "min"),
        mean_speed_mps=("mean_speed_mps", "mean"),
        collisions=("n_collisions", "sum"),
    )
    print("\n" + summary.round(2).to_string())
    for family in ("rule", "potential"):
        agg, eva = summary.loc[(family, "aggressive")], summary.loc[(family, "evasive")]
        # aggressive drivers come closer to the other cars ...
        assert agg["min_same_lane_gap_m"] < 0.5 * eva["min_same_lane_gap_m"]
        assert agg["close_share"] > eva["close_share"] == 0.0
        # ... and cut in close in front of cars; evasive ones never cut in close
        assert agg["cut_ins"] >= 1 and agg["min_cut_in_gap_m"] < 10.0
        assert eva["cut_ins"] == 0 or eva["min_cut_in_gap_m"] >= 10.0


def test_ordinary_sumo_drivers_react_instead_of_keeping_their_speed(tmp_path):
    scenario = ScenarioParams(
        course_length_m=400.0, n_vehicles=6, time_limit_s=40.0, traffic="native"
    )
    ds = batch.generate(
        _config(styles=("aggressive",), episodes=1, workers=1, scenario=scenario),
        tmp_path / "drivers",
    ).dataset
    assert (ds.episodes["status"] == "ok").all()
    others = ds.trajectories[~ds.trajectories["is_ego"]]
    # Krauss drivers with imperfection: speeds vary around (below) the desired one
    assert others["speed"].std() > 0.1
    assert others["speed"].max() <= 20.0 + 1e-6


def test_collisions_are_counted_from_sumo_once_per_car_hit(tmp_path):
    scenario = ScenarioParams(course_length_m=400.0, n_vehicles=20, time_limit_s=40.0)
    blind = "demo_gen.controllers.testing:straight_ahead"
    ds = batch.generate(
        _config(
            controller=blind,
            styles=("aggressive",),
            episodes=2,
            workers=1,
            scenario=scenario,
        ),
        tmp_path / "ram",
    ).dataset
    traj = ds.trajectories
    for _, row in ds.episodes.iterrows():
        rows = traj[traj["episode_id"] == row["episode_id"]]
        ego = rows[rows["is_ego"]].set_index("t")
        assert (ego["lane"] == 2).all()
        others = rows[~rows["is_ego"] & (rows["lane"] == 2)].join(
            ego[["x"]].rename(columns={"x": "x_ego"}), on="t"
        )
        passed = others.groupby("vehicle_id").apply(
            lambda g: bool((g["x_ego"] > g["x"]).any()), include_groups=False
        )
        assert passed.sum() >= 1
        # the blind ego drives through every car of its lane it catches up with
        assert row["n_collisions"] == passed.sum()


# ---------------------------------------------------------------------------
# workers=1 runs in this process; more workers need the __main__ guard

#: a tiny SUMO scenario: episodes of about a third of a second
TINY = ScenarioParams(course_length_m=200.0, n_vehicles=2, time_limit_s=30.0)


def test_one_worker_runs_in_this_process_and_closes_sumo_after_each_episode(
    tmp_path,
):
    libsumo = pytest.importorskip("libsumo")
    testing.BUILDER_PIDS.clear()
    config = _config(controller="demo_gen.controllers.testing:recording", workers=1)
    summary = batch.generate(config, tmp_path / "inline")
    assert testing.BUILDER_PIDS == [os.getpid()] * 4  # every episode, here
    assert (summary.dataset.episodes["status"] == "ok").all()
    assert not libsumo.simulation.isLoaded()
    testing.BUILDER_PIDS.clear()
    batch.generate(
        _config(controller="demo_gen.controllers.testing:recording", workers=2),
        tmp_path / "pooled",
    )
    assert testing.BUILDER_PIDS == []  # built in the worker processes
    # an episode that raises mid-simulation leaves no simulation behind either:
    # the next one starts afresh (flaky: evasive raises at step 5, and runs first)
    flaky = batch.generate(
        _config(
            controller="demo_gen.controllers.testing:flaky",
            styles=("evasive", "aggressive"),
            workers=1,
        ),
        tmp_path / "flaky",
    ).dataset.episodes.set_index("episode_id")
    assert flaky["status"].to_dict() == {
        "evasive-0000": "failed",
        "evasive-0001": "failed",
        "aggressive-0000": "ok",
        "aggressive-0001": "ok",
    }
    assert set(flaky["failure_reason"].dropna()) == {
        "InjectedFault: injected fault at step 5"
    }
    assert not libsumo.simulation.isLoaded()


def test_in_process_data_are_bit_identical_to_worker_processes(
    local_two_workers, tmp_path
):
    inline = batch.generate(_config(workers=1), tmp_path / "inline").dataset
    pd.testing.assert_frame_equal(
        inline.trajectories, local_two_workers.trajectories, check_exact=True
    )
    pd.testing.assert_frame_equal(
        inline.episodes, local_two_workers.episodes, check_exact=True
    )


def test_in_process_leaves_a_running_libsumo_simulation_alone(tmp_path):
    libsumo = pytest.importorskip("libsumo")
    files = write_episode_files(tmp_path / "own", TINY, 3)
    libsumo.start([sumo_binary(), "-c", str(files.sumocfg)])
    try:
        libsumo.simulationStep()
        own_time = libsumo.simulation.getTime()
        config = batch.GenerateConfig(
            styles=("aggressive",), episodes=1, seed=1, scenario=TINY, workers=1
        )
        row = batch.generate(config, tmp_path / "data").dataset.episodes.iloc[0]
        assert row["status"] == "failed"
        assert row["failure_reason"].startswith(
            "RuntimeError: a libsumo simulation is already running in this process"
        )
        assert libsumo.simulation.isLoaded()  # the caller's, untouched
        assert libsumo.simulation.getTime() == own_time
    finally:
        libsumo.close()


#: a script that generates with the workers of its first argument, guarded or not
SCRIPT = """\
import sys
from demo_gen import batch
from sumo_scenarios import ScenarioParams

def generate():
    scenario = ScenarioParams(course_length_m=200.0, n_vehicles=2, time_limit_s=30.0)
    config = batch.GenerateConfig(
        styles=("aggressive",), episodes=2, seed=1, scenario=scenario,
        workers=int(sys.argv[1]),
    )
    summary = batch.generate(config, sys.argv[2])
    print("statuses", *summary.dataset.episodes["status"])

"""
GUARDED = SCRIPT + 'if __name__ == "__main__":\n    generate()\n'
UNGUARDED = SCRIPT + "generate()\n"


def _python(args, tmp_path, stdin=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, *args],
        input=stdin,
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )


def _last_line(stderr: str) -> str:
    return stderr.strip().splitlines()[-1]


def test_a_script_without_the_main_guard_is_told_the_fix(tmp_path):
    (tmp_path / "unguarded.py").write_text(UNGUARDED)
    (tmp_path / "guarded.py").write_text(GUARDED)
    # more workers: one line naming the guard, and nothing written
    bad = _python(["unguarded.py", "2", "out"], tmp_path)
    assert bad.returncode == 1
    line = _last_line(bad.stderr)
    assert line.startswith("ValueError: workers > 1 start processes that import")
    assert "unguarded.py again, and it calls generate() when imported" in line
    assert 'if __name__ == "__main__":' in line and "workers=1" in line
    assert "worker process died" not in bad.stderr
    assert not (tmp_path / "out").exists()
    # one worker: in this process, no guard needed
    one = _python(["unguarded.py", "1", "one"], tmp_path)
    assert one.returncode == 0, one.stderr
    assert one.stdout.split() == ["statuses", "ok", "ok"]
    # the guard: worker processes
    two = _python(["guarded.py", "2", "two"], tmp_path)
    assert two.returncode == 0, two.stderr
    assert two.stdout.split() == ["statuses", "ok", "ok"]


def test_a_program_from_standard_input_runs_one_worker_and_is_told_for_more(
    tmp_path,
):
    one = _python(["-", "1", "one"], tmp_path, stdin=GUARDED)
    assert one.returncode == 0, one.stderr
    assert one.stdout.split() == ["statuses", "ok", "ok"]
    more = _python(["-", "2", "two"], tmp_path, stdin=GUARDED)
    assert more.returncode == 1
    line = _last_line(more.stderr)
    assert "is no file (a program read from standard input?)" in line
    assert 'if __name__ == "__main__":' in line
    assert not (tmp_path / "two").exists()


#: a program without a main module to import again (python -c, as a notebook)
#: whose controller is defined in it
OWN_IN_MAIN = """\
import sys
from demo_gen import batch
from demo_gen.controllers import track
from sumo_scenarios import ScenarioParams

class Steady:
    styles = ("calm", "brisk")

    def __init__(self, style, rng, limits):
        self.speed_mps = {"calm": 20.0, "brisk": 28.0}[style]
        self.limits = limits

    def act(self, obs):
        lane_y = obs.road.lane_center(obs.ego.lane)
        return track(obs, self.speed_mps, lane_y, self.limits)

scenario = ScenarioParams(course_length_m=200.0, n_vehicles=2, time_limit_s=30.0)
config = batch.GenerateConfig(
    controller="__main__:Steady", styles=("calm", "brisk"), episodes=1, seed=1,
    scenario=scenario, workers=int(sys.argv[1]),
)
episodes = batch.generate(config, sys.argv[2]).dataset.episodes
print("statuses", *episodes["status"], *episodes["style"])
"""


def test_a_controller_defined_in_a_notebook_runs_in_process_only(tmp_path):
    one = _python(["-c", OWN_IN_MAIN, "1", "one"], tmp_path)
    assert one.returncode == 0, one.stderr
    assert one.stdout.split() == ["statuses", "ok", "ok", "brisk", "calm"]
    more = _python(["-c", OWN_IN_MAIN, "2", "two"], tmp_path)
    assert more.returncode == 1
    line = _last_line(more.stderr)
    assert line.startswith("ValueError: controller '__main__:Steady' is defined in")
    assert "use workers=1" in line
    assert not (tmp_path / "two").exists()
