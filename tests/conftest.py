"""Shared pytest fixtures."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import sumo  # the eclipse-sumo wheel: netconvert for build_net

from bcirl.driving.dataset import make_manifest, write_dataset
from bcirl.driving.grid import DrivingGrid
from bcirl.driving.road import (
    LANE_WIDTH_M,
    N_LANES,
    VEHICLE_LENGTH_M,
    VEHICLE_WIDTH_M,
    lane_centre_y,
)
from bcirl.mdp import Demonstrations, Features, MDPBatch, Transitions
from bcirl.softvi import policy
from demo_gen.ray_cluster import signal_handlers_kept
from demo_gen.scripted import (
    ScriptedConfig,
    episodes_to_tables,
    generate_demonstrations,
)


@pytest.fixture
def rng() -> np.random.Generator:
    """A freshly seeded generator, the same in every test."""
    return np.random.default_rng(20261213)


# ---------------------------------------------------------------------------
# The road domain's data (tests of bcirl.driving, demo_gen's importers and FCD)


def _ok_episode(episode_id: str, e: int, seed: int, n_steps: int) -> dict:
    """The episode row of the ``e``-th test episode (aggressive, evasive, ...)."""
    return {
        "episode_id": episode_id,
        "style": ["aggressive", "evasive"][e % 2],
        "controller": "rule",
        "simulator": "sumo",
        "seed": seed,
        "status": "ok",
        "failure_reason": None,
        "n_steps": n_steps,
        "n_collisions": 0,
    }


def _dataset_tables(
    rng: np.random.Generator, n_episodes: int = 3, n_steps: int = 4, n_traffic: int = 2
) -> tuple[pd.DataFrame, pd.DataFrame]:
    rows = []
    episodes = []
    for e in range(n_episodes):
        episode_id = f"ep{e:03d}"
        for k in range(n_steps):
            t = 0.1 * k
            for v in range(n_traffic + 1):
                rows.append(
                    {
                        "episode_id": episode_id,
                        "t": t,
                        "vehicle_id": "ego" if v == 0 else f"car{v}",
                        "is_ego": v == 0,
                        "x": float(rng.uniform(0, 500)),
                        "y": float(rng.uniform(-16, 0)),
                        "lane": int(rng.integers(0, N_LANES)),
                        "speed": float(rng.uniform(10, 30)),
                        "heading": float(rng.normal(0, 0.05)),
                        "length": VEHICLE_LENGTH_M,
                        "width": VEHICLE_WIDTH_M,
                    }
                )
        episodes.append(_ok_episode(episode_id, e, seed=100 + e, n_steps=n_steps))
    return pd.DataFrame(rows), pd.DataFrame(episodes)


@pytest.fixture
def dataset_tables() -> Callable[..., tuple[pd.DataFrame, pd.DataFrame]]:
    """``make(rng, n_episodes=3, n_steps=4, n_traffic=2) -> (trajectories,
    episodes)``: small valid dataset tables, one ego and ``n_traffic`` cars per
    step, episodes ``ep000, ep001, ...``."""
    return _dataset_tables


@pytest.fixture
def dataset_manifest() -> dict:
    """A small manifest for :func:`bcirl.driving.dataset.write_dataset`."""
    return {
        "scenario": {"n_lanes": N_LANES, "length_m": 500.0},
        "generator": {"seed": 1},
    }


def _road_dataset(
    rng: np.random.Generator, n_episodes: int = 2, n_steps: int = 5, n_traffic: int = 3
) -> tuple[pd.DataFrame, pd.DataFrame]:
    rows, episodes = [], []
    for e in range(n_episodes):
        episode_id = f"run{e}"
        lanes = rng.integers(0, N_LANES, size=n_traffic + 1)
        x0 = rng.uniform(10.0, 400.0, size=n_traffic + 1)
        for k in range(n_steps):
            t = round(0.1 * k, 10)
            for v in range(n_traffic + 1):
                is_ego = v == 0
                rows.append(
                    {
                        "episode_id": episode_id,
                        "t": t,
                        "vehicle_id": "ego" if is_ego else f"veh{v:03d}",
                        "is_ego": is_ego,
                        "x": x0[v] + 20.0 * t + rng.uniform(0, 1),
                        "y": lane_centre_y(lanes[v]) + rng.uniform(-0.5, 0.5),
                        "lane": int(lanes[v]),
                        "speed": rng.uniform(15.0, 30.0),
                        "heading": rng.uniform(-0.3, 0.3),
                        "length": VEHICLE_LENGTH_M if (is_ego or v % 2) else 12.0,
                        "width": VEHICLE_WIDTH_M,
                    }
                )
        episodes.append(_ok_episode(episode_id, e, seed=e, n_steps=n_steps))
    return pd.DataFrame(rows), pd.DataFrame(episodes)


@pytest.fixture
def road_dataset() -> Callable[..., tuple[pd.DataFrame, pd.DataFrame]]:
    """``make(rng, n_episodes=2, n_steps=5, n_traffic=3) -> (trajectories,
    episodes)``: tables in the bundled highway's frame (``y`` from the right
    road edge), episodes ``run0, run1, ...`` with an ``ego`` each, every other
    vehicle of the traffic a 12 m truck."""
    return _road_dataset


@pytest.fixture
def road_manifest() -> dict:
    """The manifest of :func:`road_dataset` data: the bundled highway's frame."""
    return {"scenario": {"lane_width_m": LANE_WIDTH_M}, "generator": {"test": 1}}


