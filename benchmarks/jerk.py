"""Jerk-limited shaping (ruckig, dhkit.control.jerk) against the hand-written LimitShaper and no shaping, one run.

Steps: seeded random position-mode steps in joint space (start at home, the guard's choice anywhere in the
middle 80 % of each joint's range), through the speed stage and then the shaping stage with its shapers (none:
today's stream on fixed ground; ``LimitShaper``: speed and acceleration; ruckig: ``JerkShaper``), followed by
the MuJoCo plant's servo reference (``ServoReference``: speed and acceleration limits). Measured: the servo's
overshoot past the step's end (the worst joint, as a share of that joint's ``v^2 / 2a``), the time until servo
and command have settled (within 0.1 % of each joint's range), the ticks whose sampled command stream leaves
the speed, acceleration or jerk limit (``(q_k - q_k-1) / dt``, its first and second differences), and the CPU
per tick of the stages (median and 90th percentile, microseconds: ratios, the machine is shared; a
shared machine's preemptions make the upper tail meaningless).

Robots: the knuckle crane with its derived jerk limits (docs/robot-format.md) at 50 Hz, and a UR5e at 500 Hz
with stated stand-in limits (acceleration: full speed in 0.25 s; jerk: that acceleration in 50 ms), the arm
tick a 500 Hz loop must fit. Sea (``--sea``): the sea report's loop (``run_at_sea``, tip+winch, Hs 2.5 m, Tp 9 s)
on the knuckle without and with jerk limits, i.e. the LimitShaper against ruckig at sea.

Run: ``.venv/bin/python benchmarks/jerk.py [--steps 20] [--sea] [--no-steps] [--sea-duration 120] [--seeds 101]``.
"""

from __future__ import annotations

import argparse
import re
import time
from importlib.resources import files

import numpy as np
from rich.console import Console
from rich.table import Table

from dhkit.control.compensation import LimitShaper
from dhkit.control.mapping import Mapping
from dhkit.control.stages import Setup
from dhkit.control.stages.shaping import ShapingStage
from dhkit.control.stages.solve import SpeedStage
from dhkit.control.tick import Tick
from dhkit.model.robot import robot_from_string
from dhkit.sim.plant import ServoReference

KNUCKLE_JERK = {"slew": "4.8", "main_boom": "4", "knuckle": "5", "telescope": "0.5", "rope": "4"}
SHAPERS = ("none", "LimitShaper", "ruckig")


def knuckle(jerk: bool) -> object:
    text = (files("dhkit.robots") / "knuckle.xml").read_text()
    text = re.sub(r"<keepout [^>]*/>", "", text)  # the steps go anywhere: no zone cuts them
    if jerk:
        for name, value in KNUCKLE_JERK.items():
            text = re.sub(rf'(<joint name="{name}"[^>]*?)(\s*/>)', rf'\1 jerk="{value}"\2', text)
    return robot_from_string(text, "knuckle.xml")


def ur5e() -> object:
    """The UR5e with stand-in acceleration (velocity / 0.25 s) and jerk (acceleration / 0.05 s) limits."""
    text = re.sub(r"<keepout [^>]*/>", "", (files("dhkit.robots") / "ur5e.xml").read_text())

    def limits(m):
        v = float(m.group(2))
        return f'{m.group(1)}velocity="{m.group(2)}" acceleration="{v / 0.25:g}" jerk="{v / 0.25 / 0.05:g}"'

    return robot_from_string(re.sub(r'(<joint [^>]*?)velocity="([0-9.eE+-]+)"', limits, text), "ur5e.xml")


def _stage(robot, shaper: str):
    stage = ShapingStage(Setup(robot, None, Mapping.for_robot(robot), False, None, ()))
    if shaper == "LimitShaper":
        stage.arm = LimitShaper(robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit)
    stage.sub = None  # the arm's steps only
    return stage


def step_run(robot, shaper: str, goal: np.ndarray, dt: float, seconds: float) -> dict:
    setup = Setup(robot, None, Mapping.for_robot(robot), False, None, ())
    speed, shaping = SpeedStage(setup), None if shaper == "none" else _stage(robot, shaper)
    servo = ServoReference(robot.home, robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit)
    q, qdots, path, cpu = robot.home.copy(), [], [], []
    span = robot.upper - robot.lower
    for seq in range(1, int(seconds / dt) + 1):
        tick = Tick(source="input", seq=seq, t=seq * dt, dt=dt, mode="position", chain="arm", theta_a=servo.q,
                    q_last=q, wanted=goal, speed_limit=robot.velocity_limit)
        start = time.perf_counter()
        tick = speed.run(tick)
        if shaping is not None:
            tick = shaping.run(tick)
        cpu.append(time.perf_counter() - start)
        q = tick.q
        qdots.append(tick.qdot)
        servo.command(tick.q, tick.qdot, dt)
        substeps = max(1, int(round(dt / 0.01)))
        for _ in range(substeps):
            servo.advance(dt / substeps)
        path.append(servo.q.copy())
    path, qd = np.array(path), np.array(qdots)
    direction = np.sign(goal - robot.home)
    over = np.max(direction * (path - goal), axis=0).clip(0.0)
    peak = np.abs(qd).max(axis=0)
    bound = np.where(peak > 0, peak ** 2 / (2 * robot.acceleration_limit), np.inf)
    settled = np.all(np.abs(path - goal) <= 1e-3 * span, axis=1)
    unsettled = np.nonzero(~settled)[0]
    settle = (unsettled[-1] + 2) * dt if unsettled.size else dt
    tol = 1e-6
    viol = {
        "speed": int(np.sum(np.any(np.abs(qd) > robot.velocity_limit * (1 + tol) + 1e-9, axis=1))),
        "acceleration": int(np.sum(np.any(np.abs(np.diff(qd, axis=0)) > robot.acceleration_limit * dt * (1 + tol)
                                          + 1e-9, axis=1))),
        "jerk": int(np.sum(np.any(np.abs(np.diff(qd, 2, axis=0)) > robot.jerk_limit * dt * dt * (1 + tol) + 1e-9,
                                  axis=1))),
    }
    return {"overshoot": float(np.max(over / bound)), "overshoot_abs": float(np.max(over)), "settle": settle,
            "done": bool(settled[-1]), "viol": viol, "cpu": np.array(cpu)}


