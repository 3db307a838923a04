"""The full-pose IK benchmark with TRAC-IK's protocol, shared by ``dhkit bench --pose`` and ``benchmarks/pose.py``.

Per arm: ``samples`` (10 000 in the protocol) joint vectors drawn uniformly inside the limits (seeded),
their FK as the targets (so every target is reachable), the full pose requested at 1e-5 (position in
m, orientation in rad), every solve seeded from the nominal pose midway between the joint limits and
cut at 5 ms, keep-out zones off (the peers know none). Every answer is re-checked by FK here: a
solve counts when its position error is within 1e-5 m, its orientation error within 1e-5 rad, its
joints inside the limits and its time within the budget. Per solver: solve rate, average, median
and p95 time, CPU time, joint-limit violations, and wrong success claims (the solver said success,
the FK re-check says no). The solvers are interleaved target by target.

Peers run on the same targets in the same process, each in its documented set-up (see each class);
a peer that is not installed gives a row with the reason instead of numbers. No printing here.
"""

from __future__ import annotations

import math
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

POSITION_TOL = 1e-5  # [m]
ORIENTATION_TOL = 1e-5  # [rad]
TIME_LIMIT = 5e-3  # [s] per solve
SAMPLES = 10_000
ARMS = ("ur5e", "panda", "iiwa14", "irb120", "puma560", "gen3")
PEERS = ("placo", "ikpy", "rtb", "tracik", "pink", "mink")
# TRAC-IK's published figures with this protocol (C++; as quoted in issue 10): solve rate [%] and
# average time [ms]. Their UR5 is the closest to our ur5e (the same layout, other lengths).
TRAC_IK = {"ur5e": ("UR5", 99.17, 0.37), "panda": ("Panda", 99.88, 0.37), "iiwa14": ("iiwa 14", 99.92, 0.28),
           "irb120": ("IRB 120", 99.96, 0.24)}


@dataclass(frozen=True)
class PoseRow:
    """One solver on one arm. Times [s]; ``note`` says why a row has no numbers or what set-up it used."""

    robot: str
    solver: str
    samples: int
    solved: int | None = None  # within both tolerances, inside the limits and within the time budget
    rate: float | None = None  # solved / samples
    accurate: int | None = None  # within both tolerances and inside the limits, whatever the time
    mean_time_s: float | None = None
    median_time_s: float | None = None
    p95_time_s: float | None = None
    violations: int | None = None  # answers outside the joint limits
    wrong_claims: int | None = None  # success claimed but the FK re-check fails (None: no claim given)
    over_time: int | None = None  # answers that took longer than the budget
    note: str | None = None
    mean_cpu_s: float | None = None  # the process's CPU time per solve, all threads (TRAC-IK runs two)

    def to_json(self) -> dict:
        return asdict(self)


