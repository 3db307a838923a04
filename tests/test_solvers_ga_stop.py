"""The GA's stop relative to the commanded step (``step_stop``): validated, off by default (the paper's
``cost < 0.01``), and what makes the GA move in velocity mode (track-report over a short seeded path)."""

import numpy as np
import pytest

from dhkit.control.mapping import dexterous_configuration
from dhkit.errors import InvalidParameterError
from dhkit.model.robot import load_robot
from dhkit.reports.tracking import run_tracking
from dhkit.solvers import make_solver
from dhkit.solvers.base import SolveRequest


@pytest.fixture(scope="module")
def youbot():
    return load_robot("youbot")


def test_the_paper_stop_is_the_default(youbot):
    ga = make_solver("ga", youbot)
    assert ga.step_stop is None
    q = dexterous_configuration(youbot)
    request = SolveRequest(target=youbot.fk_batch(q[None])[0] + 0.004, q_seed=q, deadline=float("inf"))
    assert ga.stop_cost(request) == ga.target_cost == 0.01


@pytest.mark.parametrize("bad", [0, -0.1, 1.5, float("nan"), float("inf"), "half", True])
def test_step_stop_is_validated(youbot, bad):
    with pytest.raises(InvalidParameterError, match="step_stop must be none .* or a fraction in \\(0, 1\\]"):
        make_solver("ga", youbot, step_stop=bad)


def test_the_relative_stop_scales_with_the_step_within_tolerance_and_target_cost(youbot):
    ga = make_solver("ga", youbot, step_stop=0.3)
    scale = youbot.workspace.scale
    q = dexterous_configuration(youbot)
    x = youbot.fk_batch(q[None])[0]

    def stop(step):
        return ga.stop_cost(SolveRequest(target=x + np.array([step, 0.0, 0.0]), q_seed=q, deadline=float("inf")))

    assert stop(0.01) == pytest.approx(0.3 * 0.01 / scale)  # 3 mm for a 10 mm step
    assert stop(0.0) == pytest.approx(ga.tolerance / scale)  # never stricter than the tolerance
    assert stop(1.0) == pytest.approx(0.01)  # never looser than the paper's 1 %


def test_the_relative_stop_is_reachable_by_name_from_the_cli_spec(youbot):
    from dhkit.solvers.spec import coerce_params, parse_solver_spec

    name, params = parse_solver_spec("ga:step_stop=0.3")
    assert make_solver(name, youbot, **coerce_params(name, params)).step_stop == 0.3
    name, params = parse_solver_spec("ga:step_stop=none")
    assert make_solver(name, youbot, **coerce_params(name, params)).step_stop is None


@pytest.mark.slow
@pytest.mark.parametrize("stop, moves", [(None, False), (0.2, True)])
def test_velocity_mode_tracks_only_with_the_relative_stop(youbot, stop, moves):
    """A 3 s circle in velocity mode, 40 generations a tick (about the controller's budget), no clock: the
    paper's stop returns the actual joints whenever the tick's step is under 1 % of the workspace (17 mm on
    the youBot), so the tool hardly moves; relative to the step (and searching the step's reach), it follows
    the path."""
    params = {"max_generations": 40, "time_limit": 10.0, "step_stop": stop}
    res = run_tracking(youbot, "circle", mode="velocity", solver="ga", params=params, seed=3, duration=3.0,
                       time_budget=10.0)
    want = np.linalg.norm(np.diff(res.desired, axis=0), axis=1).sum()
    travel = np.linalg.norm(np.diff(res.actual, axis=0), axis=1).sum() / want
    standing = float(np.sqrt(np.mean(np.sum((res.desired - res.actual[0]) ** 2, axis=1))))  # never moving
    assert res.limit_violations == 0 and res.velocity_violations == 0
    if moves:
        assert 0.85 < travel < 1.1, travel  # it follows the path, not a part of it
        assert res.rmse < 0.25 * standing, (res.rmse, standing)
    else:
        assert travel < 0.1, travel
        assert res.rmse > 0.9 * standing, (res.rmse, standing)