def _build_net(
    folder: Path,
    n_lanes: int = N_LANES,
    length_m: float = 600.0,
    lane_width_m: float = LANE_WIDTH_M,
) -> Path:
    (folder / "road.nod.xml").write_text(
        '<nodes>\n  <node id="start" x="0" y="0"/>\n'
        f'  <node id="end" x="{length_m}" y="0"/>\n</nodes>\n'
    )
    (folder / "road.edg.xml").write_text(
        f'<edges>\n  <edge id="road" from="start" to="end" numLanes="{n_lanes}" '
        f'speed="40" width="{lane_width_m}"/>\n</edges>\n'
    )
    net = folder / "road.net.xml"
    subprocess.run(
        [
            str(Path(sumo.SUMO_HOME) / "bin" / "netconvert"),
            "--node-files",
            str(folder / "road.nod.xml"),
            "--edge-files",
            str(folder / "road.edg.xml"),
            "--output-file",
            str(net),
            "--no-turnarounds",
            "true",
        ],
        check=True,
        capture_output=True,
        timeout=60,
    )
    return net


@pytest.fixture
def build_net() -> Callable[..., Path]:
    """``build(folder, n_lanes=N_LANES, length_m=600.0, lane_width_m=LANE_WIDTH_M)
    -> net path``: a straight west -> east edge ``road`` from (0, 0), built by
    SUMO's netconvert in ``folder``."""
    return _build_net


@pytest.fixture
def small_grid() -> Callable[..., DrivingGrid]:
    """``make(n_cells=12) -> DrivingGrid`` of the default road, 0.2 s steps."""

    def make(n_cells: int = 12) -> DrivingGrid:
        return DrivingGrid(
            n_cells=n_cells,
            cell_length_m=VEHICLE_LENGTH_M,
            lane_width_m=LANE_WIDTH_M,
            dt_s=0.2,
        )

    return make


# --------------------------------------------------------------------------
# A toy gridded dataset: two planted styles on a small road (analysis tests).

TOY_LANES = 3
TOY_COLS = 8
TOY_HORIZON = 8
#: planted rewards on the action indicators: "left" steers left, "right" right
TOY_STYLE_THETA = {
    "left": np.array([2.0, 0.0, -2.0]),
    "right": np.array([-2.0, 0.0, 2.0]),
}


@dataclass(frozen=True)
class ToyGridded:
    """Stand-in for bcirl.driving.gridding.GriddedDataset (the duck-typed fields).

    Attributes:
        batch: one MDP per demonstration.
        demos: the demonstrations (``N = 2 * n_per_style``).
        episode_ids: ``N`` ids ``ep000``, ``ep001``, ...
        styles: ``N`` planted styles (``left`` then ``right``), or ``None``s.
        feature_names: the three action indicators.
        feature_set: ``toy``.
    """

    batch: MDPBatch
    demos: Demonstrations
    episode_ids: tuple[str, ...]
    styles: tuple[str | None, ...]
    feature_names: tuple[str, ...]
    feature_set: str = "toy"


