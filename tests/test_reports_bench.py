"""The benchmark's pieces: the snake order, solver specs, the peers' models, one row's numbers."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.errors import InvalidParameterError, UnknownSolverError
from dhkit.model.workspace import snake_order
from dhkit.reports.bench import (
    WITHIN,
    IkpyPeer,
    RTBPeer,
    run_benchmark,
    run_solver,
)
from dhkit.solvers.spec import parse_solver_spec


@pytest.mark.parametrize("n", [2, 3, 4, 8])
def test_snake_order_visits_every_cell_once_by_unit_steps(n):
    order = snake_order(n)
    assert sorted(order.tolist()) == list(range(n**3))
    cells = np.stack(np.unravel_index(order, (n, n, n)), axis=1)  # x slowest, as Workspace.grid
    steps = np.abs(np.diff(cells, axis=0)).sum(axis=1)
    assert np.all(steps == 1)


def test_snake_order_matches_the_grid_layout():
    robot = dhkit.load_robot("youbot")
    grid = robot.workspace.grid(4)
    walk = grid[snake_order(4)]
    spacing = robot.workspace.extent / 3
    jumps = np.abs(np.diff(walk, axis=0)) / spacing
    assert np.allclose(np.sort(jumps, axis=1), [[0, 0, 1]] * (len(walk) - 1))


def test_parse_solver_spec():
    assert parse_solver_spec("dls") == ("dls", {})
    assert parse_solver_spec("ga:refresh=false, population_size=60, x=abc") == (
        "ga", {"refresh": False, "population_size": 60, "x": "abc"})
    with pytest.raises(InvalidParameterError, match="KEY=VALUE"):
        parse_solver_spec("ga:refresh")


def test_unknown_solver_fails_before_running():
    with pytest.raises(UnknownSolverError):
        run_benchmark(["youbot"], ["nope"], peers=())


def test_run_solver_row_is_scored_against_the_best():
    robot = dhkit.load_robot("youbot")
    targets = robot.workspace.grid(3)[:6]
    best = np.full(len(targets), 10.0)  # a fake reference no answer can be 1 mm worse than
    row = run_solver(robot, "dls", targets, best, "cold", time_limit=5.0)
    assert row.targets == 6 and row.within == 6 and row.violations == 0 and row.wrong_claims == 0
    assert row.median_error <= row.p95_error <= row.max_error
    strict = run_solver(robot, "dls", targets, np.zeros(len(targets)) - 2 * WITHIN, "cold", time_limit=5.0)
    assert strict.within == 0  # nothing beats an impossible reference


@pytest.mark.parametrize("name", ["youbot", "scara", "knuckle"])
def test_ikpy_peer_has_dhkit_fk(name):
    pytest.importorskip("ikpy")  # in the test extra: runs in CI
    robot = dhkit.load_robot(name)
    ikpy = IkpyPeer(robot)  # checks its FK against dhkit's on construction
    q = robot.lower + 0.6 * (robot.upper - robot.lower)
    np.testing.assert_allclose(ikpy.chain.forward_kinematics(np.concatenate([[0], q, [0]])), robot.fk(q),
                               atol=1e-9)


@pytest.mark.parametrize("name", ["youbot", "scara", "knuckle"])
def test_rtb_peer_has_dhkit_fk(name):
    pytest.importorskip("roboticstoolbox", reason="roboticstoolbox-python is in the 'peers' extra only "
                        "(its rtb-data dependency is 147 MB of meshes): pip install -e '.[peers]'")
    robot = dhkit.load_robot(name)
    rtb = RTBPeer(robot)
    q = robot.lower + 0.6 * (robot.upper - robot.lower)
    np.testing.assert_allclose(rtb.model.fkine(q).A, robot.fk(q), atol=1e-9)


def test_solver_spec_values_take_the_type_of_the_default():
    from dhkit.solvers.spec import solver_spec

    name, params = solver_spec("ga:population_size=60.0,target_cost=1,refresh=FALSE,max_generations=none")
    assert name == "ga" and params == {"population_size": 60, "target_cost": 1.0, "refresh": False,
                                       "max_generations": None}
    assert type(params["population_size"]) is int and type(params["target_cost"]) is float
    for bad, words in (("ga:max_generations=abc", "an integer"), ("ga:refresh=3", "true/false"),
                       ("ga:population_size=1.5", "an integer"), ("dls:damping=abc", "a number"),
                       ("ga:time_limit=none", "a number")):
        with pytest.raises(InvalidParameterError, match=words):
            solver_spec(bad)
    with pytest.raises(InvalidParameterError, match="no solver name"):
        parse_solver_spec(":a=1")
