"""The GA in velocity mode: the paper's stop (cost < 0.01) against the stop relative to the step.

    .venv/bin/python benchmarks/ga_velocity_stop.py --set tune      # picks step_stop (youbot, scara; circle)
    .venv/bin/python benchmarks/ga_velocity_stop.py --set report    # other arms and paths, other seeds

Each row is one ``track-report`` run (:func:`dhkit.reports.tracking.run_tracking`, velocity mode, 50 Hz,
the scripted path's default size and period) with the GA's generations capped at ``--generations``
(default 40, about what the controller's 10 ms budget buys on this machine) and the clock taken out
(time limit and budget 10 s), so the figures depend on the seed only, not on the machine's load.
``travel`` is the length the tool travelled over the length of the desired path: the paper's stop
returns the seed (the actual joints) whenever the tick's step is below 1 % of the workspace, so the
arm barely moves. The tuning set and the report set share no robot, path or seed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rich.console import Console
from rich.table import Table

SETS = {
    "tune": {"robots": ("youbot", "scara"), "paths": ("circle",), "seeds": (0, 1),
             "stops": (None, 0.5, 0.3, 0.2, 0.1, 0.05)},
    "report": {"robots": ("ur5e", "puma560", "iiwa14", "irb120"), "paths": ("figure8", "line"), "seeds": (100,),
               "stops": (None, 0.2)},
}


def run(robot, path: str, seed: int, stop, generations: int, solver: str = "ga"):
    from dhkit.reports.tracking import run_tracking

    params = {"max_generations": generations, "time_limit": 10.0, "step_stop": stop} if solver == "ga" else {}
    budget = 10.0 if solver == "ga" else None  # a peer runs as track-report runs it (its own clock)
    res = run_tracking(robot, path, mode="velocity", solver=solver, params=params, seed=seed, time_budget=budget)
    want = float(np.linalg.norm(np.diff(res.desired, axis=0), axis=1).sum())
    moved = float(np.linalg.norm(np.diff(res.actual, axis=0), axis=1).sum())
    return res, moved / want if want > 0 else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=sorted(SETS), default="report")
    parser.add_argument("--generations", type=int, default=40)
    parser.add_argument("--robots", help="comma-separated robots instead of the set's")
    parser.add_argument("--peers", default="", help="comma-separated other solvers run alongside (e.g. dls)")
    args = parser.parse_args()
    import dhkit

    spec = SETS[args.set]
    robots = args.robots.split(",") if args.robots else spec["robots"]
    table = Table(title=f"GA, velocity mode, {args.generations} generations per tick: set '{args.set}'")
    for col in ("robot", "path", "seed", "stop", "RMSE [mm]", "max [mm]", "RMSE x/y/z [mm]", "travel",
                "at speed limit", "wall [s]"):
        table.add_column(col, justify="right")
    totals: dict = {}
    start_all = time.perf_counter()
    for name in robots:
        robot = dhkit.load_robot(name)
        for path in spec["paths"]:
            for seed in spec["seeds"]:
                peers = [("ga", stop) for stop in spec["stops"]] + [(p, None) for p in args.peers.split(",") if p]
                for solver, stop in peers:
                    start = time.perf_counter()
                    res, travel = run(robot, path, seed, stop, args.generations, solver)
                    per_axis = np.sqrt(np.mean((res.desired - res.actual) ** 2, axis=0)) * 1e3
                    label = solver if solver != "ga" else "paper (0.01)" if stop is None else f"step_stop={stop:g}"
                    # ticks whose command has a joint at its velocity limit (the controller scaled the answer down)
                    limited = float(np.mean(np.max(np.abs(res.qdot_cmd) / robot.velocity_limit, axis=1) > 0.99))
                    table.add_row(name, path, str(seed), label, f"{res.rmse * 1e3:.1f}", f"{res.max_error * 1e3:.1f}",
                                  "/".join(f"{v:.1f}" for v in per_axis), f"{travel:.2f}", f"{limited:.0%}",
                                  f"{time.perf_counter() - start:.1f}")
                    totals.setdefault(label, []).append((res.rmse / robot.workspace.scale, travel))
            table.add_section()
    summary = Table(title="Per stop over the set: RMSE over the workspace diagonal, travel (median)")
    for col in ("stop", "runs", "RMSE / diagonal [%]", "travel"):
        summary.add_column(col, justify="right")
    for label, rows in totals.items():
        arr = np.array(rows)
        summary.add_row(label, str(len(rows)), f"{np.median(arr[:, 0]) * 100:.2f}", f"{np.median(arr[:, 1]):.2f}")
    console = Console(width=140)
    console.print(table)
    console.print(summary)
    console.print(f"total {time.perf_counter() - start_all:.0f} s wall (a CPU shared with other jobs)")


if __name__ == "__main__":
    main()
