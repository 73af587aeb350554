"""The kernels against imitation's MCE IRL functions, in an environment of their own.

imitation 1.0.1 needs gymnasium 0.29 and highway-env 1.12 needs gymnasium 1.x,
so the two do not install together. ``make bench-peer`` builds ``.venv-peer``
with imitation, the toolkit without its simulators (``--no-deps``) and the
toolkit's other dependencies (``python benchmarks/peer.py --requirements``
lists them), then runs this script there:
:func:`analysis.bench.peer_comparison` on the benchmark's driving grid and on
the paper's 8 × 8 gridworld, one thread each, and prints its JSON and the
speed-ups (imitation's seconds per (MDP, cluster) pair over ours, measured in
the same run).

    make bench-peer
"""

from __future__ import annotations

import argparse
import json
import tomllib
from pathlib import Path

#: what the comparison does not import: the simulators and their gymnasium
SIMULATORS = ("eclipse-sumo", "libsumo", "sumolib", "highway-env", "gymnasium")


def requirements() -> list[str]:
    """The toolkit's dependencies (``pyproject.toml``) but the simulators."""
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    deps = tomllib.loads(pyproject.read_text())["project"]["dependencies"]
    return [d for d in deps if not d.startswith(SIMULATORS)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--requirements", action="store_true", help="print what to install and exit"
    )
    parser.add_argument(
        "--pairs", type=int, default=5, help="pairs timed with imitation"
    )
    args = parser.parse_args()
    if args.requirements:
        print(" ".join(requirements()))
        return
    from analysis.bench import ScalingConfig, peer_comparison  # after --requirements

    out = peer_comparison(ScalingConfig(peer_pairs=args.pairs))
    print(json.dumps(out, indent=1))
    for name in ("driving_grid", "gridworld"):
        if name in out:
            print(f"{name}: {out[name]['speedup']:.1f}x imitation's functions")


if __name__ == "__main__":
    main()
