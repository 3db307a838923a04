"""Keep-out zones in every solver: answers are clear whenever a clear configuration is reachable, and say
so (``zones_hit``, ``success`` False) when none is; the GA's cost and validity count the zones."""

from __future__ import annotations

from importlib.resources import files

import numpy as np
import pytest

from dhkit.model.robot import robot_from_string
from dhkit.solvers import base, make_solver
from dhkit.solvers.ga import GASolver
from tests.solverutil import deterministic_settings

SETTINGS = deterministic_settings(ga_generations=80, dls_restarts=4)  # no solve reaches a deadline
# how far above the closest clear point [m] an answer may end: the solvers that search beyond the start's
# basin (measured, not tuned: the memetic zone stage and placo-best are the weaker ones, docs/solvers.md)
SLACK = {"ga": 0.08, "dls": 0.08, "placo-best": 0.25, "memetic": 0.2, "memetic-numpy": 0.2}


def _make(key: str, robot, **params):
    return make_solver(key.replace("-numpy", ""), robot, seed=5, **{**SETTINGS[key], **params})


def test_every_registered_solver_is_covered():
    assert set(base._BUILTIN) <= {key.replace("-numpy", "") for key in SETTINGS}


def _with_zone(robot_name: str, zone: str):
    text = (files("dhkit.robots") / f"{robot_name}.xml").read_text()
    return robot_from_string(text.replace("</robot>", f"  {zone}\n</robot>"), f"{robot_name}+zone.xml")


@pytest.fixture(scope="module")
def walled():
    """The youBot with a wall in front of it, taller than it reaches."""
    return _with_zone("youbot", '<keepout name="wall" type="box" xyz="0.3 0 0.3" size="0.06 1.2 1.4"/>')


@pytest.fixture(scope="module")
def ur5e():
    """The UR5e with a table at the flange's height (the shipped floor is 0.5 m below it, docs/robot-format.md):
    targets just below it are reachable, so the zone is what keeps the answers out."""
    return _with_zone("ur5e", '<keepout name="table" type="halfspace" xyz="0 0 0" normal="0 0 1"/>')


def _floor_targets(count: int = 4) -> np.ndarray:
    rng = np.random.default_rng(21)
    return np.c_[rng.uniform(-0.6, 0.6, (count, 2)), rng.uniform(-0.25, -0.03, count)]


def _wall_targets(count: int = 2) -> np.ndarray:
    rng = np.random.default_rng(22)
    return np.c_[rng.uniform(0.38, 0.5, count), rng.uniform(-0.15, 0.15, count), rng.uniform(0.05, 0.35, count)]


def _check_clear(robot, results):
    for res in results:
        assert res.zones_hit == () and res.penetration == 0.0
        assert robot.keepout.penetration_batch(res.q)[0] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("key", list(SETTINGS))
def test_targets_below_the_floor_get_clear_answers_near_the_best(key, ur5e):
    solver = _make(key, ur5e)
    targets = _floor_targets()
    results = [solver.position(t, q_seed=ur5e.home) for t in targets]
    _check_clear(ur5e, results)
    # the closest clear tool point is a capsule radius above the floor: no clear answer is closer
    bound = -targets[:, 2] + ur5e.keepout.geometry.arm_radii[-1]
    errors = np.array([r.error for r in results])
    assert np.all(errors >= bound - 1e-6)
    if key in SLACK:
        assert np.all(errors <= bound + SLACK[key]), (errors, bound)
    unzoned = _make(key, ur5e, zones=False)
    inside = [ur5e.keepout.penetration_batch(unzoned.position(t, q_seed=ur5e.home).q)[0] > 0 for t in targets]
    assert any(inside)  # without the zones the same targets are answered inside the floor


@pytest.mark.slow
@pytest.mark.parametrize("key", list(SETTINGS))
def test_targets_behind_a_wall_get_clear_answers(key, walled):
    solver = _make(key, walled)
    results = [solver.position(t, q_seed=walled.home) for t in _wall_targets()]
    _check_clear(walled, results)
    assert all(not r.success for r in results)  # behind the wall: out of reach, and said so honestly


@pytest.mark.parametrize("key", list(SETTINGS))
def test_velocity_steps_into_the_floor_stay_clear(key, ur5e):
    solver = _make(key, ur5e)
    q = ur5e.clamp(ur5e.home)
    for _ in range(6):  # the tool pushed down towards and into the floor
        res = solver.velocity(q, [0.0, 0.0, -0.5], 0.05)
        assert res.zones_hit == ()
        q = res.q
    assert ur5e.keepout.penetration_batch(q)[0] == 0.0


@pytest.mark.parametrize("key", list(SETTINGS))
def test_no_clear_configuration_is_said_in_the_result_not_raised(key):
    # a slab around the shoulder (which no joint moves off it), clear of the base: every configuration is inside
    robot = _with_zone("youbot", '<keepout name="flood" type="box" xyz="0 0 0.45" size="2 2 0.7"/>')
    solver = _make(key, robot, **({"time_limit": 0.2} if key != "ga" else {}))
    res = solver.position(robot.position(robot.home))
    assert res.zones_hit == ("flood",) and res.penetration > 0 and res.success is False
    assert res.to_json()["zones_hit"] == ["flood"]


def test_zones_false_ignores_them(ur5e):
    target = np.array([0.4, 0.1, -0.1])
    res = make_solver("dls", ur5e, zones=False).position(target, q_seed=ur5e.home)
    assert res.error < 1e-3 and ur5e.keepout.penetration_batch(res.q)[0] > 0
    # ignored by the solve, said in the result all the same (issue 19): not counted against success
    assert res.zones_hit == ur5e.keepout.hits(res.q) != () and res.penetration > 0 and res.success is True


def test_ga_cost_ranks_every_penetrating_individual_below_every_clear_one(ur5e):
    ga = GASolver(ur5e, seed=0)
    pop = np.random.default_rng(3).uniform(ur5e.lower, ur5e.upper, size=(400, ur5e.n))
    request = base.SolveRequest(np.array([0.3, 0.2, 0.1]), ur5e.home, np.inf)
    cost = ga.cost(pop, request)
    inside = ur5e.keepout.penetration_batch(pop) > 0
    assert inside.any() and (~inside).any()
    assert cost[inside].min() > cost[~inside].max()
    plain = GASolver(ur5e, seed=0, zones=False).cost(pop, request)
    assert np.array_equal(plain[~inside], cost[~inside])  # clear individuals cost what they did
