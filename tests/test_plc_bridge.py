"""plc-sim + dhkit serve + the bridge + a scripted input on 127.0.0.1: the crane follows through OPC UA, and
holds on every fault (PLC killed, frozen, Bad status; server killed), resuming only from the actual position."""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import time

import numpy as np
import pytest

from dhkit import load_robot
from dhkit.devices.script import make_path
from tests.netutil import Lines, free_port, run, start_cli, stop, wait_listening
from tests.plcutil import SimProcess, is_hold, is_recent_hold

pytest.importorskip("asyncua")

DEG, MM = 180.0 / math.pi, 1000.0


@pytest.fixture(scope="module")
def crane():
    return load_robot("knuckle")


def _serve(port: int, record) -> object:
    proc = start_cli("serve", "--robot", "knuckle", "--solver", "dls", "--port", str(port), "--record", str(record),
                     "--watch-rate", "50")
    wait_listening(port, proc)
    return proc


def _records(path) -> list[dict]:
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return out


def _si(crane, plc_values: dict, suffix: str = "") -> np.ndarray:
    """The arm's joints from a write record's PLC values (deg, mm) in SI (``suffix``: ".Setpoint" for setpoints)."""
    return np.array([plc_values[n + suffix] / (DEG if crane.revolute[i] else MM)
                     for i, n in enumerate(crane.joint_names)])


async def _drive(port: int, seconds: float) -> int:
    from dhkit.net.clients import InputClient

    path = make_path("circle", mode="position", radius=0.6, period=4.0)
    async with InputClient(port=port) as client:
        return await client.run(path, rate=50.0, duration=seconds)


def test_the_crane_follows_the_path_through_the_plc_and_theta_a_comes_back_from_its_nodes(tmp_path, crane):
    sim = SimProcess(tmp_path, timeout=1.0).start()
    port, record = free_port(), tmp_path / "session.jsonl"
    server = _serve(port, record)
    bridge = start_cli("plc", "--robot", "knuckle", "--endpoint", sim.endpoint, "--map", str(sim.map),
                       "--port", str(port), "--duration", "60")
    try:
        out = Lines(bridge)
        out.wait_for("driving knuckle")
        sent = run(_drive(port, 5.0))
        assert sent > 50  # fewer than 250 on a loaded machine
        bridge.send_signal(signal.SIGINT)
        bridge.wait(timeout=20)
    finally:
        stop(bridge), stop(server), stop(sim.proc)
    # every setpoint the PLC got is a command the server sent, in the server's order (never a stale one
    # after a newer one), and most of them got there (a bridge behind its server skips to the newest)
    rec = _records(record)
    sent_seqs = [r["command"]["seq"] for r in rec if r["kind"] == "command"]
    written = [w["values"]["Bridge.Seq"] for w in sim.writes() if "Bridge.Seq" in w["values"]]
    assert len(written) > 40 and set(written) <= set(sent_seqs)
    assert all(b > a for a, b in zip(written, written[1:]))
    assert len(written) > 0.5 * len([s for s in sent_seqs if written[0] <= s <= written[-1]])

    writes = [w for w in sim.writes() if w["values"].get("Bridge.Enable")]
    setpoints = np.array([_si(crane, w["values"], ".Setpoint") for w in writes])
    actuals = np.array([_si(crane, w["actual"]) for w in writes])
    moved = setpoints.max(axis=0) - setpoints.min(axis=0)
    assert moved[0] > math.radians(0.2), moved  # the slew went round with the circle (slower on a busy machine)
    for q in (setpoints, actuals):  # limits hold on the PLC's side too
        assert np.all(q >= crane.lower - 1e-9) and np.all(q <= crane.upper + 1e-9)

    # the server's theta_a is the PLC's actual: the first is where the simulator's crane stands, and it
    # follows the commanded q within a few ticks all along
    calls = [r for r in rec if r["kind"] == "command" and r.get("call") and r["call"].get("theta_a") is not None]
    sync = next(r for r in rec if r["kind"] == "sync")
    assert np.allclose(sync["theta_a"], _si(crane, sim.writes()[0]["actual"]), atol=1e-9)
    theta = np.array([c["call"]["theta_a"] for c in calls])
    q = np.array([c["command"]["q"] for c in calls])
    assert np.ptp(theta[:, 0]) > 0.8 * np.ptp(q[:, 0]) > 0
    lag = np.abs(theta[5:] - q[4:-1]).max(axis=0)
    assert np.all(lag <= crane.velocity_limit * 0.5), lag  # within half a second of motion


