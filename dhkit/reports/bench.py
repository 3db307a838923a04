"""The IK grid benchmark (issue 3), shared by ``dhkit bench`` and ``benchmarks/ik_grid.py``.

For each robot: ``n**3`` targets equally spaced in the workspace box (``robot.workspace.grid``,
corners included; 8**3 = 512), the best achievable error per target from
:mod:`dhkit.reports.reference` (cached), then for each solver a **cold** run (``reset()`` before every
target, so each solve starts from the robot's home) and a **warm** run (targets visited in snake
order, so that consecutive targets are neighbours, carrying the solver's state: previous solution,
population). Per run: median and p95 solve time, median/p95/max error, how many targets end within
1 mm of the best achievable, and how many returned joint vectors violate the limits.

A solver with a ``prepare()`` method (the memetic solver's archive, 0.3-0.7 s) has it called once
before its run, outside the timed solves, as a controller does at start; its rows say
``prepared=True``. The times are each result's own ``time_s``.

Peers (roboticstoolbox-python's ``ikine_LM`` and ikpy) run on the same targets where they are
installed; they are wrapped here, not registered as dhkit solvers, and their raw answers are scored
(a peer's out-of-limit answer counts as a violation; dhkit solvers always clamp).

No printing here: :func:`run_benchmark` returns rows and reports progress through a callback.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import numpy as np

from dhkit.errors import InvalidParameterError
from dhkit.model.workspace import snake_order
from dhkit.solvers.spec import parse_solver_spec, solver_spec

WITHIN = 1e-3  # [m] a target counts as solved when its error is within this of the best achievable
PEERS = ("rtb", "ikpy")


@dataclass(frozen=True)
class BenchRow:
    """One solver in one mode on one robot. Times [s], errors [m]; ``note`` explains a missing row."""

    robot: str
    solver: str
    mode: str  # "cold" or "warm"
    targets: int
    median_time_s: float | None = None
    p95_time_s: float | None = None
    median_error: float | None = None
    p95_error: float | None = None
    max_error: float | None = None
    within: int | None = None  # targets within WITHIN of the best achievable (and inside the limits)
    claimed: int | None = None  # targets the solver called a success
    wrong_claims: int | None = None  # success claimed with the error outside the tolerance
    violations: int | None = None  # returned joint vectors outside the limits
    at_time_limit: int | None = None  # answers that stopped at the time limit (dhkit solvers)
    note: str | None = None
    prepared: bool | None = None  # the solver's prepare() ran before the timed solves

    def to_json(self) -> dict:
        return asdict(self)


# ---- peers --------------------------------------------------------------------------------------
class _Peer:
    """A peer IK library on a dhkit robot: ``solve(target, q_seed) -> q`` (raw, maybe outside limits)."""

    name = "peer"

    def __init__(self, robot):
        self.robot = robot


class RTBPeer(_Peer):
    """roboticstoolbox-python ``DHRobot.ikine_LM``: position mask, joint limits on, its defaults else."""

    name = "rtb ikine_LM"

    def __init__(self, robot, seed: int = 0):
        super().__init__(robot)
        import roboticstoolbox as rtb
        from spatialmath import SE3

        links = []
        for j in robot.joints:
            qlim = [j.lower, j.upper]
            if robot.convention == "standard":
                revolute, prismatic = rtb.RevoluteDH, rtb.PrismaticDH
            else:
                revolute, prismatic = rtb.RevoluteMDH, rtb.PrismaticMDH
            if j.revolute:  # the joint variable adds to theta: rtb calls that the offset
                links.append(revolute(d=j.d, a=j.a, alpha=j.alpha, offset=j.theta, qlim=qlim))
            else:  # the joint variable adds to d
                links.append(prismatic(theta=j.theta, a=j.a, alpha=j.alpha, offset=j.d, qlim=qlim))
        self._se3 = SE3
        self.model = rtb.DHRobot(links, base=SE3(robot.base), tool=SE3(robot.tool), name=robot.name)
        self.seed = seed
        q = robot.lower + 0.37 * (robot.upper - robot.lower)
        if not np.allclose(self.model.fkine(q).A, robot.fk(q), atol=1e-9):
            raise RuntimeError("the rtb model's FK differs from dhkit's")

    def solve(self, target, q_seed):
        sol = self.model.ikine_LM(self._se3.Trans(*target), q0=q_seed, mask=[1, 1, 1, 0, 0, 0],
                                  joint_limits=True, seed=self.seed)
        return np.asarray(sol.q, dtype=float)


class IkpyPeer(_Peer):
    """ikpy ``Chain.inverse_kinematics`` (scipy least squares with the joint bounds), position only."""

    name = "ikpy"

    def __init__(self, robot):
        super().__init__(robot)
        import ikpy.chain
        import ikpy.link

        from dhkit.model.dh import matrix_rpy

        links = [ikpy.link.OriginLink()]
        for i, j in enumerate(robot.joints):
            c = robot.consts[i]  # the fixed transform before joint i's motion
            motion = ({"rotation": np.array([0.0, 0.0, 1.0])} if j.revolute else
                      {"translation": np.array([0.0, 0.0, 1.0]), "joint_type": "prismatic"})
            links.append(ikpy.link.URDFLink(j.name, c[:3, 3], matrix_rpy(c[:3, :3]),
                                            bounds=(j.lower, j.upper), **motion))
        c = robot.consts[robot.n]
        links.append(ikpy.link.URDFLink("tool", c[:3, 3], matrix_rpy(c[:3, :3]), joint_type="fixed"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ikpy warns about the inactive origin and tool links
            self.chain = ikpy.chain.Chain(links, active_links_mask=[False] + [True] * robot.n + [False])
        q = robot.lower + 0.37 * (robot.upper - robot.lower)
        if not np.allclose(self.chain.forward_kinematics(self._full(q)), robot.fk(q), atol=1e-9):
            raise RuntimeError("the ikpy chain's FK differs from dhkit's")

    def _full(self, q):
        return np.concatenate([[0.0], q, [0.0]])

    def solve(self, target, q_seed):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            full = self.chain.inverse_kinematics(np.asarray(target), initial_position=self._full(q_seed))
        return np.asarray(full[1:-1], dtype=float)


def make_peer(name: str, robot) -> _Peer:
    if name == "rtb":
        return RTBPeer(robot)
    if name == "ikpy":
        return IkpyPeer(robot)
    raise InvalidParameterError(f"no peer named '{name}'; peers: {', '.join(PEERS)}")


# ---- runs ---------------------------------------------------------------------------------------
def _summary(robot, label, mode, errors, times, best, qs, claimed, tolerance, at_limit, note=None):
    errors, times = np.asarray(errors), np.asarray(times)
    inside = np.array([robot.within_limits(q, tol=0.0) for q in qs])
    ok = (errors <= best + WITHIN) & inside
    claimed = np.asarray(claimed, dtype=bool)
    return BenchRow(robot=robot.name, solver=label, mode=mode, targets=len(errors),
                    median_time_s=float(np.median(times)), p95_time_s=float(np.percentile(times, 95)),
                    median_error=float(np.median(errors)), p95_error=float(np.percentile(errors, 95)),
                    max_error=float(errors.max()), within=int(ok.sum()), claimed=int(claimed.sum()),
                    wrong_claims=int(np.sum(claimed & (errors > tolerance))),
                    violations=int(np.sum(~inside)), at_time_limit=at_limit, note=note)


def run_solver(robot, spec: str, targets, best, mode: str, *, seed: int = 0,
               time_limit: float | None = None) -> BenchRow:
    """One dhkit solver (``spec`` as in :func:`parse_solver_spec`) over ``targets`` in that order."""
    from dhkit.solvers import make_solver

    name, params = solver_spec(spec)
    params.setdefault("seed", seed)
    if time_limit is not None:
        params.setdefault("time_limit", time_limit)
    solver = make_solver(name, robot, **params)
    prepared = callable(getattr(solver, "prepare", None))
    if prepared:
        solver.prepare()  # one-time set-up (the memetic archive) outside the timed solves
    errors, times, qs, claimed, at_limit = [], [], [], [], 0
    for target in targets:
        if mode == "cold":
            solver.reset()
        res = solver.position(target)
        errors.append(res.error)
        times.append(res.time_s)
        qs.append(res.q)
        claimed.append(res.success)
        at_limit += "time" in res.reason
    row = _summary(robot, spec, mode, errors, times, best, qs, claimed, solver.tolerance, at_limit)
    return replace(row, prepared=prepared)


def run_peer(robot, name: str, targets, best, mode: str, tolerance: float = 1e-3) -> BenchRow:
    """A peer library over ``targets``; a cold run starts each from home, a warm one from the last answer."""
    peer = make_peer(name, robot)
    errors, times, qs = [], [], []
    seed = robot.home
    for target in targets:
        start = time.perf_counter()
        q = peer.solve(target, seed)
        times.append(time.perf_counter() - start)
        errors.append(float(np.linalg.norm(target - robot.fk_batch(q[None])[0])))
        qs.append(q)
        if mode == "warm":
            seed = robot.clamp(q)  # a peer's answer may leave the limits: its next seed may not
    # peers have no honest success flag of ours: count "claimed" as within the tolerance
    return _summary(robot, PEER_LABELS[name], mode, errors, times, best, qs,
                    np.asarray(errors) <= tolerance, tolerance, None)


PEER_LABELS = {"rtb": "rtb ikine_LM", "ikpy": "ikpy"}


def default_bench_solvers() -> list[str]:
    """Every registered solver, plus the paper's bare GA carry-over (no immigrants) to show its effect."""
    from dhkit.solvers import available_solvers

    names = available_solvers()
    return names + (["ga:refresh=False"] if "ga" in names else [])


