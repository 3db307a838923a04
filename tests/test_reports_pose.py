"""The full-pose benchmark (TRAC-IK's protocol): the FK re-check, the counting, the peers' models and the CLI."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

import dhkit
from dhkit.reports import pose as pb
from dhkit.solvers.base import Solver
from dhkit_cli.main import app


@pytest.fixture(scope="module")
def ur5e():
    return dhkit.load_robot("ur5e")


class Oracle(Solver):
    """Knows the sampled configurations (by target position) and answers them exactly."""

    name = "oracle"
    table: dict = {}

    def _solve(self, request):
        key = tuple(np.round(request.target, 9))
        return self.table.get(key, request.q_seed), 1, "converged"


def test_targets_are_seeded_reachable_and_inside_the_limits(ur5e):
    q1, t1 = pb.pose_targets(ur5e, 50, seed=4)
    q2, t2 = pb.pose_targets(ur5e, 50, seed=4)
    assert np.array_equal(q1, q2) and np.array_equal(t1, t2)
    assert np.all(q1 >= ur5e.lower) and np.all(q1 <= ur5e.upper)
    assert np.allclose(t1[7], ur5e.fk(q1[7]))
    assert np.allclose(pb.mid_pose(ur5e), 0.0)


def test_rotation_angle_is_accurate_near_zero():
    from dhkit.model.dh import rpy_matrix

    for angle in (1e-9, 1e-6, 0.3, 3.0):
        assert pb.rotation_angle(rpy_matrix(0, angle, 0)) == pytest.approx(angle, rel=1e-6)


def test_exact_answers_count_and_a_wrong_claim_is_caught(ur5e, monkeypatch):
    qs, targets = pb.pose_targets(ur5e, 6, seed=1)
    Oracle.table = {tuple(np.round(t[:3, 3], 9)): q for q, t in zip(qs, targets)}
    row = pb.run_one(ur5e, pb._DhkitSolver(ur5e, Oracle, {}), "oracle", (qs, targets))
    # exact answers all pass the FK re-check; one could still miss the 5 ms budget on a loaded machine
    assert (row.violations, row.wrong_claims, row.samples, row.accurate) == (0, 0, 6, 6)
    assert row.solved + row.over_time >= 6
    assert row.rate == row.solved / 6 and 0 < row.median_time_s <= row.p95_time_s

    # the same position with the wrist turned: the position-only success flag is a wrong claim
    class Twisted:
        def solve(self, target, q_seed):
            q = Oracle.table[tuple(np.round(target[:3, 3], 9))].copy()
            q[5] += 0.5 if q[5] < 0 else -0.5  # wrist 3 turns about the tool axis: same position
            return q, True, True

    row = pb.run_one(ur5e, Twisted(), "twisted", (qs, targets))
    assert row.solved == row.accurate == 0 and row.wrong_claims == 6 and row.violations == 0

    class Outside:
        def solve(self, target, q_seed):
            return ur5e.upper + 0.1, None, None

    row = pb.run_one(ur5e, Outside(), "outside", (qs, targets))
    assert row.violations == 6 and row.solved == 0 and row.wrong_claims is None


def test_a_missing_peer_is_a_row_with_the_reason(ur5e, monkeypatch):
    class Missing:
        def __init__(self, robot):
            raise ModuleNotFoundError("No module named 'nosuchpeer'", name="nosuchpeer")

    monkeypatch.setitem(pb.PEER_CLASSES, "nosuch", Missing)
    rows = pb.run_pose_benchmark([ur5e], [("dls", {})], peers=("nosuch",), samples=3)
    assert [r.solver for r in rows] == ["dls", "nosuch"]
    assert rows[0].samples == 3 and rows[0].solved is not None
    assert rows[1].solved is None and "not installed (nosuchpeer)" in rows[1].note


@pytest.mark.parametrize("name", ["panda", "gen3", "irb120"])
def test_the_mujoco_model_for_mink_has_dhkits_fk(name):
    mujoco = pytest.importorskip("mujoco", reason="mink's MuJoCo is in the peers extra")
    robot = dhkit.load_robot(name)
    model = mujoco.MjModel.from_xml_string(pb.mjcf(robot))
    data = mujoco.MjData(model)
    site = model.site("tool").id
    for q in np.random.default_rng(0).uniform(robot.lower, robot.upper, size=(10, robot.n)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        t = robot.fk(q)
        assert np.allclose(data.site_xpos[site], t[:3, 3], atol=1e-9)
        assert np.allclose(data.site_xmat[site].reshape(3, 3), t[:3, :3], atol=1e-9)


def test_cli_bench_pose_prints_the_table_with_trac_ik_beside(monkeypatch):
    from dhkit_cli import common

    monkeypatch.setattr(common.console, "width", 200)  # made at import: COLUMNS below comes too late for it
    result = CliRunner().invoke(app, ["bench", "--pose", "--robot", "ur5e", "--robot", "puma560", "--solver",
                                      "dls", "--no-peers", "--samples", "3"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "TRAC-IK published (UR5)" in result.output and "99.17 %" in result.output
    assert "ur5e dls: " in result.output and "puma560 dls: " in result.output
    bad = CliRunner().invoke(app, ["bench", "--pose", "--samples", "0"])
    assert bad.exit_code == 1 and "--samples must be >= 1" in bad.output


def test_the_solvers_are_interleaved_and_cpu_time_is_kept(ur5e, monkeypatch):
    calls = []

    class Recorder:
        def __init__(self, robot, name):
            self.name = name

        def solve(self, target, q_seed):
            calls.append(self.name)
            return q_seed, None, None

    monkeypatch.setitem(pb.PEER_CLASSES, "rec_a", lambda robot: Recorder(robot, "a"))
    monkeypatch.setitem(pb.PEER_CLASSES, "rec_b", lambda robot: Recorder(robot, "b"))
    rows = pb.run_pose_benchmark([ur5e], [], peers=("rec_a", "rec_b"), samples=3)
    assert calls == ["a", "b", "b", "a", "a", "b"]  # target by target, the first rotating
    assert all(r.mean_cpu_s is not None and r.mean_cpu_s >= 0 for r in rows)


@pytest.mark.parametrize("name", ["ur5e", "panda"])
def test_trac_ik_peer_has_dhkits_fk_and_its_answers_pass_the_recheck(name, capfd):
    pytest.importorskip("pytracik", reason="TRAC-IK's binding is in the peers extra")
    robot = dhkit.load_robot(name)
    peer = pb.TracIKPeer(robot)  # checks KDL's FK on the URDF against dhkit's
    qs, targets = pb.pose_targets(robot, 12, seed=2)
    row = pb.run_one(robot, peer, peer.label, (qs, targets))
    assert row.violations == 0 and row.wrong_claims == 0  # eps 1e-5/sqrt 3: a success passes the norm test
    assert row.accurate >= 6
    assert capfd.readouterr().out == ""  # the C++ side's prints are silenced
