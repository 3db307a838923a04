"""The control loop at the arm's rate: ``dhkit serve --rate R`` with a driving view and watchers, per robot and mode.

For each robot, ``dhkit serve --robot R --solver memetic --rate RATE`` runs in its own process with
timers wrapped around its stages (``--instrumented``: the same CLI, the same server, a clock around
each stage; the JSON of the per-tick figures is written at SIGTERM). This process is the robot (a
driving view with simulated actuators, feedback on) and its input (a scripted stick at RATE); a third
process, the crowd (``load.py``), holds the watching views (half read everything, half never read).
Each row is one mode (position / velocity) and one target (``pos``: 3 axes, the tool's position;
``pose``: 6 axes, position and roll-pitch-yaw), driven for ``--seconds``.

Printed per row, over the ticks while the input drives (the first 0.5 s of each row left out):

- tick interval p50/p99/max [ms] (from one tick's start to the next), the share of ticks within
  0.5 ms of the period (``|interval - period| <= 0.5 ms``), ticks late by more than half a period
  (interval > 1.5 periods), and the commands the driving view missed (gaps in ``seq``) and stale ones;
- CPU per tick [ms] (the threads' own CPU time, ``time.thread_time``): the solver, the other
  controller stages (the step less the solver), serialisation (command message + JSON), socket writes
  (every view's send), and the rest of the process (asyncio, reading inputs and states, the
  hand-off to the solver thread: the process's CPU per tick less those four); ``inline``: the share of
  ticks whose solve ran on the loop's thread (it fitted its tick; else the worker thread's);
- input-to-command latency p50/p99 [ms]: an input's send to the driving view's receipt of the first
  command computed from it.

Run: ``.venv/bin/python benchmarks/loop.py --rate 500 [--seconds 4] [--robots ur5e,panda,...]
[--watchers 10] [--modes position,velocity] [--targets pos,pose]``. Timings on a busy machine are
noisy: compare ratios.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from load import free_port, start_crowd, wait_listening  # noqa: E402

HERE = Path(__file__).resolve()
ARMS = ("ur5e", "panda", "iiwa14", "irb120", "gen3")
SETTLE = 0.5  # [s] left out at the start of each row (the input takes over, the arm catches up)
ON_TIME = 0.5e-3  # [s] a tick within this of the period is on time (the goal)


# ---- the instrumented server (a process of its own: ``loop.py --instrumented -- serve ...``) --------------
def instrumented_serve(cli_args: list[str], stats_path: str) -> None:
    """``dhkit serve`` with a clock around each stage; the per-tick figures to ``stats_path`` at exit."""
    import atexit

    from dhkit.net import codec
    from dhkit.net import protocol as proto
    from dhkit.net import server as srv
    from dhkit.net.connection import Connection

    clock = time.thread_time
    ticks: list[tuple] = []  # (start monotonic, process CPU, solver, controller, encode, send CPU [s], inline)
    acc = {"solver": 0.0, "control": 0.0, "encode": 0.0, "send": 0.0}
    cpu0 = [None]

    def timed(fn, key):
        def wrapper(*a, **k):
            t = clock()
            try:
                return fn(*a, **k)
            finally:
                acc[key] += clock() - t
        return wrapper

    codec.encode = timed(codec.encode, "encode")
    proto.command_message = timed(proto.command_message, "encode")
    send = Connection.send

    def timed_send(self, message, *, droppable=True):
        t, e = clock(), acc["encode"]
        try:
            return send(self, message, droppable=droppable)
        finally:  # an encode inside (a dict message) is serialisation, not the socket's
            acc["send"] += clock() - t - (acc["encode"] - e)

    Connection.send = timed_send
    control = srv.ControlServer._control

    def timed_control(self, call):  # in the solver thread: its own CPU clock
        solver = self.controller.solver
        if not getattr(solver, "_loop_timed", False):
            for name in ("position", "velocity"):
                setattr(solver, name, timed(getattr(solver, name), "solver"))
            solver._loop_timed = True
        t = clock()
        try:
            return control(self, call)
        finally:
            acc["control"] += clock() - t

    srv.ControlServer._control = timed_control
    tick = srv.ControlServer._tick

    async def timed_tick(self, dt):
        if cpu0[0] is None:
            cpu0[0] = (time.monotonic(), time.process_time())
        start = time.monotonic()
        before = dict(acc)
        inline = getattr(self._solver, "inline_calls", 0)
        await tick(self, dt)
        spent = (acc[k] - before[k] for k in ("solver", "control", "encode", "send"))
        ticks.append((start, time.process_time(), *spent, getattr(self._solver, "inline_calls", 0) - inline))

    srv.ControlServer._tick = timed_tick

    def dump():
        Path(stats_path).write_text(json.dumps({"ticks": ticks}))

    atexit.register(dump)
    from dhkit_cli.main import app

    app(cli_args, prog_name="dhkit")


def start_server(robot: str, rate: float, port: int, stats: str, solver: str) -> subprocess.Popen:
    cmd = [sys.executable, str(HERE), "--instrumented", stats, "--", "serve", "--robot", robot, "--solver", solver,
           "--rate", f"{rate:g}", "--port", str(port), "--max-clients", "1000"]
    return wait_listening(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True), port)


# ---- the robot and its input, in this process -------------------------------------------------------
def stick(mode: str, target: str):
    """The scripted stick of one row: a figure-eight; ``pose`` adds three slow roll-pitch-yaw axes."""
    from dhkit.control import ControlInput
    from dhkit.devices.script import make_path

    path = make_path("figure8", mode=mode, radius=0.3 if mode == "position" else 0.5, period=8.0)
    if target == "pos":
        return path

    def source(t):
        s = path(t)
        rpy = 0.3 * np.sin(2 * np.pi * t / np.array([7.0, 9.0, 11.0]))
        axes = np.concatenate([np.asarray(s.axes, dtype=float)[:3], rpy if mode == "position" else 0.5 * rpy])
        return ControlInput(axes=axes, buttons=s.buttons, mode=mode)

    return source


async def drive_rows(robot, port: int, rate: float, rows: list[tuple[str, str]], seconds: float) -> list[dict]:
    """Drive each row for ``seconds`` as the driving view and the input; what the view and input saw."""
    from dhkit.net.clients import InputClient, ViewClient

    view = ViewClient(robot, "127.0.0.1", port, keep_history=True, name="robot")
    await view.connect()
    view_task = asyncio.create_task(view.run())
    out = []
    for mode, target in rows:
        async with InputClient("127.0.0.1", port, keep_send_times=True, name="stick") as client:
            start = time.monotonic()
            await client.run(stick(mode, target), rate=rate, duration=seconds)
            end = time.monotonic()
            await asyncio.sleep(0.05)
            sent_at = dict(client.sent_at)
        out.append({"mode": mode, "target": target, "window": (start + SETTLE, end), "sent_at": sent_at})
        await asyncio.sleep(0.3)  # the input gone: the server holds; the next row's input takes over
    view_task.cancel()
    await view.close()
    for row in out:
        lo, hi = row["window"]
        got = [(t, m) for t, m in view.received if lo <= t <= hi]
        seqs = np.array([m["seq"] for _, m in got], dtype=int)
        first, lat = set(), []
        for t, m in got:
            k = m.get("input_seq")
            if k is not None and k in row["sent_at"] and k not in first:
                first.add(k)
                lat.append(t - row["sent_at"][k])
        row["latency"] = np.array(lat) if lat else np.array([np.nan])
        row["missed"] = int(seqs.max() - seqs.min() + 1 - len(np.unique(seqs))) if len(seqs) else 0
        row["received"] = len(seqs)
        row["stale"] = int(sum(bool(m.get("stale")) for _, m in got))
        del row["sent_at"]
    return out


def tick_figures(ticks: np.ndarray, window: tuple[float, float], period: float) -> dict:
    """The server's ticks within ``window``: intervals, on-time share, late ticks, CPU per tick by stage."""
    lo, hi = window
    inside = ticks[(ticks[:, 0] >= lo) & (ticks[:, 0] <= hi)]
    if len(inside) < 3:
        return {}
    start, proc = inside[:, 0], inside[:, 1]
    iv = np.diff(start)
    solver, control, encode, send = (inside[1:, i] for i in (2, 3, 4, 5))
    total = np.diff(proc)  # the process's CPU from one tick to the next: everything it did for that tick
    return {
        "ticks": len(iv),
        "p50": np.median(iv), "p99": np.percentile(iv, 99), "max": iv.max(),
        "on_time": float(np.mean(np.abs(iv - period) <= ON_TIME)),
        "late": int(np.sum(iv > 1.5 * period)),
        "solver": solver.mean(), "stages": (control - solver).mean(), "encode": encode.mean(),
        "send": send.mean(), "rest": (total - control - encode - send).mean(), "total": total.mean(),
        "inline": float(np.mean(inside[1:, 6])) if inside.shape[1] > 6 else 0.0,
    }