def steps_table(console: Console, robot, name: str, dt: float, n: int, seconds: float) -> None:
    rng = np.random.default_rng(2026)
    lo, hi = robot.lower + 0.1 * (robot.upper - robot.lower), robot.upper - 0.1 * (robot.upper - robot.lower)
    goals = [rng.uniform(lo, hi) for _ in range(n)]
    table = Table(title=f"{name}: {n} seeded position steps at {1 / dt:g} Hz (servo reference as the plant)")
    for col in ("shaping", "overshoot / (v²/2a) max", "overshoot max", "settle mean [s]", "settle max [s]",
                "ticks over speed / accel / jerk", "CPU per tick median / p90 [µs]", "of the tick (median)"):
        table.add_column(col, justify="right")
    for shaper in SHAPERS:
        runs = [step_run(robot, shaper, g, dt, seconds) for g in goals]
        cpu = np.concatenate([r["cpu"] for r in runs]) * 1e6
        viol = {k: sum(r["viol"][k] for r in runs) for k in ("speed", "acceleration", "jerk")}
        settle = np.array([r["settle"] if r["done"] else np.inf for r in runs])
        table.add_row(shaper, f"{max(r['overshoot'] for r in runs):.3f}",
                      f"{max(r['overshoot_abs'] for r in runs):.4f}", f"{settle.mean():.2f}", f"{settle.max():.2f}",
                      f"{viol['speed']} / {viol['acceleration']} / {viol['jerk']}",
                      f"{np.median(cpu):.0f} / {np.percentile(cpu, 90):.0f}",
                      f"{np.median(cpu) / (dt * 1e6):.1%}")
    console.print(table)


def sea_table(console: Console, duration: float, seeds: list[int]) -> None:
    import dhkit.reports.sea as report
    from dhkit.sea.spectrum import SeaState

    table = Table(title=f"knuckle at sea, Hs 2.5 m, Tp 9 s, heading 150°, tip+winch, {duration:g} s "
                        "(limit violations: ticks over speed, acceleration or jerk, against the jerk limits)")
    for col in ("shaping", "mode", "seed", "hook_z", "saturation", "limit violations", "max swing"):
        table.add_column(col, justify="right")
    checked = knuckle(True)
    count = report._violations
    # both streams counted against the jerk limits (the robots differ only in them)
    report._violations = lambda robot, cmd, previous=None, tol=1e-9, before=None: count(
        checked, cmd, previous, tol, before)
    try:
        for shaper, robot in (("LimitShaper", knuckle(False)), ("ruckig", checked)):
            for mode in ("position", "velocity"):
                for seed in seeds:
                    sea = SeaState(2.5, 9.0, heading=np.radians(150.0))
                    off = report.run_at_sea(robot, sea, compensation="off", duration=duration, seed=seed, mode=mode)
                    on = report.run_at_sea(robot, sea, compensation="tip+winch", duration=duration, seed=seed,
                                           mode=mode)
                    eff = 1 - np.std(on.hook[:, 2]) / np.std(off.hook[:, 2])
                    table.add_row(shaper, mode, str(seed), f"{eff:.1%}", f"{on.saturation:.1%}",
                                  str(on.limit_violations), f"{np.degrees(on.swing.max()):.2f}°")
    finally:
        report._violations = count
    console.print(table)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--sea", action="store_true")
    parser.add_argument("--no-steps", action="store_true")
    parser.add_argument("--sea-duration", type=float, default=120.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[101])
    args = parser.parse_args()
    console = Console(width=170)
    if not args.no_steps:
        steps_table(console, knuckle(True), "knuckle (jerk limits derived)", 0.02, args.steps, 40.0)
        steps_table(console, ur5e(), "UR5e (stand-in limits)", 0.002, args.steps, 6.0)
    if args.sea:
        sea_table(console, args.sea_duration, args.seeds)


if __name__ == "__main__":
    main()
