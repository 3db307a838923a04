"""The control server under load: what the driving view receives while watchers and garbage crowd it.

``dhkit serve --robot scara --rate 100`` runs in its own process. This process is the robot (a
driving view with simulated actuators, feedback on) and its input client (a stick moving at 100 Hz);
a third process, the crowd, opens the watching views (``feedback: false``; half read everything, half
never read) and the garbage clients (random bytes, reconnecting when dropped). For each row: the ticks
the driving view received out of those the server sent (and out of rate x duration), the input-to-command
latency (send of an input to the arrival of the first command computed from it), and the server's
memory (VmRSS) before and after. Goal (issue 13): >= 99 % of ticks and p99 < 10 ms with 100 watchers.

Run: ``.venv/bin/python benchmarks/load.py [--seconds 10] [--watchers 0,10,100,300] [--garbage 20]``.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

RATE = 100.0  # [Hz]
HERE = Path(__file__).resolve()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mb(pid: int) -> float:
    """Resident memory of process ``pid`` [MB] (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_server(port: int, *extra: str, stderr=subprocess.DEVNULL, robot: str = "scara",
                 rate: float = RATE) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "dhkit_cli.main", "serve", "--robot", robot, "--rate", f"{rate:g}",
           "--port", str(port), "--max-clients", "1000", *extra]
    return wait_listening(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=stderr, text=True), port)


def wait_listening(proc: subprocess.Popen, port: int, wait: float = 120.0) -> subprocess.Popen:
    """``proc`` once something listens on ``port``; killed, and SystemExit, if it died or took longer."""
    deadline = time.monotonic() + wait
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return proc
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                said = proc.stderr.read()[-400:] if proc.stderr else ""
                raise SystemExit(f"dhkit serve did not start (exit {proc.returncode}) {said}") from None
            time.sleep(0.1)


# ---- the crowd (a process of its own: `load.py --crowd ...`) ------------------------------------------
async def watcher(port: int, reads: bool, churn: tuple[float, float] | None, rng: random.Random, counts: dict):
    hello = b'{"type": "hello", "version": 1, "role": "view", "feedback": false, "name": "watcher"}\n'
    while True:
        try:
            reader, writer = await asyncio.open_connection("127.0.0.1", port)
            writer.write(hello)
            await writer.drain()
            counts["connected"] += 1
            stay = rng.uniform(*churn) if churn else None
            end = time.monotonic() + stay if stay else None
            while end is None or time.monotonic() < end:
                if reads:
                    left = None if end is None else max(0.01, end - time.monotonic())
                    line = await asyncio.wait_for(reader.readline(), left)
                    if not line:
                        break
                    counts["lines"] += 1
                else:
                    await asyncio.sleep(1.0 if end is None else min(1.0, max(0.01, end - time.monotonic())))
            writer.close()
        except (OSError, asyncio.TimeoutError):
            pass
        if churn is None:
            await asyncio.sleep(0.5)  # dropped: come back, as a stubborn client would
        else:
            await asyncio.sleep(rng.uniform(1.0, 5.0))


async def garbage(port: int, rng: random.Random, counts: dict):
    while True:
        try:
            reader, writer = await asyncio.open_connection("127.0.0.1", port)
            while not reader.at_eof():
                junk = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 200)))
                writer.write(junk.replace(b"\n", b" ") + b"\n")
                await writer.drain()
                counts["garbage"] += 1
                await asyncio.sleep(0.02)
                if len(reader._buffer) > 1 << 16:  # noqa: SLF001 read the errors now and then
                    await reader.read(1 << 16)
        except (OSError, ConnectionError):
            await asyncio.sleep(0.2)


async def crowd(port: int, watchers: int, garbages: int, churn: bool, seed: int):
    rng = random.Random(seed)
    counts = {"connected": 0, "lines": 0, "garbage": 0}
    tasks = [asyncio.create_task(watcher(port, i % 2 == 0, (5.0, 30.0) if churn else None, random.Random(rng.random()),
                                         counts)) for i in range(watchers)]
    tasks += [asyncio.create_task(garbage(port, random.Random(rng.random()), counts)) for _ in range(garbages)]
    while counts["connected"] < watchers:
        await asyncio.sleep(0.05)
    print("ready", flush=True)
    await asyncio.gather(*tasks)


def start_crowd(port: int, watchers: int, garbages: int, *, churn: bool = False, seed: int = 0) -> subprocess.Popen:
    if not watchers and not garbages:
        return None
    proc = subprocess.Popen(
        [sys.executable, str(HERE), "--crowd", "--port", str(port), "--watchers", str(watchers),
         "--garbage", str(garbages), "--seed", str(seed)] + (["--churn"] if churn else []),
        stdout=subprocess.PIPE, text=True,
    )
    if watchers:
        assert proc.stdout.readline().strip() == "ready", "the crowd did not start"
    else:
        proc.stdout.readline()
    return proc