def bench_robot(name: str, rate: float, rows: list[tuple[str, str]], seconds: float, watchers: int,
                solver: str) -> list[dict]:
    import dhkit

    robot = dhkit.load_robot(name)
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        stats = os.path.join(tmp, "ticks.json")
        server = start_server(name, rate, port, stats, solver)
        crowd = None
        try:
            crowd = start_crowd(port, watchers, 0)
            result = asyncio.run(drive_rows(robot, port, rate, rows, seconds))
        finally:
            if crowd is not None:
                crowd.kill()
                crowd.wait()
            server.send_signal(signal.SIGTERM)
            try:
                server.wait(120)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
        ticks = np.array(json.loads(Path(stats).read_text())["ticks"]) if os.path.exists(stats) else np.zeros((0, 7))
    for row in result:
        row.update(tick_figures(ticks, row["window"], 1.0 / rate) if len(ticks) else {})
        row["robot"] = name
    return result


def table(rows: list[dict], rate: float, watchers: int, solver: str):
    """The rich table of the rows (built without a run by the tests)."""
    from rich.table import Table

    t = Table(title=f"dhkit serve --rate {rate:g} --solver {solver}: a driving view, {watchers} watchers; "
                    f"period {1e3 / rate:g} ms (tick interval and CPU per tick \\[ms], latency \\[ms])")
    cols = ("robot", "mode", "target", "ticks", "intv p50", "p99", "max", "on time", "late", "missed", "stale",
            "cpu solver", "stages", "serialise", "send", "rest", "total", "inline", "lat p50", "lat p99")
    for c in cols:
        t.add_column(c, justify="left" if c in ("robot", "mode", "target") else "right")

    def ms(v):
        return "-" if v is None or not np.isfinite(v) else f"{1e3 * v:.2f}"

    for r in rows:
        t.add_row(r["robot"], r["mode"], r["target"], str(r.get("ticks", 0)), ms(r.get("p50")), ms(r.get("p99")),
                  ms(r.get("max")), f"{100 * r.get('on_time', 0.0):.1f} %", str(r.get("late", "-")), str(r["missed"]),
                  str(r["stale"]), ms(r.get("solver")), ms(r.get("stages")), ms(r.get("encode")), ms(r.get("send")),
                  ms(r.get("rest")), ms(r.get("total")), f"{100 * r.get('inline', 0.0):.0f} %",
                  ms(float(np.nanmedian(r["latency"]))),
                  ms(float(np.nanpercentile(r["latency"], 99))))
    return t


