"""Benchmark: batch generation in highway-env against SUMO, the same episodes.

50 episodes (25 aggressive + 25 evasive, rule-based controllers) of 40 simulated
seconds with 30 other vehicles at a 0.1 s step, on 2 workers, once with
``sim="highway-env"`` and once with ``sim="sumo"`` (the same batch seed, so the
same traffic and controller seeds), measured in the same run. The course is
1300 m, so that no ego reaches the end within the 40 s (every episode runs all
400 steps and ends on the time limit, recorded as status ``failed``).

Prints one JSON object: wall seconds of both batches (the whole
:func:`demo_gen.batch.generate`, worker start-up and dataset writes included),
per-episode seconds (wall x workers / episodes), the ratio highway-env / SUMO,
and, because wall times on a shared machine depend on the load, CPU seconds per
episode of both measured one at a time in this process on the first
``--cpu-episodes`` episodes (simulation + control + recording).

Usage: ``.venv/bin/python benchmarks/bench_highway.py [--episodes 50] [--workers 2]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from demo_gen import batch
from sumo_scenarios import ScenarioParams

SCENARIO = ScenarioParams(
    course_length_m=1300.0, n_vehicles=30, step_length_s=0.1, time_limit_s=40.0
)
SIMS = ("highway-env", "sumo")


def _config(sim: str, args: argparse.Namespace) -> batch.GenerateConfig:
    return batch.GenerateConfig(
        sim=sim,
        styles=("aggressive", "evasive"),
        controller=args.controller,
        episodes=args.episodes // 2,
        seed=2026,
        scenario=SCENARIO,
        workers=args.workers,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50, help="episodes in total")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--controller", default="rule")
    parser.add_argument("--cpu-episodes", type=int, default=6)
    args = parser.parse_args(argv)
    result: dict = {
        "benchmark": "highway-env vs sumo generation",
        "episodes": (args.episodes // 2) * 2,
        "workers": args.workers,
        "controller": args.controller,
        "simulated_s_per_episode": SCENARIO.time_limit_s,
        "steps_per_episode": SCENARIO.max_steps,
        "other_vehicles": SCENARIO.n_vehicles,
        "course_length_m": SCENARIO.course_length_m,
    }
    with tempfile.TemporaryDirectory(prefix="bench-highway-") as tmp:
        for sim in SIMS:
            config = _config(sim, args)
            t0 = time.perf_counter()
            summary = batch.generate(config, Path(tmp) / sim)
            wall = time.perf_counter() - t0
            eps = summary.dataset.episodes
            key = sim.replace("-", "_")
            result[f"{key}_wall_s"] = round(wall, 3)
            result[f"{key}_per_episode_s"] = round(wall * args.workers / len(eps), 4)
            result[f"{key}_status_counts"] = eps["status"].value_counts().to_dict()
            result[f"{key}_ego_samples"] = sorted(set(eps["n_steps"].tolist()))
            result[f"{key}_trajectory_rows"] = len(summary.dataset.trajectories)
        for sim in SIMS:
            tasks = batch.episode_tasks(_config(sim, args))[: args.cpu_episodes]
            batch.run_task(tasks[0])  # imports, network cache
            c0 = time.process_time()
            for task in tasks:
                batch.run_task(task)
            result[f"{sim.replace('-', '_')}_cpu_s_per_episode"] = round(
                (time.process_time() - c0) / len(tasks), 4
            )
    result["wall_ratio_highway_env_to_sumo"] = round(
        result["highway_env_wall_s"] / result["sumo_wall_s"], 3
    )
    result["cpu_ratio_highway_env_to_sumo"] = round(
        result["highway_env_cpu_s_per_episode"] / result["sumo_cpu_s_per_episode"], 3
    )
    result["machine"] = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
    }
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
