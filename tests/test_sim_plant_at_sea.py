"""Every shipped robot works at sea once its file has a <mount>: default accelerations, no NaN, a diverging
plant stopped with one line (issue 19 item 3)."""

import re
import warnings
from importlib import resources

import numpy as np
import pytest

from dhkit.errors import DHKitWarning, InvalidParameterError, SimulationError
from dhkit.model.robot import DEFAULT_ACCELERATION_RAMP, load_robot, shipped_robots
from dhkit.reports.sea import run_at_sea
from dhkit.sea.spectrum import SeaState
from dhkit.sim.plant import MujocoPlant

MOUNT = '<mount xyz="-20 0 4" length="90" beam="20" deck="4"/>'


def mounted(name: str, folder) -> str:
    """A temp copy of shipped robot ``name`` with a <mount> added (the issue's recipe)."""
    xml = (resources.files("dhkit.robots") / f"{name}.xml").read_text(encoding="utf-8")
    xml = re.sub(r"<mount\b[^>]*/>", "", xml)  # the knuckle's own
    xml = re.sub(r"(<robot\b[^>]*>)", r"\1\n  " + MOUNT, xml, count=1)
    path = folder / f"{name}_sea.xml"
    path.write_text(xml, encoding="utf-8")
    return str(path)


@pytest.mark.parametrize("name", shipped_robots())
def test_every_shipped_robot_with_a_mount_runs_at_sea_finite_and_within_limits(name, tmp_path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DHKitWarning)
        robot = load_robot(mounted(name, tmp_path))
    original = load_robot(name)
    missing = [n for n, a in zip(original.joint_names, original.acceleration_limit) if not np.isfinite(a)]
    # joints without an acceleration limit get velocity / ramp, and the user hears it once
    assert np.all(np.isfinite(robot.acceleration_limit))
    for j in missing:
        i = robot.joint_names.index(j)
        assert robot.acceleration_limit[i] == pytest.approx(robot.velocity_limit[i] / DEFAULT_ACCELERATION_RAMP)
    said = [str(w.message) for w in caught if issubclass(w.category, DHKitWarning)]
    assert bool(said) == bool(missing or robot.default_accelerations)
    if missing:
        assert all(j in said[0] for j in missing) and "acceleration" in said[0]
    run = run_at_sea(robot, SeaState(2.5, 9.0), compensation="tip+winch", duration=2.0, seed=3, settle=0.0)
    for arr in (run.tip, run.hook, run.theta, run.rope, run.swing, run.speed_use):
        assert np.all(np.isfinite(arr))
    assert run.limit_violations == 0
    assert np.all(run.theta >= robot.lower - 1e-6) and np.all(run.theta <= robot.upper + 1e-6)
    assert run.speed_use.max() <= 1.0 + 1e-3  # the plant's joints never faster than their limits


def test_an_unmounted_robot_at_sea_is_a_clear_error():
    with pytest.raises(InvalidParameterError, match="no <mount>"):
        run_at_sea(load_robot("stiffboom"), SeaState(2.5, 9.0), compensation="tip+winch", duration=3.0, seed=1,
                   settle=0.0)


def test_a_diverging_plant_is_stopped_with_one_line_naming_the_cause():
    plant = MujocoPlant(load_robot("stiffboom"))
    plant.data.qvel[0] = np.inf  # what a runaway servo does
    with pytest.raises(SimulationError, match=r"diverged near t = .* at DOF 0 \(slew\)"):
        plant.advance(0.02)
    plant = MujocoPlant(load_robot("stiffboom"))
    with pytest.raises(SimulationError, match="non-finite"):
        plant._arm.command([np.nan, 0.0, 0.0], [0.0, 0.0, 0.0], 0.05)
