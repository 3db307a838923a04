"""The OSP case (dhkit.fmi.cosim) in libcosim and FMPy against dhkit's own loop; a third-party vessel FMU."""

from __future__ import annotations

import dataclasses
import json
import zipfile

import numpy as np
import pytest
from typer.testing import CliRunner

pytest.importorskip("pythonfmu")
pytest.importorskip("fmpy")
try:
    import libcosimpy  # noqa: F401  (a wheel for CPython 3.11 only)

    HAVE_LIBCOSIM = True
except ImportError:
    HAVE_LIBCOSIM = False
needs_libcosim = pytest.mark.skipif(not HAVE_LIBCOSIM, reason="libcosimpy has no wheel for this Python")

import dhkit.reports.sea as sea_module  # noqa: E402
from dhkit.fmi.cosim import read_case, run_case  # noqa: E402
from dhkit.fmi.seafmu import FmuMotion  # noqa: E402
from dhkit.model.robot import load_robot  # noqa: E402
from dhkit.reports.sea import efficiency, run_at_sea  # noqa: E402
from dhkit.sea.spectrum import SeaState  # noqa: E402
from dhkit_cli.main import app  # noqa: E402
from tests.fmiutil import knuckle_case, ship_fmu, ship_map  # noqa: E402

runner = CliRunner()
DURATION = 3.0  # [s] simulated: short runs prove the same as long ones here, step for step
SEA = SeaState(2.5, 9.0)  # the case's sea: Hs 2.5 m, Tp 9 s, heading 150 deg, seed 1


@pytest.fixture(scope="module")
def in_process():
    """dhkit's own loop (sea-report's run_at_sea) for the case's sea, seed and step, from t = 0."""
    robot = load_robot("knuckle")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sea_module, "SETTLE", 0.0)
        return {m: run_at_sea(robot, SEA, compensation=m, duration=DURATION, seed=1, settle=0.0)
                for m in ("off", "tip+winch")}


def _after(run, t0):
    keep = run.t >= t0
    return dataclasses.replace(run, **{k: getattr(run, k)[keep] for k in ("t", "tip", "hook", "pose", "rope", "swing",
                                                                          "speed_use", "theta")})


@pytest.mark.parametrize("engine", ["fmpy", pytest.param("libcosim", marks=needs_libcosim)])
def test_the_cosimulated_crane_equals_the_in_process_one(engine, in_process):
    robot = load_robot("knuckle")
    case = read_case(knuckle_case())
    runs = {m: run_case(robot, case, duration=DURATION, engine=engine, compensation=m) for m in ("off", "tip+winch")}
    ref, got = in_process["tip+winch"], runs["tip+winch"]
    assert got.t == pytest.approx(ref.t)
    if engine == "fmpy":  # controller first, then the plant: dhkit's loop order, step for step
        assert np.abs(got.theta - ref.theta).max() < 1e-6
    else:  # libcosim steps every FMU from the last communication point: the command lands one step later
        assert np.abs(got.theta[1:] - ref.theta[:-1]).max() < 1e-6
    # hook_z efficiency after the first second (the hook starts hanging still), as sea-report's settle does
    eff = efficiency(_after(got, 1.0), _after(runs["off"], 1.0))
    eff_ref = efficiency(_after(ref, 1.0), _after(in_process["off"], 1.0))
    assert abs(eff["hook_z"] - eff_ref["hook_z"]) < 0.005  # within half a point