def main() -> None:
    if "--instrumented" in sys.argv:  # the server process: loop.py --instrumented STATS -- serve ...
        i = sys.argv.index("--instrumented")
        instrumented_serve(sys.argv[sys.argv.index("--") + 1:], sys.argv[i + 1])
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate", type=float, default=100.0, help="control loop and input rate [Hz]")
    parser.add_argument("--seconds", type=float, default=4.0, help="driven time per row [s]")
    parser.add_argument("--robots", default=",".join(ARMS))
    parser.add_argument("--modes", default="position,velocity")
    parser.add_argument("--targets", default="pos,pose", help="pos (3 axes) and/or pose (6 axes)")
    parser.add_argument("--watchers", type=int, default=10, help="watching views (half never read)")
    parser.add_argument("--solver", default="memetic")
    args = parser.parse_args()
    from rich.console import Console

    rows = [(m, t) for m in args.modes.split(",") for t in args.targets.split(",")]
    console = Console(width=200)
    results = []
    for name in args.robots.split(","):
        results += bench_robot(name, args.rate, rows, args.seconds, args.watchers, args.solver)
        print(f"{name}: done", file=sys.stderr, flush=True)
    console.print(table(results, args.rate, args.watchers, args.solver))
    print(f"(2 shared cores, load average {os.getloadavg()[0]:.1f} at the end; 'on time': |interval - period| <= "
          f"{ON_TIME * 1e3:g} ms; 'late': interval > 1.5 periods; CPU: the threads' own time)")


if __name__ == "__main__":
    main()