def _toy_batch(n_mdps: int) -> MDPBatch:
    """A 3-lane road of 8 columns: actions left/forward/right move one column on.

    Each action succeeds w.p. 0.95, else the car stays put (at the road's edge
    a turn towards it goes straight on). Features: one indicator per action
    (shared by every MDP).
    """
    n_states = TOY_LANES * TOY_COLS
    p = np.zeros((n_states, 3, n_states))
    for lane in range(TOY_LANES):
        for col in range(TOY_COLS):
            s = col * TOY_LANES + lane
            for a, d_lane in enumerate((1, 0, -1)):
                new_lane = min(max(lane + d_lane, 0), TOY_LANES - 1)
                new_col = min(col + 1, TOY_COLS - 1)
                p[s, a, new_col * TOY_LANES + new_lane] += 0.95
                p[s, a, s] += 0.05
    ind = np.zeros((1, 1, n_states, 3, 1), dtype=np.int32)
    ind[0, 0, :, :, 0] = np.arange(3)[None, :]
    feats = Features(
        ind,
        np.zeros((1, 1, n_states, 3, 0)),
        3,
        ("steer_left", "forward", "steer_right"),
    )
    start = np.full(n_mdps, 1, dtype=np.int64)  # column 0, middle lane
    return MDPBatch(
        Transitions.from_dense(p), feats, start, np.full(n_mdps, TOY_HORIZON)
    )


def _toy_gridded(
    rng: np.random.Generator, n_per_style: int = 8, known: bool = True
) -> ToyGridded:
    """Demonstrations sampled from the planted soft-optimal policies."""
    styles = [s for s in TOY_STYLE_THETA for _ in range(n_per_style)]
    batch = _toy_batch(len(styles))
    succ, prob = batch.transitions.successors, batch.transitions.prob
    state_seqs, action_seqs = [], []
    for b, style in enumerate(styles):
        pi = policy(batch, b, TOY_STYLE_THETA[style])
        s = int(batch.start_state[b])
        states, actions = [s], []
        for t in range(TOY_HORIZON):
            a = int(rng.choice(3, p=pi[t, s]))
            s = int(rng.choice(succ[s, a], p=prob[s, a]))
            states.append(s)
            actions.append(a)
        state_seqs.append(np.array(states))
        action_seqs.append(np.array(actions))
    demos = Demonstrations.from_lists(state_seqs, action_seqs)
    return ToyGridded(
        batch,
        demos,
        tuple(f"ep{b:03d}" for b in range(len(styles))),
        tuple(styles) if known else tuple(None for _ in styles),
        batch.features.names,
    )


@pytest.fixture(scope="session")
def make_toy_gridded() -> Callable[..., ToyGridded]:
    """Factory ``(rng, n_per_style=8, known=True) -> ToyGridded``: 2 planted styles.

    Styles ``left`` (reward ``[2, 0, -2]`` on steer left/forward/right) and
    ``right`` (``[-2, 0, 2]``), ``n_per_style`` demonstrations each, sampled
    from their soft-optimal policies; ``known=False`` hides the styles.
    """
    return _toy_gridded


@pytest.fixture
def toy(rng: np.random.Generator, make_toy_gridded) -> ToyGridded:
    """The toy dataset of the shared ``rng``: 8 demonstrations per style."""
    return make_toy_gridded(rng)


def _sample_demos(rng, transitions, features, rewards, labels, horizon, starts=None):
    """Demonstrations of ``rewards[labels[i]]`` from random (or given) starts.

    Returns:
        ``(batch, demos)``: one MDP per demonstration.
    """
    # imported here: conftest is loaded by every test file, most need no numba
    from bcirl import Demonstrations, MDPBatch, policy
    from bcirl.softvi import sample_trajectory

    n = len(labels)
    if starts is None:
        starts = rng.integers(0, transitions.n_states, size=n)
    batch = MDPBatch(transitions, features, starts, np.full(n, horizon))
    states, actions = [], []
    for i, label in enumerate(labels):
        pi = policy(batch, i, rewards[label])
        s_seq, a_seq = sample_trajectory(rng, transitions, pi, int(starts[i]))
        states.append(s_seq)
        actions.append(a_seq)
    return batch, Demonstrations.from_lists(states, actions)


