"""The best-achievable reference: ~0 on reachable targets, the true distance outside, cached on disk."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.reports import reference as refmod
from dhkit.reports.reference import REACHABLE_TOLERANCE, best_achievable, dense_samples, reference

ROBOTS = ["knuckle", "scara", "youbot"]


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return dhkit.load_robot(request.param)


def test_reachable_targets_give_zero(robot, tmp_path):
    rng = np.random.default_rng(11)
    q = rng.uniform(robot.lower, robot.upper, size=(400, robot.n))
    q = q[robot.keepout.penetration_batch(q) == 0.0][:25]  # reachable by a clear configuration (the crane's deck)
    targets = robot.fk_batch(q)
    ref = reference(robot, targets, directory=tmp_path)
    assert ref.error.shape == (25,)
    assert np.all(ref.error < 1e-9 * max(1.0, robot.workspace.scale))
    assert np.all(ref.reachable)
    # the returned q is inside the limits and really reaches the returned point
    assert np.all(ref.q >= robot.lower) and np.all(ref.q <= robot.upper)
    np.testing.assert_allclose(robot.fk_batch(ref.q), ref.position, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(targets - ref.position, axis=1), ref.error, atol=1e-12)


def test_far_target_gives_distance_to_nearest_reachable_point(robot, tmp_path):
    ws = robot.workspace
    origin = robot.base[:3, 3]
    far = np.array([origin + np.array([3.0, 2.0, 1.0]) * ws.scale,
                    ws.upper + 0.5 * ws.extent,
                    ws.lower - 0.25 * ws.extent])
    ref = reference(robot, far, directory=tmp_path)
    # never worse than dense sampling, and at the other side bounded by the reach sphere
    qs = dense_samples(robot, 100_000, seed=123)
    sampled = np.linalg.norm(robot.fk_batch(qs)[None, :, :] - far[:, None, :], axis=2).min(axis=1)
    assert np.all(ref.error <= sampled + 1e-12)
    assert np.all(ref.error <= ref.sample_error + 1e-12)
    lower_bound = np.linalg.norm(far - origin, axis=1) - ws.reach * 1.001
    assert np.all(ref.error >= lower_bound)
    assert not np.any(ref.reachable)


def test_reference_beats_local_perturbations(tmp_path):
    """A local optimum check: no small random move of the best q (within limits) does better."""
    robot = dhkit.load_robot("youbot")
    targets = robot.workspace.grid(3)
    ref = reference(robot, targets, directory=tmp_path)
    rng = np.random.default_rng(5)
    for i in range(len(targets)):
        moves = robot.clamp(ref.q[i] + rng.normal(scale=1e-3, size=(200, robot.n)))
        err = np.linalg.norm(robot.fk_batch(moves) - targets[i], axis=1)
        assert err.min() >= ref.error[i] - 1e-9


def test_cache_hit_is_identical_and_skips_the_computation(tmp_path, monkeypatch):
    robot = dhkit.load_robot("scara")
    targets = robot.workspace.grid(3)
    monkeypatch.setenv("DHKIT_CACHE_DIR", str(tmp_path))
    first = reference(robot, targets)
    files = list((tmp_path / "reference").glob("*.npz"))
    assert len(files) == 1 and files[0].name.startswith("scara-")
    assert not list((tmp_path / "reference").glob("*.tmp"))

    def boom(*args, **kwargs):
        raise AssertionError("the cache should have answered")

    monkeypatch.setattr(refmod, "compute_reference", boom)
    second = reference(robot, targets)
    for name in ("error", "q", "position", "sample_error", "targets"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    np.testing.assert_array_equal(best_achievable(robot, targets), first.error)
    # other targets or other kinematics are other keys
    with pytest.raises(AssertionError, match="cache"):
        reference(robot, targets[:-1])


def test_cache_key_follows_kinematics_not_text():
    from importlib import resources

    a = dhkit.load_robot("youbot")
    xml = (resources.files("dhkit.robots") / "youbot.xml").read_text()
    same = dhkit.robot_from_string(xml.replace("<robot ", "<!-- a comment -->\n<robot ", 1))
    targets = np.zeros((1, 3))

    def key(robot):
        return refmod._key(robot, targets, 10, 1, 1, 0)

    assert key(a) == key(same)
    assert key(a) != key(dhkit.load_robot("scara"))
    # the one robot key: a zone or a velocity limit is another robot, hence another reference
    walled = xml.replace("</robot>", '<keepout name="wall" type="halfspace" xyz="2 0 0" normal="-1 0 0"/></robot>')
    assert key(a) != key(dhkit.robot_from_string(walled))
    assert key(a) != key(dhkit.robot_from_string(xml.replace('velocity="90"', 'velocity="91"', 1)))


def test_corrupt_cache_file_is_recomputed(tmp_path):
    robot = dhkit.load_robot("scara")
    targets = robot.workspace.grid(2)
    first = reference(robot, targets, directory=tmp_path)
    (path,) = tmp_path.glob("*.npz")
    path.write_bytes(b"not a zip")
    again = reference(robot, targets, directory=tmp_path)
    np.testing.assert_array_equal(first.error, again.error)


def test_deterministic_without_cache():
    robot = dhkit.load_robot("knuckle")
    targets = robot.workspace.grid(3)
    a = reference(robot, targets, cache=False)
    b = reference(robot, targets, cache=False)
    np.testing.assert_array_equal(a.error, b.error)
    assert REACHABLE_TOLERANCE == 1e-4


def test_bad_targets_are_refused():
    robot = dhkit.load_robot("scara")
    with pytest.raises(InvalidParameterError, match="shape"):
        reference(robot, np.zeros((4, 2)), cache=False)
    with pytest.raises(InvalidParameterError, match="non-finite"):
        reference(robot, np.array([[0.0, np.nan, 0.0]]), cache=False)


def test_with_keep_out_zones_the_reference_is_the_best_clear_answer(tmp_path):
    """The solvers keep out of a robot's zones by default, so the yardstick does too: below a table at the
    UR5e's flange height no clear answer comes nearer than a capsule radius above it."""
    from importlib.resources import files

    from dhkit.model.robot import robot_from_string

    text = (files("dhkit.robots") / "ur5e.xml").read_text()
    table = robot_from_string(text.replace(
        "</robot>", '<keepout name="table" type="halfspace" xyz="0 0 0" normal="0 0 1"/></robot>'), "ur5e+table.xml")
    rng = np.random.default_rng(21)
    targets = np.c_[rng.uniform(-0.6, 0.6, (4, 2)), rng.uniform(-0.25, -0.03, 4)]
    ref = reference(table, targets, samples=20_000, directory=tmp_path)
    assert np.all(table.keepout.penetration_batch(ref.q) == 0.0)
    assert np.all(ref.error >= -targets[:, 2] + table.keepout.geometry.arm_radii[-1] - 1e-6)
    free = reference(dhkit.load_robot("ur5e"), targets, samples=20_000, directory=tmp_path)
    assert np.all(free.error < 1e-4)  # without the table the same targets are reached: the zone made the difference
