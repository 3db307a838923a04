"""The branch guard and the velocity guard on a busy CPU, without sockets: every solver, with and without.

    .venv/bin/python benchmarks/branch_loop.py [--part position|velocity|all] [--seconds 5] [--variants ...]

Position mode, the scenario of tests/test_control_branch.py (figure 8 at the default period, 50 Hz, the
default budget of half a tick, two busy processes): the youBot from home, the knuckle crane from the path's
start. "without" replaces the guard by one that hands every answer over (the controller before
issue 15). Reported once the commanded tool first came within 10 mm of its target: the largest
distance, the ticks beyond 50 mm, joint 1's range, and how the guard's choices split.

Velocity mode (issue 19), the track-report's scenario: the UR5e, Panda, iiwa 14 and youBot start at the
best configuration for ``x_w`` and follow a velocity-mode circle and line of radius 0.25 (they leave the
UR5e's reach) at the default period, and the same circle at twice the speed (input radius 0.5, half the
period), for ``--seconds`` at 50 Hz with the default budget; exact actuators (``theta_a`` is the last command).
"without" hands every answer over (the controller before issue 19: no guard, no limit against the
previous command). Per run: the largest tool step beyond the commanded one ``|FK(q) - FK(theta_a)| -
|xdot dt|``, the largest angle between the two (steps over 1 um), the largest command-to-command step in
units of ``v_max dt``, the ticks breaking a rule (step > commanded + 1 mm, > 90 deg off, or command
step > ``v_max dt``) and the ticks the guard replaced.
"""

from __future__ import annotations

import argparse
import collections
import subprocess
import sys

import numpy as np
from rich.console import Console
from rich.table import Table

import dhkit
from dhkit.control import Controller, Mapping
from dhkit.control.actuators import SimulatedActuators
from dhkit.control.branch import Verdict
from dhkit.control.mapping import dexterous_configuration
from dhkit.control.velocity_guard import BACKWARD, STEP_SLACK, StepVerdict
from dhkit.devices.script import default_period, make_path
from dhkit.reports.tracking import plan_tracking
from dhkit.reports.tracking_paths import start_configuration
from dhkit.solvers.base import available_solvers, make_solver

DT = 0.02
TRACK = 0.05  # [m]
REACHED = 0.01  # [m] on the path
CASES = {"youbot": ("home", 8.0, {}), "knuckle": ("path", 10.0, {"ga": {"target_cost": 1e-4}})}


class NoGuard:
    """Hands every answer over, as the controller did before the guard."""

    changing = False

    def check(self, q_last, target, answer, **_):
        return Verdict(np.asarray(answer, dtype=float), "solver", 0.0)

    def reset(self):
        pass


def run(robot_name: str, solver: str, guard: bool) -> dict:
    robot = dhkit.load_robot(robot_name)
    start, seconds, params = CASES[robot_name]
    mapping = Mapping.for_robot(robot)
    period = default_period(0.15, mapping.k_p, mapping.k_v, "position", "figure8")
    path = make_path("figure8", radius=0.15, period=period)
    controller = Controller(robot, make_solver(solver, robot, **params.get(solver, {})), mapping)
    if not guard:
        controller.branch_guard = NoGuard()
    controller.warm_up()
    controller.sync(robot.home if start == "home" else dexterous_configuration(robot))
    errors, q1, sources = [], [], collections.Counter()
    for k in range(int(seconds / DT)):
        cmd = controller.step(path(k * DT), None, DT)
        errors.append(float(np.linalg.norm(cmd.position - cmd.target)))
        q1.append(np.degrees(cmd.q[0]))
        sources[cmd.guard] += 1
    errors = np.array(errors)
    reached = np.flatnonzero(errors < REACHED)
    first = int(reached[0]) if reached.size else len(errors)
    after, q1_after = errors[first:], np.array(q1[first:])
    return {"reached": first, "max": float(after.max()) if after.size else float("nan"),
            "beyond": int((after >= TRACK).sum()), "q1": (q1_after.min(), q1_after.max()) if after.size else None,
            "sources": dict(sources)}


VELOCITY_ROBOTS = ("ur5e", "panda", "iiwa14", "youbot")
VELOCITY_PATHS = {"circle": ("circle", 1.0), "line": ("line", 1.0), "circle-fast": ("circle", 2.0)}  # (path, speed)
VELOCITY_RADIUS = 0.25  # [input units] the circle


class NoVelocityGuard:
    """Hands every answer over, as the velocity step did before issue 19."""

    active = False

    def check(self, theta_a, candidate, xdot, dt, **_):
        return StepVerdict(np.asarray(candidate, dtype=float), "solver", np.zeros(3), np.zeros(3))

    def reset(self):
        pass


