"""A PLC simulator (``dhkit plc-sim``): a plant behind an asyncua server with a crane PLC's nodes.

Address space (namespace ``urn:dhkit:plc-sim:crane``, string node ids under ``Objects/Crane``), each joint in
degrees (revolute) or millimetres (prismatic), as PLCs commonly keep them:

- ``Crane.<joint>.Setpoint``, ``.VelocitySetpoint`` (Double, written by the bridge), ``.Actual``,
  ``.ActualVelocity`` (Double, the plant's);
- ``Crane.PLC.Heartbeat`` (UInt32, +1 every 50 ms), ``Crane.PLC.Fault`` (Boolean);
- ``Crane.Bridge.Heartbeat`` (UInt32), ``Crane.Bridge.Enable`` (Boolean), ``Crane.Bridge.Seq`` (UInt32);
- at sea ``Crane.Vessel.{Surge,Sway,Heave,Roll,Pitch,Yaw}`` (mm, deg), with a hanging hook
  ``Crane.Hook.{SwingX,SwingY,SwingRateX,SwingRateY}`` (deg, deg/s) and ``Crane.Hook.RopeLength`` (mm).

The PLC's own rules: it follows the setpoints only while Enable is true, its fault flag is false and
the bridge's heartbeat changed within ``watchdog`` seconds; otherwise it holds its joints where they
are. SIGUSR1 turns the actual-position nodes Bad (a sensor failure drill), SIGUSR2 raises the fault
flag; each signal again undoes it. ``log`` (JSON lines) records every write the PLC receives.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dhkit.plc.nodes import Security, asyncua, der

log = logging.getLogger(__name__)

NAMESPACE = "urn:dhkit:plc-sim:crane"
WATCHDOG = 0.5  # [s] the bridge's heartbeat must change this often or the PLC holds
HEARTBEAT_PERIOD = 0.05  # [s] the PLC's own heartbeat counts up this often
VESSEL_FIELDS = ("Surge", "Sway", "Heave", "Roll", "Pitch", "Yaw")


@dataclass(frozen=True)
class _Setpoint:
    """What the plant steps towards (the fields of a Command it reads)."""

    q: np.ndarray
    qdot: np.ndarray
    q_sub: np.ndarray | None
    qdot_sub: np.ndarray | None
    dt: float
    mode: str = "position"


class _Users:
    """asyncua's user manager: these users with these passwords, nobody else (no anonymous login)."""

    def __init__(self, users: dict[str, str]):
        self.users = users

    def get_user(self, iserver, username=None, password=None, certificate=None):
        import hmac

        from asyncua.crypto.permission_rules import User, UserRole

        known = self.users.get(username or "")
        if known is None or password is None or not hmac.compare_digest(known.encode(), str(password).encode()):
            return None
        return User(role=UserRole.User, name=username)


def _unit(revolute: bool) -> tuple[str, float]:
    return ("deg", 180.0 / math.pi) if revolute else ("mm", 1000.0)


