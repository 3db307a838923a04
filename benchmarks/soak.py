"""Soak: the control server for minutes at its rate with scripted input and watchers that come and go.

``dhkit serve --robot scara --rate 100`` (``--robot``, ``--rate``, ``--solver`` choose others) runs in
its own process (its log on stderr: warnings and errors only). This process is the plant and the input:
a driving view with the simulated actuators (SimulatedActuators: the MuJoCo plant is being built in
another branch; swap it in when it lands) and a scripted figure-eight at the same rate. A crowd process
keeps 5 watchers coming and going (each stays 5-30 s, leaves, returns 1-5 s later).
Printed: ticks the driving view missed (gaps in ``seq``), stale
commands, the server's memory (VmRSS) each minute and its growth after the first minute, and the
server's warning lines. Goals (issue 13): no missed tick, growth < 5 MB, no warnings.

Run: ``.venv/bin/python benchmarks/soak.py [--minutes 10]``; an arm at 500 Hz (issue 22):
``.venv/bin/python benchmarks/soak.py --rate 500 --robot ur5e --solver memetic --watchers 10 --minutes 10``.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from load import RATE, cpu_s, free_port, rss_mb, start_crowd, start_server, stick  # noqa: E402


async def soak(robot, port: int, seconds: float, pid: int, samples: list, rate: float = RATE) -> dict:
    from dhkit.net.clients import InputClient, ViewClient

    seqs = []
    view = ViewClient(robot, "127.0.0.1", port, name="plant", on_state=lambda th, cmd, v: seqs.append(cmd.seq))
    await view.connect()
    view_task = asyncio.create_task(view.run())
    stale = 0

    def count(msg):
        nonlocal stale
        stale += bool(msg.get("stale"))

    async def sample():
        start = time.monotonic()
        while True:
            samples.append((time.monotonic() - start, rss_mb(pid), cpu_s(pid)))
            await asyncio.sleep(60.0 if seconds >= 120 else max(1.0, seconds / 10))

    sampler = asyncio.create_task(sample())
    async with InputClient("127.0.0.1", port, name="script") as client:
        await client.run(stick(), rate=rate, duration=seconds)
    samples.append((seconds, rss_mb(pid), cpu_s(pid)))
    sampler.cancel()
    await asyncio.sleep(0.1)
    view_task.cancel()
    await view.close()
    s = np.array(seqs)
    gaps = np.diff(s) - 1
    return {"received": len(s), "ticks": int(s[-1] - s[0] + 1), "missed": int(gaps[gaps > 0].sum()),
            "longest gap": int(gaps.max()) if len(gaps) else 0, "closed": view.closed_by_server}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="how long [min]")
    parser.add_argument("--watchers", type=int, default=5, help="watchers that come and go")
    parser.add_argument("--rate", type=float, default=RATE, help="control loop and input rate [Hz]")
    parser.add_argument("--robot", default="scara", help="shipped robot name")
    parser.add_argument("--solver", default=None, help="the server's solver (default: dhkit serve's)")
    args = parser.parse_args()

    from rich.console import Console
    from rich.table import Table

    import dhkit

    robot = dhkit.load_robot(args.robot)
    port = free_port()
    with tempfile.TemporaryFile("w+") as log:
        extra = ("--solver", args.solver) if args.solver else ()
        server = start_server(port, *extra, stderr=log, robot=args.robot, rate=args.rate)
        crowd = None
        samples: list = []
        try:
            crowd = start_crowd(port, args.watchers, 0, churn=True, seed=1)
            result = asyncio.run(soak(robot, port, 60.0 * args.minutes, server.pid, samples, args.rate))
        finally:
            if crowd is not None:
                crowd.kill()
                crowd.wait()
            server.terminate()
            server.wait()
        log.seek(0)
        lines = log.read().splitlines()
    warnings = [line for line in lines if "WARNING" in line or "ERROR" in line or "Traceback" in line]

    console = Console(width=160)
    mem = Table(title="server memory and CPU over the soak")
    for col in ("t [s]", "VmRSS [MB]", "CPU since start [s]"):
        mem.add_column(col, justify="right")
    for t, rss, cpu in samples:
        mem.add_row(f"{t:.0f}", f"{rss:.1f}", f"{cpu - samples[0][2]:.1f}")
    console.print(mem)
    base = next((rss for t, rss, _ in samples if t >= min(60.0, 0.1 * 60 * args.minutes)), samples[0][1])
    growth = samples[-1][1] - base
    table = Table(title=f"soak: dhkit serve --robot {args.robot} --rate {args.rate:g}"
                        + (f" --solver {args.solver}" if args.solver else "") + f", {args.minutes:g} min, "
                        f"{args.watchers} watchers coming and going, simulated-actuator plant")
    for col in ("", "measured", "goal", ""):
        table.add_column(col)

    def row(name, value, goal, ok):
        table.add_row(name, value, goal, "[green]met[/]" if ok else "[red]missed[/]")

    row("ticks missed by the driving view", f"{result['missed']} of {result['ticks']} (longest gap "
        f"{result['longest gap']})", "0", result["missed"] == 0)
    expected = args.rate * 60.0 * args.minutes
    table.add_row("ticks the server ran, of rate x time", f"{result['ticks']} of {expected:.0f} "
                  f"({100 * result['ticks'] / expected:.1f} %)", "(no goal: the machine's load)", "")
    row("memory growth after the first minute", f"{growth:+.1f} MB", "< 5 MB", growth < 5.0)
    row("server warnings", str(len(warnings)), "0", not warnings)
    console.print(table)
    for line in warnings[:10]:
        console.print(f"  {line}", highlight=False)
    print(f"(2 shared cores, load average {os.getloadavg()[0]:.1f} at the end: other jobs ran at the same time)")
    if not result["closed"] and result["missed"] == 0 and growth < 5.0 and not warnings:
        return
    sys.exit(1)


if __name__ == "__main__":
    main()
