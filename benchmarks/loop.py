"""The control loop: control-step time per solver and robot, and input-to-command latency over loopback.

Part 1 runs :meth:`Controller.step` in-process (a random-walk stick, both modes, the simulated joints
following) with the per-tick budget of a 100 Hz loop. Part 2 starts ``dhkit serve`` in its own
process at 100 Hz and measures, from one client process, the time from sending an input to receiving
the first command computed from it (``input_seq``), the command rate the view sees, and the stale
(overrun) commands. Run: ``.venv/bin/python benchmarks/loop.py [--seconds 4] [--solvers dls,memetic,ga]``.
"""

from __future__ import annotations

import argparse
import asyncio
import socket
import subprocess
import sys
import time

import numpy as np

import dhkit
from dhkit.control import ControlInput, Controller, SimulatedActuators
from dhkit.devices.script import make_path, suggested_period
from dhkit.net.clients import InputClient, ViewClient
from dhkit.solvers.base import available_solvers, make_solver

RATE = 100.0  # [Hz] the target loop rate


def step_times(robot, solver_name: str, steps: int, seed: int = 0) -> dict:
    """Control-step wall time [s] over a random-walk stick, half the steps in each mode."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / RATE
    controller = Controller(robot, make_solver(solver_name, robot, seed=seed), time_budget=0.5 * dt)
    act = SimulatedActuators(robot)
    controller.warm_up()  # solver caches built outside the timing, as the server does
    axes = np.zeros(3)
    times = []
    for k in range(steps):
        mode = "position" if k < steps // 2 else "velocity"
        axes = np.clip(axes + rng.normal(0.0, 0.02, 3), -0.5, 0.5)
        s = ControlInput(axes=axes, mode=mode)
        start = time.perf_counter()
        cmd = controller.step(s, act.theta, dt)
        times.append(time.perf_counter() - start)
        act.step(cmd, dt)
    t = np.array(times)
    return {"median": np.median(t), "p99": np.percentile(t, 99), "max": t.max()}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _latency(robot, port: int, seconds: float) -> dict:
    view = ViewClient(robot, "127.0.0.1", port, keep_history=True)
    await view.connect()
    view_task = asyncio.create_task(view.run())
    m = view.welcome["mapping"]
    path = make_path("circle", radius=0.1, period=suggested_period(0.1, m["k_p"], m["k_v"]))
    async with InputClient("127.0.0.1", port, keep_send_times=True) as client:
        await client.run(path, rate=RATE, duration=seconds)
    await asyncio.sleep(0.1)
    view_task.cancel()
    await view.close()
    first_seen: dict[int, float] = {}
    for t, msg in view.received:
        seq = msg.get("input_seq")
        if seq is not None and seq not in first_seen:
            first_seen[seq] = t
    lat = np.array([first_seen[s] - client.sent_at[s] for s in first_seen if s in client.sent_at])
    times = np.array([t for t, msg in view.received if msg.get("input_seq") is not None])
    rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0
    stale = sum(1 for _, msg in view.received if msg.get("stale"))
    return {
        "median": np.median(lat),
        "p99": np.percentile(lat, 99),
        "answered": len(lat) / max(1, len(client.sent_at)),
        "rate": rate,
        "stale": stale,
    }


def latency(robot_name: str, solver_name: str, seconds: float) -> dict:
    port = _free_port()
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dhkit_cli.main",
            "serve",
            "--robot",
            robot_name,
            "--solver",
            solver_name,
            "--rate",
            str(RATE),
            "--port",
            str(port),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60.0
        while True:  # wait until it listens (it builds the workspace and warms the solver up first)
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    reason = server.stderr.read().decode()[-500:]
                    raise RuntimeError(f"dhkit serve did not start: {reason}") from None
                time.sleep(0.1)
        return asyncio.run(_latency(dhkit.load_robot(robot_name), port, seconds))
    finally:
        server.terminate()
        server.wait(10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="latency run per solver and robot [s]")
    parser.add_argument("--steps", type=int, default=400, help="control steps per solver and robot")
    parser.add_argument("--solvers", default=None, help="comma-separated (default: all registered)")
    parser.add_argument("--robots", default=",".join(dhkit.shipped_robots()))
    args = parser.parse_args()
    solvers = args.solvers.split(",") if args.solvers else available_solvers()
    robots = args.robots.split(",")
    print(
        f"control loop at {RATE:g} Hz (solver budget {0.5e3 / RATE:g} ms per step); "
        f"latency = input sent -> first command computed from it, server in its own process"
    )
    header = (
        f"{'solver':8s} {'robot':8s} | {'step med':>8s} {'p99':>7s} {'max':>7s} [ms] | "
        f"{'rate':>6s} [Hz] {'lat med':>7s} {'p99':>6s} [ms] {'answered':>8s} {'stale':>5s}"
    )
    print(header)
    print("-" * len(header))
    for solver_name in solvers:
        for robot_name in robots:
            robot = dhkit.load_robot(robot_name)
            try:
                st = step_times(robot, solver_name, args.steps)
            except (dhkit.DHKitError, ImportError) as exc:
                print(f"{solver_name:8s} {robot_name:8s} | unavailable: {exc}")
                break
            lt = latency(robot_name, solver_name, args.seconds)
            print(
                f"{solver_name:8s} {robot_name:8s} | {1e3 * st['median']:8.2f} {1e3 * st['p99']:7.2f} "
                f"{1e3 * st['max']:7.2f}      | {lt['rate']:6.1f}      {1e3 * lt['median']:7.2f} "
                f"{1e3 * lt['p99']:6.2f}      {100 * lt['answered']:7.0f}% {lt['stale']:5d}",
                flush=True,
            )


if __name__ == "__main__":
    main()
