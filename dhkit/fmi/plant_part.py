"""The plant FMU's model: dhkit.sim's MuJoCo plant behind FMI variables (joint commands in, sensors out).

The vessel under a mounted robot moves either with the plant's own sea (``vessel.source = internal``:
the ``sea.*`` parameters, dhkit's JONSWAP sea and box-hull RAOs; ``sea.hs = 0`` is calm water) or with
the ``vessel.*`` inputs (``vessel.source = inputs``: pose, rates and accelerations at each communication
point, extrapolated to second order over the step, as a vessel FMU sends them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dhkit.errors import InvalidParameterError
from dhkit.fmi.variables import DOFS, Var, joint_unit, real, sea_parameters, vessel_vars
from dhkit.sim.mjcf import DEFAULT_TIMESTEP

STARTS = ("q0", "off", "tip", "tip+winch")
DEFAULT_HOOK_MASS = 500.0  # [kg] MujocoPlant's
SOURCES = ("internal", "inputs")


@dataclass(frozen=True)
class JointCommand:
    """What the plant follows over one step: arm ``q``/``qdot`` ``(n,)``, sub-chain ``(m,)`` or None."""

    q: np.ndarray
    qdot: np.ndarray
    q_sub: np.ndarray | None
    qdot_sub: np.ndarray | None
    dt: float


class SampledMotion:
    """A vessel known at sample times: ``at(t)`` extrapolates the last sample to second order."""

    def __init__(self):
        self.t0, self.pose, self.vel, self.acc = 0.0, np.zeros(6), np.zeros(6), np.zeros(6)

    def sample(self, t: float, pose, vel, acc) -> None:
        self.t0 = float(t)
        self.pose, self.vel, self.acc = (np.asarray(a, dtype=float) for a in (pose, vel, acc))

    def at(self, t: float):
        s = float(t) - self.t0
        return self.pose + self.vel * s + 0.5 * self.acc * s * s, self.vel + self.acc * s, self.acc.copy()


def joint_groups(robot):
    """``[(group, names, prismatic flags, home)]`` for the arm and, with one, the sub-chain."""
    groups = [("arm", robot.joint_names, [not r for r in robot.revolute], robot.home)]
    sub = robot.end_effector
    if sub is not None:
        groups.append(("sub", sub.joint_names, [not r for r in sub.revolute], sub.home))
    return groups


def plant_variables(robot) -> list[Var]:
    out: list[Var] = []
    for group, names, prismatic, home in joint_groups(robot):
        for i, (nm, pr, h) in enumerate(zip(names, prismatic, home), start=1):
            out.append(real(f"{group}.q_cmd[{i}]", "input", h, joint_unit(pr), f"commanded position of joint {nm}"))
            out.append(real(f"{group}.qdot_cmd[{i}]", "input", 0.0, joint_unit(pr, 1),
                            f"commanded velocity of joint {nm} (feed-forward)"))
    out.append(Var("cmd.active", "Boolean", "input", False, None,
                   "true when the joint commands are valid (false: hold the start pose)"))
    if robot.mount is not None:
        out += vessel_vars("input", acceleration=True, what="vessel motion (vessel.source = inputs)")
    for group, names, prismatic, home in joint_groups(robot):
        for i, (nm, pr, h) in enumerate(zip(names, prismatic, home), start=1):
            out.append(real(f"{group}.q0[{i}]", "parameter", h, joint_unit(pr), f"start position of joint {nm} "
                            "(start = q0)"))
    out.append(Var("start", "String", "parameter", "q0", None,
                   "the start pose: q0 (the q0 parameters), or off, tip, tip+winch: as dhkit sea-report starts "
                   "with that compensation (the tip at the mapping's centre)"))
    out.append(real("plant.timestep", "parameter", DEFAULT_TIMESTEP, "s", "MuJoCo's time step"))
    out.append(real("hook.mass", "parameter", DEFAULT_HOOK_MASS, "kg", "mass of the hook"))
    if robot.mount is not None:
        out.append(Var("vessel.source", "String", "parameter", "internal", None,
                       "internal: the plant's own sea (sea.* parameters); inputs: the vessel.* inputs"))
        out += sea_parameters()
    for group, names, prismatic, _ in joint_groups(robot):
        for i, (nm, pr) in enumerate(zip(names, prismatic), start=1):
            out.append(real(f"{group}.q[{i}]", "output", 0.0, joint_unit(pr), f"measured position of joint {nm}"))
            out.append(real(f"{group}.qdot[{i}]", "output", 0.0, joint_unit(pr, 1), f"measured velocity of {nm}"))
    for axis in "xyz":
        out.append(real(f"tip.{axis}", "output", 0.0, "m", f"the arm's tool point, earth frame {axis}"))
    if robot.end_effector is not None:
        for axis in "xyz":
            out.append(real(f"hook.{axis}", "output", 0.0, "m", f"the hook (sub-chain tool), earth frame {axis}"))
        for axis in "xyz":
            out.append(real(f"hook.v{axis}", "output", 0.0, "m/s", f"the hook's velocity, earth frame {axis}"))
        out.append(real("rope.length", "output", 0.0, "m", "the winch joint (rope length)"))
    if robot.end_effector is not None and robot.end_effector.orientation == "world":
        for i, about in ((1, "x"), (2, "y")):
            out.append(real(f"hook.swing[{i}]", "output", 0.0, "rad", f"swing hinge about the base's {about}"))
            out.append(real(f"hook.swing_rate[{i}]", "output", 0.0, "rad/s", f"rate of swing hinge {i}"))
        out.append(real("hook.swing_angle", "output", 0.0, "rad", "the rope's angle from the earth vertical"))
    out.append(real("mru.t", "output", 0.0, "s", "time of the MRU measurement"))
    out += vessel_vars("output", acceleration=False, what="the vessel at the MRU (read from the simulation)",
                       prefix="mru")
    return out


class PlantModel:
    """The plant part: ``values`` holds every variable; ``initialize()`` then ``step(t, h)``."""

    part = "plant"
    lazy = True  # the start pose depends on the vessel's pose at t = 0 (an input)

    def __init__(self, robot):
        self.robot = robot
        self.variables = plant_variables(robot)
        self.values = {v.name: v.start for v in self.variables}
        self.plant = None
        self._sampled = SampledMotion()

    def _vector(self, fmt: str, n: int) -> np.ndarray:
        return np.array([self.values[fmt.format(i)] for i in range(1, n + 1)], dtype=float)

    def _vessel_inputs(self):
        v = self.values
        return ([v[f"vessel.{d}"] for d in DOFS], [v[f"vessel.{d}_rate"] for d in DOFS],
                [v[f"vessel.{d}_acc"] for d in DOFS])

    def _motion(self):
        if self.robot.mount is None:
            return None
        source = self.values["vessel.source"]
        if source not in SOURCES:
            raise InvalidParameterError(f"vessel.source '{source}' is not one of {', '.join(SOURCES)}")
        if source == "inputs":
            self._sampled.sample(0.0, *self._vessel_inputs())
            return self._sampled
        from dhkit.fmi.vessel_part import motion_from

        return motion_from(self.values)

    def initialize(self) -> None:
        from dhkit.sim.plant import MujocoPlant

        robot, v = self.robot, self.values
        start = v["start"]
        if start not in STARTS:
            raise InvalidParameterError(f"start '{start}' is not one of {', '.join(STARTS)}")
        motion = self._motion()
        sub = robot.end_effector
        q0 = self._vector("arm.q0[{}]", robot.n)
        q_sub0 = self._vector("sub.q0[{}]", sub.n) if sub is not None else None
        if start != "q0":
            from dhkit.control.controller import Controller
            from dhkit.reports.sea import starting_pose
            from dhkit.sea.vessel import VesselState

            pose, vel, _ = motion.at(0.0) if motion is not None else (np.zeros(6), np.zeros(6), None)
            q0, q_sub0, _ = starting_pose(robot, Controller(robot, "dls"), start, VesselState(0.0, pose, vel))
        self.plant = MujocoPlant(robot, vessel=motion, q0=q0, q_sub0=q_sub0, timestep=v["plant.timestep"],
                                 hook_mass=v["hook.mass"])
        self._publish()

    def step(self, t: float, h: float) -> None:
        robot, v = self.robot, self.values
        if robot.mount is not None and v["vessel.source"] == "inputs":
            self._sampled.sample(t, *self._vessel_inputs())
        command = None
        if v["cmd.active"]:
            sub = robot.end_effector
            command = JointCommand(
                q=self._vector("arm.q_cmd[{}]", robot.n), qdot=self._vector("arm.qdot_cmd[{}]", robot.n),
                q_sub=self._vector("sub.q_cmd[{}]", sub.n) if sub is not None else None,
                qdot_sub=self._vector("sub.qdot_cmd[{}]", sub.n) if sub is not None else None, dt=h)
        self.plant.step(command, h)
        self._publish()

    def _publish(self) -> None:
        st, v = self.plant.state(), self.values
        for group, q, qdot in (("arm", st.theta, st.thetadot), ("sub", st.theta_sub, st.thetadot_sub)):
            if q is None:
                continue
            for i in range(q.size):
                v[f"{group}.q[{i + 1}]"], v[f"{group}.qdot[{i + 1}]"] = float(q[i]), float(qdot[i])
        for k, axis in enumerate("xyz"):
            v[f"tip.{axis}"] = float(st.tip[k])
            if st.hook is not None:
                v[f"hook.{axis}"], v[f"hook.v{axis}"] = float(st.hook[k]), float(st.hook_velocity[k])
        if st.rope_length is not None:
            v["rope.length"] = st.rope_length
        if st.swing is not None:
            for i in range(2):
                v[f"hook.swing[{i + 1}]"], v[f"hook.swing_rate[{i + 1}]"] = float(st.swing[i]), float(st.swing_rate[i])
            v["hook.swing_angle"] = st.swing_angle
        v["mru.t"] = st.vessel.t
        for k, d in enumerate(DOFS):
            v[f"mru.{d}"], v[f"mru.{d}_rate"] = float(st.vessel.pose[k]), float(st.vessel.velocity[k])
