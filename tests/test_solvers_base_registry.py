"""The solver registry: names, classes, and parameters checked before a solver is built."""

from __future__ import annotations

import pytest

import dhkit
from dhkit.errors import InvalidParameterError, UnknownSolverError
from dhkit.solvers.base import Solver, available_solvers, get_solver_class, make_solver, solver_parameters


@pytest.fixture(scope="module")
def robot():
    return dhkit.load_robot("scara")


def test_builtin_solvers_are_registered():
    assert {"ga", "memetic", "dls", "placo"} <= set(available_solvers())
    for name in ("ga", "memetic", "dls", "placo"):
        assert issubclass(get_solver_class(name), Solver)


def test_unknown_solver_lists_the_available_ones():
    with pytest.raises(UnknownSolverError, match="available: .*dls.*ga.*memetic.*placo"):
        get_solver_class("newton")


def test_parameters_include_the_base_ones_with_defaults():
    params = solver_parameters(get_solver_class("ga"))
    assert params["population_size"] == 125 and params["time_limit"] == 0.1 and params["tolerance"] == 1e-3


def test_unknown_parameter_is_refused_with_the_valid_ones(robot):
    with pytest.raises(InvalidParameterError, match=r"solver 'ga' has no parameter 'pop'; valid .*population_size=125"):
        make_solver("ga", robot, pop=5)


@pytest.mark.parametrize("params", [{"tolerance": 0}, {"time_limit": -1}, {"orientation_weight": -1}])
def test_base_parameters_are_checked(robot, params):
    with pytest.raises(InvalidParameterError):
        make_solver("dls", robot, **params)


PLUGIN = '''
import numpy as np
from dhkit.solvers.base import Solver


class HomeSolver(Solver):
    """Always answers the robot's home (a plugin only needs _solve)."""

    name = "home"

    def _solve(self, request):
        return self.robot.home, 0, "home"


class NotASolver:
    pass
'''


def test_third_party_solvers_plug_in_through_the_entry_point_group(tmp_path, monkeypatch, robot):
    (tmp_path / "dhkit_plugin_demo.py").write_text(PLUGIN)
    dist = tmp_path / "dhkit_plugin_demo-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: dhkit-plugin-demo\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[dhkit.solvers]\nhome = dhkit_plugin_demo:HomeSolver\nbroken = dhkit_plugin_demo:NotASolver\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert {"home", "broken"} <= set(available_solvers())
    result = make_solver("home", robot).position([0.3, 0.2, 0.3])
    assert result.reason == "home" and result.solver == "home" and result.error > 0 and not result.success
    with pytest.raises(UnknownSolverError, match="'broken' .* is not a Solver subclass"):
        get_solver_class("broken")


@pytest.mark.parametrize("name", ["ga", "memetic", "dls", "placo"])
def test_every_reason_starts_with_one_of_the_documented_words(name, robot):
    from dhkit.solvers.base import REASONS

    solver = make_solver(name, robot, seed=1, time_limit=0.05)
    ws = robot.workspace
    for target in (robot.position(robot.lower + 0.3 * (robot.upper - robot.lower)), ws.upper + 1.0, ws.lower):
        reason = solver.position(target).reason
        assert reason.split(":")[0] in REASONS, reason
    tight = make_solver(name, robot, seed=1, time_limit=1e-6)  # the deadline passes at once
    assert tight.position(ws.upper + 1.0).reason.split(":")[0] in REASONS