def _three_styles(rng, n_per=8, horizon=30):
    """A 6 x 6 gridworld with three strong, clearly different rewards.

    Returns:
        ``(batch, demos, labels)``: ``n_per`` demonstrations of each reward,
        all from the centre cell.
    """
    # imported here: conftest is loaded by every test file, most need no numba
    from bcirl.gridworld import gridworld_transitions, macro_cell_features

    tr = gridworld_transitions(6, 0.1)
    feats = macro_cell_features(6, 2)  # 9 macro-cells
    rewards = np.zeros((3, 9))
    rewards[0, 0] = rewards[1, 8] = rewards[2, 2] = 2.0
    labels = np.repeat(np.arange(3), n_per)
    starts = np.full(labels.size, 6 * 3 + 3)  # all from the centre
    batch, demos = _sample_demos(rng, tr, feats, rewards, labels, horizon, starts)
    return batch, demos, labels


@pytest.fixture
def sample_demos():
    """``sample_demos(rng, transitions, features, rewards, labels, horizon,
    starts=None) -> (batch, demos)``: demonstrations of planted rewards."""
    return _sample_demos


@pytest.fixture
def three_styles():
    """``three_styles(rng, n_per=8, horizon=30) -> (batch, demos, labels)``:
    three strong, clearly different styles on a 6 x 6 gridworld."""
    return _three_styles


def _left_out_refits(batch, demos, members, prior_scale, theta0):
    """``[n]`` each member's log-likelihood under the MAP reward of the
    others, refitted to convergence from ``theta0``."""
    from bcirl.estimators.mstep import fit_reward
    from bcirl.softvi import evaluate_pairs

    out = np.empty(members.size)
    for k, i in enumerate(members):
        theta = fit_reward(batch, demos, members[members != i], prior_scale, theta0)
        out[k] = evaluate_pairs(
            batch,
            theta.theta[None],
            np.array([i]),
            np.array([0]),
            demos=demos,
            want_features=False,
        ).loglik[0]
    return out


@pytest.fixture
def left_out_refits():
    """``refits(batch, demos, members, prior_scale, theta0) -> [n]``: each
    member's log-likelihood under its group's reward refitted without it."""
    return _left_out_refits


# ---------------------------------------------------------------------------
# Batch generation (tests of demo_gen.batch and its backends)


def _same_data(a, b) -> None:
    pd.testing.assert_frame_equal(a.trajectories, b.trajectories)
    pd.testing.assert_frame_equal(a.episodes, b.episodes)


def _finished_parts(out: Path) -> list[Path]:
    parts = out / ".parts"
    return sorted(parts.glob("ep-*.json")) if parts.is_dir() else []


@pytest.fixture
def same_data() -> Callable[..., None]:
    """``check(a, b)``: two datasets hold exactly the same tables."""
    return _same_data


@pytest.fixture
def finished_parts() -> Callable[[Path], list[Path]]:
    """``parts(out)``: the finished episode parts of an unfinished dataset."""
    return _finished_parts


# ---------------------------------------------------------------------------
# A small dataset folder for fits end to end (tests of the pipeline and reports)


@pytest.fixture(scope="session")
def scripted_dataset(tmp_path_factory):
    """A small dataset folder of scripted grid demonstrations, two styles
    (``aggressive``, ``evasive``: 3 each) on a 12-cell road."""
    world = ScriptedConfig(n_cells=12, n_vehicles=3)
    rng = np.random.default_rng(1)
    episodes = generate_demonstrations(world, {"aggressive": 3, "evasive": 3}, rng)
    traj, eps = episodes_to_tables(world, episodes, seed=1)
    manifest = make_manifest(scenario={"n_cells": 12}, generator={"seed": 1})
    return write_dataset(tmp_path_factory.mktemp("pipe") / "data", traj, eps, manifest)