def run_velocity(robot, path: str, speed: float, solver: str, guard: bool, seconds: float) -> dict:
    """``speed`` times the input (and 1 / ``speed`` times the period): the same path, ``speed`` times as fast."""
    options = dict(mode="velocity", solver=solver, duration=seconds)
    plan = plan_tracking(robot, path, radius=VELOCITY_RADIUS, **options)
    if speed != 1.0:
        plan = plan_tracking(robot, path, radius=VELOCITY_RADIUS * speed, period=plan.period / speed, **options)
    q0 = start_configuration(robot, plan.mapping.x_w)
    controller = Controller(robot, make_solver(solver, robot), plan.mapping, mode="velocity")
    if not guard:
        controller.velocity_guard = NoVelocityGuard()
    controller.warm_up()
    controller.sync(q0)
    actuators = SimulatedActuators(robot, q0=q0)
    theta_a, q_prev, max_step = actuators.theta, None, robot.velocity_limit * DT
    excess, angle, jump, broken, guarded = 0.0, 0.0, 0.0, 0, 0
    for k in range(plan.steps):
        cmd = controller.step(plan.script(k * DT), theta_a, DT)
        step = robot.fk_batch(np.array(cmd.q)[None])[0] - robot.fk_batch(theta_a[None])[0]
        commanded = np.zeros(3) if cmd.xdot is None else np.array(cmd.xdot) * DT
        length, wanted = float(np.linalg.norm(step)), float(np.linalg.norm(commanded))
        off = np.degrees(np.arccos(np.clip(step @ commanded / (length * wanted), -1, 1))) \
            if length > 1e-6 and wanted > 0 else 0.0
        stride = 0.0 if q_prev is None else float(np.max(np.abs(np.array(cmd.q) - q_prev) / max_step))
        backward = wanted > 0 and -float(step @ commanded) / wanted > BACKWARD
        broken += int(length > wanted + STEP_SLACK or backward or stride > 1 + 1e-9)
        excess, angle, jump = max(excess, length - wanted), max(angle, off), max(jump, stride)
        guarded += cmd.guard not in ("", "solver")
        q_prev = np.array(cmd.q)
        theta_a, _ = actuators.step(cmd, DT)
    return {"excess": excess, "angle": angle, "jump": jump, "broken": broken, "guarded": guarded, "ticks": plan.steps}


def velocity_table(seconds: float, variants) -> Table:
    table = Table(title=f"Velocity mode, radius {VELOCITY_RADIUS}, {seconds:g} s at 50 Hz, default budget, "
                        "2 busy processes: every tick's command")
    for col in ("robot", "path", "solver", "guard", "max step beyond commanded [mm]", "max angle off [deg]",
                "max command step / (v_max dt)", "ticks breaking a rule", "ticks guarded"):
        table.add_column(col, justify="right")
    for robot_name in VELOCITY_ROBOTS:
        robot = dhkit.load_robot(robot_name)
        for variant in variants:
            path, speed = VELOCITY_PATHS[variant]
            label = path if speed == 1.0 else f"{path} x{speed:g} speed"
            for solver in available_solvers():
                for guard in (False, True):
                    r = run_velocity(robot, path, speed, solver, guard, seconds)
                    table.add_row(robot_name, label, solver, "with" if guard else "without",
                                  f"{max(r['excess'], 0.0) * 1000:.1f}", f"{r['angle']:.0f}", f"{r['jump']:.2f}",
                                  f"{r['broken']} / {r['ticks']}", str(r["guarded"]))
    return table


def position_table() -> Table:
    table = Table(title="Figure 8, 50 Hz, default budget, 2 busy processes: commanded tool once on the path")
    for col in ("robot", "solver", "guard", "reached at", "max error [mm]", "ticks > 50 mm", "joint 1 [deg]",
                "solver / local ticks"):
        table.add_column(col, justify="right")
    for robot_name in CASES:
        for solver in available_solvers():
            for guard in (False, True):
                r = run(robot_name, solver, guard)
                q1 = f"{r['q1'][0]:.0f} .. {r['q1'][1]:.0f}" if r["q1"] else "-"
                split = f"{r['sources'].get('solver', 0)} / {r['sources'].get('local', 0)}"
                table.add_row(robot_name, solver, "with" if guard else "without", str(r["reached"]),
                              f"{r['max'] * 1000:.1f}", str(r["beyond"]), q1, split)
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("position", "velocity", "all"), default="all")
    parser.add_argument("--seconds", type=float, default=5.0, help="velocity-mode run length [s]")
    parser.add_argument("--variants", nargs="+", choices=list(VELOCITY_PATHS), default=list(VELOCITY_PATHS),
                        help="velocity-mode paths (circle-fast: the circle at twice the speed)")
    args = parser.parse_args()
    code = "import time\nend = time.monotonic() + 1800\nwhile time.monotonic() < end:\n    pass\n"
    busy = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(2)]
    tables = []
    try:
        if args.part in ("position", "all"):
            tables.append(position_table())
        if args.part in ("velocity", "all"):
            tables.append(velocity_table(args.seconds, args.variants))
    finally:
        for p in busy:
            p.kill()
            p.wait()
    for table in tables:
        Console(width=160).print(table)


if __name__ == "__main__":
    main()