def pose_targets(robot, samples: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(q, T)``: ``(samples, n)`` seeded uniform joint vectors inside the limits and their tool poses."""
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, size=(samples, robot.n))
    return qs, robot.fk_batch_transforms(qs)


def mid_pose(robot) -> np.ndarray:
    return 0.5 * (robot.lower + robot.upper)


def rotation_angle(r: np.ndarray) -> float:
    """Angle [rad] of a 3x3 rotation, accurate near 0."""
    skew = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return float(np.arctan2(0.5 * np.linalg.norm(skew), 0.5 * (np.trace(r) - 1)))


def pose_error(robot, q, target: np.ndarray) -> tuple[float, float]:
    t = robot.fk(q)
    return float(np.linalg.norm(t[:3, 3] - target[:3, 3])), rotation_angle(target[:3, :3].T @ t[:3, :3])


# ---- solvers and peers: solve(T, q_seed) -> (q, claimed: bool | None) ------------------------------
class _DhkitSolver:
    def __init__(self, robot, name: str, params: dict):
        from dhkit.solvers import make_solver

        self.label = getattr(name, "name", name)
        _ = robot.workspace  # cached: computed here, not inside the first timed solve
        # zones off, as in the protocol: the peers know no keep-out zones, and a target inside one is no miss
        self.solver = make_solver(name, robot, tolerance=POSITION_TOL, orientation_tolerance=ORIENTATION_TOL,
                                  time_limit=TIME_LIMIT, **{"zones": False, **params})
        prepare = getattr(self.solver, "prepare", None)
        if callable(prepare):
            prepare()  # outside the timed solves, as a controller does at start

    def solve(self, target, q_seed):
        res = self.solver.position(target[:3, 3], q_seed=q_seed, rotation=target[:3, :3])  # no Euler angles
        # the solver's own claim: its success flag (1e-5 m and 1e-5 rad); the FK re-check checks both again
        return res.q, bool(res.success), bool(res.success)


class PlacoPeer:
    """Placo's own kinematics solver on the robot's URDF: one frame task (position and orientation),
    joint limits on, iterated (``solve(True)``) until the pose error is below the tolerance or 5 ms."""

    label = "placo (KinematicsSolver)"

    def __init__(self, robot):
        import placo

        self.robot = robot
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "robot.urdf"
            path.write_text(robot.to_urdf())
            self.wrapper = placo.RobotWrapper(str(path), placo.Flags.ignore_collisions)
        self.solver = placo.KinematicsSolver(self.wrapper)
        self.solver.mask_fbase(True)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(False)
        self.task = self.solver.add_frame_task("tool", np.eye(4))
        self.task.configure("tool", "soft", 1.0, 1.0)
        self.names = robot.joint_names

    def solve(self, target, q_seed):
        for name, v in zip(self.names, q_seed):
            self.wrapper.set_joint(name, float(v))
        self.wrapper.update_kinematics()
        self.task.T_world_frame = target
        end = time.perf_counter() + TIME_LIMIT
        converged = False
        while time.perf_counter() < end:
            self.solver.solve(True)
            self.wrapper.update_kinematics()
            t = self.wrapper.get_T_world_frame("tool")
            if (np.linalg.norm(t[:3, 3] - target[:3, 3]) <= POSITION_TOL
                    and rotation_angle(target[:3, :3].T @ t[:3, :3]) <= ORIENTATION_TOL):
                converged = True
                break
        q = np.array([self.wrapper.get_joint(n) for n in self.names])
        return q, converged, converged


class IkpyPeer:
    """ikpy ``Chain.inverse_kinematics`` with ``orientation_mode="all"`` (scipy least squares with the joint
    bounds), its defaults otherwise; it has no time limit, so a slow answer counts as over time."""

    label = "ikpy"

    def __init__(self, robot):
        from dhkit.reports.bench import IkpyPeer as Base

        self.base = Base(robot)

    def solve(self, target, q_seed):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            full = self.base.chain.inverse_kinematics(target[:3, 3], target_orientation=target[:3, :3],
                                                      orientation_mode="all",
                                                      initial_position=self.base._full(q_seed))
        return np.asarray(full[1:-1], dtype=float), None, None


class RTBPeer:
    """roboticstoolbox-python ``ik_LM`` (its C++ Levenberg-Marquardt, Chan's damping), joint limits on,
    residual tolerance 5e-11 (= 1e-5 of error), its default 30 iterations x 100 searches (random
    restarts after the first, which starts from the seed). It has no time limit: a slow answer counts
    as over time."""

    label = "rtb ik_LM (C++)"

    def __init__(self, robot):
        from dhkit.reports.bench import RTBPeer as Base

        self.model = Base(robot).model

    def solve(self, target, q_seed):
        # tool=I: the model's ETS already ends with the tool, and ik_LM's default (the model's tool)
        # would apply it a second time (rtb 1.5.0; found on the Panda, whose flange tool is not I).
        sol = self.model.ik_LM(target, q0=q_seed, tol=5e-11, joint_limits=True, method="chan", tool=np.eye(4))
        return np.asarray(sol.q, dtype=float), bool(sol.success), bool(sol.success)


class PinkPeer:
    """pink (differential IK on Pinocchio): one FrameTask (position and orientation cost 1), the
    configuration limit, QP solver daqp; steps of dt = 1 s (a full Gauss-Newton step at gain 1) until
    the pose error is below the tolerance or 5 ms."""

    label = "pink 4.4"

    def __init__(self, robot):
        import pink
        import pinocchio as pin
        from pink.limits import ConfigurationLimit

        self.pink, self.pin = pink, pin
        self.model = robot.to_pinocchio()
        self.data = self.model.createData()
        self.task = pink.tasks.FrameTask("tool", position_cost=1.0, orientation_cost=1.0, lm_damping=1e-6)
        self.limits = [ConfigurationLimit(self.model)]

    def solve(self, target, q_seed):
        pink, pin = self.pink, self.pin
        config = pink.Configuration(self.model, self.data, np.array(q_seed, dtype=float))
        self.task.set_target(pin.SE3(target))
        end = time.perf_counter() + TIME_LIMIT
        converged = False
        while time.perf_counter() < end:
            err = self.task.compute_error(config)
            if np.linalg.norm(err[:3]) <= POSITION_TOL and np.linalg.norm(err[3:]) <= ORIENTATION_TOL:
                converged = True
                break
            v = pink.solve_ik(config, [self.task], 1.0, solver="daqp", limits=self.limits, safety_break=False)
            config.integrate_inplace(v, 1.0)
        return np.array(config.q), converged, converged


def mjcf(robot) -> str:
    """A MuJoCo model of the arm: one body per joint at ``C_{i-1}``, hinge/slide about z, site ``tool``."""
    def pose_attrs(c):
        w, x, y, z = _quaternion(c[:3, :3])
        return 'pos="{!r} {!r} {!r}" quat="{!r} {!r} {!r} {!r}"'.format(*map(float, (*c[:3, 3], w, x, y, z)))

    parts = ['<mujoco model="dhkit"><compiler angle="radian"/><worldbody>']
    for i, j in enumerate(robot.joints):
        kind = "hinge" if j.revolute else "slide"
        parts.append(f'<body name="b{i}" {pose_attrs(robot.consts[i])}><inertial pos="0 0 0" mass="0.01" '
                     f'diaginertia="1e-5 1e-5 1e-5"/><joint name="{j.name}" type="{kind}" axis="0 0 1" '
                     f'limited="true" range="{float(j.lower)!r} {float(j.upper)!r}"/>')
    parts.append(f'<site name="tool" {pose_attrs(robot.consts[robot.n])}/>')
    parts.append("</body>" * robot.n + "</worldbody></mujoco>")
    return "".join(parts)


def _quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return w, x, y, z


class MinkPeer:
    """mink (differential IK on MuJoCo) on an MJCF built from the D-H table: one FrameTask on the
    ``tool`` site (position and orientation cost 1), the configuration limit, QP solver daqp, steps
    of dt = 1 s until the pose error is below the tolerance or 5 ms."""

    label = "mink 1.3 (MuJoCo)"

    def __init__(self, robot):
        import mink
        import mujoco

        self.mink = mink
        self.model = mujoco.MjModel.from_xml_string(mjcf(robot))
        self.config = mink.Configuration(self.model)
        self.task = mink.FrameTask("tool", "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1e-6)
        self.limits = [mink.ConfigurationLimit(self.model)]
        q = robot.lower + 0.37 * (robot.upper - robot.lower)
        self.config.update(q)
        t = self.config.get_transform_frame_to_world("tool", "site").as_matrix()
        if not np.allclose(t, robot.fk(q), atol=1e-9):
            raise RuntimeError("the MuJoCo model's FK differs from dhkit's")

    def solve(self, target, q_seed):
        mink = self.mink
        self.config.update(np.array(q_seed, dtype=float))
        self.task.set_target(mink.SE3.from_matrix(target))
        end = time.perf_counter() + TIME_LIMIT
        converged = False
        while time.perf_counter() < end:
            err = self.task.compute_error(self.config)
            if np.linalg.norm(err[:3]) <= POSITION_TOL and np.linalg.norm(err[3:]) <= ORIENTATION_TOL:
                converged = True
                break
            v = mink.solve_ik(self.config, [self.task], 1.0, solver="daqp", limits=self.limits)
            self.config.integrate_inplace(v, 1.0)
        return np.array(self.config.q), converged, converged


class _QuietStdout:
    """Silences the C++ side's writes to file descriptor 1 (TRAC-IK prints on a failed solve)."""

    def __enter__(self):
        import os
        import sys

        sys.stdout.flush()
        self.saved = os.dup(1)
        self.null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self.null, 1)
        return self

    def __exit__(self, *exc):
        import os

        os.dup2(self.saved, 1)
        os.close(self.saved)
        os.close(self.null)


class TracIKPeer:
    """TRAC-IK (C++: KDL's Newton with random restarts and an SQP, run in two threads, first answer
    wins), the PyPI binding ``pytracik`` on the robot's URDF (``Robot.to_urdf()``, the same FK), solve
    type Speed, its own 5 ms timeout. Its epsilon bounds each of the six twist components, so it gets
    ``1e-5 / sqrt(3)``: then its success means ``|dp| <= 1e-5`` m and ``|dw| <= 1e-5`` rad, the norm
    test used here. The binding's quirks, handled: joint limits read from the URDF as C++ float (set
    again in double), a failed solve returns garbage (the seed is the answer then), and the C++ side
    writes to stdout (silenced at the file-descriptor level while solving)."""

    label = "TRAC-IK (C++, Speed, eps 1e-5/sqrt 3)"

    def __init__(self, robot):
        import pytracik

        from dhkit.model.rotation import matrix_quaternion

        self.pytracik, self.quaternion = pytracik, matrix_quaternion
        with tempfile.TemporaryDirectory() as folder, _QuietStdout():
            path = Path(folder) / "robot.urdf"
            path.write_text(robot.to_urdf())
            self.solver = pytracik.TRAC_IK("base_link", "tool", path.read_text(), TIME_LIMIT,
                                           POSITION_TOL / math.sqrt(3.0), pytracik.SolveType.Speed)
        if pytracik.get_num_joints(self.solver) != robot.n:
            raise RuntimeError(f"TRAC-IK sees {pytracik.get_num_joints(self.solver)} joints, the robot has {robot.n}")
        pytracik.set_joint_limits(self.solver, [float(v) for v in robot.lower], [float(v) for v in robot.upper])
        q = robot.lower + 0.37 * (robot.upper - robot.lower)
        if not np.allclose(np.asarray(pytracik.fk(self.solver, q)), robot.fk(q), atol=1e-9):
            raise RuntimeError("TRAC-IK's FK (KDL on the URDF) differs from dhkit's")

    def solve(self, target, q_seed):
        x, y, z, w = self.quaternion(target[:3, :3])
        p = target[:3, 3]
        with _QuietStdout():
            r = self.pytracik.ik(self.solver, q_seed, float(p[0]), float(p[1]), float(p[2]), x, y, z, w)
        ok = bool(r[0] >= 0)
        return (np.asarray(r[1:], dtype=float) if ok else q_seed), ok, ok


PEER_CLASSES = {"placo": PlacoPeer, "ikpy": IkpyPeer, "rtb": RTBPeer, "tracik": TracIKPeer, "pink": PinkPeer,
                "mink": MinkPeer}


def make_peer(name: str, robot):
    return PEER_CLASSES[name](robot)


# ---- the run --------------------------------------------------------------------------------------
class _Tally:
    """One entry's counts over the targets, as :func:`run_one` and the interleaved run keep them."""

    def __init__(self, robot):
        self.robot = robot
        self.times, self.cpu = [], []
        self.solved = self.accurate = self.violations = self.wrong = self.over = 0
        self.any_claim = False

    def add(self, target, q, claimed, elapsed: float, cpu: float) -> None:
        robot = self.robot
        self.times.append(elapsed)
        self.cpu.append(cpu)
        q = np.asarray(q, dtype=float)
        inside = bool(np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9))
        ok = False
        if np.all(np.isfinite(q)):
            pos, rot = pose_error(robot, q, target)
            ok = pos <= POSITION_TOL and rot <= ORIENTATION_TOL and inside
        in_time = elapsed <= TIME_LIMIT * 1.02  # the last iteration may run a little over the budget
        self.violations += not inside
        self.over += not in_time
        if claimed is not None:
            self.any_claim = True
            self.wrong += bool(claimed) and not ok
        self.solved += ok and in_time
        self.accurate += ok

    def row(self, label: str) -> PoseRow:
        t, n = np.array(self.times), len(self.times)
        return PoseRow(robot=self.robot.name, solver=label, samples=n, solved=self.solved, rate=self.solved / n,
                       accurate=self.accurate, mean_time_s=float(t.mean()), median_time_s=float(np.median(t)),
                       p95_time_s=float(np.percentile(t, 95)), violations=self.violations,
                       wrong_claims=self.wrong if self.any_claim else None, over_time=self.over,
                       mean_cpu_s=float(np.mean(self.cpu)))


