"""The OSP case: an ``OspSystemStructure.xml`` wiring vessel -> plant <-> controller <- input, and its FMUs.

The file is generated from the same variable tables as the FMUs (:func:`connections`), so a wire can
only join variables that exist with the same unit. ``write_case`` writes the FMUs and the file into a
folder; ``dhkit cosim`` runs it (:mod:`dhkit.fmi.cosim`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from dhkit.fmi.build import build_fmu
from dhkit.fmi.controller_part import controller_variables
from dhkit.fmi.input_part import input_variables
from dhkit.fmi.plant_part import plant_variables
from dhkit.fmi.variables import DOFS
from dhkit.fmi.vessel_part import vessel_variables

OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
SYSTEM_FILE = "OspSystemStructure.xml"
SIMULATORS = ("vessel", "plant", "controller", "input")  # instance name = part = <part>.fmu


def connections(robot) -> list[tuple[str, str, str, str]]:
    """``(from simulator, output, to simulator, input)`` for every wire of the case."""
    plant = {v.name: v for v in plant_variables(robot)}
    ctrl = {v.name: v for v in controller_variables(robot)}
    out = []
    if robot.mount is not None:
        out += [("vessel", v.name, "plant", v.name) for v in vessel_variables() if v.causality == "output"]
    for name, v in ctrl.items():
        if v.causality == "output" and name in plant and plant[name].causality == "input":
            out.append(("controller", name, "plant", name))
    for name, v in plant.items():
        if v.causality == "output" and name in ctrl and ctrl[name].causality == "input":
            out.append(("plant", name, "controller", name))
    out += [("input", v.name, "controller", v.name) for v in input_variables()
            if v.causality == "output" and v.name in ctrl]
    return out


def system_structure(robot, *, step: float = 0.05, hs: float = 2.5, tp: float = 9.0, heading: float | None = None,
                     seed: int = 1, compensation: str = "tip+winch", solver: str = "dls", path: str = "neutral") -> str:
    """The ``OspSystemStructure.xml`` text: FMUs ``<part>.fmu`` beside it, one step size for all."""
    import math

    ET.register_namespace("", OSP_NS)
    root = ET.Element(f"{{{OSP_NS}}}OspSystemStructure", {"version": "0.1"})
    ET.SubElement(root, f"{{{OSP_NS}}}StartTime").text = "0.0"
    ET.SubElement(root, f"{{{OSP_NS}}}BaseStepSize").text = f"{step:g}"
    ET.SubElement(root, f"{{{OSP_NS}}}Algorithm").text = "fixedStep"
    sims = ET.SubElement(root, f"{{{OSP_NS}}}Simulators")
    heading = math.radians(150.0) if heading is None else heading
    initial = {
        "vessel": {"sea.hs": ("Real", hs), "sea.tp": ("Real", tp), "sea.heading": ("Real", heading),
                   "sea.seed": ("Integer", seed)},
        "plant": {"vessel.source": ("String", "inputs"), "start": ("String", compensation)},
        "controller": {"compensation": ("String", compensation), "solver": ("String", solver)},
        "input": {"path": ("String", path)},
    }
    if robot.mount is None:
        initial["plant"] = {"start": ("String", "q0")}
        initial["controller"] = {"compensation": ("String", "off"), "solver": ("String", solver)}
    for name in SIMULATORS:
        if name == "vessel" and robot.mount is None:
            continue
        sim = ET.SubElement(sims, f"{{{OSP_NS}}}Simulator", {"name": name, "source": f"{name}.fmu",
                                                             "stepSize": f"{step:g}"})
        values = ET.SubElement(sim, f"{{{OSP_NS}}}InitialValues")
        for var, (kind, value) in initial[name].items():
            iv = ET.SubElement(values, f"{{{OSP_NS}}}InitialValue", {"variable": var})
            ET.SubElement(iv, f"{{{OSP_NS}}}{kind}", {"value": f"{value:.17g}" if kind == "Real" else str(value)})
    conns = ET.SubElement(root, f"{{{OSP_NS}}}Connections")
    for a, va, b, vb in connections(robot):
        c = ET.SubElement(conns, f"{{{OSP_NS}}}VariableConnection")
        ET.SubElement(c, f"{{{OSP_NS}}}Variable", {"simulator": a, "name": va})
        ET.SubElement(c, f"{{{OSP_NS}}}Variable", {"simulator": b, "name": vb})
    ET.indent(root, "  ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def build_case_fmus(folder: str | Path, robot, *, force: bool = False) -> list[Path]:
    """Build the case's FMUs (``<part>.fmu``) into ``folder``: the missing ones, or all with ``force``."""
    folder = Path(folder)
    built = []
    for part in SIMULATORS:
        if part == "vessel" and robot.mount is None:
            continue
        target = folder / f"{part}.fmu"
        if force or not target.exists():
            build_fmu(part, target, robot)
            built.append(target)
    return built


def write_case(folder: str | Path, robot, **options) -> Path:
    """The FMUs and ``OspSystemStructure.xml`` of the case for ``robot`` in ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    build_case_fmus(folder, robot, force=True)
    path = folder / SYSTEM_FILE
    path.write_text(system_structure(robot, **options))
    return path


MRU_COLUMNS = tuple(f"mru.{d}" for d in DOFS)