class _Scenario:
    """An in-process bridge (its writes and what it says time-stamped), a watching view, an input."""

    def __init__(self, crane, sim, port):
        from dhkit.plc.bridge import PlcBridge
        from dhkit.plc.link import PlcLink
        from dhkit.plc.mapping import load_map

        self.said: list[tuple[float, str]] = []
        self.writes: list[tuple[float, str, bool]] = []  # (time, "hold" or "command", enable)
        self.bridge = PlcBridge(crane, load_map(sim.map, crane), sim.endpoint, port=port,
                                say=lambda line: self.said.append((time.monotonic(), line)))
        log = self.writes
        original = PlcLink.write_setpoints

        async def logged(link, q, qdot, q_sub, qdot_sub, *, seq, enable, timeout):
            log.append((time.monotonic(), "command" if seq is not None else "hold", enable))
            return await original(link, q, qdot, q_sub, qdot_sub, seq=seq, enable=enable, timeout=timeout)

        self.patch = ("write_setpoints", logged)

    async def driving(self, within: float = 30.0) -> None:
        """Until the bridge drives: no fault, a view at the server, commands being written."""
        deadline = time.monotonic() + within
        while time.monotonic() < deadline:
            bridge = self.bridge
            if bridge.faulted is None and bridge.view is not None:
                written = bridge.stats["written"]
                await asyncio.sleep(0.3)
                if bridge.stats["written"] > written and bridge.faulted is None:
                    return
            await asyncio.sleep(0.05)
        raise AssertionError(f"the bridge is not driving: {self.said}")

    async def wait_said(self, text: str, after: float, within: float = 15.0) -> float:
        deadline = time.monotonic() + within
        while time.monotonic() < deadline:
            for t, line in self.said:
                if t > after and text in line:
                    return t
            await asyncio.sleep(0.02)
        raise AssertionError(f"the bridge never said {text!r} after {after}: {self.said}")


async def _watch(port: int, views: list):
    from dhkit.net.clients import ViewClient

    view = ViewClient(port=port, feedback=False, keep_history=True)
    await view.connect()
    views.append(view)
    await view.run()


def _quiet_between_holds(writes, since: float, fault_at: float) -> None:
    """The bridge's own writes after ``since``: commands until the fault, at most one hold that disables the
    PLC (when it still answers), then a hold at the actual position that enables it (the reconnection)."""
    after = [(t, kind, enable) for t, kind, enable in writes if t > since]
    assert all(kind == "command" for t, kind, _ in after if t < fault_at)
    stopped = [(kind, enable) for t, kind, enable in after if t >= fault_at]
    assert stopped[:1] in ([("hold", False)], [("hold", True)]), stopped[:3]
    if stopped[0] == ("hold", False):
        stopped = stopped[1:]
    assert stopped[0] == ("hold", True), stopped[:3]


def _holds_within(views, t_fault: float, deadline: float) -> None:
    """Every command the server sent from ``deadline`` s after the fault on holds (the dead man)."""
    after = [(t, m) for v in views for t, m in v.received if t > t_fault + deadline]
    assert after, "no commands after the fault"
    assert all(m["hold"] and m["reason"] == "no driving view" for t, m in after[:5]), after[:5]


