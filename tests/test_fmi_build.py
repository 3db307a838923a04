"""dhkit's FMUs (dhkit.fmi): FMPy's validation, units, the plant FMU against the in-process plant, errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from typer.testing import CliRunner

pytest.importorskip("pythonfmu")
pytest.importorskip("fmpy")

from dhkit.fmi.errors import FmuError  # noqa: E402
from dhkit.fmi.fmpy_run import FmuInstance, read_description, validation_problems  # noqa: E402
from dhkit.fmi.plant_part import JointCommand  # noqa: E402
from dhkit.model.robot import load_robot  # noqa: E402
from dhkit.sea.spectrum import SeaState, wave_components  # noqa: E402
from dhkit.sea.vessel import VesselMotion  # noqa: E402
from dhkit.sim.plant import MujocoPlant  # noqa: E402
from dhkit_cli.main import app  # noqa: E402
from tests.fmiutil import knuckle_case, workdir  # noqa: E402

runner = CliRunner()
PARTS = ("vessel", "plant", "controller", "input")


@pytest.mark.parametrize("part", PARTS)
def test_every_fmu_passes_fmpy_validation_with_si_units(part):
    path = knuckle_case() / f"{part}.fmu"
    assert validation_problems(path) == []
    md = read_description(path)
    assert md.coSimulation is not None
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in units, v.name  # every Real declares a unit that the FMU defines
        if v.causality in ("input", "parameter"):
            assert v.start is not None, v.name
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert {u.variable.name for u in md.outputs} == {v.name for v in outputs}
    assert {u.variable.name for u in md.initialUnknowns} == {v.name for v in outputs}


def test_naming_scheme_and_units():
    md = read_description(knuckle_case() / "plant.fmu")
    var = {v.name: v for v in md.modelVariables}
    assert var["arm.q[1]"].unit == "rad" and var["arm.q[1]"].causality == "output"
    assert var["sub.q[1]"].unit == "m"  # the winch: a prismatic joint, in m
    assert var["vessel.heave"].causality == "input" and var["vessel.heave"].unit == "m"
    assert var["vessel.roll_rate"].unit == "rad/s" and var["vessel.roll_acc"].unit == "rad/s2"
    assert var["hook.z"].unit == "m" and var["mru.pitch"].unit == "rad"


def test_plant_fmu_in_fmpy_equals_the_in_process_plant():
    robot = load_robot("knuckle")
    h, n = 0.05, robot.n
    fmu = FmuInstance(knuckle_case() / "plant.fmu", start={"sea.hs": 2.5, "sea.seed": 4})
    plant = MujocoPlant(robot, vessel=VesselMotion(wave_components(SeaState(2.5, 9.0), 4)))
    read = fmu.reals([f"arm.q[{i}]" for i in range(1, n + 1)] + ["sub.q[1]", "hook.z"])
    write = fmu.real_writer([f"arm.q_cmd[{i}]" for i in range(1, n + 1)]
                            + [f"arm.qdot_cmd[{i}]" for i in range(1, n + 1)] + ["sub.q_cmd[1]", "sub.qdot_cmd[1]"])
    fmu.set({"cmd.active": True})
    worst = 0.0
    try:
        for k in range(60):  # 3 s of a joint motion and a paying-out winch
            w = 0.8 * k * h
            q = robot.clamp(robot.home + 0.15 * np.sin(w))
            qd = np.full(n, 0.12 * np.cos(w))
            q_sub, qd_sub = np.array([robot.end_effector.home[0] + 0.05 * k * h]), np.array([0.05])
            write([*q, *qd, *q_sub, *qd_sub])
            fmu.step(k * h, h)
            plant.step(JointCommand(q, qd, q_sub, qd_sub, h), h)
            out = np.array(read())
            st = plant.state()
            worst = max(worst, float(np.abs(out[:n] - st.theta).max()), abs(out[n] - st.theta_sub[0]))
            assert out[-1] == pytest.approx(st.hook[2], abs=1e-6)
    finally:
        fmu.close()
    assert worst < 1e-6


def test_dhkit_fmu_cli_json_lists_the_variables(tmp_path):
    out = tmp_path / "v.fmu"
    result = runner.invoke(app, ["fmu", "--part", "vessel", "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["validation_problems"] == [] and data["model_identifier"] == "DhkitVessel"
    names = {v["name"]: v for v in data["variables"]}
    assert names["vessel.heave"]["unit"] == "m" and names["sea.hs"]["causality"] == "parameter"


def test_fmu_cli_refuses_bad_arguments(tmp_path):
    for args, words in ((["fmu", "--part", "plant", "-o", str(tmp_path / "p.fmu")], "needs a ROBOT"),
                        (["fmu", "knuckle", "--part", "winch", "-o", str(tmp_path / "p.fmu")], "is not one of"),
                        (["fmu", "knuckle", "-o", str(tmp_path / "p.zip")], "must end in .fmu")):
        result = runner.invoke(app, args)
        assert result.exit_code == 1 and words in result.output, result.output


def _rewrite(src, dst, change):
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for item in a.infolist():
            data = a.read(item.filename)
            b.writestr(item.filename, change(data) if item.filename == "modelDescription.xml" else data)


def test_unusable_fmus_give_one_line_errors():
    vessel = knuckle_case() / "vessel.fmu"
    model_exchange = workdir() / "me.fmu"
    only_me = b'<ModelExchange modelIdentifier="DhkitVessel"/>'
    _rewrite(vessel, model_exchange, lambda x: re.sub(rb"<CoSimulation [^>]*/>", only_me, x))
    broken = workdir() / "broken.fmu"
    broken.write_bytes(vessel.read_bytes()[: vessel.stat().st_size // 2])
    text = workdir() / "text.fmu"
    text.write_text("not a zip")
    for path, words in ((model_exchange, "not a co-simulation FMU"), (broken, "not a zip file"),
                        (text, "not a zip file"), (workdir() / "none.fmu", "no such file")):
        with pytest.raises(FmuError, match=words) as info:
            read_description(path)
        assert "\n" not in str(info.value)


def test_a_python_without_dhkit_is_told_at_instantiation():
    """The FMU needs a Python with dhkit installed: without it, instantiation fails with that message."""
    code = ("import sys; sys.modules['dhkit'] = None\n"  # 'import dhkit' now raises ImportError
            "from fmpy import simulate_fmu\n"
            "log = []\n"
            "try:\n"
            f"    simulate_fmu({str(knuckle_case() / 'input.fmu')!r}, stop_time=0.1,\n"
            "                 logger=lambda *a: log.append(a[-1].decode()), debug_logging=True)\n"
            "except Exception as exc:\n"
            "    print('FAILED', exc, log)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "FAILED" in out.stdout and "needs a Python with dhkit installed" in out.stdout, out.stdout + out.stderr


def test_docs_variable_tables_are_the_generated_ones():
    from pathlib import Path

    from dhkit.fmi.docs import BEGIN, END, variable_tables

    text = (Path(__file__).parent.parent / "docs" / "fmi.md").read_text()
    block = text[text.index(BEGIN) + len(BEGIN):text.index(END)].strip()
    assert block == variable_tables().strip(), "docs/fmi.md is stale: run python -m dhkit.fmi.docs docs/fmi.md"


def test_the_shipped_osp_case_is_the_generated_one():
    """examples/osp/OspSystemStructure.xml is what dhkit.fmi.osp writes for the knuckle (the tests run a copy)."""
    from pathlib import Path

    from dhkit.fmi.osp import system_structure

    shipped = Path(__file__).parent.parent / "examples" / "osp" / "OspSystemStructure.xml"
    assert shipped.read_text() == system_structure(load_robot("knuckle"))
    assert (knuckle_case() / "OspSystemStructure.xml").read_text() == shipped.read_text()


def test_a_shipped_robot_packs_into_an_fmu_from_any_folder(tmp_path, monkeypatch):
    """A shipped robot's ``path`` is its name (robots/knuckle.xml), not a file here: the FMU packs the text."""
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, ["fmu", "knuckle", "--part", "plant", "-o", "plant.fmu"])
    assert result.exit_code == 0, result.output
    with zipfile.ZipFile(tmp_path / "plant.fmu") as z:
        packed = [n for n in z.namelist() if n.endswith(".xml") and "resources" in n and "knuckle" in z.read(n).decode(
            "utf-8", "replace")[:2000]]
    assert packed and validation_problems(tmp_path / "plant.fmu") == []
