"""Every size and count parameter of every solver is bounded, and the error says the bound (issue 15)."""

from __future__ import annotations

import math

import pytest
from typer.testing import CliRunner

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.solvers.base import MAX_ROWS, available_solvers, bounded, get_solver_class, make_solver, solver_parameters
from dhkit_cli.main import app

COUNTS_DEFAULT_NONE = {"max_generations", "restarts", "velocity_restarts"}  # ints whose default is None
NOT_SIZES = {"seed", "archive_seed"}  # any integer is a fine seed


def _size_parameters(name: str) -> list[str]:
    params = solver_parameters(get_solver_class(name))
    return sorted(
        k for k, v in params.items()
        if k not in NOT_SIZES and ((isinstance(v, int) and not isinstance(v, bool)) or k in COUNTS_DEFAULT_NONE)
    )


@pytest.fixture(scope="module")
def youbot():
    return dhkit.load_robot("youbot")


def test_bounded_says_the_bound():
    assert bounded("n", 5, 1, 10) == (True, "n must be a whole number in [1, 10], got 5")
    for bad in (0, 11, 2.5, float("nan"), float("inf"), "5", True, None):
        ok, message = bounded("n", bad, 1, 10, why="memory")
        assert not ok and message.startswith("n must be a whole number in [1, 10] (memory), got")
    assert bounded("n", None, 1, 10, none_ok=True)[0]
    assert bounded("n", 1e3, 1, 1000)[0]  # 1e3 typed on a command line is a whole number


@pytest.mark.parametrize("solver", available_solvers())
def test_every_size_parameter_refuses_1e12_and_says_its_bound(youbot, solver):
    names = _size_parameters(solver)
    assert names, f"{solver} has no size parameter?"
    for name in names:
        with pytest.raises(InvalidParameterError, match=rf"^{solver}: {name} must be .*\[\d+, [^\]]*\d+\]") as info:
            make_solver(solver, youbot, **{name: 1e12})
        assert "1e+12" in str(info.value) or "1000000000000" in str(info.value)


@pytest.mark.parametrize("bad", [math.nan, math.inf, 0.0, -1e-3])
def test_a_tolerance_must_be_finite_and_positive(bad):
    with pytest.raises(InvalidParameterError, match="tolerance must be a finite number > 0 m"):
        make_solver("dls", dhkit.load_robot("youbot"), tolerance=bad)


def test_the_largest_allowed_population_still_builds(youbot):
    solver = make_solver("ga", youbot, population_size=MAX_ROWS)
    assert solver.population_size == MAX_ROWS


def test_memetic_archive_grid_and_neighbours_are_bounded_together(youbot):
    with pytest.raises(InvalidParameterError, match=r"archive_grid must be a whole number in \[2, 40\]"):
        make_solver("memetic", youbot, archive_grid=100, archive_neighbours=4)
    # each within its own bound, together beyond the archive's memory bound (1 GiB)
    with pytest.raises(InvalidParameterError, match=r"archive_grid=40 with archive_neighbours=32 needs \d+ MiB"):
        make_solver("memetic", youbot, archive_grid=40, archive_neighbours=32)


@pytest.mark.parametrize("command", [
    ["ik", "youbot", "0.2", "-0.1", "0.4", "--solver", "ga:population_size=1e12"],
    ["track-report", "--robot", "youbot", "--solver", "ga:population_size=1e12", "--duration", "1"],
])
def test_the_cli_says_the_bound_in_one_line(command, tmp_path):
    if command[0] == "track-report":
        command = [*command, "--out", str(tmp_path / "out")]
    result = CliRunner().invoke(app, command)
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1, result.output
    assert "population_size must be a whole number in [4, 100000]" in lines[0]
    assert "Traceback" not in result.output and "MemoryError" not in result.output
