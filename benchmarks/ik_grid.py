"""The IK grid benchmark (issue 3): every solver and peer on every shipped robot, cold and warm.

    .venv/bin/python benchmarks/ik_grid.py                      # 512 targets per robot (slow: GA)
    .venv/bin/python benchmarks/ik_grid.py --quick              # 64 targets per robot
    .venv/bin/python benchmarks/ik_grid.py --robots youbot --solvers dls memetic --no-peers
    .venv/bin/python benchmarks/ik_grid.py --solvers "ga:refresh=False" --json out.json

The same run as ``dhkit bench`` (the library part is dhkit/reports/bench.py). Times depend on the
machine and its load: compare rows of one run, not runs of different days.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import dhkit
from dhkit.reports.bench import PEERS, default_bench_solvers, run_benchmark
from dhkit_cli.commands.ik import bench_table
from dhkit_cli.common import console


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=dhkit.shipped_robots())
    parser.add_argument(
        "--solvers",
        nargs="+",
        default=None,
        help="solver specs NAME[:KEY=VALUE,...] (default: all registered + ga:refresh=False)",
    )
    parser.add_argument("--peers", nargs="*", default=list(PEERS), help="peers to include (rtb, ikpy)")
    parser.add_argument("--no-peers", action="store_true")
    parser.add_argument("--modes", nargs="+", default=["cold", "warm"], choices=["cold", "warm"])
    parser.add_argument("--quick", action="store_true", help="4^3 = 64 targets instead of 8^3 = 512")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="write the rows here (SI units)")
    args = parser.parse_args()
    grid = 4 if args.quick else 8

    def progress(row) -> None:
        status = row.note or f"{row.within}/{row.targets} within 1 mm, median {row.median_time_s * 1e3:.3g} ms"
        console.print(f"[dim]{row.robot} {row.solver} {row.mode}: {status}[/]", highlight=False)

    rows = run_benchmark(
        args.robots,
        args.solvers or default_bench_solvers(),
        peers=() if args.no_peers else tuple(args.peers),
        modes=tuple(args.modes),
        grid=grid,
        seed=args.seed,
        progress=progress,
    )
    console.print(bench_table(rows, f"IK grid benchmark: {grid}^3 = {grid**3} targets per robot"))
    if args.json is not None:
        args.json.write_text(json.dumps([row.to_json() for row in rows], indent=2) + "\n")
        console.print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
