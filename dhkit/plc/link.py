"""One live OPC UA session with the PLC: the latest actual values (subscribed), its health, the writes.

The link converts at the boundary: the PLC's numbers (``scale`` x unit) in, SI out, and back for the
setpoints. ``theta``/``thetadot``/``theta_sub``/``thetadot_sub`` are what the bridge reports as the
robot's state; :meth:`fault` says why the PLC cannot be trusted (or ``None``).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time

import numpy as np

from dhkit.plc.mapping import PlcMap, VectorMap
from dhkit.plc.nodes import INTEGER, Resolved

log = logging.getLogger(__name__)

COUNTER_MOD = {"Byte": 2**8, "SByte": 2**7, "Int16": 2**15, "UInt16": 2**16, "Int32": 2**31, "UInt32": 2**32}


class PlcLink:
    """The PLC's values as the bridge sees them, kept current by one subscription."""

    def __init__(self, client, nodes: dict[str, Resolved], plc_map: PlcMap, robot, *, publish_period: float,
                 alarm=None):
        self.client, self.nodes, self.map, self.robot = client, nodes, plc_map, robot
        self.publish_period = publish_period  # [s]
        n, m = robot.n, (robot.end_effector.n if robot.end_effector is not None else 0)
        self._q = {"arm": np.full(n, np.nan), "sub": np.full(m, np.nan)}
        self._qdot = {"arm": np.zeros(n), "sub": np.zeros(m)}
        self._vectors = {name: None for name in ("vessel", "vessel_velocity", "swing", "swing_rate", "rope_length")}
        self._bad: dict[str, str] = {}  # field -> the status it reports
        self.plc_fault = False
        self._beat: object = None
        self.beat_at = time.monotonic()
        self.lost: str | None = None  # the session itself failed (closed, timed out)
        self._handlers: dict = {}
        self._subscription = None
        self._my_beat = 0
        self.writes = 0  # setpoint writes done (tests, benchmark)
        self.alarm = alarm or (lambda: None)  # called at once when a fault shows (the bridge's supervisor wakes)

    # ---- reading ---------------------------------------------------------------------------------------
    def _on_value(self, field: str, value, status) -> None:
        if status is not None and not status.is_good():
            self._bad[field] = status.name if hasattr(status, "name") else str(status)
            self.alarm()
            return
        self._bad.pop(field, None)
        if field == "plc.heartbeat":
            if value != self._beat:
                self._beat, self.beat_at = value, time.monotonic()
            return
        if field == "plc.fault":
            self.plc_fault = bool(value)
            if self.plc_fault:
                self.alarm()
            return
        try:
            raw = float(value)
        except (TypeError, ValueError):
            self._bad[field] = f"not a number ({value!r})"
            return
        if not math.isfinite(raw):
            self._bad[field] = f"not finite ({raw})"
            return
        head, _, rest = field.partition(".")
        if head == "joints":
            name, kind = rest.rsplit(".", 1)
            j = next(j for j in self.map.joints if j.name == name)
            si = j.scale.from_plc(raw)
            (self._q if kind == "actual" else self._qdot)[j.chain][j.index] = si
            return
        name, index = field.rsplit("[", 1)
        key = name.replace(".", "_")
        vec_map: VectorMap = getattr(self.map, key)
        vec = self._vectors[key]
        if vec is None:
            vec = self._vectors[key] = np.full(len(vec_map.nodes), np.nan)
        i = int(index.rstrip("]"))
        vec[i] = vec_map.scales[i].from_plc(raw)

    def datachange_notification(self, node, val, data) -> None:  # asyncua's subscription handler
        field = self._handlers.get(node.nodeid)
        if field is not None:
            self._on_value(field, val, data.monitored_item.Value.StatusCode)

    def status_change_notification(self, status) -> None:
        self.lost = f"the PLC's subscription ended ({status})"
        self.alarm()

    async def start(self) -> None:
        """Read every input once (their first values), then subscribe to their changes."""
        inputs = [r for f, r in self.nodes.items() if not _written(f, self.map)]
        values = await self.client.read_attributes([r.node for r in inputs])
        for r, dv in zip(inputs, values):
            self._on_value(r.field, dv.Value.Value if dv.Value is not None else None, dv.StatusCode)
        self._handlers = {r.node.nodeid: r.field for r in inputs}
        try:
            self._subscription = await self.client.create_subscription(self.publish_period * 1000.0, self)
            await self._subscription.subscribe_data_change([r.node for r in inputs],
                                                          sampling_interval=self.publish_period * 500.0)
        except Exception as exc:  # a PLC without subscriptions: the bridge polls instead
            log.info("no subscription (%s): polling the PLC", exc)
            self._subscription = None

    async def poll(self) -> None:
        """Without a subscription: read the inputs now."""
        if self._subscription is not None:
            return
        inputs = [r for f, r in self.nodes.items() if not _written(f, self.map)]
        values = await self.client.read_attributes([r.node for r in inputs])
        for r, dv in zip(inputs, values):
            self._on_value(r.field, dv.Value.Value if dv.Value is not None else None, dv.StatusCode)

    # ---- what the bridge reports -----------------------------------------------------------------------
    @property
    def theta(self) -> np.ndarray:
        return self._q["arm"].copy()

    @property
    def thetadot(self) -> np.ndarray:
        return self._qdot["arm"].copy()

    @property
    def theta_sub(self) -> np.ndarray | None:
        return self._q["sub"].copy() if self.robot.end_effector is not None else None

    @property
    def thetadot_sub(self) -> np.ndarray | None:
        return self._qdot["sub"].copy() if self.robot.end_effector is not None else None

    def vector(self, name: str) -> np.ndarray | None:
        vec = self._vectors[name]
        return None if vec is None or not np.all(np.isfinite(vec)) else vec.copy()

    def fault(self, now: float | None = None) -> str | None:
        """Why the PLC is not to be trusted now (dead man), or ``None``: session lost, the PLC's fault flag,
        a Bad status on a mapped node, its heartbeat standing still, an actual never read."""
        now = time.monotonic() if now is None else now
        if self.lost:
            return self.lost
        if self.plc_fault:
            return f"the PLC reports a fault ({self.map.fault} is true)"
        if self._bad:
            field, status = next(iter(self._bad.items()))
            ref = self.nodes[field].ref if field in self.nodes else field
            return f"{field}: node {ref} reports {status}"
        silent = now - self.beat_at
        if silent > self.map.heartbeat_timeout:
            return f"the PLC's heartbeat ({self.map.heartbeat}) has not changed for {silent:.2f} s"
        for chain, q in self._q.items():
            if not np.all(np.isfinite(q)):
                j = next(j for j in self.map.joints if j.chain == chain and not math.isfinite(q[j.index]))
                return f"joints.{j.name}.actual: no value from node {j.actual} yet"
        return None

    # ---- writing ---------------------------------------------------------------------------------------
    def _value(self, field: str, value):
        from asyncua import ua

        r = self.nodes[field]
        kind = r.variant.name
        if kind == "Boolean":
            value = bool(value)
        elif kind in INTEGER:
            value = int(round(value))
        return r.node, ua.DataValue(ua.Variant(value, r.variant))

    async def _write(self, pairs, timeout: float) -> None:
        nodes = [p[0] for p in pairs]
        values = [p[1] for p in pairs]
        try:
            await asyncio.wait_for(self.client.write_values(nodes, values), timeout)
        except asyncio.TimeoutError:
            self.lost = self.lost or f"the PLC did not answer a write within {timeout:g} s"
            raise
        except Exception as exc:
            self.lost = self.lost or f"writing to the PLC failed ({' '.join(str(exc).split()) or type(exc).__name__})"
            raise

    async def write_setpoints(self, q, qdot, q_sub, qdot_sub, *, seq: int | None, enable: bool,
                              timeout: float) -> None:
        """The joints' setpoints (SI in, the PLC's units out), the enable flag and the command's seq."""
        pairs = []
        chains = {"arm": (q, qdot), "sub": (q_sub, qdot_sub)}
        for j in self.map.joints:
            pos, vel = chains[j.chain]
            if pos is None:
                continue
            pairs.append(self._value(f"joints.{j.name}.setpoint", j.scale.to_plc(float(pos[j.index]))))
            if j.velocity:
                v = 0.0 if vel is None else float(vel[j.index])
                pairs.append(self._value(f"joints.{j.name}.velocity", j.scale.to_plc(v)))
        if self.map.seq and seq is not None:
            mod = COUNTER_MOD.get(self.nodes["bridge.seq"].variant.name, 2**31)
            pairs.append(self._value("bridge.seq", seq % mod))
        pairs.append(self._value("bridge.enable", enable))
        await self._write(pairs, timeout)
        self.writes += 1

    async def write_hold(self, *, enable: bool, timeout: float) -> None:
        """Setpoints = the last actual position, velocity zero."""
        sub = self.theta_sub
        await self.write_setpoints(self.theta, np.zeros(self.robot.n), sub,
                                   None if sub is None else np.zeros_like(sub), seq=None, enable=enable,
                                   timeout=timeout)

    async def write_heartbeat(self, timeout: float) -> None:
        mod = COUNTER_MOD.get(self.nodes["bridge.heartbeat"].variant.name, 2**31)
        self._my_beat = (self._my_beat + 1) % mod
        await self._write([self._value("bridge.heartbeat", self._my_beat)], timeout)


def _written(field: str, plc_map: PlcMap) -> bool:
    return field.startswith("bridge.") or field.endswith(".setpoint") or field.endswith(".velocity")