def _interrupted(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"{signal.Signals(signum).name}")


#: SIGTERMs that a session fixture's teardown held back (:func:`_sigterm_held`)
_HELD: list[int] = []


@contextmanager
def _sigterm_held() -> Iterator[None]:
    """Hold SIGTERM back while a session fixture tears down.

    Its teardown comes at the end of the session, so the signal stops
    nothing else: the session ends as interrupted (:func:`pytest_sessionfinish`)
    once every fixture has torn down.
    """
    previous = signal.signal(signal.SIGTERM, lambda sig, frame: _HELD.append(sig))
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@pytest.hookimpl(trylast=True)  # after the session fixtures' teardown
def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _HELD:
        session.exitstatus = pytest.ExitCode.INTERRUPTED


def pytest_configure(config: pytest.Config) -> None:
    """SIGTERM stops the session as Ctrl-C does, so that its fixtures tear down.

    Without it a terminated run left the Ray cluster of :func:`ray_cluster`
    (its GCS server, raylets and temporary folder) behind.
    """
    signal.signal(signal.SIGTERM, _interrupted)


# ---------------------------------------------------------------------------
# A real Ray cluster (the ``ray`` tests: generation and the analysis' executors)

#: the checkout's root (the cluster's nodes import the toolkit from it)
ROOT = Path(__file__).resolve().parents[1]
#: the longest one ``ray start`` and the cluster's coming up may take [s]
RAY_START_TIMEOUT_S = 90
#: environment variable that marks every process of the test cluster
RAY_CLUSTER_MARK = "BCIRL_TEST_RAY_CLUSTER"
#: object store of each node [bytes] (Ray's smallest is 75 MB)
RAY_OBJECT_STORE_BYTES = 100_000_000


