"""FMUs built once per test session (FMU builds are slow): the knuckle's case and a third-party vessel."""

from __future__ import annotations

import functools
import tempfile
import textwrap
from pathlib import Path

from dhkit.model.robot import load_robot

SHIP_NAMES = {"surge": "ship.x", "sway": "ship.y", "heave": "ship.z", "roll": "ship.phi", "pitch": "ship.theta",
              "yaw": "ship.psi"}


@functools.cache
def workdir() -> Path:
    return Path(tempfile.mkdtemp(prefix="dhkit_fmi_tests_"))


@functools.cache
def knuckle_case() -> Path:
    """examples/osp's case for the knuckle, its FMUs built (vessel, plant, controller, input)."""
    from dhkit.fmi.osp import build_case_fmus, system_structure

    folder = workdir() / "osp"
    folder.mkdir()
    robot = load_robot("knuckle")
    build_case_fmus(folder, robot)
    (folder / "OspSystemStructure.xml").write_text(system_structure(robot))
    return folder


SHIP_SCRIPT = '''
"""A vessel model as another supplier might write it: other names, rates ('_dot') and accelerations."""
import math
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

NAMES = {names!r}


class ShipMotion(Fmi2Slave):
    description = "a third-party vessel motion FMU (test)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.hs, self.seed = 2.5, 1
        self.register_variable(Real("hs", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    start=2.5))
        self.register_variable(Integer("seed", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed, start=1))
        self.values = {{}}
        for dof, name in NAMES.items():
            for suffix in ("", "_dot", "_ddot"):
                self.values[name + suffix] = 0.0
                self.register_variable(Real(name + suffix, causality=Fmi2Causality.output,
                                            getter=lambda n=name + suffix: self.values[n]))
        self.motion = None

    def exit_initialization_mode(self):
        from dhkit.sea.spectrum import SeaState, wave_components
        from dhkit.sea.vessel import VesselMotion

        self.motion = VesselMotion(wave_components(SeaState(self.hs, 9.0, heading=math.radians(150)), self.seed))
        self._publish(0.0)

    def _publish(self, t):
        pose, vel, acc = self.motion.at(t)
        for k, name in enumerate(NAMES.values()):
            self.values[name], self.values[name + "_dot"], self.values[name + "_ddot"] = pose[k], vel[k], acc[k]

    def do_step(self, t, h):
        self._publish(t + h)
        return True
'''


@functools.cache
def ship_fmu() -> Path:
    """A vessel FMU written with pythonfmu alone (not dhkit fmu): names ship.z, ship.z_dot, ... no units."""
    from pythonfmu import FmuBuilder

    src = workdir() / "ship_src"
    src.mkdir()
    script = src / "ship_motion.py"
    script.write_text(textwrap.dedent(SHIP_SCRIPT.format(names=SHIP_NAMES)))
    return Path(FmuBuilder.build_FMU(script, dest=workdir() / "ShipMotion.fmu"))


def ship_map() -> str:
    pairs = [f"{d}:{n}" for d, n in SHIP_NAMES.items()]
    pairs += [f"{d}_rate:{n}_dot" for d, n in SHIP_NAMES.items()] + [f"{d}_acc:{n}_ddot" for d, n in SHIP_NAMES.items()]
    return ";".join(pairs)
