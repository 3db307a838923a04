"""What keep-out zones cost the solvers: solve time and error with and without zones, all solvers in one run.

Robots: the UR5e (its floor), the knuckle crane (its deck and bridge) and the youBot with a wall in front
of it (a box added here; the youBot file has no zones). Targets, seeded: half *free* (the tool point of a
random clear configuration: reachable without entering a zone), half *blocked* (below the floor, inside or
behind the zones). Each solver runs with ``zones=True`` (the default) and ``zones=False`` from the robot's
home per target (cold), with its own time limit; a solve is "in zone" when its answer penetrates a zone.

    .venv/bin/python benchmarks/zones.py [--targets 16] [--robots ur5e,knuckle,youbot-wall] [--solvers ...]

The times are on whatever CPU this runs on; on a shared machine they are noisy (compare the rows of one run).
"""

from __future__ import annotations

import argparse
import time
from importlib.resources import files

import numpy as np
from rich.console import Console
from rich.table import Table

import dhkit
from dhkit.model.robot import robot_from_string
from dhkit.solvers import make_solver

SOLVERS = ("memetic", "dls", "ga", "placo", "placo-best")
WALL = '<keepout name="wall" type="box" xyz="0.3 0 0.3" size="0.06 1.2 1.4"/>'


def load(name: str):
    if name == "youbot-wall":
        text = (files("dhkit.robots") / "youbot.xml").read_text()
        return robot_from_string(text.replace("</robot>", f"  {WALL}\n</robot>"), "youbot-wall.xml")
    return dhkit.load_robot(name)


def targets(robot, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(free (k, 3), blocked (k, 3))``: tool points of clear random configurations, and points in or
    behind the zones (inside a zone's box or below a half-space, or behind the youBot's wall)."""
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, size=(20 * count, robot.n))
    clear = qs[robot.keepout.penetration_batch(qs) == 0.0][:count]
    free = robot.fk_batch(clear)
    blocked = []
    zones = [z for z in robot.keepout.zones if z.applies != "hook"]
    for k in range(count):
        zone = zones[k % len(zones)]
        if zone.type == "halfspace":  # just below the surface, within the arm's horizontal reach
            ws = robot.workspace
            xy = rng.uniform(0.6 * ws.lower[:2], 0.6 * ws.upper[:2])
            blocked.append(np.r_[xy, zone.center[2] - rng.uniform(0.02, 0.2)])
        elif zone.name == "wall":  # behind the wall
            blocked.append([rng.uniform(0.38, 0.5), rng.uniform(-0.15, 0.15), rng.uniform(0.05, 0.35)])
        else:  # inside the box
            local = (rng.random(3) - 0.5) * 0.8 * zone.size
            blocked.append(zone.center + zone.axes @ local)
    return free, np.array(blocked)


def run(robot, name: str, points: np.ndarray, zones: bool, seed: int):
    solver = make_solver(name, robot, seed=seed, zones=zones)
    if hasattr(solver, "prepare"):
        solver.prepare()
    solver.position(points[0], q_seed=robot.home)  # warm caches outside the timing
    times, errors, inside = [], [], 0
    for p in points:
        solver.reset()
        start = time.perf_counter()
        res = solver.position(p, q_seed=robot.home)
        times.append(time.perf_counter() - start)
        errors.append(res.error)
        inside += int(robot.keepout.penetration_batch(res.q)[0] > 0.0)
    return np.array(times), np.array(errors), inside


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=16, help="free and blocked targets per robot, each")
    parser.add_argument("--robots", default="ur5e,knuckle,youbot-wall")
    parser.add_argument("--solvers", default=",".join(SOLVERS))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    console = Console(width=150)
    table = Table(title=f"Keep-out zones: cold solves from home, {args.targets} free + {args.targets} blocked "
                  "targets per robot, each solver's own time limit")
    for col in ("robot", "solver", "targets", "zones", "t50", "t95", "in zone", "err50", "err95"):
        left = col in ("robot", "solver", "targets", "zones")
        table.add_column(col, justify="left" if left else "right", no_wrap=True)
    for robot_name in args.robots.split(","):
        robot = load(robot_name)
        free, blocked = targets(robot, args.targets, args.seed)
        for name in args.solvers.split(","):
            for label, points in (("free", free), ("blocked", blocked)):
                for zones in (False, True):
                    t, e, inside = run(robot, name, points, zones, args.seed)
                    table.add_row(robot_name, name, label, "on" if zones else "off",
                                  f"{np.median(t) * 1e3:.2f} ms", f"{np.percentile(t, 95) * 1e3:.2f} ms",
                                  f"{inside}/{len(points)}", f"{np.median(e) * 1e3:.1f} mm",
                                  f"{np.percentile(e, 95) * 1e3:.1f} mm")
            table.add_section()
        console.print(f"[dim]{robot_name} done[/]")
    console.print(table)


if __name__ == "__main__":
    main()
