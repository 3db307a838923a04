"""The scripted-input FMU's model: a dhkit.devices.script path (or a neutral stick) as input axes."""

from __future__ import annotations

from dhkit.errors import InvalidParameterError
from dhkit.fmi.variables import Var, real

AXES = 6
BUTTONS = 2
PATHS = ("neutral", "circle", "line", "figure8")


def input_variables() -> list[Var]:
    out = [Var("path", "String", "parameter", "neutral", None,
               "neutral (a released stick), circle, line or figure8 (dhkit input --device script)"),
           real("radius", "parameter", 0.25, "1", "the path's radius in input units"),
           real("period", "parameter", 8.0, "s", "the path's period"),
           Var("mode", "String", "parameter", "position", None, "position or velocity: which input the path is")]
    out += [real(f"input.axis[{i}]", "output", 0.0, "1", f"input axis {i} in [-1, 1]") for i in range(1, AXES + 1)]
    out += [Var(f"input.button[{i}]", "Boolean", "output", False, None, f"input button {i}")
            for i in range(1, BUTTONS + 1)]
    return out


class InputModel:
    """The input part: the path's axes at each communication point."""

    part = "input"

    def __init__(self, robot=None):
        self.variables = input_variables()
        self.values = {v.name: v.start for v in self.variables}
        self.path = None

    def initialize(self) -> None:
        from dhkit.devices.script import ScriptedPath

        kind = self.values["path"]
        if kind not in PATHS:
            raise InvalidParameterError(f"path '{kind}' is not one of {', '.join(PATHS)}")
        self.path = None if kind == "neutral" else ScriptedPath(kind, radius=self.values["radius"],
                                                                period=self.values["period"],
                                                                mode=self.values["mode"])
        self._publish(0.0)

    def step(self, t: float, h: float) -> None:
        self._publish(t + h)

    def _publish(self, t: float) -> None:
        if self.path is None:
            return
        axes = self.path.axes(t)
        for i, a in enumerate(axes[:AXES], start=1):
            self.values[f"input.axis[{i}]"] = float(a)
