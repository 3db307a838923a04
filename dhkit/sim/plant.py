"""The MuJoCo plant: steps the generated model, drives its servos within limits, reports what sensors see.

:class:`MujocoPlant` is a drop-in for :class:`~dhkit.control.actuators.SimulatedActuators`
(``theta``, ``thetadot``, ``theta_sub``, ``step(command, dt)``, ``tool_position()``,
``hook_position()``) and adds the physics: the base moving with the vessel, the rope and the hook
swinging under gravity, and :meth:`state`, what an MRU and the crane's own sensors would publish.

Each servo follows a reference from :class:`ServoReference`: the command is approached at no more
than the joint's velocity limit and the joint's acceleration limit (``acceleration`` in the robot
file), braking in time (``v <= sqrt(2 a |e|)``), never beyond the position limits.

Frames: *earth* is the world of the MuJoCo model (z up; the vessel's centre of motion at rest is its
origin). *robot* is the robot's own world frame (the frame of ``Robot.fk``), placed by ``<mount>`` on
the vessel; without a mount robot and earth coincide.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from dhkit.errors import InvalidParameterError, MissingDependencyError, SimulationError
from dhkit.sea.vessel import VesselState
from dhkit.sim.mjcf import DEFAULT_TIMESTEP, DRIVE_INERTIA, VESSEL_INERTIA, build_mjcf

MRU_KEEP = 10000  # MRU samples kept for mru_samples() (100 s at 100 Hz) when nobody takes them
TRACKING_TIME = 0.05  # [s] a servo closes its position error with this time constant when far from it


def _mujoco_warning(message: str) -> None:
    logging.getLogger(__name__).warning("MuJoCo: %s", message.strip())


def _mujoco():
    try:
        import mujoco
    except ImportError:  # pragma: no cover - a dependency of dhkit, but say so clearly
        raise MissingDependencyError("the physics plant needs MuJoCo: pip install mujoco") from None
    if mujoco.get_mju_user_warning() is None:  # else MuJoCo appends to MUJOCO_LOG.TXT in the current folder
        mujoco.set_mju_user_warning(_mujoco_warning)
    return mujoco


class ServoReference:
    """Position/velocity/acceleration set points ``(k,)`` that honour velocity and acceleration limits.

    A command ``(q, qdot, duration)`` is a trajectory, the way a servo drive reads a position command
    with velocity feed-forward: be at ``q`` in ``duration`` [s], moving at ``qdot`` on the way, i.e.
    follow ``q - qdot * (remaining time)``. On that trajectory the reference moves at exactly ``qdot``;
    off it (a command the joint cannot follow, a stop) it catches up with time constant
    ``TRACKING_TIME`` and braking in time (``|v| <= sqrt(2 a |e|)``). Once ``duration`` has run out it
    holds ``q``. (The catch-up used to act on the distance to ``q`` itself, a whole tick of motion
    ahead, so in velocity mode the joints ran about 1.25-1.4x faster than commanded.)
    """

    def __init__(self, q0, lower, upper, velocity, acceleration):
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.vmax, self.amax = np.asarray(velocity, float), np.asarray(acceleration, float)
        self.q = np.clip(np.array(q0, dtype=float), self.lower, self.upper)
        self.v = np.zeros_like(self.q)
        self.a = np.zeros_like(self.q)
        self.target = self.q.copy()
        self.feed = np.zeros_like(self.q)  # the command's own velocity [rad/s or m/s]
        self.remaining = 0.0  # [s] until the command's trajectory reaches ``target``

    def command(self, q, qdot=None, duration: float = 0.0) -> None:
        """Reach ``q`` in ``duration`` [s] at ``qdot`` (None or a duration of 0: go to ``q`` and hold it)."""
        q = np.asarray(q, dtype=float)
        if not (np.all(np.isfinite(q)) and (qdot is None or np.all(np.isfinite(qdot)))):
            raise SimulationError(f"a servo command has a non-finite value: q {q.tolist()}"
                                  + ("" if qdot is None else f", qdot {np.asarray(qdot, float).tolist()}"))
        self.target = np.clip(q, self.lower, self.upper)
        self.feed = np.zeros_like(self.q) if qdot is None else np.clip(np.asarray(qdot, float), -self.vmax, self.vmax)
        self.remaining = max(0.0, float(duration)) if qdot is not None else 0.0

    def advance(self, h: float) -> None:
        """One step of ``h`` [s]. Plain floats: for the five joints of a crane numpy's per-call cost would
        dominate the physics step (see benchmarks/sea.py)."""
        q_out, v_out, a_out = [], [], []
        rem = self.remaining
        for q, v, target, feed, vmax, amax, lo, hi in zip(self.q.tolist(), self.v.tolist(), self.target.tolist(),
                                                           self.feed.tolist(), self.vmax.tolist(),
                                                           self.amax.tolist(), self.lower.tolist(),
                                                           self.upper.tolist()):
            if rem <= 0.0 or feed * (target - q) < 0:  # the trajectory has ended, or never feed past its end
                feed = 0.0
            e = target - feed * rem - q  # from the trajectory's point now
            correction = min(abs(e) / TRACKING_TIME, math.sqrt(2.0 * amax * abs(e)) if amax != math.inf else math.inf)
            correction = math.copysign(correction, e)
            v_des = min(max(feed + correction, -vmax), vmax)
            a = min(max((v_des - v) / h, -amax), amax)
            v_new = v + a * h
            q_new = q + v_new * h
            if q_new < lo or q_new > hi:
                q_new, v_new = min(max(q_new, lo), hi), 0.0
            q_out.append(q_new)
            a_out.append((v_new - v) / h)
            v_out.append(v_new)
        self.q, self.v, self.a = np.array(q_out), np.array(v_out), np.array(a_out)
        self.remaining = max(0.0, rem - h)


@dataclass(frozen=True)
class PlantState:
    """Everything the plant reports at time ``t`` [s]. Positions in the earth frame [m] unless named.

    ``theta``/``thetadot`` ``(n,)`` and ``theta_sub``/``thetadot_sub`` ``(m,)`` are read from the
    simulation; ``swing`` ``(2,)`` [rad] are the hook's swing hinges (about the base-aligned x, then y;
    zero hangs along the base's -z) and ``swing_rate`` their rates; ``swing_angle`` [rad] is the rope's
    angle from the earth vertical; ``rope_length`` [m] the winch joint (None without a winch).
    """

    t: float
    theta: np.ndarray
    thetadot: np.ndarray
    theta_sub: np.ndarray | None
    thetadot_sub: np.ndarray | None
    tip: np.ndarray
    hook: np.ndarray | None
    hook_velocity: np.ndarray | None
    swing: np.ndarray | None
    swing_rate: np.ndarray | None
    swing_angle: float | None
    rope_length: float | None
    vessel: VesselState


def _mru_model(mru):
    """An :class:`~dhkit.sea.mru.MRU` from ``mru`` (an MRU, an MRUSpec, a preset or KEY=VALUE text), or None."""
    if mru is None:
        return None
    from dhkit.sea.mru import MRU, MRUSpec

    if isinstance(mru, MRU):
        return mru
    return MRU(mru if isinstance(mru, MRUSpec) else MRUSpec.parse(str(mru)))


class MujocoPlant:
    """The robot on MuJoCo, optionally on a moving vessel.

    ``vessel`` is anything with ``at(t) -> (pose (6,), velocity (6,), acceleration (6,))`` (see
    :class:`dhkit.sea.vessel.VesselMotion`), or ``None`` for a vessel at rest; a robot without
    ``<mount>`` stands on fixed ground and ignores it. ``timestep`` [s] is MuJoCo's; ``step(command, dt)``
    runs as many of them as fit in ``dt``. Masses [kg]. ``mru`` (an :class:`~dhkit.sea.mru.MRUSpec`, a
    preset name or ``KEY=VALUE`` text, see :mod:`dhkit.sea.mru`): the vessel is reported through that sensor
    model (:meth:`mru`, :meth:`mru_samples`); None: the true pose at each call.
    """

    def __init__(self, robot, *, vessel=None, timestep: float = DEFAULT_TIMESTEP, hook_mass: float = 500.0,
                 payload_mass: float = 0.0, q0=None, q_sub0=None, swing_damping: float = 0.0, mru=None):
        if not (np.isfinite(timestep) and 0 < timestep <= 0.02):
            raise InvalidParameterError(f"timestep must be in (0, 0.02] s, got {timestep}")
        for name, value in (("hook_mass", hook_mass), ("payload_mass", payload_mass)):
            if not (np.isfinite(value) and value >= 0):
                raise InvalidParameterError(f"{name} must be >= 0 kg, got {value}")
        if not hook_mass > 0:
            raise InvalidParameterError("hook_mass must be > 0 kg: the rope needs something to hang")
        mujoco = _mujoco()
        self._mj = mujoco
        self.robot = robot
        self.vessel_motion = vessel if robot.mount is not None else None
        self.spec = build_mjcf(robot, timestep=timestep, hook_mass=hook_mass, payload_mass=payload_mass,
                               swing_damping=swing_damping)
        self.model = mujoco.MjModel.from_xml_string(self.spec.xml)
        self.data = mujoco.MjData(self.model)
        self.timestep = float(timestep)
        self.t = 0.0
        m = self.model

        def adr(names, table):
            return np.array([table(m.joint(nm).id) for nm in names], dtype=int)

        self._qadr = lambda names: adr(names, lambda j: m.jnt_qposadr[j])
        self._vadr = lambda names: adr(names, lambda j: m.jnt_dofadr[j])
        spec = self.spec
        self._arm_q, self._arm_v = self._qadr(spec.arm_joints), self._vadr(spec.arm_joints)
        self._sub_q, self._sub_v = self._qadr(spec.sub_joints), self._vadr(spec.sub_joints)
        self._hang_q, self._hang_v = self._qadr(spec.hang_joints), self._vadr(spec.hang_joints)
        self._swing_q, self._swing_v = self._qadr(spec.swing_joints), self._vadr(spec.swing_joints)
        self._ves_q, self._ves_v = self._qadr(spec.vessel_joints), self._vadr(spec.vessel_joints)
        self._servo_v = self._vadr(spec.servo_joints)
        self._armature = np.array([VESSEL_INERTIA if nm in spec.vessel_joints else DRIVE_INERTIA
                                   for nm in spec.servo_joints])
        self._tool_site = m.site("linktool").id
        self._mount_site = m.site("mount").id
        sub = robot.end_effector
        self._hook_site = m.site("subtool").id if sub is not None else None
        self._attach_site = None
        if spec.hang_joints:
            self._attach_site = (m.site("linktool").id if sub.attach == "tool"
                                 else m.site(f"linkframe{1 + robot.joint_names.index(sub.attach)}").id)
            self._hang_rot = robot.base[:3, :3]
        q0 = robot.home if q0 is None else robot.check_q(q0)
        self._arm = ServoReference(q0, robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit)
        self._sub = None
        if sub is not None:
            q_sub0 = sub.home if q_sub0 is None else np.asarray(q_sub0, dtype=float)
            self._sub = ServoReference(q_sub0, sub.lower, sub.upper, sub.velocity_limit, sub.acceleration_limit)
        self._hang_ref = np.zeros(3)
        self._hang_vel = np.zeros(3)
        self._place_initial()
        self.mru_model = _mru_model(mru) if self.spec.vessel_joints else None
        self._truth: list = []  # (t, pose (6,), velocity (6,)) per physics step, for the MRU's samples
        if self.mru_model is not None:
            self._record_truth()
            self._feed_mru()

    # ---- set-up ----------------------------------------------------------------------------------
    def _vessel_ref(self, t: float):
        if self.vessel_motion is None:
            return np.zeros(6), np.zeros(6), np.zeros(6)
        pose, vel, acc = self.vessel_motion.at(t)
        # MuJoCo's vessel joints are ordered surge, sway, heave, yaw, pitch, roll
        order = [0, 1, 2, 5, 4, 3]
        return np.asarray(pose)[order], np.asarray(vel)[order], np.asarray(acc)[order]

    def _place_initial(self) -> None:
        d = self.data
        d.qpos[self._arm_q] = self._arm.q
        if self._sub is not None:
            d.qpos[self._sub_q] = self._sub.q
        if self.spec.vessel_joints:
            pose, vel, _ = self._vessel_ref(0.0)
            d.qpos[self._ves_q], d.qvel[self._ves_v] = pose, vel
        self._mj.mj_kinematics(self.model, d)
        if self.spec.hang_joints:
            self._hang_ref = self._attachment()
            d.qpos[self._hang_q] = self._hang_ref
            self._mj.mj_kinematics(self.model, d)
        self._set_controls()
        self._mj.mj_forward(self.model, d)

    def _attachment(self) -> np.ndarray:
        """The rope's top in the hang frame (the mount frame turned by the base's rotation)."""
        d = self.data
        r_mount = d.site_xmat[self._mount_site].reshape(3, 3)
        p = r_mount.T @ (d.site_xpos[self._attach_site] - d.site_xpos[self._mount_site])
        return self._hang_rot.T @ p

    def _set_controls(self, arm=None, sub=None) -> None:
        """Servo set points for the step from t to t + h: positions at t (``arm``/``sub`` ``(q, None)``, default
        the references'), velocities at t + h (MuJoCo's implicit damping acts on the end-of-step velocity),
        the acceleration over the step as feed-forward; so a servo that is on its reference stays on it."""
        d, spec = self.data, self.spec
        arm = arm if arm is not None else (self._arm.q, None)
        refs_q, refs_v, refs_a = [], [], []
        if spec.vessel_joints:
            vq, vv, va = self._vessel_ref(self.t)
            refs_q.append(vq), refs_v.append(vv + va * self.timestep), refs_a.append(va)
        refs_q.append(arm[0]), refs_v.append(self._arm.v), refs_a.append(self._arm.a)
        if spec.hang_joints:
            refs_q.append(self._hang_ref), refs_v.append(self._hang_vel), refs_a.append(np.zeros(3))
        if self._sub is not None:
            sub = sub if sub is not None else (self._sub.q, None)
            refs_q.append(sub[0]), refs_v.append(self._sub.v), refs_a.append(self._sub.a)
        k = len(spec.servo_joints)
        d.ctrl[:k] = np.concatenate(refs_q)
        d.ctrl[k:] = np.concatenate(refs_v)
        # acceleration feed-forward on the drive's inertia, plus the bias (gravity on what it carries)
        d.qfrc_applied[self._servo_v] = self._armature * np.concatenate(refs_a) + d.qfrc_bias[self._servo_v]

    # ---- the SimulatedActuators interface --------------------------------------------------------
    @property
    def theta(self) -> np.ndarray:
        """Actual arm joints ``(n,)`` read from the simulation."""
        return self.data.qpos[self._arm_q].copy()

    @property
    def thetadot(self) -> np.ndarray:
        return self.data.qvel[self._arm_v].copy()

    @property
    def theta_sub(self) -> np.ndarray | None:
        return None if self._sub is None else self.data.qpos[self._sub_q].copy()

    @property
    def thetadot_sub(self) -> np.ndarray | None:
        return None if self._sub is None else self.data.qvel[self._sub_v].copy()

    def _to_robot(self, p_earth: np.ndarray) -> np.ndarray:
        d = self.data
        r_mount = d.site_xmat[self._mount_site].reshape(3, 3)
        return r_mount.T @ (p_earth - d.site_xpos[self._mount_site])

    def tool_position(self) -> np.ndarray:
        """The arm's tool point ``(3,)`` [m] in the robot frame (``Robot.fk``'s frame)."""
        return self._to_robot(self.data.site_xpos[self._tool_site])

    def hook_position(self) -> np.ndarray | None:
        """The sub-chain's tool point (the crane's hook) ``(3,)`` [m] in the robot frame, or ``None``."""
        if self._hook_site is None:
            return None
        return self._to_robot(self.data.site_xpos[self._hook_site])

    def step(self, command, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``dt`` [s] following ``command`` (a Command, or None to keep the last one)."""
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidParameterError(f"dt must be a finite value > 0 s, got {dt}")
        if command is not None:
            # the command's q is where to be one tick (its own dt) from now, moving at its qdot
            span = float(getattr(command, "dt", dt))
            self._arm.command(command.q, command.qdot, span)
            if self._sub is not None and command.q_sub is not None:
                self._sub.command(command.q_sub, command.qdot_sub, span)
        self.advance(dt)
        return self.theta, self.thetadot

    # ---- physics ---------------------------------------------------------------------------------
    def advance(self, duration: float) -> None:
        """Run MuJoCo for ``duration`` [s] (rounded to whole timesteps, at least one)."""
        h = self.timestep
        for _ in range(max(1, int(round(duration / h)))):
            # PD set points for the state's own time t and the reference's acceleration over [t, t + h]:
            # the reference and MuJoCo integrate the same way (semi-implicit Euler), so they stay together
            arm = (self._arm.q, None)
            sub = (self._sub.q, None) if self._sub is not None else None
            self._arm.advance(h)
            if self._sub is not None:
                self._sub.advance(h)
            self._set_controls(arm, sub)
            self._mj.mj_step(self.model, self.data)
            self.t += h
            if self.mru_model is not None:
                self._record_truth()
            if self.spec.hang_joints:
                new = self._attachment()
                self._hang_vel = (new - self._hang_ref) / h
                self._hang_ref = new
        self._mj.mj_forward(self.model, self.data)  # positions and velocities of the state just reached
        self._check_finite()
        if self.mru_model is not None:
            self._feed_mru()

    _UNSTABLE = (("mjWARN_BADQACC", "acceleration", "DOF"), ("mjWARN_BADQVEL", "velocity", "DOF"),
                 ("mjWARN_BADQPOS", "position", "DOF"), ("mjWARN_BADCTRL", "control", "actuator"))

    def _check_finite(self) -> None:
        """Stop a diverging simulation with one line naming the cause. MuJoCo, on a non-finite or huge
        state, warns and resets the model to its initial state (the robot would jump there and run on as if
        nothing happened), so its warning counters are checked as well as the state itself."""
        d, m, mj = self.data, self.model, self._mj
        for key, what, kind in self._UNSTABLE:
            stat = d.warning[int(getattr(mj.mjtWarning, key))]
            if stat.number:
                i = int(stat.lastinfo)
                name = self._dof_name(i) if kind == "DOF" else (m.actuator(i).name if 0 <= i < m.nu else str(i))
                raise SimulationError(f"the MuJoCo plant diverged near t = {self.t:.3f} s: a non-finite or huge "
                                      f"{what} at {kind} {i} ({name}); the simulation is unstable")
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            bad = int(np.flatnonzero(~np.isfinite(np.concatenate([d.qvel, d.qpos[:m.nv]])))[0] % m.nv)
            raise SimulationError(f"the MuJoCo plant diverged near t = {self.t:.3f} s: a non-finite state at "
                                  f"DOF {bad} ({self._dof_name(bad)})")

    def _dof_name(self, i: int) -> str:
        m = self.model
        return m.joint(int(m.dof_jntid[i])).name if 0 <= i < m.nv else "?"

    def vessel_state(self) -> VesselState:
        """The vessel's true pose and velocity at its centre of motion, read from the simulation now."""
        if not self.spec.vessel_joints:
            return VesselState(self.t, np.zeros(6), np.zeros(6))
        order = [0, 1, 2, 5, 4, 3]  # back to surge, sway, heave, roll, pitch, yaw
        q = self.data.qpos[self._ves_q][order]
        v = self.data.qvel[self._ves_v][order]
        return VesselState(self.t, q.copy(), v.copy())

    # ---- the MRU: what the controller is told about the vessel ------------------------------------
    def mru(self) -> VesselState:
        """The MRU's latest output: without an MRU model (``mru=None``) the true pose now; with one the last
        sample that has left the sensor (its ``t`` the sensor's time stamp, ``latency`` its age now)."""
        if self.mru_model is None:
            return self.vessel_state()
        samples = self._mru_out
        if samples:
            return samples[-1]
        last = self.mru_model.last
        return last if last is not None else self.vessel_state()

    def mru_samples(self) -> list[VesselState]:
        """Every MRU output since the last call, oldest first (what a 100-200 Hz unit streams between two
        control ticks); without an MRU model the true pose now."""
        if self.mru_model is None:
            return [self.vessel_state()]
        out, self._mru_out = self._mru_out, []
        return out

    def _record_truth(self) -> None:
        d = self.data  # MuJoCo's order (surge, sway, heave, yaw, pitch, roll): reordered once per batch
        self._truth.append((self.t, d.qpos[self._ves_q], d.qvel[self._ves_v]))

    def _feed_mru(self) -> None:
        """Sample the recorded truth at the sensor's own times (linear between physics steps) and collect
        what has left the sensor by now."""
        model, rec = self.mru_model, self._truth
        t = model.sample_times(self.t)
        if t.size:
            order = [0, 1, 2, 5, 4, 3]
            times = np.array([r[0] for r in rec])
            pose = np.array([r[1] for r in rec])[:, order]
            vel = np.array([r[2] for r in rec])[:, order]
            t = t[t <= times[-1] + 1e-9]
            if times.size == 1:
                at_p, at_v = np.repeat(pose, t.size, 0), np.repeat(vel, t.size, 0)
            else:
                at_p = np.stack([np.interp(t, times, pose[:, j]) for j in range(6)], -1)
                at_v = np.stack([np.interp(t, times, vel[:, j]) for j in range(6)], -1)
            model.observe(t, at_p, at_v)
        self._truth = rec[-1:]
        self._mru_out = (getattr(self, "_mru_out", []) + model.output(self.t))[-MRU_KEEP:]

    def state(self) -> PlantState:
        d = self.data
        hook = hook_vel = swing = swing_rate = swing_angle = rope = None
        if self._hook_site is not None:
            hook = d.site_xpos[self._hook_site].copy()
            vel = np.zeros(6)
            self._mj.mj_objectVelocity(self.model, d, self._mj.mjtObj.mjOBJ_SITE, self._hook_site, vel, 0)
            hook_vel = vel[3:].copy()
            rope = float(d.qpos[self._sub_q][0])
        if self.spec.swing_joints:
            swing = d.qpos[self._swing_q].copy()
            swing_rate = d.qvel[self._swing_v].copy()
            top = d.site_xpos[self._attach_site]
            down = top - hook
            swing_angle = float(np.arctan2(np.hypot(down[0], down[1]), down[2]))
        return PlantState(
            t=self.t, theta=self.theta, thetadot=self.thetadot, theta_sub=self.theta_sub,
            thetadot_sub=self.thetadot_sub, tip=d.site_xpos[self._tool_site].copy(), hook=hook,
            hook_velocity=hook_vel, swing=swing, swing_rate=swing_rate, swing_angle=swing_angle,
            rope_length=rope, vessel=self.vessel_state(),
        )

    def set_swing(self, angles, rates=(0.0, 0.0)) -> None:
        """Start the hook at swing ``angles`` ``(2,)`` [rad] with ``rates`` [rad/s] (tests, scenarios)."""
        if not self.spec.swing_joints:
            raise InvalidParameterError(f"robot '{self.robot.name}' has no hanging hook")
        self.data.qpos[self._swing_q] = angles
        self.data.qvel[self._swing_v] = rates
        self._mj.mj_forward(self.model, self.data)
