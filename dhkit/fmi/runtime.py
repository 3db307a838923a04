"""Inside a running FMU: the part's model attached to the pythonfmu slave (variables, init, steps).

The slave script that ``dhkit fmu`` packs (:data:`SLAVE_SCRIPT`) imports this module when the FMU is
instantiated; a Python without dhkit fails there, with a message that says so.
"""

from __future__ import annotations

import json
from pathlib import Path

CONFIG = "dhkit_fmu.json"
ROBOT_FILE = "robot.xml"


def model_for(part: str, robot):
    """The model of ``part`` (plant, controller, vessel, input) for ``robot`` (None for vessel and input)."""
    if part == "plant":
        from dhkit.fmi.plant_part import PlantModel as cls
    elif part == "controller":
        from dhkit.fmi.controller_part import ControllerModel as cls
    elif part == "vessel":
        from dhkit.fmi.vessel_part import VesselModel as cls
    elif part == "input":
        from dhkit.fmi.input_part import InputModel as cls
    else:
        from dhkit.errors import InvalidParameterError

        raise InvalidParameterError(f"part '{part}' is not one of plant, controller, vessel, input")
    return cls(robot)


def load_model(resources: str | Path):
    """The model an FMU's ``resources`` folder describes (its config and robot file)."""
    res = Path(resources)
    config = json.loads((res / CONFIG).read_text())
    robot = None
    if config.get("robot"):
        from dhkit import load_robot

        robot = load_robot(str(res / config["robot"]))
    return model_for(config["part"], robot)


class Runner:
    """A part's model as the slave drives it. Until the first step, a part whose outputs at t = 0 depend on
    its inputs (``model.lazy``: the plant's start pose on the vessel's pose, the vessel's motion on the sea)
    is (re)started when an output is read after an input or parameter changed, so a master that passes
    values around in initialisation mode (libcosim does) sees consistent start values."""

    def __init__(self, model):
        self.model = model
        self.values = model.values
        self.lazy = bool(getattr(model, "lazy", False))
        self.dirty, self.started, self.initialized = True, False, False

    def set(self, name: str, value) -> None:
        if not self.started and self.values.get(name) != value:
            self.dirty = True
        self.values[name] = value

    def get(self, name: str):
        if self.lazy and self.dirty and not self.started:
            self._initialize()
        return self.values[name]

    def _initialize(self) -> None:
        self.dirty = False
        self.model.initialize()
        self.initialized = True

    def exit_initialization(self) -> None:
        if self.dirty or not self.initialized:
            self._initialize()

    def step(self, t: float, h: float) -> None:
        self.started = True
        self.model.step(t, h)


def attach(slave) -> None:
    """Register the model's variables on ``slave`` (a pythonfmu ``Fmi2Slave``) and keep its runner on it."""
    from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real, String

    kinds = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
    casts = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
    runner = Runner(load_model(slave.resources))
    for var in runner.model.variables:
        cast = casts[var.kind]

        def getter(name=var.name):
            return runner.get(name)

        def setter(value, name=var.name, cast=cast):
            runner.set(name, cast(value))

        slave.register_variable(kinds[var.kind](
            var.name, causality=getattr(Fmi2Causality, var.causality),
            variability=getattr(Fmi2Variability, var.variability), start=var.start, getter=getter,
            setter=setter, description=var.description))
    slave.dhkit_runner = runner


SLAVE_SCRIPT = '''"""dhkit's {part} as an FMI 2.0 co-simulation slave, written by `dhkit fmu` with pythonfmu.

The model is dhkit's own Python code: the machine that runs this FMU needs a Python with dhkit
installed (pip install "dhkit[fmi]"), the same Python that pythonfmu's binary loads.
"""

from pythonfmu import Fmi2Slave

NEEDS = ("this FMU runs dhkit's Python code: it needs a Python with dhkit installed "
         "(pip install 'dhkit[fmi]')")


class {cls}(Fmi2Slave):
    description = {description!r}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        try:
            from dhkit.fmi.runtime import attach
        except ImportError as exc:
            raise RuntimeError(NEEDS + f"; import failed: {{exc}}") from None
        attach(self)

    def exit_initialization_mode(self):
        self.dhkit_runner.exit_initialization()

    def do_step(self, current_time, step_size):
        self.dhkit_runner.step(current_time, step_size)
        return True
'''