def _timed(entry, target, seed):
    """``(q, claimed, wall [s], CPU [s])`` of one solve; CPU is the process's, all threads together."""
    cpu0, start = time.process_time(), time.perf_counter()
    q, _success, claimed = entry.solve(target, seed.copy())
    elapsed = time.perf_counter() - start
    return q, claimed, elapsed, time.process_time() - cpu0


def run_one(robot, entry, label: str, qs_targets) -> PoseRow:
    """Every target through ``entry.solve`` from the mid-limit pose, re-checked by FK."""
    _qs, targets = qs_targets
    seed, tally = mid_pose(robot), _Tally(robot)
    for target in targets:
        q, claimed, elapsed, cpu = _timed(entry, target, seed)
        tally.add(target, q, claimed, elapsed, cpu)
    return tally.row(label)


def run_pose_benchmark(robots, solvers, *, peers=PEERS, samples: int = SAMPLES, seed: int = 0,
                       progress: Callable[[PoseRow], None] | None = None) -> list[PoseRow]:
    """Rows for every robot x (dhkit solver, then peer). ``solvers`` are ``(name, params)`` pairs.

    Interleaved: each target goes to every solver in turn (the first one rotating from target to
    target) before the next target, so that a change of the machine's load hits every row alike."""
    rows = []
    for robot in robots:
        targets = pose_targets(robot, samples, seed)[1]
        factories = [(name, lambda robot=robot, name=name, params=params: _DhkitSolver(robot, name, params))
                     for name, params in solvers]
        factories += [(name, lambda robot=robot, name=name: make_peer(name, robot)) for name in peers]
        slots = []  # (row, None) for a skipped entry, (entry, tally) for a live one, in the given order
        for name, factory in factories:
            try:
                slots.append((factory(), _Tally(robot)))
            except ImportError as exc:
                slots.append((PoseRow(robot=robot.name, solver=name, samples=samples,
                                      note=f"skipped: not installed ({exc.name or exc}); pip install -e '.[peers]'"),
                              None))
            except Exception as exc:  # a peer that cannot model this robot: say so, keep going
                slots.append((PoseRow(robot=robot.name, solver=name, samples=samples,
                                      note=f"skipped: {type(exc).__name__}: {exc}"), None))
        live = [(entry, tally) for entry, tally in slots if tally is not None]
        start_q = mid_pose(robot)
        for k, target in enumerate(targets):
            for j in range(len(live)):
                entry, tally = live[(k + j) % len(live)]
                q, claimed, elapsed, cpu = _timed(entry, target, start_q)
                tally.add(target, q, claimed, elapsed, cpu)
        for (entry, tally), (name, _) in zip(slots, factories):
            row = entry if tally is None else tally.row(getattr(entry, "label", name))
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows
