"""Generalisation suite: solvers on seeded random arms and target orders nobody tuned them on.

Arms (:func:`random_arm`): 3 to 7 joints, revolute and prismatic mixed, standard or modified D-H,
reach from 0.1 m to 50 m (log-uniform), random limits (one joint in five narrow: 5-20 degrees or a
short stroke), random base and tool offsets; plus the shipped robots. Targets per arm: half FK of
random configurations (inside), half uniform in the workspace box grown by 30 % (many outside).
Orders: ``cold`` (``reset()`` before every target), ``path`` (warm, a nearest-neighbour tour: each
target close to the last), ``arbitrary`` (warm, a seeded shuffle: each solve starts from a distant
answer). Reference: :func:`dhkit.reports.reference.best_achievable` (cached), checked against a
denser run (4x samples, 2x starts) on a sample of targets; the largest disagreement is printed.

Per solver and order: share within 1 mm of the best achievable (and inside the limits), limit
violations, wrong claims (``success`` with an FK error above the tolerance), median and p95 time.
Peers in the same run, each labelled with its settings: ``placo-best`` (Placo's documented set-up:
regularisation task plus random restarts), plain ``placo``, and ``ikpy`` (scipy least squares with
the joint bounds, on fewer targets: it takes milliseconds per solve).

Seed sets: constants are tuned on ``--set tune`` (arm seeds 0-99) and reported on ``--set report``
(arm seeds 1000-1099, never used while tuning).

    .venv/bin/python benchmarks/generalise.py [--set report] [--arms 12] [--targets 64]
        [--solvers memetic,placo-best,placo,dls] [--peers ikpy] [--no-shipped]

``--pose N``: instead, TRAC-IK's full-pose protocol on the seed set's random 6-7 joint arms.
``--solvers`` takes specs with parameters, as ``dhkit bench`` does: ``memetic:evidence_steps=6``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rich.console import Console
from rich.table import Table

import dhkit
from dhkit.model.robot import robot_from_string, shipped_robots
from dhkit.reports.reference import best_achievable
from dhkit.solvers import make_solver

SEED_SETS = {"tune": 0, "report": 1000}
WITHIN = 1e-3  # [m] a result counts when within 1 mm of the best achievable error
ORDERS = ("cold", "path", "arbitrary")
LABELS = {
    "memetic": "memetic (defaults)",
    "dls": "dls (defaults)",
    "placo": "placo (plain: regularisation 1e-2, no restarts)",
    "placo-best": "placo-best (regularisation task + 16 restarts)",
    "ga": "ga (defaults)",
    "ikpy": "ikpy (scipy least squares, bounds)",
}


def random_arm(seed: int):
    """A seeded random serial arm (a :class:`dhkit.Robot`); the same seed gives the same arm."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 8))
    reach = float(10 ** rng.uniform(np.log10(0.1), np.log10(50.0)))
    link = reach / n
    convention = str(rng.choice(["standard", "modified"]))
    rows = []
    for i in range(n):
        prismatic = i > 0 and rng.random() < 0.25
        theta = float(rng.choice([0.0, np.pi / 2, -np.pi / 2, rng.uniform(-np.pi, np.pi)]))
        alpha = float(rng.choice([0.0, np.pi / 2, -np.pi / 2, rng.uniform(-np.pi, np.pi)]))
        a = float(rng.uniform(0, link)) if rng.random() < 0.7 else 0.0
        d = float(rng.uniform(-link, link)) if rng.random() < 0.5 else 0.0
        narrow = rng.random() < 0.2
        if prismatic:
            stroke = link * (rng.uniform(0.05, 0.2) if narrow else rng.uniform(0.3, 1.5))
            lo = float(rng.uniform(-0.5, 0.5) * link)
            hi = lo + stroke
            kind = "prismatic"
        else:
            half = np.radians(rng.uniform(2.5, 10.0)) if narrow else np.radians(rng.uniform(30.0, 180.0))
            centre = rng.uniform(-np.pi + half, np.pi - half) if half < np.pi else 0.0
            lo, hi = float(centre - half), float(centre + half)
            kind = "revolute"
        rows.append(f'<joint name="j{i + 1}" type="{kind}" theta="{theta!s}" d="{d!s}" a="{a!s}" '
                    f'alpha="{alpha!s}" min="{lo!s}" max="{hi!s}" velocity="1"/>')
    base = (rng.uniform(-0.5, 0.5, 3) * reach).tolist()
    base_rpy = (rng.uniform(-np.pi, np.pi, 3) * (rng.random() < 0.5)).tolist()
    tool = (rng.uniform(-0.3, 0.3, 3) * link).tolist()
    xml = (f'<robot name="arm{seed}" format="1"><source>benchmarks/generalise.py random_arm({seed})</source>'
           f'<kinematics convention="{convention}" angle="rad" length="m">'
           f'<base xyz="{base[0]!s} {base[1]!s} {base[2]!s}" rpy="{base_rpy[0]!s} {base_rpy[1]!s} {base_rpy[2]!s}"/>'
           + "".join(rows) + f'<tool xyz="{tool[0]!s} {tool[1]!s} {tool[2]!s}" rpy="0 0 0"/></kinematics></robot>')
    return robot_from_string(xml, f"random_arm({seed})")


