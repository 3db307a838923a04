"""CPU per controller tick, per stage: ``Controller.step`` under a seeded random-walk stick, median and p99 of the
tick and the mean time of each stage (the solver, the guards, keep-out, the rest), with the keep-out outcome.

Cases: the knuckle crane at 50 Hz (memetic, dls; its deck and bridge zones, the rope and hook), the UR5e at
500 Hz (memetic; its floor) and the Panda at 500 Hz (memetic; no zones, for comparison). Each case: the
controller's ``warm_up()``, 50 ticks not timed, then ``--ticks`` timed ticks, each fed the last command as the
measured joints.

    .venv/bin/python benchmarks/tick.py [--ticks 300] [--cases knuckle:memetic:50,ur5e:memetic:500]
    .venv/bin/python benchmarks/tick.py --against /tmp/geom_base   # old (a checkout there) vs this tree

``--against`` runs every case in a fresh interpreter for each tree, the other tree's first, case by case (so
the two see the same load); ``stops`` and ``slowed`` count the ticks the keep-out stage cut or slowed, and
``q end`` is the last command's joints: equal in both trees when the keep-out answers are the same (the
solvers' deadlines can make runs differ on a busy machine). Times are CPU on a shared machine: compare
the rows of one run, as ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CASES = "knuckle:memetic:50,knuckle:dls:50,ur5e:memetic:500,panda:memetic:500"
GROUPS = {"solve": "solve", "guard": "guard", "keep_out": "keep-out"}  # the rest is "other"


def run_case(robot_name: str, solver: str, rate: float, ticks: int, seed: int = 0) -> dict:
    """One case in this interpreter: tick times [ms] (median, p99), mean ms per stage group, the outcome."""
    from dhkit.control.controller import Controller
    from dhkit.control.mapping import ControlInput
    from dhkit.model.robot import load_robot

    robot = load_robot(robot_name)
    ctrl = Controller(robot, solver)
    ctrl.warm_up()
    spent: dict[str, float] = {}
    for stage in ctrl.stages:
        def timed(tick, _run=stage.run, _name=stage.name):
            start = time.perf_counter()
            try:
                return _run(tick)
            finally:
                spent[_name] = spent.get(_name, 0.0) + time.perf_counter() - start
        stage.run = timed
    rng = np.random.default_rng(seed)
    q = robot.home.copy()
    k = 6 if robot.n >= 6 else 3
    axes = np.zeros(k)
    times, stops, slowed = [], 0, 0
    for i in range(50 + ticks):
        axes = np.clip(axes + rng.normal(0.0, 0.05, k), -1.0, 1.0)
        if i == 50:
            spent.clear()
        start = time.perf_counter()
        cmd = ctrl.step(ControlInput(axes), q, 1.0 / rate)
        if i >= 50:
            times.append(time.perf_counter() - start)
            stops += cmd.keepout is not None
            slowed += "slowing for keep-out" in (cmd.reason or "")
        q = np.asarray(cmd.q, dtype=float)
    t = np.array(times) * 1e3
    stages = {label: 0.0 for label in list(GROUPS.values()) + ["other"]}
    for name, seconds in spent.items():
        stages[GROUPS.get(name, "other")] += seconds * 1e3 / ticks
    return {"median": float(np.median(t)), "p99": float(np.percentile(t, 99)), "stages": stages, "stops": stops,
            "slowed": slowed, "q_end": [round(float(v), 4) for v in q]}


def in_tree(tree: str, case: str, ticks: int) -> dict:
    """:func:`run_case` in a fresh interpreter with ``tree`` first on the path (a checkout of dhkit)."""
    env = dict(os.environ, PYTHONPATH=str(Path(tree).resolve()))
    out = subprocess.run([sys.executable, __file__, "--case-json", case, "--ticks", str(ticks)], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=300)
    parser.add_argument("--cases", default=CASES, help="robot:solver:rate[Hz], comma-separated")
    parser.add_argument("--against", help="a second dhkit checkout to time first, case by case (old vs new)")
    parser.add_argument("--case-json", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case_json:
        name, solver, rate = args.case_json.split(":")
        print(json.dumps(run_case(name, solver, float(rate), args.ticks)))
        return
    from rich.console import Console
    from rich.table import Table

    here = str(Path(__file__).resolve().parents[1])
    table = Table(title=f"CPU per controller tick, {args.ticks} ticks, ms (shared CPU: compare rows as ratios)")
    for col in ("case", "tree", "median", "p99", "solve", "guard", "keep-out", "other", "stops", "slowed", "q end"):
        table.add_column(col, justify="left" if col in ("case", "tree", "q end") else "right", no_wrap=True)
    for case in args.cases.split(","):
        rows = [("old", in_tree(args.against, case, args.ticks))] if args.against else []
        rows.append(("new" if args.against else "this", in_tree(here, case, args.ticks)))
        for label, r in rows:
            s = r["stages"]
            table.add_row(case, label, f"{r['median']:.2f}", f"{r['p99']:.2f}", f"{s['solve']:.2f}",
                          f"{s['guard']:.2f}", f"{s['keep-out']:.2f}", f"{s['other']:.2f}", str(r["stops"]),
                          str(r["slowed"]), " ".join(f"{v:g}" for v in r["q_end"]))
        if args.against:
            old, new = rows[0][1], rows[1][1]
            table.add_row("", "new/old", f"{new['median'] / old['median']:.2f}", f"{new['p99'] / old['p99']:.2f}",
                          *(f"{new['stages'][g] / max(old['stages'][g], 1e-9):.2f}"
                            for g in ("solve", "guard", "keep-out", "other")), "", "", "")
        table.add_section()
    Console(width=170).print(table)
    print(f"load average: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