@needs_libcosim
def test_dhkit_cosim_writes_the_observer_csv_and_the_sea_report_files(tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["cosim", str(knuckle_case()), "--duration", "1", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert [r["compensation"] for r in summary["runs"]] == ["off", "tip+winch"]
    assert summary["engine"] == "libcosim" and summary["runs"][1]["limit_violations"] == 0
    for name in ("summary.json", "timeseries.csv", "sea.png", "report.html"):
        assert (out / name).stat().st_size > 0
    plant_csv = list((out / "observer-tip+winch").glob("plant*.csv"))
    assert plant_csv and "arm.q[1]" in plant_csv[0].read_text().splitlines()[0]


def test_a_third_party_vessel_fmu_drives_the_crane_as_the_built_in_sea(in_process):
    robot = load_robot("knuckle")
    motion = FmuMotion(str(ship_fmu()), dict(p.split(":") for p in ship_map().split(";")))
    try:
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(sea_module, "SETTLE", 0.0)
            run = run_at_sea(robot, SEA, compensation="tip+winch", duration=DURATION, seed=1, motion=motion,
                             settle=0.0)
    finally:
        motion.close()
    ref = in_process["tip+winch"]
    assert np.abs(run.theta - ref.theta).max() < 1e-6  # the same record: equal but for rounding in the FMU's times
    assert np.abs(run.hook - ref.hook).max() < 1e-6


def _with_unit(src, dst, name, unit):
    """The FMU at src with output ``name`` declared in ``unit``."""
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for item in a.infolist():
            data = a.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                at = text.index(f'name="{name}"')
                real = text.index("<Real", at)
                text = text[:real] + f'<Real unit="{unit}"' + text[real + 5:]
                text = text.replace("<LogCategories>", f'<UnitDefinitions><Unit name="{unit}"/></UnitDefinitions>'
                                    "<LogCategories>", 1)
                data = text.encode()
            b.writestr(item.filename, data)


def test_bad_vessel_fmus_are_one_line_errors(tmp_path):
    degrees = tmp_path / "deg.fmu"
    _with_unit(ship_fmu(), degrees, "ship.phi", "deg")
    broken = tmp_path / "broken.fmu"
    broken.write_bytes(ship_fmu().read_bytes()[:2000])
    cases = ((f"fmu={ship_fmu()}", "has no output 'vessel.surge'"),  # its names are not dhkit's: map them
             (f"fmu={ship_fmu()},map={ship_map().replace('heave:ship.z', 'heave:ship.w')}", "has no output 'ship.w'"),
             (f"fmu={degrees},map={ship_map()}", "has unit 'deg'; dhkit needs rad"),
             (f"fmu={broken}", "not a zip file"),
             (f"fmu={tmp_path / 'none.fmu'}", "no such file"),
             (f"fmu={ship_fmu()},map=heel:ship.phi", "is not one of surge"))
    for spec, words in cases:
        result = runner.invoke(app, ["sea-report", "--robot", "knuckle", "--sea", spec, "--duration", "11",
                                     "--out", str(tmp_path / "r")])
        assert result.exit_code == 1, (spec, result.output)
        assert words in result.output and len(result.output.strip().splitlines()) == 1, result.output


def test_run_and_view_take_a_vessel_fmu():
    """``dhkit run/view --plant mujoco --sea fmu=...`` build their plant on the FMU's motion."""
    from dhkit.live.at_sea import at_sea_setup

    robot = load_robot("knuckle")
    at_sea = at_sea_setup(robot, "mujoco", f"fmu={ship_fmu()},map={ship_map()}", "tip+winch", "earth")
    plant = at_sea.plant
    assert isinstance(plant.vessel_motion, FmuMotion) and "vessel FMU" in at_sea.description
    plant.advance(0.5)
    assert plant.mru().pose == pytest.approx(plant.vessel_motion.at(0.5)[0], abs=1e-4)  # the servoed vessel
    plant.vessel_motion.close()


@needs_libcosim
def test_the_osp_case_loads_and_runs_in_libcosim_with_no_warning(capfd):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    try:
        ex = CosimExecution.from_osp_config_file(str(knuckle_case() / "OspSystemStructure.xml"))
        assert all(ex.step() for _ in range(5))
    finally:
        log_output_level(CosimLogLevel.ERROR)
    captured = capfd.readouterr()
    assert "warning" not in (captured.err + captured.out).lower()


@needs_libcosim
def test_a_bad_value_in_the_case_is_one_line_not_an_abort(tmp_path):
    """libcosim aborts the process when an FMU fails in initialisation; dhkit cosim checks in FMPy first."""
    import shutil

    case = tmp_path / "case"
    shutil.copytree(knuckle_case(), case)
    text = (case / "OspSystemStructure.xml").read_text()
    text = text.replace('<InitialValue variable="solver">', '<InitialValue variable="mode">\n          '
                        '<String value="fly" />\n        </InitialValue>\n        <InitialValue variable="solver">')
    (case / "OspSystemStructure.xml").write_text(text)
    result = runner.invoke(app, ["cosim", str(case), "--duration", "1", "--out", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert "mode 'fly' is not one of position, velocity" in result.output
    assert len(result.output.strip().splitlines()) == 1