@pytest.fixture(scope="session", autouse=True)
def ray_auth_token() -> Iterator[Path]:
    """A Ray authentication token of the session's own, in a temporary folder.

    Ray 2.61 turns token authentication on for local clusters: ``ray start``
    refuses to start without a token, and ``ray.init()`` writes one to
    ``~/.ray/auth_token``. Every Ray process of the tests (the two-node
    cluster, its clients, the instances tests start themselves, the workers)
    reads this one instead (``RAY_AUTH_MODE=token``, ``RAY_AUTH_TOKEN_PATH``);
    older Ray ignores the variables.
    """
    folder = Path(tempfile.mkdtemp(prefix="bcirl-ray-auth-"))
    token = folder / "auth_token"
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    names = ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN_PATH")
    before = {name: os.environ.get(name) for name in names}
    os.environ.update({"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(token)})
    try:
        yield token
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        shutil.rmtree(folder, ignore_errors=True)


@dataclass(frozen=True)
class RayCluster:
    """A local Ray cluster of two nodes, one CPU each (:func:`ray_cluster`).

    Attributes:
        address: the head's ``HOST:PORT``, what ``RAY_ADDRESS`` would hold.
        temp_dir: the cluster's own Ray temporary folder.
        n_cpus: the CPUs of all its nodes.
    """

    address: str
    temp_dir: Path
    n_cpus: int


def _free_ports(n: int) -> list[int]:
    """``n`` distinct TCP ports free on this host now."""
    import socket

    sockets = [socket.socket() for _ in range(n)]
    try:
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


def _cluster_processes(mark: str) -> list:
    """The live processes of the test cluster marked ``mark``, and their children.

    Every process ``ray start`` leaves (GCS, raylets, agents, the client
    server, the workers) inherits the environment variable
    :data:`RAY_CLUSTER_MARK`; workers whose environment cannot be read are
    found as children of the raylets.
    """
    import psutil

    found = {}
    for proc in psutil.process_iter():
        try:
            if proc.pid != os.getpid() and proc.environ().get(RAY_CLUSTER_MARK) == mark:
                found[proc.pid] = proc
                for child in proc.children(recursive=True):
                    found[child.pid] = child
        except psutil.Error:
            continue
    alive = []
    for proc in found.values():
        try:
            if proc.status() != psutil.STATUS_ZOMBIE:
                alive.append(proc)
        except psutil.Error:
            continue
    return alive


def _stop_cluster(mark: str) -> list:
    """Stop the test cluster's processes; returns those still alive after.

    ``ray stop`` is not used: it stops *every* Ray process of the machine,
    also other users' clusters and other test sessions'.
    """
    import psutil

    procs = _cluster_processes(mark)
    for proc in procs:
        try:
            proc.terminate()
        except psutil.Error:
            pass
    _, alive = psutil.wait_procs(procs, timeout=5)
    for proc in alive:
        try:
            proc.kill()
        except psutil.Error:
            pass
    psutil.wait_procs(alive, timeout=5)
    return _cluster_processes(mark)


def _ray_start(args: list[str], env: dict[str, str]) -> None:
    ray_cli = Path(sys.executable).with_name("ray")
    result = subprocess.run(
        [str(ray_cli), "start", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=RAY_START_TIMEOUT_S,
    )
    if result.returncode != 0:
        tail = (result.stdout + result.stderr)[-2000:]
        raise RuntimeError(f"ray start {' '.join(args)} failed:\n{tail}")


@pytest.fixture(scope="session")
def ray_cluster() -> Iterator[RayCluster]:
    """A real local Ray cluster for the whole session: a head and a worker node.

    Started with ``ray start --head`` and a second ``ray start --address``
    that joins it (one CPU each), in a temporary folder and on ports of its
    own, so that it meets no other Ray instance of this machine; each start
    has a timeout (:data:`RAY_START_TIMEOUT_S`). Its nodes run with this
    checkout on ``PYTHONPATH`` (a cluster's nodes need the toolkit). The
    finalizer stops exactly its processes and checks that none is left.
    Tests connect to it by its address (``RAY_ADDRESS`` or
    ``--ray-address``); none may leave Ray initialised.
    """
    pytest.importorskip("ray")
    import ray

    temp_dir = Path(tempfile.mkdtemp(prefix="bcirl-ray-", dir="/tmp"))  # short
    mark = temp_dir.name
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)
    env.update(
        {
            RAY_CLUSTER_MARK: mark,
            "RAY_USAGE_STATS_ENABLED": "0",
            "PYTHONPATH": os.pathsep.join(
                p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p
            ),
        }
    )
    gcs, client, dashboard, agent_head, agent_worker = _free_ports(5)
    common = [
        "--num-cpus=1",
        f"--object-store-memory={RAY_OBJECT_STORE_BYTES}",
        f"--temp-dir={temp_dir}",
        "--disable-usage-stats",
    ]
    address = f"127.0.0.1:{gcs}"
    try:
        _ray_start(
            [
                "--head",
                f"--port={gcs}",
                f"--ray-client-server-port={client}",
                "--include-dashboard=false",
                f"--dashboard-port={dashboard}",
                f"--dashboard-agent-listen-port={agent_head}",
                *common,
            ],
            env,
        )
        _ray_start(
            [
                f"--address={address}",
                f"--dashboard-agent-listen-port={agent_worker}",
                *common,
            ],
            env,
        )
        # the worker node counts once the head has registered it
        with signal_handlers_kept() as restore:  # SIGTERM stops the session
            ray.init(address=address, log_to_driver=False)
            restore()
            try:
                deadline = time.monotonic() + RAY_START_TIMEOUT_S
                while len([n for n in ray.nodes() if n["Alive"]]) < 2:
                    if time.monotonic() > deadline:
                        raise RuntimeError("the worker node did not join the cluster")
                    time.sleep(0.2)
                n_cpus = int(ray.cluster_resources().get("CPU", 0))
            finally:
                ray.shutdown()
        yield RayCluster(address=address, temp_dir=temp_dir, n_cpus=n_cpus)
    finally:
        with _sigterm_held():  # a stop now would leave the cluster behind
            if ray.is_initialized():
                ray.shutdown()
            left = _stop_cluster(mark)
            shutil.rmtree(temp_dir, ignore_errors=True)
        assert not left, f"Ray processes left behind: {[p.pid for p in left]}"
