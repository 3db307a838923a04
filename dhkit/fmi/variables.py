"""FMU variables: one table per part (name, type, causality, variability, SI unit, start, description).

Naming scheme (FMI 2.0 ``structured`` names): ``<group>.<quantity>[<i>]`` with 1-based indices, e.g.
``arm.q[1]`` (the first arm joint), ``arm.q_cmd[1]`` (its command), ``sub.q[1]`` (the sub-chain's
first joint: the crane's winch), ``vessel.heave`` and ``vessel.heave_rate``, ``hook.z`` (earth frame),
``sea.hs`` (a parameter). Rotations in rad, lengths in m, a prismatic joint's value in m.

The same table builds the slave's registered variables at run time and the ``modelDescription.xml``'s
unit definitions and model structure (:func:`finish_model_description`), so the two never disagree.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")
ROTATION = (False, False, False, True, True, True)

# FMI 2.0 unit definitions: SI base-unit exponents (kg, m, s, A, K, mol, cd, rad)
UNITS = {
    "m": {"m": 1},
    "rad": {"rad": 1},
    "s": {"s": 1},
    "m/s": {"m": 1, "s": -1},
    "rad/s": {"rad": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s2": {"rad": 1, "s": -2},
    "kg": {"kg": 1},
    "1": {},
}


@dataclass(frozen=True)
class Var:
    """One scalar variable. ``kind``: Real, Integer, Boolean or String; ``causality``: input, output or
    parameter; ``unit`` one of :data:`UNITS` (Real only; ``1`` for a pure number)."""

    name: str
    kind: str
    causality: str
    start: object
    unit: str | None
    description: str

    @property
    def variability(self) -> str:
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.kind == "Real" else "discrete"


def real(name, causality, start, unit, description) -> Var:
    return Var(name, "Real", causality, float(start), unit, description)


def joint_unit(prismatic: bool, rate: int = 0) -> str:
    base = "m" if prismatic else "rad"
    return base + ("", "/s", "/s2")[rate]


def vessel_vars(causality: str, *, acceleration: bool, what: str, prefix: str = "vessel") -> list[Var]:
    """``vessel.<dof>``, ``vessel.<dof>_rate`` (and ``vessel.<dof>_acc``) for the six motions."""
    out = []
    for d, rot in zip(DOFS, ROTATION):
        out.append(real(f"{prefix}.{d}", causality, 0.0, "rad" if rot else "m", f"{what}: {d}, earth frame"))
        out.append(real(f"{prefix}.{d}_rate", causality, 0.0, "rad/s" if rot else "m/s", f"{what}: d{d}/dt"))
        if acceleration:
            out.append(real(f"{prefix}.{d}_acc", causality, 0.0, "rad/s2" if rot else "m/s2",
                            f"{what}: d2{d}/dt2"))
    return out


def sea_parameters(hs: float = 0.0, tp: float = 9.0, heading_deg: float = 150.0, seed: int = 1,
                   gamma: float = 3.3) -> list[Var]:
    """The sea state of dhkit's own vessel model (JONSWAP, the box-hull RAOs)."""
    import math

    return [
        real("sea.hs", "parameter", hs, "m", "significant wave height (0: calm water)"),
        real("sea.tp", "parameter", tp, "s", "peak period"),
        real("sea.gamma", "parameter", gamma, "1", "JONSWAP peak factor"),
        real("sea.heading", "parameter", math.radians(heading_deg), "rad",
             "wave direction of travel relative to the bow (pi: head seas)"),
        Var("sea.seed", "Integer", "parameter", int(seed), None, "seed of the wave record"),
    ]


# ---- the model description ---------------------------------------------------------------------
def finish_model_description(xml: bytes, variables: list[Var], description: str) -> bytes:
    """pythonfmu's ``modelDescription.xml`` completed: unit definitions and units on every Real, the
    model's description, and the model structure FMI 2.0 asks for (outputs and initial unknowns)."""
    root = ET.fromstring(xml)
    root.set("description", description)
    by_name = {v.name: v for v in variables}
    model_vars = root.find("ModelVariables")
    used = []
    for sv in model_vars.findall("ScalarVariable"):
        v = by_name[sv.get("name")]
        sv.set("description", v.description)
        sv.set("variability", v.variability)
        typed = sv[0]
        if v.kind == "Real" and v.unit is not None:
            typed.set("unit", v.unit)
            if v.unit not in used:
                used.append(v.unit)
        if v.causality == "output":
            sv.set("initial", "calculated")
            typed.attrib.pop("start", None)
    # element order of FMI 2.0: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
    units = ET.Element("UnitDefinitions")
    for u in used:
        el = ET.SubElement(units, "Unit", {"name": u})
        ET.SubElement(el, "BaseUnit", {k: str(e) for k, e in UNITS[u].items()})
    children = list(root)
    at = next(i for i, c in enumerate(children) if c.tag == "CoSimulation") + 1
    root.insert(at, units)
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = [i + 1 for i, sv in enumerate(model_vars.findall("ScalarVariable")) if sv.get("causality") == "output"]
    if outputs:
        out_el = ET.SubElement(structure, "Outputs")
        init_el = ET.Element("InitialUnknowns")
        for index in outputs:
            ET.SubElement(out_el, "Unknown", {"index": str(index)})
            ET.SubElement(init_el, "Unknown", {"index": str(index)})
        structure.append(init_el)
    ET.indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def markdown_table(variables: list[Var]) -> str:
    """The variables as a Markdown table (docs/fmi.md is generated from these)."""
    lines = ["| name | type | causality | variability | unit | start | description |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for v in variables:
        start = "" if v.causality == "output" else (f"{v.start:g}" if isinstance(v.start, float) else f"{v.start}")
        lines.append(f"| `{v.name}` | {v.kind} | {v.causality} | {v.variability} | {v.unit or ''} | {start} | "
                     f"{v.description} |")
    return "\n".join(lines)
