"""``dhkit fmu``: an FMI 2.0 co-simulation FMU of one part, built with pythonfmu, its model description
completed (units, descriptions, model structure) so that FMPy's validation finds no problem."""

from __future__ import annotations

import json
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from dhkit.errors import DHKitError, InvalidParameterError, MissingDependencyError
from dhkit.fmi.runtime import CONFIG, ROBOT_FILE, SLAVE_SCRIPT, model_for
from dhkit.fmi.variables import Var, finish_model_description

PARTS = ("plant", "controller", "vessel", "input")
CLASSES = {"plant": "DhkitPlant", "controller": "DhkitController", "vessel": "DhkitVessel", "input": "DhkitInput"}
DESCRIPTIONS = {
    "plant": "dhkit MuJoCo plant of robot '{robot}': joint commands in; joints, tip, hook, swing, MRU out",
    "controller": "dhkit controller of robot '{robot}': input axes and sensors in; joint commands and flags out",
    "vessel": "dhkit vessel: JONSWAP sea and the 90 m box-hull RAOs; six motions, rates and accelerations out",
    "input": "dhkit scripted input: a neutral stick or a circle, line or figure-8 path as input axes",
}


@dataclass(frozen=True)
class BuiltFmu:
    """An FMU written by :func:`build_fmu`: its ``path``, ``part``, model identifier and variables."""

    path: Path
    part: str
    model_identifier: str
    robot: str | None
    variables: tuple[Var, ...]


def _pythonfmu():
    try:
        from pythonfmu import FmuBuilder
    except ImportError:
        raise MissingDependencyError("building FMUs needs pythonfmu: pip install 'dhkit[fmi]'") from None
    return FmuBuilder


def build_fmu(part: str, out: str | Path, robot=None) -> BuiltFmu:
    """Write the FMU of ``part`` for ``robot`` (a :class:`~dhkit.model.robot.Robot` read from a file;
    none for ``vessel`` and ``input``) to ``out``."""
    if part not in PARTS:
        raise InvalidParameterError(f"--part '{part}' is not one of {', '.join(PARTS)}")
    if part in ("plant", "controller") and robot is None:
        raise InvalidParameterError(f"the {part} FMU needs a robot")
    builder = _pythonfmu()
    out = Path(out)
    if out.suffix != ".fmu":
        raise InvalidParameterError(f"{out}: the output file must end in .fmu")
    out.parent.mkdir(parents=True, exist_ok=True)
    model = model_for(part, robot if part in ("plant", "controller") else None)  # checks the robot first
    cls = CLASSES[part]
    description = DESCRIPTIONS[part].format(robot=getattr(robot, "name", ""))
    with tempfile.TemporaryDirectory(prefix="dhkit_fmu_") as tmp:
        tmp = Path(tmp)
        script = tmp / f"dhkit_fmu_{part}.py"
        script.write_text(SLAVE_SCRIPT.format(part=part, cls=cls, description=description))
        config = {"part": part, "robot": ROBOT_FILE if part in ("plant", "controller") else None}
        files = [tmp / CONFIG]
        (tmp / CONFIG).write_text(json.dumps(config, indent=2) + "\n")
        if config["robot"]:
            text = getattr(robot.spec, "text", None)  # the file as read: a shipped robot's path is only its name
            if text is None:
                raise InvalidParameterError(f"robot '{robot.name}' was not read from a file; the FMU packs the file")
            (tmp / ROBOT_FILE).write_text(text, encoding="utf-8")
            files.append(tmp / ROBOT_FILE)
        staged = tmp / "staged.fmu"
        try:
            builder.build_FMU(script, dest=staged, project_files=files)
        except DHKitError:
            raise
        except Exception as exc:  # pythonfmu's own errors: a message, not a traceback
            raise InvalidParameterError(f"pythonfmu could not build the {part} FMU: {exc}") from None
        _finish(staged, out, list(model.variables), description)
    return BuiltFmu(out, part, cls, getattr(robot, "name", None), tuple(model.variables))


def _finish(staged: Path, out: Path, variables: list[Var], description: str) -> None:
    """Copy the FMU, its ``modelDescription.xml`` completed."""
    tmp_out = out.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(staged) as src, zipfile.ZipFile(tmp_out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = finish_model_description(data, variables, description)
            dst.writestr(item.filename, data)
    tmp_out.replace(out)
