"""The contract every registered solver keeps, on every shipped robot (issue 3).

Limits kept, error verified by FK, an honest ``success`` flag, the same answer twice with a seed,
velocity mode, orientation accepted. Solvers run with generous time limits and, where the class has
them, iteration caps (``max_generations``, ``restarts``), so that results do not depend on the
machine's speed.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import dhkit
from dhkit.errors import InvalidParameterError, UnknownSolverError
from dhkit.solvers import IKResult, Solver, available_solvers, get_solver_class, make_solver

BUILTIN = ("dls", "ga", "memetic", "placo")
ROBOTS = tuple(dhkit.shipped_robots())
EXACT = {"dls", "memetic"}  # promised to reach every reachable target within the tolerance


def _solver_class(name: str) -> type[Solver]:
    try:
        return get_solver_class(name)
    except ModuleNotFoundError as exc:  # another helper's module not written yet
        pytest.skip(f"solver '{name}' is not implemented yet: {exc}")


def _params(cls: type[Solver]) -> dict:
    """Deterministic, bounded settings: a huge time limit, and an iteration cap where one exists."""
    accepted = inspect.signature(cls.__init__).parameters
    params = {"seed": 7, "time_limit": 60.0}
    if "max_generations" in accepted:
        params["max_generations"] = 25
    if "restarts" in accepted and cls.name == "dls":
        params["restarts"] = 16
    return params


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return dhkit.load_robot(request.param)


@pytest.fixture(params=available_solvers())
def solver_name(request):
    return request.param


def _make(name: str, robot):
    cls = _solver_class(name)
    return make_solver(name, robot, **_params(cls))


def _reachable(robot, count: int = 3, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, size=(count, robot.n))
    if robot.keepout:  # reachable means clear of the keep-out zones too (tests/test_solvers_zones.py)
        qs = rng.uniform(robot.lower, robot.upper, size=(40 * count, robot.n))
        qs = qs[robot.keepout.penetration_batch(qs) == 0.0][:count]
    return np.array([robot.position(q) for q in qs])  # Pinocchio FK: independent of the solvers' numpy FK


def _unreachable(robot) -> np.ndarray:
    ws = robot.workspace
    return np.array([ws.upper + 0.3 * ws.extent, ws.lower - np.array([0.2, 0.5, 0.1]) * ws.extent])


def _check(robot, res: IKResult, target) -> None:
    assert isinstance(res, IKResult)
    assert res.q.shape == (robot.n,)
    assert robot.within_limits(res.q, tol=0.0), f"{res.solver}: q outside the limits: {res.q}"
    reached = robot.position(res.q)
    np.testing.assert_allclose(res.position, reached, atol=1e-9)
    np.testing.assert_allclose(res.target, target)
    assert res.error == pytest.approx(np.linalg.norm(target - reached), abs=1e-9)
    assert res.success == (res.error <= res.tolerance), f"{res.solver}: success flag is dishonest"
    assert res.time_s >= 0 and res.iterations >= 0 and isinstance(res.reason, str) and res.reason


def test_builtins_registered():
    assert set(BUILTIN) <= set(available_solvers())


def test_every_builtin_module_exists():
    """By the end of issue 3 all four exist; until then the others are skipped, not failed."""
    missing = []
    for name in BUILTIN:
        try:
            get_solver_class(name)
        except ModuleNotFoundError:
            missing.append(name)
    if missing:
        pytest.skip(f"not implemented yet: {missing}")


def test_unknown_solver_names_the_valid_ones():
    with pytest.raises(UnknownSolverError, match="available: .*dls"):
        make_solver("nope", dhkit.load_robot("youbot"))


def test_make_solver_accepts_a_class(robot):
    cls = _solver_class("dls")
    solver = make_solver(cls, robot, seed=0)
    assert isinstance(solver, cls) and solver.name == "dls"
    with pytest.raises(UnknownSolverError):
        make_solver(dict, robot)


def test_bad_parameter_is_a_dhkit_error(solver_name, robot):
    _solver_class(solver_name)
    with pytest.raises(InvalidParameterError):
        make_solver(solver_name, robot, no_such_parameter=1)
    with pytest.raises(InvalidParameterError):
        make_solver(solver_name, robot, tolerance=-1.0)


def test_reachable_targets(solver_name, robot):
    solver = _make(solver_name, robot)
    for target in _reachable(robot):
        solver.reset()
        res = solver.position(target)
        _check(robot, res, target)
        if solver_name in EXACT:
            assert res.success, f"{solver_name} missed a reachable target by {res.error} m ({res.reason})"


def test_unreachable_targets_never_claim_success(solver_name, robot):
    solver = _make(solver_name, robot)
    ws = robot.workspace
    for target in _unreachable(robot):
        res = solver.position(target)
        _check(robot, res, target)
        # the reachable points lie in the box: the error is at least the distance to it
        gap = np.linalg.norm(target - np.clip(target, ws.lower, ws.upper))
        assert res.error >= gap - 1e-9
        assert not res.success


def test_seeded_runs_repeat(solver_name, robot):
    targets = np.concatenate([_reachable(robot, 2, seed=11), _unreachable(robot)[:1]])
    runs = []
    for _ in range(2):
        solver = _make(solver_name, robot)
        runs.append([solver.position(t).q for t in targets])  # warm-started along the sequence
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


def test_reset_repeats_a_cold_solve(solver_name, robot):
    solver = _make(solver_name, robot)
    target = _reachable(robot, 1, seed=5)[0]
    first = solver.position(target).q
    solver.position(_reachable(robot, 1, seed=6)[0])
    solver.reset()
    np.testing.assert_array_equal(solver.position(target).q, first)


def test_velocity_mode(solver_name, robot):
    solver = _make(solver_name, robot)
    q_actual = robot.lower + 0.45 * (robot.upper - robot.lower)
    dt = 0.01  # [s]
    xdot = 0.01 * robot.workspace.scale * np.array([1.0, -0.5, 0.3])  # [m/s]
    res = solver.velocity(q_actual, xdot, dt)
    assert res.qdot is not None and res.qdot.shape == (robot.n,)
    assert np.all(np.isfinite(res.qdot))
    np.testing.assert_allclose(q_actual + res.qdot * dt, res.q, atol=1e-9)
    x_actual = robot.position(q_actual)
    _check(robot, res, x_actual + xdot * dt)


def test_orientation_is_accepted(solver_name, robot):
    solver = _make(solver_name, robot)
    q = robot.lower + 0.3 * (robot.upper - robot.lower)
    from dhkit.model.dh import matrix_rpy

    placement = robot.fk(q)
    rpy = matrix_rpy(placement[:3, :3])
    res = solver.position(placement[:3, 3], rpy=rpy)
    _check(robot, res, placement[:3, 3])
    assert res.orientation_error is not None and 0.0 <= res.orientation_error <= np.pi + 1e-9
    # an explicit weight is accepted too
    res = solver.position(placement[:3, 3], rpy=rpy, orientation_weight=0.5)
    _check(robot, res, placement[:3, 3])