# ---- the robot and its input ----------------------------------------------------------------------
async def drive(robot, port: int, seconds: float, source) -> dict:
    """Drive for ``seconds`` as the robot (driving view) and the input; what the driving view saw."""
    from dhkit.net.clients import InputClient, ViewClient

    view = ViewClient(robot, "127.0.0.1", port, keep_history=True, name="robot")
    await view.connect()
    view_task = asyncio.create_task(view.run())
    async with InputClient("127.0.0.1", port, keep_send_times=True, name="stick") as client:
        start = time.monotonic()
        await client.run(source, rate=RATE, duration=seconds)
        elapsed = time.monotonic() - start
        await asyncio.sleep(0.1)
        sent_at = dict(client.sent_at)
    view_task.cancel()
    await view.close()
    received = [(t, m) for t, m in view.received if start <= t <= start + elapsed]
    seqs = np.array([m["seq"] for _, m in received])
    first_for_input, lat = set(), []
    for t, m in received:
        k = m.get("input_seq")
        if k is not None and k in sent_at and k not in first_for_input:
            first_for_input.add(k)
            lat.append(t - sent_at[k])
    lat = np.array(lat) if lat else np.array([np.nan])
    sent_by_server = int(seqs.max() - seqs.min() + 1) if len(seqs) else 0
    return {
        "received": len(seqs),
        "server_ticks": sent_by_server,
        "expected": int(round(elapsed * RATE)),
        "missed": sent_by_server - len(np.unique(seqs)),
        "p50": float(np.median(lat)),
        "p99": float(np.percentile(lat, 99)),
        "stale": int(sum(m["stale"] for _, m in received)),
    }


def stick():
    from dhkit.devices.script import make_path

    return make_path("figure8", mode="position", radius=0.3, period=8.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="measured time per row [s]")
    parser.add_argument("--watchers", default="0,10,100,300", help="watcher counts, one row each")
    parser.add_argument("--garbage", type=int, default=20, help="garbage clients in every row but the first")
    parser.add_argument("--crowd", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--churn", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.crowd:
        asyncio.run(crowd(args.port, int(args.watchers), args.garbage, args.churn, args.seed))
        return

    from rich.console import Console
    from rich.table import Table

    import dhkit

    robot = dhkit.load_robot("scara")
    rows = [(0, 0)] + [(int(w), args.garbage) for w in args.watchers.split(",")]
    table = Table(title=f"driving view of dhkit serve --robot scara --rate {RATE:g} (dls), {args.seconds:g} s per row")
    for col in ("watchers", "garbage", "received / server ticks", "of rate x time", "missed", "p50 [ms]",
                "p99 [ms]", "stale", "server CPU per tick [ms]", "server RSS [MB]", "goal"):
        table.add_column(col, justify="right")
    for watchers, garbages in rows:
        port = free_port()
        server = start_server(port)
        crowd_proc = None
        try:
            crowd_proc = start_crowd(port, watchers, garbages, seed=watchers)
            time.sleep(1.0)
            before, cpu0 = rss_mb(server.pid), cpu_s(server.pid)
            r = asyncio.run(drive(robot, port, args.seconds, stick()))
            after, cpu = rss_mb(server.pid), cpu_s(server.pid) - cpu0
        finally:
            if crowd_proc is not None:
                crowd_proc.kill()
                crowd_proc.wait()
            server.terminate()
            server.wait()
        share = r["received"] / max(1, r["server_ticks"])
        goal = ""
        if watchers == 100:
            ok = share >= 0.99 and r["p99"] < 0.010
            goal = "[green]met[/]" if ok else "[red]missed[/]"
        table.add_row(str(watchers), str(garbages), f"{r['received']} / {r['server_ticks']} ({100 * share:.1f} %)",
                      f"{100 * r['received'] / max(1, r['expected']):.1f} %", str(r["missed"]),
                      f"{1e3 * r['p50']:.2f}", f"{1e3 * r['p99']:.2f}", str(r["stale"]),
                      f"{1e3 * cpu / max(1, r['server_ticks']):.2f}", f"{before:.0f} -> {after:.0f}", goal)
    Console(width=200).print(table)
    print(f"(2 shared cores, load average {os.getloadavg()[0]:.1f} at the end: other jobs ran at the same time)")


if __name__ == "__main__":
    main()
