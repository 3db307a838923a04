"""FK speed, side by side in one run: Pinocchio single, numpy single, numpy batch of 125 (the GA population).

Run: ``.venv/bin/python benchmarks/fk.py`` (or ``make bench``). Prints µs per call (median of repeats).
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np
import pinocchio as pin
from rich.console import Console
from rich.table import Table

import dhkit


def per_call_us(fn, number: int, repeat: int = 7) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def time_robot(robot, rng) -> tuple[float, ...]:
    """µs per call: pin fk, pin raw, numpy 1, numpy 125, numpy 125 per config, numpy Jacobian 125."""
    q = rng.uniform(robot.lower, robot.upper)
    qs = rng.uniform(robot.lower, robot.upper, size=(125, robot.n))
    model = robot.to_pinocchio()
    data = model.createData()
    tool = model.getFrameId("tool")

    def raw():
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacement(model, data, tool)

    t_batch = per_call_us(lambda: robot.fk_batch(qs), 2000)
    return (per_call_us(lambda: robot.fk(q), 20000), per_call_us(raw, 20000),
            per_call_us(lambda: robot.fk_batch(q[None]), 5000), t_batch, t_batch / 125,
            per_call_us(lambda: robot.position_jacobian_batch(qs), 1000))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", default="", help="comma-separated robot names (default: every shipped robot)")
    args = ap.parse_args()
    table = Table(title="Forward kinematics, µs per call (best of 7 repeats)")
    # pin fk: Robot.fk (checks q, returns 4x4); pin raw: forwardKinematics + updateFramePlacement alone;
    # np: the vectorised numpy chain (Robot.fk_batch), for 1 and for 125 configurations (a GA population).
    for col in ("robot", "joints", "pin fk", "pin raw", "np 1", "np 125", "np 125 / cfg", "np jac 125"):
        table.add_column(col, justify="right")
    rng = np.random.default_rng(0)
    for name in [r for r in args.robots.split(",") if r] or dhkit.shipped_robots():
        robot = dhkit.load_robot(name)
        table.add_row(name, str(robot.n), *(f"{t:.2f}" if i == 4 else f"{t:.1f}"
                                            for i, t in enumerate(time_robot(robot, rng))))
    Console(width=120).print(table)


if __name__ == "__main__":
    main()
