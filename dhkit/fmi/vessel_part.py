"""The vessel FMU's model: dhkit's own sea (JONSWAP record, box-hull RAOs) as six motions over time."""

from __future__ import annotations

from dhkit.fmi.variables import DOFS, Var, sea_parameters, vessel_vars


def motion_from(values: dict):
    """The vessel motion of the ``sea.*`` parameters (None in calm water, ``sea.hs = 0``)."""
    from dhkit.sea.spectrum import SeaState, wave_components
    from dhkit.sea.vessel import VesselMotion

    if values["sea.hs"] == 0.0:
        return None
    sea = SeaState(values["sea.hs"], values["sea.tp"], gamma=values["sea.gamma"], heading=values["sea.heading"])
    return VesselMotion(wave_components(sea, int(values["sea.seed"])))


def vessel_variables() -> list[Var]:
    return sea_parameters(hs=2.5) + vessel_vars("output", acceleration=True, what="vessel motion at its centre")


class VesselModel:
    """The vessel part: outputs the motion at the end of each step (at t = 0 after initialisation)."""

    part = "vessel"
    lazy = True  # the motion at t = 0 depends on the sea parameters

    def __init__(self, robot=None):
        self.variables = vessel_variables()
        self.values = {v.name: v.start for v in self.variables}
        self.motion = None

    def initialize(self) -> None:
        self.motion = motion_from(self.values)
        self._publish(0.0)

    def step(self, t: float, h: float) -> None:
        self._publish(t + h)

    def _publish(self, t: float) -> None:
        if self.motion is None:
            return
        pose, vel, acc = self.motion.at(t)
        for k, d in enumerate(DOFS):
            self.values[f"vessel.{d}"] = float(pose[k])
            self.values[f"vessel.{d}_rate"] = float(vel[k])
            self.values[f"vessel.{d}_acc"] = float(acc[k])