class PlcSimulator:
    """The plant (``SimulatedActuators`` or ``MujocoPlant``) behind an OPC UA server at ``endpoint``."""

    def __init__(self, robot, plant, endpoint: str, *, security: Security | None = None, allow_none: bool = True,
                 trust: list[str] | None = None, rate: float = 100.0, watchdog: float = WATCHDOG,
                 log_path: str | None = None):
        self.robot, self.plant, self.endpoint = robot, plant, endpoint
        self.security = security or Security()
        self.allow_none, self.trust = allow_none, list(trust or [])
        self.period, self.watchdog = 1.0 / rate, watchdog
        self.log_path = log_path
        self._log = None
        chains = [("arm", robot)] + ([("sub", robot.end_effector)] if robot.end_effector is not None else [])
        self.joints = [(chain, i, name, bool(c.revolute[i])) for chain, c in chains
                       for i, name in enumerate(c.joint_names)]
        self.server = None
        self.idx = 2
        self.nodes: dict[str, object] = {}
        self.values: dict[str, object] = {}  # the last value the bridge wrote, by node name
        self.fault = False
        self.bad = False
        self._beat = 0
        self._published: dict[str, tuple] = {}
        self._bridge_beat, self._bridge_beat_at = None, -math.inf
        self.following = False

    # ---- the address space -----------------------------------------------------------------------------
    def node_id(self, name: str) -> str:
        return f"ns={self.idx};s=Crane.{name}"

    def has_vessel(self) -> bool:
        return getattr(self.plant, "vessel_motion", None) is not None

    def has_hook(self) -> bool:
        return hasattr(self.plant, "state") and getattr(self.plant.state(), "swing", None) is not None

    async def start(self) -> None:
        ua_mod = asyncua()
        from asyncua import ua

        server = ua_mod.Server()
        await server.init()
        server.set_endpoint(self.endpoint)
        server.set_server_name("dhkit plc-sim")
        await server.set_application_uri("urn:dhkit:plc-sim")
        policies = []
        if self.security.cert:
            await server.load_certificate(self.security.cert)
            await server.load_private_key(self.security.key)
            policies += [ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt, ua.SecurityPolicyType.Basic256Sha256_Sign]
        if self.allow_none or not policies:
            policies.append(ua.SecurityPolicyType.NoSecurity)
        server.set_security_policy(policies)
        if self.trust:
            await self._trust_only(server)
        if self.security.user is not None:
            server.iserver.set_user_manager(_Users({self.security.user: self.security.password}))
            server.set_security_IDs(["Username"])
        self.idx = await server.register_namespace(NAMESPACE)
        crane = await server.nodes.objects.add_object(ua.NodeId("Crane", self.idx), ua.QualifiedName("Crane", self.idx))

        async def var(parent, name: str, value, vtype, writable=False):
            node = await parent.add_variable(ua.NodeId(f"Crane.{name}", self.idx),
                                             ua.QualifiedName(name.rsplit(".", 1)[-1], self.idx),
                                             ua.Variant(value, vtype))
            if writable:
                await node.set_writable()
            self.nodes[name] = node
            return node

        D, U32, B = ua.VariantType.Double, ua.VariantType.UInt32, ua.VariantType.Boolean
        plc = await crane.add_object(ua.NodeId("Crane.PLC", self.idx), ua.QualifiedName("PLC", self.idx))
        await var(plc, "PLC.Heartbeat", 0, U32)
        await var(plc, "PLC.Fault", False, B)
        bridge = await crane.add_object(ua.NodeId("Crane.Bridge", self.idx), ua.QualifiedName("Bridge", self.idx))
        await var(bridge, "Bridge.Heartbeat", 0, U32, True)
        await var(bridge, "Bridge.Enable", False, B, True)
        await var(bridge, "Bridge.Seq", 0, U32, True)
        q, q_sub = self.plant.theta, self.plant.theta_sub
        for chain, i, name, revolute in self.joints:
            _, k = _unit(revolute)
            value = float((q if chain == "arm" else q_sub)[i]) * k
            obj = await crane.add_object(ua.NodeId(f"Crane.{name}", self.idx), ua.QualifiedName(name, self.idx))
            await var(obj, f"{name}.Setpoint", value, D, True)
            await var(obj, f"{name}.VelocitySetpoint", 0.0, D, True)
            await var(obj, f"{name}.Actual", value, D)
            await var(obj, f"{name}.ActualVelocity", 0.0, D)
        if self.has_vessel():
            ves = await crane.add_object(ua.NodeId("Crane.Vessel", self.idx), ua.QualifiedName("Vessel", self.idx))
            for f in VESSEL_FIELDS:
                await var(ves, f"Vessel.{f}", 0.0, D)
                await var(ves, f"Vessel.{f}Rate", 0.0, D)
        if self.has_hook():
            hook = await crane.add_object(ua.NodeId("Crane.Hook", self.idx), ua.QualifiedName("Hook", self.idx))
            for f in ("SwingX", "SwingY", "SwingRateX", "SwingRateY", "RopeLength"):
                await var(hook, f"Hook.{f}", 0.0, D)
        from asyncua.common.callback import CallbackType

        server.subscribe_server_callback(CallbackType.PostWrite, self._on_write)
        await server.start()
        self.server = server
        if self.log_path:
            self._log = open(self.log_path, "a", encoding="utf-8", buffering=1)

    async def _trust_only(self, server) -> None:
        """Only the client certificates in ``trust`` may connect."""
        import tempfile

        from asyncua.crypto.truststore import TrustStore
        from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions

        folder = Path(tempfile.mkdtemp(prefix="dhkit-plc-trust-"))
        for i, path in enumerate(self.trust):
            (folder / f"trusted-{i}.der").write_bytes(der(path))
        store = TrustStore([folder], [])
        await store.load()
        server.set_certificate_validator(CertificateValidator(
            CertificateValidatorOptions.TRUSTED_VALIDATION | CertificateValidatorOptions.PEER_CLIENT, store))

    def _on_write(self, event, dispatcher) -> None:
        """Every write the PLC accepts: remembered (the next cycle follows it) and logged."""
        now = time.monotonic()
        written = {}
        results = event.response_params or []
        for k, wv in enumerate(event.request_params.NodesToWrite):
            if k < len(results) and not results[k].is_good():
                continue
            ident = wv.NodeId.Identifier
            if isinstance(ident, str) and ident.startswith("Crane."):
                name = ident[len("Crane."):]
                value = wv.Value.Value.Value if wv.Value.Value is not None else None
                self.values[name] = value
                written[name] = value
        if "Bridge.Heartbeat" in written and written["Bridge.Heartbeat"] != self._bridge_beat:
            self._bridge_beat, self._bridge_beat_at = written["Bridge.Heartbeat"], now
        if self._log is not None and any(k != "Bridge.Heartbeat" for k in written):
            self._log.write(json.dumps({"t": now, "kind": "write", "values": written,
                                        "actual": self._actual_plc(), "fault": self.fault, "bad": self.bad}) + "\n")

    def _actual_plc(self) -> dict:
        q, q_sub = self.plant.theta, self.plant.theta_sub
        return {name: float((q if chain == "arm" else q_sub)[i]) * _unit(rev)[1] for chain, i, name, rev in self.joints}

    def event(self, what: str) -> None:
        if self._log is not None:
            self._log.write(json.dumps({"t": time.monotonic(), "kind": "event", "event": what}) + "\n")

    # ---- faults on request (signals) --------------------------------------------------------------------
    def toggle_bad(self) -> None:
        self.bad = not self.bad
        self.event("bad" if self.bad else "good")
        log.warning("actual-position nodes %s", "report BadSensorFailure" if self.bad else "good again")

    def toggle_fault(self) -> None:
        self.fault = not self.fault
        self.event("fault" if self.fault else "fault cleared")
        log.warning("fault flag %s", "raised" if self.fault else "cleared")

    # ---- the PLC cycle -------------------------------------------------------------------------------------
    def _setpoint(self, now: float) -> _Setpoint:
        q, q_sub = self.plant.theta, self.plant.theta_sub
        self.following = (bool(self.values.get("Bridge.Enable")) and not self.fault
                          and now - self._bridge_beat_at < self.watchdog)
        qdot = np.zeros_like(q)
        qdot_sub = None if q_sub is None else np.zeros_like(q_sub)
        if self.following:
            for chain, i, name, revolute in self.joints:
                k = _unit(revolute)[1]
                sp, vel = self.values.get(f"{name}.Setpoint"), self.values.get(f"{name}.VelocitySetpoint")
                if sp is not None:
                    (q if chain == "arm" else q_sub)[i] = float(sp) / k
                if vel is not None:
                    (qdot if chain == "arm" else qdot_sub)[i] = float(vel) / k
        return _Setpoint(q, qdot, q_sub, qdot_sub, self.period)

    async def _put(self, name: str, dv) -> None:
        """Write a node only when its value or status changed (a subscriber hears of changes only)."""
        key = (dv.Value.Value, dv.StatusCode.value if dv.StatusCode is not None else 0)
        if self._published.get(name) != key:
            self._published[name] = key
            await self.server.write_attribute_value(self.nodes[name].nodeid, dv)

    async def _publish(self, beat: bool) -> None:
        from asyncua import ua

        D = ua.VariantType.Double
        bad = ua.StatusCode(ua.StatusCodes.BadSensorFailure)
        q, qd, qs, qsd = self.plant.theta, self.plant.thetadot, self.plant.theta_sub, self.plant.thetadot_sub
        for chain, i, name, revolute in self.joints:
            k = _unit(revolute)[1]
            pos, vel = (q[i], qd[i]) if chain == "arm" else (qs[i], qsd[i])
            dv = ua.DataValue(ua.Variant(float(pos) * k, D), StatusCode=bad if self.bad else ua.StatusCode())
            await self._put(f"{name}.Actual", dv)
            await self._put(f"{name}.ActualVelocity", ua.DataValue(ua.Variant(float(vel) * k, D)))
        if self.has_vessel():
            mru = self.plant.mru()
            for j, f in enumerate(VESSEL_FIELDS):
                k = 1000.0 if j < 3 else 180.0 / math.pi
                await self._put(f"Vessel.{f}", ua.DataValue(ua.Variant(float(mru.pose[j]) * k, D)))
                await self._put(f"Vessel.{f}Rate", ua.DataValue(ua.Variant(float(mru.velocity[j]) * k, D)))
        if self.has_hook():
            from dhkit.control.shaping import SwingMeasurement

            st = self.plant.state()
            m = SwingMeasurement.from_plant(st)
            deg = 180.0 / math.pi
            for f, v in (("SwingX", m.angle[0] * deg), ("SwingY", m.angle[1] * deg), ("SwingRateX", m.rate[0] * deg),
                         ("SwingRateY", m.rate[1] * deg), ("RopeLength", (st.rope_length or 0.0) * 1000.0)):
                await self._put(f"Hook.{f}", ua.DataValue(ua.Variant(float(v), D)))
        if beat:
            self._beat = (self._beat + 1) % 2**32
        await self._put("PLC.Heartbeat", ua.DataValue(ua.Variant(self._beat, ua.VariantType.UInt32)))
        await self._put("PLC.Fault", ua.DataValue(ua.Variant(self.fault, ua.VariantType.Boolean)))

    async def run(self, duration: float | None = None) -> None:
        """The PLC cycle at ``rate`` until ``duration`` [s] passes or it is cancelled."""
        if self.server is None:
            await self.start()
        loop = asyncio.get_running_loop()
        for signum, fn in ((signal.SIGUSR1, self.toggle_bad), (signal.SIGUSR2, self.toggle_fault)):
            try:
                loop.add_signal_handler(signum, fn)
            except (RuntimeError, ValueError, NotImplementedError):  # not the main thread: no drills by signal
                pass
        start = last = beat_at = time.monotonic()
        cycles = 0
        try:
            while duration is None or time.monotonic() - start < duration:
                now = time.monotonic()
                self.plant.step(self._setpoint(now), max(1e-4, min(now - last, 0.1)))
                last = now
                cycles += 1
                await self._publish(beat=now - beat_at >= HEARTBEAT_PERIOD)
                if now - beat_at >= HEARTBEAT_PERIOD:
                    beat_at = now
                await asyncio.sleep(max(0.0, start + cycles * self.period - time.monotonic()))
        finally:
            await self.stop()

    async def stop(self) -> None:
        if self.server is not None:
            server, self.server = self.server, None
            try:
                await asyncio.wait_for(server.stop(), 2.0)
            except Exception:  # a client that never said goodbye must not keep the simulator up
                pass
        if self._log is not None:
            self._log.close()
            self._log = None

    # ---- the mapping file for the bridge ---------------------------------------------------------------------
    def map_text(self) -> str:
        """This PLC's plc.toml (what ``dhkit plc --map`` reads)."""
        n = self.node_id
        lines = [
            f"# The node map of dhkit plc-sim at {self.endpoint} for robot '{self.robot.name}' (docs/plc.md).",
            "[plc]",
            f'robot = "{self.robot.name}"',
            f'heartbeat = "{n("PLC.Heartbeat")}"   # the PLC counts up every 50 ms',
            f'fault = "{n("PLC.Fault")}"',
            "heartbeat_timeout = 0.5   # [s]",
            "",
            "[bridge]",
            f'heartbeat = "{n("Bridge.Heartbeat")}"',
            f'enable = "{n("Bridge.Enable")}"',
            f'seq = "{n("Bridge.Seq")}"',
        ]
        for _, _, name, revolute in self.joints:
            unit, _ = _unit(revolute)
            lines += ["", f"[joints.{name}]", f'setpoint = "{n(name + ".Setpoint")}"',
                      f'velocity = "{n(name + ".VelocitySetpoint")}"', f'actual = "{n(name + ".Actual")}"',
                      f'actual_velocity = "{n(name + ".ActualVelocity")}"', f'unit = "{unit}"']
        if self.has_vessel():
            pose = ", ".join(f'"{n("Vessel." + f)}"' for f in VESSEL_FIELDS)
            rate = ", ".join(f'"{n("Vessel." + f + "Rate")}"' for f in VESSEL_FIELDS)
            lines += ["", "[vessel]   # the MRU: surge, sway, heave, roll, pitch, yaw", f"pose = [{pose}]",
                      f"velocity = [{rate}]", 'length_unit = "mm"', 'angle_unit = "deg"']
        if self.has_hook():
            lines += ["", "[swing]   # the hook's swing (rope angle sensor)",
                      f'angle = ["{n("Hook.SwingX")}", "{n("Hook.SwingY")}"]',
                      f'rate = ["{n("Hook.SwingRateX")}", "{n("Hook.SwingRateY")}"]',
                      f'rope_length = "{n("Hook.RopeLength")}"', 'angle_unit = "deg"', 'length_unit = "mm"']
        return "\n".join(lines) + "\n"
