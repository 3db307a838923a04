"""Quick benchmark of the GA and the memetic solver on the 8x8x8 workspace grid of each shipped robot.

Cold: ``reset()`` before every target (seed = home, fresh population). Warm: targets in snake order,
carrying the previous solution and population. Errors are compared with the best achievable error
(``dhkit.reports.reference.best_achievable``, cached). ``ga-paper`` is the GA with ``refresh=False``:
the paper's bare population carry-over, to show what the immigrants fix.

    .venv/bin/python benchmarks/solvers_quick.py [--robots youbot,scara] [--solvers memetic] [--grid 8]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import dhkit
from dhkit.model.workspace import snake_order
from dhkit.reports.reference import REACHABLE_TOLERANCE, best_achievable
from dhkit.solvers.base import make_solver

VARIANTS = {
    "ga": ("ga", {}),
    "ga-paper": ("ga", {"refresh": False}),
    "memetic": ("memetic", {}),
    "placo-best": ("placo-best", {}),
}


def run(robot, variant: str, targets: np.ndarray, order: np.ndarray, warm: bool, seed: int):
    name, params = VARIANTS[variant]
    solver = make_solver(name, robot, seed=seed, **params)
    if hasattr(solver, "prepare"):
        solver.prepare()  # the memetic archive: built once, outside the timing
    solver.position(targets[order[0]])  # warms caches (workspace, Pinocchio data) outside the timing
    solver.reset()
    err, times, viol = np.empty(len(order)), np.empty(len(order)), 0
    capped = np.zeros(len(order), dtype=bool)
    for k, i in enumerate(order):
        if not warm:
            solver.reset()
        start = time.perf_counter()
        res = solver.position(targets[i])
        times[k] = time.perf_counter() - start
        err[i] = res.error
        viol += int(not robot.within_limits(res.q, tol=0.0))
        capped[i] = res.reason == "time_limit"
    return err, times, viol, capped


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default=",".join(dhkit.shipped_robots()))
    parser.add_argument("--solvers", default=",".join(VARIANTS))
    parser.add_argument("--grid", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    header = (f"{'robot':8} {'solver':9} {'start':5} {'med ms':>7} {'p95 ms':>7} {'med err':>9} "
              f"{'p95 err':>9} {'max err':>9} {'<=1mm best':>10} {'viol':>4} {'capped':>6} {'reach':>5} "
              f"{'r cost<1%':>9} {'r capped':>8}")
    print(header)
    print("-" * len(header))
    for robot_name in args.robots.split(","):
        robot = dhkit.load_robot(robot_name)
        targets = robot.workspace.grid(args.grid)
        best = best_achievable(robot, targets)
        reach = best < REACHABLE_TOLERANCE
        order = snake_order(args.grid)
        for variant in args.solvers.split(","):
            for warm in (False, True):
                err, times, viol, capped = run(robot, variant, targets, order, warm, args.seed)
                within = int(np.sum(err - best <= 1e-3))
                paper_cost = int(np.sum(err[reach] / robot.workspace.scale < 0.01))
                start = "warm" if warm else "cold"
                print(f"{robot_name:8} {variant:9} {start:5} {np.median(times) * 1e3:7.2f} "
                      f"{np.percentile(times, 95) * 1e3:7.2f} {np.median(err):9.4f} "
                      f"{np.percentile(err, 95):9.4f} {err.max():9.4f} {within:6d}/{len(targets)} {viol:4d} "
                      f"{int(capped.sum()):6d} {int(reach.sum()):5d} {paper_cost:9d} "
                      f"{int(capped[reach].sum()):8d}", flush=True)
    print("errors in m; '<=1mm best': targets within 1 mm of the best achievable error; 'capped': stopped "
          "at the time limit; 'reach': reachable targets (best < 0.1 mm); 'r cost<1%': of those, how many "
          "end within the paper's 1 % of the box diagonal; 'r capped': of those, how many hit the time limit")
    print("before each timed run: the solver's prepare() where it has one (memetic: the archive, built once "
          "per instance, as a controller does at start) and one untimed warm-up solve, then reset()")


if __name__ == "__main__":
    main()