def run_benchmark(robots, solvers, *, peers=PEERS, modes=("cold", "warm"), grid: int = 8, seed: int = 0,
                  time_limit: float | None = None, jobs: int = 1,
                  progress: Callable[[BenchRow], None] | None = None) -> list[BenchRow]:
    """Every solver spec and peer, in every mode, on every robot (names or :class:`Robot`).

    ``jobs > 1`` runs the (robot, solver, mode) runs on that many Dask workers
    (:mod:`dhkit.parallel`, as ``dhkit sweep`` and ``grid-report --jobs``); the rows come back
    in the same order, but each run's times then share the machine with the others.
    """
    import dhkit
    from dhkit.errors import UnknownSolverError
    from dhkit.parallel import run_parallel
    from dhkit.reports.reference import best_achievable
    from dhkit.solvers import available_solvers

    known = available_solvers()
    for spec in solvers:  # a typo fails now, not after minutes of benchmarking
        name, _ = parse_solver_spec(spec)
        if name not in known:
            raise UnknownSolverError(f"no solver named '{name}'; available: {', '.join(known)}")
        solver_spec(spec)  # a badly typed value fails now too
    for peer in peers:
        if peer not in PEERS:
            raise InvalidParameterError(f"no peer named '{peer}'; peers: {', '.join(PEERS)}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InvalidParameterError(f"jobs must be an integer >= 1; got {jobs!r}")
    tasks = []
    for robot in robots:
        robot = dhkit.load_robot(robot) if isinstance(robot, str) else robot
        targets = robot.workspace.grid(grid)
        best = best_achievable(robot, targets)
        order = {"cold": np.arange(len(targets)), "warm": snake_order(grid)}
        runs = [(spec, False) for spec in solvers] + [(peer, True) for peer in peers]
        for spec, is_peer in runs:
            for mode in modes:
                idx = order[mode]
                tasks.append((robot if jobs == 1 else (robot.spec, robot.workspace), spec, is_peer, mode,
                              targets[idx], best[idx], seed, time_limit))
    rows: list[BenchRow | None] = [None] * len(tasks)
    skip: set[tuple[str, str]] = set()  # (robot, spec) whose cold run found the package missing

    def done(index: int, row: BenchRow) -> None:
        rows[index] = row
        if progress is not None and (row.robot, tasks[index][1]) not in skip:
            progress(row)
        if row.note and row.note.startswith("not installed"):
            skip.add((row.robot, tasks[index][1]))

    run_parallel(_bench_run, tasks, jobs=jobs, progress=done)
    out, seen_missing = [], set()
    for task, row in zip(tasks, rows):
        if (row.robot, task[1]) in seen_missing:
            continue  # the warm run fails the same way as the cold one: one row says so
        out.append(row)
        if row.note and row.note.startswith("not installed"):
            seen_missing.add((row.robot, task[1]))
    return out


def _bench_run(task: tuple) -> BenchRow:
    """One (robot, solver or peer, mode) run; in this process (a Robot) or on a worker (its spec)."""
    from dhkit.errors import DHKitError

    robot, spec, is_peer, mode, targets, best, seed, time_limit = task
    if isinstance(robot, tuple):
        from dhkit.model.robot import Robot

        spec_, workspace = robot
        robot = Robot(spec_)
        robot.__dict__["workspace"] = workspace  # the parent's: not recomputed on the worker
    try:
        if is_peer:
            return run_peer(robot, spec, targets, best, mode)
        return run_solver(robot, spec, targets, best, mode, seed=seed, time_limit=time_limit)
    except DHKitError:  # a bad parameter is the user's to fix
        raise
    except ImportError as exc:
        return BenchRow(robot.name, PEER_LABELS.get(spec, spec), mode, len(targets), note=f"not installed: {exc}")
    except Exception as exc:  # a peer or plugin that breaks must not sink the whole run
        return BenchRow(robot.name, PEER_LABELS.get(spec, spec), mode, len(targets),
                        note=f"failed: {type(exc).__name__}: {exc}")