def test_plc_faults_hold_the_robot_nothing_is_written_after_them_and_reconnection_starts_at_the_actual_position(
        tmp_path, crane, monkeypatch):
    sim = SimProcess(tmp_path, timeout=1.0).start()
    port, record = free_port(), tmp_path / "session.jsonl"
    server = _serve(port, record)
    procs = [sim.proc, server]
    scenario = _Scenario(crane, sim, port)
    from dhkit.plc.link import PlcLink

    monkeypatch.setattr(PlcLink, *scenario.patch)
    timeout = scenario.bridge.map.heartbeat_timeout

    async def main():
        nonlocal sim, server
        bridge_task = asyncio.create_task(scenario.bridge.run())
        await scenario.wait_said("driving knuckle", 0.0)
        views: list = []
        watch = asyncio.create_task(_watch(port, views))
        drive = asyncio.create_task(_drive(port, 60.0))
        await asyncio.sleep(1.5)

        # 1. a node that starts returning Bad status: one last hold, then nothing until it is good again
        await scenario.driving()
        t0 = time.monotonic()
        os.kill(sim.proc.pid, signal.SIGUSR1)
        t_fault = await scenario.wait_said("PLC fault", t0)
        assert "BadSensorFailure" in scenario.said[-1][1]
        await asyncio.sleep(0.6)
        _holds_within(views[:1], t_fault, 0.3)
        os.kill(sim.proc.pid, signal.SIGUSR1)
        await scenario.wait_said("healthy again", t_fault)
        await asyncio.sleep(1.0)
        everything = sim.writes()
        after = sim.writes(sim.event_time("bad"))
        # what was on its way when the node turned Bad, then the last hold (disabled), then nothing until
        # the bridge resumes: a hold at the actual position, enabled, then the commands again
        stop_at = next(i for i, w in enumerate(after) if not w["values"]["Bridge.Enable"])
        # the last actual the bridge read before the node turned Bad: the PLC may have moved on since (a busy
        # machine delays the subscription), but it is a place the crane was within the dead man's time
        assert is_recent_hold(after[stop_at], everything, timeout + 0.5) and stop_at <= 5, after[:stop_at + 1]
        resumed = after[stop_at + 1]
        assert resumed["t"] > sim.event_time("good") and is_hold(resumed) and resumed["values"]["Bridge.Enable"]
        assert any(not is_hold(w, 1e-9) for w in after[stop_at + 2:]), "the crane did not move again"
        _quiet_between_holds(scenario.writes, t0, scenario.bridge.fault_at)

        # 2. the PLC frozen mid-move (SIGSTOP): its heartbeat stands still, the bridge stops writing
        await scenario.driving()
        t0 = time.monotonic()
        os.kill(sim.proc.pid, signal.SIGSTOP)
        try:
            t_fault = await scenario.wait_said("PLC fault", t0, within=5.0)
            assert t_fault - t0 < timeout + 0.5
            assert "heartbeat" in scenario.said[-1][1] or "did not answer" in scenario.said[-1][1]
            await asyncio.sleep(0.5)
        finally:
            os.kill(sim.proc.pid, signal.SIGCONT)
        _holds_within(views[:1], t_fault, 0.3)
        await scenario.wait_said("healthy again", t_fault)
        _quiet_between_holds(scenario.writes, t0, scenario.bridge.fault_at)

        # 3. the PLC killed (kill -9) mid-move, then started again on its port
        await scenario.driving()
        t0 = time.monotonic()
        sim.proc.kill()
        t_fault = await scenario.wait_said("PLC fault", t0, within=5.0)
        assert t_fault - t0 < timeout + 0.5
        await asyncio.sleep(0.5)
        _holds_within(views[:1], t_fault, 0.3)
        sim = SimProcess(tmp_path, port=sim.port, name="sim-again", timeout=1.0)
        await asyncio.to_thread(sim.start)
        procs.append(sim.proc)
        await scenario.wait_said("healthy again", t_fault, within=30.0)
        await asyncio.sleep(1.0)
        again = sim.writes()
        assert is_hold(again[0]) and again[0]["values"]["Bridge.Enable"], again[0]
        assert any(not is_hold(w, 1e-9) for w in again[1:]), "the crane did not move again"

        # 4. the server killed: the bridge writes a hold at the actual position and says so
        await scenario.driving()
        t0 = time.monotonic()
        server.kill()
        t_lost = await scenario.wait_said("holding the crane at its actual position", t0, within=5.0)
        assert t_lost - t0 < 1.0
        await asyncio.sleep(0.5)
        everything = sim.writes()
        lost = [w for w in everything if w["t"] > t0 - 0.05]
        assert lost and lost[-1]["values"]["Bridge.Enable"], lost[-1:]
        assert is_recent_hold(lost[-1], everything, timeout + 0.5), lost[-3:]
        server = _serve(port, record)  # the server back: it takes the PLC's actual position
        procs.append(server)
        await scenario.wait_said("is back", t_lost, within=30.0)
        for task in (drive, watch, bridge_task):
            task.cancel()
        await asyncio.gather(drive, watch, bridge_task, return_exceptions=True)
        for view in views:
            await view.close()

    try:
        run(main(), timeout=120)
    finally:
        for proc in procs:
            stop(proc)
    sync = [r for r in _records(record) if r["kind"] == "sync"]
    assert sync and np.allclose(sync[0]["theta_a"], _si(crane, sim.writes()[-1]["actual"]), atol=1e-6)
