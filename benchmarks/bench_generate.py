"""Benchmark: batch generation against bare SUMO on the same scenario and steps.

50 episodes (25 aggressive + 25 evasive, rule-based controllers) of 40 simulated
seconds with 30 other vehicles at a 0.1 s step, on 2 workers; then bare
``sumo -c`` on the very same episode files (traffic, seeds, 400 steps, the ego
driven by SUMO itself), also 2 at a time. The course is 1300 m, so that no ego
reaches the end within the 40 s (every episode runs all 400 steps; they end on
the time limit, which the dataset records as status ``failed`` / "time limit").

Prints one JSON object: wall seconds of both, per-episode seconds (wall x
parallel runs / episodes) and the ratio. Targets: generation <= 10 s and
<= 3x bare SUMO. On a shared machine wall times depend on the load, so it also
prints CPU seconds per episode of both, measured one at a time on the first
``--cpu-episodes`` episodes (the toolkit: simulation + control + recording in
this process, without the dataset writes; bare SUMO: its child processes).

Usage: ``.venv/bin/python benchmarks/bench_generate.py [--episodes 50] [--workers 2]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import sumo_scenarios
from demo_gen import batch
from sumo_scenarios import ScenarioParams

SCENARIO = ScenarioParams(
    course_length_m=1300.0, n_vehicles=30, step_length_s=0.1, time_limit_s=40.0
)


def _bare_sumo(cfg: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [
            sumo_scenarios.sumo_binary(),
            "-c",
            str(cfg),
            "--end",
            f"{SCENARIO.time_limit_s:g}",
        ],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50, help="episodes in total")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--controller", default="rule")
    parser.add_argument("--cpu-episodes", type=int, default=10)
    args = parser.parse_args(argv)
    per_style = args.episodes // 2
    config = batch.GenerateConfig(
        styles=("aggressive", "evasive"),
        controller=args.controller,
        episodes=per_style,
        seed=2026,
        scenario=SCENARIO,
        workers=args.workers,
    )
    n = per_style * 2
    with tempfile.TemporaryDirectory(prefix="bench-generate-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        summary = batch.generate(config, tmp / "dataset")
        gen_wall = time.perf_counter() - t0
        eps = summary.dataset.episodes
        steps = sorted(set(eps["n_steps"].tolist()))
        # bare SUMO on the same episode files (same traffic and SUMO seeds)
        cfgs = [
            sumo_scenarios.write_episode_files(
                tmp / f"bare{i}", SCENARIO, task.seed
            ).sumocfg
            for i, task in enumerate(batch.episode_tasks(config))
        ]
        t0 = time.perf_counter()
        with ThreadPoolExecutor(max_workers=args.workers) as pool:
            single = list(pool.map(_bare_sumo, cfgs))
        bare_wall = time.perf_counter() - t0
        # CPU seconds, one episode at a time
        tasks = batch.episode_tasks(config)[: args.cpu_episodes]
        batch.run_task(tasks[0])  # imports, network cache
        c0 = time.process_time()
        for task in tasks:
            batch.run_task(task)
        gen_cpu = (time.process_time() - c0) / len(tasks)
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        for cfg in cfgs[: len(tasks)]:
            _bare_sumo(cfg)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        bare_cpu = ((r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)) / len(
            tasks
        )
    result = {
        "benchmark": "generate",
        "episodes": n,
        "workers": args.workers,
        "controller": args.controller,
        "simulated_s_per_episode": SCENARIO.time_limit_s,
        "steps_per_episode": int(round(SCENARIO.time_limit_s / SCENARIO.step_length_s)),
        "recorded_ego_samples": steps,
        "other_vehicles": SCENARIO.n_vehicles,
        "status_counts": eps["status"].value_counts().to_dict(),
        "generate_wall_s": round(gen_wall, 3),
        "bare_sumo_wall_s": round(bare_wall, 3),
        "generate_s_per_episode": round(gen_wall * args.workers / n, 4),
        "bare_sumo_s_per_episode": round(bare_wall * args.workers / n, 4),
        "bare_sumo_mean_single_run_s": round(sum(single) / len(single), 4),
        "ratio_generate_to_bare": round(gen_wall / bare_wall, 3),
        "generate_cpu_s_per_episode": round(gen_cpu, 4),
        "bare_sumo_cpu_s_per_episode": round(bare_cpu, 4),
        "cpu_ratio_generate_to_bare": round(gen_cpu / bare_cpu, 3),
        "target_generate_wall_s": 10.0,
        "target_ratio": 3.0,
        "meets_wall_target": gen_wall <= 10.0,
        "meets_ratio_target": gen_wall / bare_wall <= 3.0,
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
