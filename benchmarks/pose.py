"""The full-pose IK benchmark with TRAC-IK's protocol: every registered dhkit solver and the peers on
six arms (UR5e, Panda, iiwa 14, IRB 120, PUMA 560, Gen3), TRAC-IK's published figures beside.

    .venv/bin/python benchmarks/pose.py                         # 10 000 poses per arm (the protocol)
    .venv/bin/python benchmarks/pose.py --samples 200           # a quick look
    .venv/bin/python benchmarks/pose.py --peers rtb tracik --solvers memetic --seed 1  # against the C++ solvers
    .venv/bin/python benchmarks/pose.py --robots ur5e panda --solvers dls --no-peers --json out.json

The same run as ``dhkit bench --pose`` (the library part is dhkit/reports/pose.py). Peers (Placo,
ikpy, roboticstoolbox-python, TRAC-IK (pytracik), pink, mink) come with ``pip install -e '.[peers]'``;
a missing one is a row with the reason. The solvers are interleaved target by target. Times depend
on the machine and its load: compare rows of one run (and the CPU column on a shared machine).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import dhkit
from dhkit.reports.pose import ARMS, PEERS, SAMPLES
from dhkit_cli.commands.pose_bench import run_pose_cli


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=list(ARMS))
    parser.add_argument("--solvers", nargs="+", default=None,
                        help="dhkit solver specs NAME[:KEY=VALUE,...] (default: every registered solver)")
    parser.add_argument("--no-peers", action="store_true")
    parser.add_argument("--peers", nargs="+", default=list(PEERS), choices=list(PEERS),
                        help="which peers (default: all)")
    parser.add_argument("--samples", type=int, default=SAMPLES, help=f"poses per arm (default {SAMPLES})")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="write the rows here (SI units)")
    args = parser.parse_args()
    if args.samples < 1:
        parser.error("--samples must be >= 1")
    run_pose_cli([dhkit.load_robot(r) for r in args.robots], args.solvers,
                 peers=[] if args.no_peers else args.peers, samples=args.samples, seed=args.seed, json_file=args.json)


if __name__ == "__main__":
    main()