def suite_targets(robot, count: int, seed: int) -> np.ndarray:
    """``count`` targets ``(count, 3)``: half FK of random configurations, half in the grown box."""
    rng = np.random.default_rng(seed)
    inside = robot.fk_batch(rng.uniform(robot.lower, robot.upper, size=(count // 2, robot.n)))
    ws = robot.workspace
    grown = rng.uniform(-0.65, 0.65, size=(count - count // 2, 3)) * ws.extent + ws.center
    return np.concatenate([inside, grown])


def visiting_order(targets: np.ndarray, order: str, seed: int) -> np.ndarray:
    """Indices of ``targets`` in the visiting ``order`` (``cold`` and ``arbitrary``: a seeded shuffle)."""
    if order in ("cold", "arbitrary"):
        return np.random.default_rng(seed).permutation(len(targets))
    left = list(range(1, len(targets)))
    tour = [0]
    while left:  # nearest neighbour: each target close to the previous one
        d = np.linalg.norm(targets[left] - targets[tour[-1]], axis=1)
        tour.append(left.pop(int(np.argmin(d))))
    return np.array(tour)


def run_one(robot, name: str, targets, order: str, seed: int):
    """``(errors, (wall times, CPU times), inside, claimed, tolerance, order)`` of solver spec or peer
    ``name`` over ``targets``."""
    idx = visiting_order(targets, order, seed)
    errors, times, cpu = np.empty(len(idx)), np.empty(len(idx)), np.empty(len(idx))
    inside, claimed = np.ones(len(idx), bool), np.zeros(len(idx), bool)
    if name == "ikpy":
        from dhkit.reports.bench import make_peer

        peer, tolerance, q = make_peer("ikpy", robot), 1e-3, robot.home
        for k, i in enumerate(idx):
            seed_q = robot.home if order == "cold" else q
            start, start_cpu = time.perf_counter(), time.thread_time()
            q = peer.solve(targets[i], seed_q)
            times[k], cpu[k] = time.perf_counter() - start, time.thread_time() - start_cpu
            inside[k] = robot.within_limits(q, tol=1e-9)
            errors[k] = float(np.linalg.norm(robot.position(q) - targets[i]))
            claimed[k] = errors[k] <= tolerance
        return errors, (times, cpu), inside, claimed, tolerance, idx
    return run_orders(robot, name, targets, [order], seed)[order]


def run_orders(robot, name: str, targets, orders, seed: int) -> dict:
    """:func:`run_one`'s tuple per order for dhkit solver spec ``name``, the orders interleaved: one
    solver per order, and each target (they share the seeded visiting order unless ``path``) goes to
    every order's solver in turn before the next, so that the machine's load hits every order alike."""
    from dhkit.solvers.spec import solver_spec

    solver_name, params = solver_spec(name)  # "memetic:evidence_steps=6" works too
    runs = {}
    for order in orders:
        idx = visiting_order(targets, order, seed)
        solver = make_solver(solver_name, robot, **{"seed": seed, **params})
        if hasattr(solver, "prepare"):
            solver.prepare()  # the memetic archive: once per instance, as a controller does at start
        solver.position(targets[idx[0]])  # warms caches outside the timing
        solver.reset()
        runs[order] = (solver, idx, np.empty(len(idx)), np.empty(len(idx)), np.empty(len(idx)),
                       np.ones(len(idx), bool), np.zeros(len(idx), bool))
    for k in range(len(targets)):
        for j in range(len(orders)):
            order = orders[(k + j) % len(orders)]
            solver, idx, errors, times, cpu, inside, claimed = runs[order]
            i = idx[k]
            if order == "cold":
                solver.reset()
            start_cpu = time.thread_time()
            res = solver.position(targets[i])
            times[k], cpu[k] = res.time_s, time.thread_time() - start_cpu
            errors[k] = float(np.linalg.norm(robot.position(res.q) - targets[i]))  # re-checked by FK
            inside[k] = robot.within_limits(res.q, tol=0.0)
            claimed[k] = res.success
    return {order: (errors, (times, cpu), inside, claimed, solver.tolerance, idx)
            for order, (solver, idx, errors, times, cpu, inside, claimed) in runs.items()}


def check_reference(robot, targets, best, sample: int, seed: int) -> float:
    """The largest amount [m] by which a denser reference run beats ``best`` on a sample of targets."""
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(targets), size=min(sample, len(targets)), replace=False)
    dense = best_achievable(robot, targets[pick], samples=240_000, starts=16)
    return float(np.max(best[pick] - dense))


def pose_suite(first: int, arms: int, count: int, names, console) -> None:
    """TRAC-IK's protocol on the seed set's random 6-7 joint arms: random reachable configurations
    (seeded), the full pose asked at 1e-5 m and 1e-5 rad, 5 ms per solve, every solve seeded from the
    pose midway between the limits; answers re-checked by FK."""
    seeds = [s for s in range(first, first + 100) if random_arm(s).n >= 6][:arms]
    table = Table(title=f"Full pose at 1e-5 m / 1e-5 rad, 5 ms, seeded mid-limit: random 6-7 joint arms (seeds "
                        f"{', '.join(map(str, seeds))}), {count} poses each")
    for col in ("solver", "arm", "n", "solved", "rate", "avg ms", "med ms", "p95 ms", "cpu avg", "viol", "wrong"):
        table.add_column(col, justify="left" if col in ("solver", "arm") else "right")

    for name in names:
        for seed in seeds:
            robot = random_arm(seed)
            solver = make_solver(name, robot, seed=0, tolerance=1e-5, orientation_tolerance=1e-5, time_limit=5e-3,
                                 orientation_weight=0.1 * robot.workspace.reach)
            if hasattr(solver, "prepare"):
                solver.prepare()
            mid = (robot.lower + robot.upper) / 2
            rng = np.random.default_rng(seed)
            times, cpu, solved, viol, wrong = [], [], 0, 0, 0
            for q in rng.uniform(robot.lower, robot.upper, size=(count, robot.n)):
                goal = robot.fk(q)
                start_cpu = time.thread_time()
                res = solver.position(goal[:3, 3], rotation=goal[:3, :3], q_seed=mid)
                cpu.append(time.thread_time() - start_cpu)
                times.append(res.time_s)
                got = robot.fk(res.q)
                angle = np.arccos(np.clip((np.trace(goal[:3, :3].T @ got[:3, :3]) - 1) / 2, -1, 1))
                ok = np.linalg.norm(got[:3, 3] - goal[:3, 3]) <= 1e-5 and angle <= 1e-5
                solved += ok
                wrong += res.success and not ok
                viol += not robot.within_limits(res.q, tol=0.0)
            t = np.array(times)
            table.add_row(LABELS.get(name, name), robot.name, str(robot.n), f"{solved}/{count}",
                          f"{100 * solved / count:.2f} %", f"{1e3 * t.mean():.3f}", f"{1e3 * np.median(t):.3f}",
                          f"{1e3 * np.percentile(t, 95):.3f}", f"{1e3 * np.mean(cpu):.3f}", str(viol), str(wrong))
    console.print(table)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--set", choices=sorted(SEED_SETS), default="report")
    parser.add_argument("--arms", type=int, default=12)
    parser.add_argument("--targets", type=int, default=64)
    parser.add_argument("--solvers", default="memetic,placo-best,placo,dls")
    parser.add_argument("--peers", default="ikpy")
    parser.add_argument("--peer-targets", type=int, default=16, help="targets per arm for the slow peers")
    parser.add_argument("--orders", default=",".join(ORDERS))
    parser.add_argument("--no-shipped", action="store_true")
    parser.add_argument("--reference-sample", type=int, default=8)
    parser.add_argument("--pose", type=int, default=0, metavar="N",
                        help="instead: the full-pose protocol (TRAC-IK's), N poses on each of 6 random 6-7 joint arms")
    args = parser.parse_args(argv)
    first = SEED_SETS[args.set]
    if args.pose:
        pose_suite(first, 6, args.pose, [s for s in args.solvers.split(",") if s], Console(width=160))
        return 0
    robots = [random_arm(first + i) for i in range(args.arms)]
    if not args.no_shipped:
        robots += [dhkit.load_robot(name) for name in shipped_robots()]
    names = [s for s in args.solvers.split(",") if s] + [p for p in args.peers.split(",") if p]
    orders = [o for o in args.orders.split(",") if o]
    console = Console(width=160)
    stats: dict = {(n, o): {"err": [], "best": [], "t": [], "cpu": [], "inside": [], "claim": [], "tol": 1e-3}
                   for n in names for o in orders}
    worst_reference = 0.0
    for r_index, robot in enumerate(robots):
        targets = suite_targets(robot, args.targets, seed=first + 500 + r_index)
        best = best_achievable(robot, targets)
        worst_reference = max(worst_reference, check_reference(robot, targets, best, args.reference_sample,
                                                               seed=first + r_index))
        for name in names:
            use = targets[: args.peer_targets // 2].tolist() + targets[len(targets) // 2:][
                : args.peer_targets - args.peer_targets // 2].tolist() if name == "ikpy" else None
            t_run = np.array(use) if use is not None else targets
            b_run = best_achievable(robot, t_run) if use is not None else best
            if name == "ikpy":
                done = {order: run_one(robot, name, t_run, order, seed=first + r_index) for order in orders}
            else:
                done = run_orders(robot, name, t_run, orders, seed=first + r_index)
            for order in orders:
                err, times, inside, claimed, tol, idx = done[order]
                s = stats[(name, order)]
                s["err"].append(err)
                s["best"].append(b_run[idx])
                s["t"].append(times[0])
                s["cpu"].append(times[1])
                s["inside"].append(inside)
                s["claim"].append(claimed)
                s["tol"] = tol
        console.print(f"[dim]{robot.name}: n={robot.n}, {robot.convention}, reach {robot.workspace.reach:.3g} m[/dim]")
    shipped = ", plus the shipped robots" if not args.no_shipped else ""
    table = Table(title=f"Generalisation suite, seed set '{args.set}' (arm seeds {first}-{first + args.arms - 1}"
                        f"{shipped}), {args.targets} targets per arm")
    for col in ("solver", "order", "N", "<=1mm best", "viol", "wrong", "med ms", "p95 ms", "cpu med", "cpu p95",
                "max exc m"):
        table.add_column(col, justify="left" if col in ("solver", "order") else "right")
    for name in names:
        for order in orders:
            s = stats[(name, order)]
            err, best, t, cpu = (np.concatenate(s[k]) for k in ("err", "best", "t", "cpu"))
            inside, claim = np.concatenate(s["inside"]), np.concatenate(s["claim"])
            ok = (err <= best + WITHIN) & inside
            table.add_row(LABELS.get(name, name), order, str(len(err)), f"{100 * ok.mean():.2f} %",
                          str(int((~inside).sum())), str(int((claim & (err > s["tol"])).sum())),
                          f"{1e3 * np.median(t):.2f}", f"{1e3 * np.percentile(t, 95):.2f}",
                          f"{1e3 * np.median(cpu):.2f}", f"{1e3 * np.percentile(cpu, 95):.2f}",
                          f"{float(np.max(err - best)):.3g}")
    console.print(table)
    console.print(f"reference check: a denser run (4x samples, 2x starts) beat the reference by at most "
                  f"{worst_reference:.3g} m on {args.reference_sample} targets per arm")
    console.print("med/p95 ms: wall time per solve (the solver's time_s, after prepare()); cpu: the thread's CPU "
                  "time for the same call (not counting time the OS gave to other jobs on a shared CPU)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
