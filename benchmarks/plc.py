"""Through the PLC bridge on loopback: serve -> dhkit plc -> OPC UA -> dhkit plc-sim, and back.

For each server rate: a control server in this process (its commands time-stamped as they are sent and
its states as they arrive), ``dhkit plc-sim`` and ``dhkit plc`` as processes, a scripted circle for
``--duration`` seconds; then the PLC's fault flag is raised (SIGUSR2) and the last writes are read.
Figures: the share of the server's ticks whose setpoints reached the PLC's nodes, the time from the
server sending a command to the PLC node holding its value (the simulator's write log, same clock:
CLOCK_MONOTONIC), the round trip to the server's receiving the PLC's actual joints for that command,
and after the fault whether the last setpoint written is a hold and how long after the fault; and the
CPU time the simulator and the bridge spent per server tick (a figure a loaded machine disturbs less
than the latencies). A row with
``dhkit view --headless`` as the driving view (no PLC) gives the protocol's own round trip beside it.

    .venv/bin/python benchmarks/plc.py --rates 50,100 --duration 10 [--load 2]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from dhkit import load_robot
from dhkit.devices.script import make_path
from dhkit.net.clients import InputClient
from dhkit.net.protocol import StateMsg
from dhkit.net.server import ControlServer, ServerConfig

CLI = "from dhkit_cli.main import main; main()"
DEG, MM = 180.0 / np.pi, 1000.0


def _cpu(proc: subprocess.Popen) -> float:
    """CPU seconds (user + system) the process has used so far (Linux /proc)."""
    try:
        fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dhkit(*args: str, log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CLI, *args], stdout=log.open("w"), stderr=subprocess.STDOUT)


def _records(path: Path) -> list[dict]:
    out = []
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return out


def _stamped_server(robot, rate: float) -> tuple[ControlServer, dict, dict]:
    """A server whose command sends and state arrivals are time-stamped by seq."""
    server = ControlServer(robot, solver="dls", config=ServerConfig(port=0, rate=rate))
    sent, back = {}, {}
    emit, receive = server._emit, server.session.receive

    def stamped_emit(cmd, call, *, stale=False):
        t = time.monotonic()
        emit(cmd, call, stale=stale)
        sent[server.session.seq] = t

    def stamped_receive(client, msg, now):
        if isinstance(msg, StateMsg) and msg.seq is not None and msg.seq not in back:
            back[msg.seq] = time.monotonic()
        return receive(client, msg, now)

    server._emit, server.session.receive = stamped_emit, stamped_receive
    return server, sent, back


async def _wait(predicate, timeout: float, what: str, procs=()) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise RuntimeError(f"{what} did not happen within {timeout:g} s")
        if any(p.poll() is not None for p in procs):
            raise RuntimeError(f"a process ended before {what}")
        await asyncio.sleep(0.05)


def _hold(write: dict, robot) -> bool:
    """Setpoints at the actual position (within a tick's motion at the speed limits), velocities zero."""
    slack = {n: c.velocity_limit[i] * 0.02 * (DEG if c.revolute[i] else MM)
             for c in (robot, robot.end_effector) for i, n in enumerate(c.joint_names)}
    values = write["values"]
    return all(abs(values[f"{j}.Setpoint"] - a) <= slack[j] + 1e-9 and values.get(f"{j}.VelocitySetpoint", 0) == 0
               for j, a in write["actual"].items())


async def run_once(robot, rate: float, duration: float, folder: Path, *, plc: bool = True) -> dict:
    server, sent, back = _stamped_server(robot, rate)
    await server.start()
    port = server.address[1]
    sim_port = _free_port()
    name = f"{rate:g}-{'plc' if plc else 'view'}"
    sim_log, map_file = folder / f"sim-{name}.jsonl", folder / f"plc-{name}.toml"
    procs = []
    try:
        if plc:
            sim = _dhkit("plc-sim", "--robot", robot.name, "--endpoint", f"opc.tcp://127.0.0.1:{sim_port}",
                         "--map-out", str(map_file), "--log", str(sim_log), log=folder / f"sim-{name}.out")
            procs.append(sim)
            await _wait(map_file.exists, 120, "plc-sim listening", procs)
            procs.append(_dhkit("plc", "--robot", robot.name, "--endpoint", f"opc.tcp://127.0.0.1:{sim_port}",
                                "--map", str(map_file), "--port", str(port), log=folder / f"plc-{name}.out"))
        else:
            procs.append(_dhkit("view", "--headless", "--port", str(port), log=folder / f"view-{name}.out"))
        await _wait(lambda: server.session.state_from is not None, 120, "the driving view", procs)
        await asyncio.sleep(1.0)
        path = make_path("circle", mode="position", radius=0.6, period=6.0)
        async with InputClient(port=port) as client:
            t0, cpu0 = time.monotonic(), [_cpu(p) for p in procs]
            await client.run(path, rate=rate, duration=duration)
            t1, cpu1 = time.monotonic(), [_cpu(p) for p in procs]
            fault = None
            if plc:
                procs[0].send_signal(signal.SIGUSR2)  # the PLC's fault flag
                await asyncio.sleep(1.5)
                fault = _fault_figures(_records(sim_log), robot, rate)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        await server.stop()
    window = [s for s, t in sent.items() if t0 + 0.5 <= t <= t1]  # ticks while the input drives
    arrived = {}
    for r in _records(sim_log):
        seq = r["kind"] == "write" and r["values"].get("Bridge.Seq")
        if seq and seq not in arrived:
            arrived[seq] = r["t"]
    to_node = np.array([arrived[s] - sent[s] for s in window if s in arrived]) * 1e3
    round_trip = np.array([back[s] - sent[s] for s in window if s in back]) * 1e3
    commands = max(1, len([s for s, t in sent.items() if t0 <= t <= t1]))
    cpu = [1e3 * (b - a) / commands for a, b in zip(cpu0, cpu1)]  # [ms] per command: sim, bridge (or view)
    return {
        "rate": rate, "plc": plc, "ticks": len(window), "cpu": cpu,
        "written": 100.0 * len(to_node) / max(1, len(window)) if plc else None,
        "answered": 100.0 * len(round_trip) / max(1, len(window)),
        "node": _pcts(to_node), "round": _pcts(round_trip), "fault": fault,
    }


def _pcts(ms: np.ndarray) -> tuple | None:
    return None if len(ms) == 0 else (np.percentile(ms, 50), np.percentile(ms, 99), ms.max())


def _fault_figures(records: list[dict], robot, rate: float) -> dict:
    fault_t = [r["t"] for r in records if r["kind"] == "event" and r["event"] == "fault"][-1]
    after = [r for r in records if r["kind"] == "write" and r["t"] > fault_t]
    holds = [r for r in after if not r["values"].get("Bridge.Enable")]
    last = after[-1] if after else None
    return {
        "last_is_hold": bool(last is not None and _hold(last, robot) and not last["values"].get("Bridge.Enable")),
        "hold_after_ms": (holds[0]["t"] - fault_t) * 1e3 if holds else None,
        "tick_ms": 1e3 / rate,
        "writes_after": len(after),
    }


def _fmt(p: tuple | None) -> str:
    return "-" if p is None else f"{p[0]:.1f} / {p[1]:.1f} / {p[2]:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="knuckle")
    parser.add_argument("--rates", default="50,100")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--load", type=int, default=0, help="busy processes beside (while True: pass)")
    args = parser.parse_args()
    robot = load_robot(args.robot)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    rows = []
    try:
        with tempfile.TemporaryDirectory(prefix="dhkit-plc-bench-") as tmp:
            for rate in (float(r) for r in args.rates.split(",")):
                for plc in (True, False):
                    rows.append(asyncio.run(run_once(robot, rate, args.duration, Path(tmp), plc=plc)))
    finally:
        for b in busy:
            b.kill()
    table = Table(title=f"{args.robot}: serve -> bridge -> OPC UA -> plc-sim and back, loopback, {args.duration:g} s "
                  f"circle per row, {args.load} busy processes beside, {os.cpu_count()} cores (shared machine)")
    for col in ("rate [Hz]", "driving view", "ticks", "written to PLC %", "server cmd -> PLC node p50/p99/max [ms]",
                "answered %", "round trip p50/p99/max [ms]", "CPU per tick [ms]", "after PLC fault: last write",
                "hold after [ms]"):
        table.add_column(col)
    for r in rows:
        f = r["fault"]
        cpu = (f"sim {r['cpu'][0]:.2f}, bridge {r['cpu'][1]:.2f}" if r["plc"] else f"view {r['cpu'][0]:.2f}")
        last = "-" if f is None else ("hold (enable off)" if f["last_is_hold"] else "NOT a hold")
        after = "-"
        if f is not None and f["hold_after_ms"] is not None:
            after = f"{f['hold_after_ms']:.1f} (tick {f['tick_ms']:.0f})"
        table.add_row(f"{r['rate']:g}", "dhkit plc + plc-sim" if r["plc"] else "dhkit view --headless",
                      str(r["ticks"]), "-" if r["written"] is None else f"{r['written']:.1f}", _fmt(r["node"]),
                      f"{r['answered']:.1f}", _fmt(r["round"]), cpu, last, after)
    Console(width=200).print(table)


if __name__ == "__main__":
    main()
