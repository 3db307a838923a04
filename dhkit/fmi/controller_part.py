"""The controller FMU's model: dhkit.control's Controller (mapping, mode, solver, compensation, anti-sway,
keep-out zones, the branch guard) behind FMI variables: input axes and the plant's sensors in, joint
commands and flags out. It starts as ``dhkit sea-report`` does (:func:`dhkit.reports.sea.starting_pose`)
and syncs to the measured joints on its first step."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np

from dhkit.errors import InvalidParameterError
from dhkit.fmi.input_part import AXES, BUTTONS
from dhkit.fmi.plant_part import joint_groups
from dhkit.fmi.variables import DOFS, Var, joint_unit, real, vessel_vars

FRAMES = ("earth", "vessel")


def controller_variables(robot) -> list[Var]:
    from dhkit.control.mapping import Mapping

    mapping = Mapping.for_robot(robot)
    out = [real(f"input.axis[{i}]", "input", 0.0, "1", f"input device axis {i} in [-1, 1]")
           for i in range(1, AXES + 1)]
    out += [Var(f"input.button[{i}]", "Boolean", "input", False, None, f"input device button {i}")
            for i in range(1, BUTTONS + 1)]
    groups = joint_groups(robot)
    for group, names, prismatic, home in groups:
        for i, (nm, pr, h) in enumerate(zip(names, prismatic, home), start=1):
            out.append(real(f"{group}.q[{i}]", "input", h, joint_unit(pr), f"measured position of joint {nm}"))
    if robot.mount is not None:
        out.append(real("mru.t", "input", 0.0, "s", "time of the MRU measurement"))
        out += vessel_vars("input", acceleration=False, what="the vessel as the MRU measures it", prefix="mru")
    hanging = robot.end_effector is not None and robot.end_effector.orientation == "world"
    if hanging:
        for i in (1, 2):
            out.append(real(f"hook.swing[{i}]", "input", 0.0, "rad", f"measured swing hinge {i} (anti-sway feedback)"))
            out.append(real(f"hook.swing_rate[{i}]", "input", 0.0, "rad/s", f"rate of swing hinge {i}"))
    out += [Var("solver", "String", "parameter", "dls", None, "mapping solver spec NAME[:KEY=VALUE,...]"),
            Var("mode", "String", "parameter", "position", None, "position or velocity mode"),
            Var("compensation", "String", "parameter", "tip+winch" if robot.mount is not None else "off", None,
                "vessel-motion compensation: off, tip or tip+winch"),
            Var("frame", "String", "parameter", "earth", None, "the operator commands in the earth or vessel frame"),
            Var("anti_sway", "String", "parameter", "off", None, "anti-sway: off, a shaper or feedback")]
    for k, axis in enumerate("xyz"):
        out.append(real(f"mapping.k_p[{k + 1}]", "parameter", mapping.k_p[k], "m", f"position scale, {axis}"))
    for k, axis in enumerate("xyz"):
        out.append(real(f"mapping.k_v[{k + 1}]", "parameter", mapping.k_v[k], "m/s", f"velocity scale, {axis}"))
    for k, axis in enumerate("xyz"):
        out.append(real(f"mapping.x_w[{k + 1}]", "parameter", mapping.x_w[k], "m", f"working centre, {axis}"))
    for group, names, prismatic, home in groups:
        for i, (nm, pr, h) in enumerate(zip(names, prismatic, home), start=1):
            out.append(real(f"{group}.q_cmd[{i}]", "output", h, joint_unit(pr), f"commanded position of {nm}"))
            out.append(real(f"{group}.qdot_cmd[{i}]", "output", 0.0, joint_unit(pr, 1), f"commanded velocity of {nm}"))
    out += [Var("cmd.active", "Boolean", "output", False, None, "true once the commands are valid"),
            Var("ctrl.hold", "Boolean", "output", False, None, "the arm holds (dead man, released stick, ...)"),
            Var("ctrl.keepout", "Boolean", "output", False, None, "the command was stopped at a keep-out zone"),
            Var("ctrl.branch_change", "Boolean", "output", False, None, "a change of IK branch is under way"),
            real("ctrl.error", "output", 0.0, "m", "the solver's position error |target - FK(q)|"),
            Var("ctrl.success", "Boolean", "output", False, None, "the solver reached its tolerance"),
            real("ctrl.saturation", "output", 0.0, "1",
                 "share of compensated ticks that reached a speed or acceleration limit"),
            Var("ctrl.stale_ticks", "Integer", "output", 0, None, "ticks compensated from a stale MRU")]
    return out


class ControllerModel:
    """The controller part: ``initialize()`` builds the Controller from the parameters, ``step`` runs a tick."""

    part = "controller"

    def __init__(self, robot):
        self.robot = robot
        self.variables = controller_variables(robot)
        self.values = {v.name: v.start for v in self.variables}
        self.ctrl = None
        self._synced = False
        self._branch = False

    def _vector(self, fmt: str, n: int) -> np.ndarray:
        return np.array([self.values[fmt.format(i)] for i in range(1, n + 1)], dtype=float)

    def _vessel(self):
        from dhkit.sea.vessel import VesselState

        v = self.values
        return VesselState(v["mru.t"], np.array([v[f"mru.{d}"] for d in DOFS]),
                           np.array([v[f"mru.{d}_rate"] for d in DOFS]))

    def initialize(self) -> None:
        from dhkit.control.compensation import Compensator
        from dhkit.control.controller import Controller
        from dhkit.control.mapping import Mapping
        from dhkit.solvers import make_solver
        from dhkit.solvers.spec import solver_spec

        robot, v = self.robot, self.values
        if v["frame"] not in FRAMES:
            raise InvalidParameterError(f"frame '{v['frame']}' is not one of {', '.join(FRAMES)}")
        name, params = solver_spec(v["solver"])
        mapping = Mapping.for_robot(robot)
        wanted = {k: self._vector(f"mapping.{k}[{{}}]", 3) for k in ("k_p", "k_v", "x_w")}
        if any(not np.array_equal(getattr(mapping, k), w) for k, w in wanted.items()):
            mapping = mapping.replace(**wanted)
        self.ctrl = Controller(robot, make_solver(name, robot, **params), mapping, mode=v["mode"])
        self.ctrl.solver.clock = time.thread_time  # co-simulated time: the budget is CPU, as in sea-report's run
        if robot.mount is not None:
            from dhkit.reports.sea import starting_pose

            compensation = v["compensation"] if v["frame"] == "earth" else "off"
            _, _, comp = starting_pose(robot, self.ctrl, compensation, self._vessel())
            if v["frame"] == "vessel":
                comp = Compensator(robot, "off", "vessel")
            self.ctrl.set_compensation(comp)
        elif v["compensation"] != "off":
            raise InvalidParameterError(f"compensation: robot '{robot.name}' has no <mount>; use off")
        if v["anti_sway"] != "off":
            from dhkit.control.shaping import AntiSway

            self.ctrl.set_anti_sway(AntiSway(v["anti_sway"], default_length=float(robot.end_effector.home[0])))

    def step(self, t: float, h: float) -> None:
        robot, v, ctrl = self.robot, self.values, self.ctrl
        sub = robot.end_effector
        theta = self._vector("arm.q[{}]", robot.n)
        theta_sub = self._vector("sub.q[{}]", sub.n) if sub is not None else None
        if not self._synced:
            ctrl.sync(theta, theta_sub)
            self._synced = True
        if robot.mount is not None:
            ctrl.receive_vessel(self._vessel())
        if ctrl.anti_sway is not None:
            from dhkit.control.shaping import SwingMeasurement

            st = SimpleNamespace(t=t, swing=self._vector("hook.swing[{}]", 2),
                                 swing_rate=self._vector("hook.swing_rate[{}]", 2),
                                 rope_length=None if theta_sub is None else float(theta_sub[0]))
            ctrl.receive_swing(SwingMeasurement.from_plant(st))
        from dhkit.control.mapping import ControlInput

        axes = self._vector("input.axis[{}]", AXES)
        s = ControlInput(axes=axes if ctrl.orientation else axes[:3],
                         buttons=tuple(bool(v[f"input.button[{i}]"]) for i in range(1, BUTTONS + 1)))
        cmd = ctrl.step(s, theta, h, theta_sub_a=theta_sub)
        for group, q, qdot in (("arm", cmd.q, cmd.qdot), ("sub", cmd.q_sub, cmd.qdot_sub)):
            if q is None:
                continue
            for i in range(q.size):
                v[f"{group}.q_cmd[{i + 1}]"], v[f"{group}.qdot_cmd[{i + 1}]"] = float(q[i]), float(qdot[i])
        if cmd.event is not None:
            self._branch = cmd.event == "branch_change"
        v["cmd.active"], v["ctrl.hold"], v["ctrl.keepout"] = True, bool(cmd.hold), cmd.keepout is not None
        v["ctrl.branch_change"] = self._branch or cmd.guard == "branch_change"
        v["ctrl.error"] = float(cmd.error) if cmd.error is not None else 0.0
        v["ctrl.success"] = bool(cmd.success)
        comp = ctrl.compensation
        if comp is not None:
            v["ctrl.saturation"], v["ctrl.stale_ticks"] = float(comp.saturation), int(comp.stale_ticks)
