"""Keep-out checks, side by side in one run: the solvers' batch (penetration_batch on populations of 125 and
2000, next to the batch FK of the same population), and the controller's stage per tick (a step of one
tick at full joint speed, 20 ms).

Run: ``.venv/bin/python benchmarks/keepout.py``. Prints ms per call (best of repeats). Robots: the knuckle
crane (deck, bridge; rope and hook with q_sub), the UR5e (floor), and the crane with three extra zones.
"""

from __future__ import annotations

import timeit
from importlib import resources

import numpy as np
from rich.console import Console
from rich.table import Table

import dhkit
from dhkit.control.keepout import KeepOutGuard
from dhkit.model.robot import robot_from_string


def ms(fn, number: int, repeat: int = 5) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e3


def robots():
    crane_xml = (resources.files("dhkit.robots") / "knuckle.xml").read_text().replace(
        "</robot>", '<keepout name="sea" type="halfspace" xyz="0 0 -14" normal="0 0 1" applies="hook"/>'
        '<keepout name="stack" type="box" xyz="22 -10 4" size="10 12 8"/>'
        '<keepout name="mast" type="cylinder" xyz="-12 12 10" radius="1.5" length="20"/></robot>')
    return [("knuckle", dhkit.load_robot("knuckle")), ("ur5e", dhkit.load_robot("ur5e")),
            ("knuckle +3 zones", robot_from_string(crane_xml))]


def row(name, robot, rng) -> tuple[str, ...]:
    ko = robot.keepout
    sub = robot.end_effector
    q_sub = None if sub is None else np.array([10.0])
    small = rng.uniform(robot.lower, robot.upper, size=(125, robot.n))
    big = rng.uniform(robot.lower, robot.upper, size=(2000, robot.n))
    guard = KeepOutGuard(robot)
    q0 = robot.home
    q1 = q0 + robot.velocity_limit * 0.02 * np.sign(rng.normal(size=robot.n))
    sub_args = (q_sub, q_sub) if sub is not None else (None, None)

    def rope(qs):
        return f"{ms(lambda: ko.penetration_batch(qs, q_sub=q_sub), 5):.2f}" if sub is not None else "-"

    return (
        name, str(len(ko)),
        f"{ms(lambda: robot.fk_batch(small), 50):.2f}", f"{ms(lambda: ko.penetration_batch(small), 20):.2f}",
        rope(small),
        f"{ms(lambda: robot.fk_batch(big), 10):.2f}", f"{ms(lambda: ko.penetration_batch(big), 5):.2f}",
        rope(big),
        f"{ms(lambda: guard.check(q0, q1, *sub_args), 20):.2f}", str(ko.samples_for(q0, q1, *sub_args) + 1),
    )


def main() -> None:
    rng = np.random.default_rng(0)
    table = Table(title="keep-out checks, ms per call, best of 5 (CPU shared with other jobs)")
    for col in ("robot", "zones", "fk 125", "pen 125", "pen 125 +rope", "fk 2000", "pen 2000", "pen 2000 +rope",
                "stage / tick", "samples / tick"):
        table.add_column(col, justify="right")
    for name, robot in robots():
        table.add_row(*row(name, robot, rng))
    Console(width=150).print(table)


if __name__ == "__main__":
    main()
