"""One ``dhkit ik`` run: targets checked and solved in order, each answer judged against the best achievable
error, with its JSON record, the keep-out zones its target is in, why the solver stopped, and what an arm
that cannot serve every orientation serves (the CLI prints it; keys in docs/cli-json.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dhkit.errors import DHKitError, InvalidParameterError

SERVED_DEG = 1.0  # [deg] an orientation reached within this counts as served (the note says so)


def check_target_value(value: float, *, where: str) -> None:
    """A target coordinate [m] must be finite and within the robot file's length bound (10 km)."""
    from dhkit.model.robotfile import MAX_LENGTH

    if not (np.isfinite(value) and abs(value) <= MAX_LENGTH):
        raise InvalidParameterError(
            f"{where}: {value:g} m is not a target dhkit solves for; coordinates are finite and within "
            f"+-{MAX_LENGTH:g} m (10 km, the bound on every length in a robot file)"
        )


def read_targets_csv(path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Targets ``(N, 3)`` [m], roll-pitch-yaw ``(N, 3)`` [rad] or None, quaternions ``(N, 4)`` ``(x, y, z, w)``
    or None, from a CSV whose header is ``x,y,z``, ``x,y,z,roll,pitch,yaw`` or ``x,y,z,qx,qy,qz,qw``;
    read by :mod:`dhkit.tables`, errors name ``file:line``."""
    from dhkit.tables import POSE_COLUMNS, QUATERNION_COLUMNS, read_targets

    table = read_targets(path)  # its columns, bounds and quaternions checked there
    rpy = table.data[:, 3:6] if table.columns == POSE_COLUMNS else None
    quaternions = table.data[:, 3:7] if table.columns == QUATERNION_COLUMNS else None
    return table.data[:, :3], rpy, quaternions


def best_achievable(robot, targets: np.ndarray):
    """Best achievable errors ``(N,)`` [m] from the reference, or ``None`` if it is not available."""
    try:
        from dhkit.reports.reference import best_achievable as best
    except ImportError:
        return None
    return best(robot, targets)


def achieved(result, best) -> bool:
    """The exit-code rule: the answer is within the tolerance of the best achievable (0 if unknown)."""
    return result.error <= (0.0 if best is None else best) + result.tolerance


def answer_record(result, best) -> dict:
    """An answer's JSON record: the result's, with the best achievable error and the exit-code rule's verdict."""
    out = result.to_json()
    if best is not None:
        from dhkit.reports.reference import REACHABLE_TOLERANCE

        out["best_error"] = float(best)
        out["reachable"] = bool(best < REACHABLE_TOLERANCE)
    out["achieved"] = achieved(result, best)
    return out


def zones_containing(robot, point) -> list[str]:
    """The keep-out zones (of the arm: not those for the hook alone) that contain the point ``(3,)`` [m]."""
    zones = robot.keepout.zones if robot.keepout else ()
    p = np.asarray(point, dtype=float)[None]
    return [z.name for z in zones if z.applies != "hook" and z.signed_distance(p)[0] < 0.0]


def stop_text(solver, res) -> str:
    """Why the solver stopped, in words that do not claim more than the solver checked."""
    reason = res.reason
    if reason == "converged" and hasattr(solver, "target_cost"):  # the GA's stop is on its own cost
        from dhkit.reports.units import length_text

        cost = float(solver.target_cost)
        size = length_text(cost * float(solver.robot.workspace.scale))
        return (
            f"stopped: cost < {cost:g} (the paper's stop: {cost * 100:g} % of the workspace size, {size}; "
            f"reason '{reason}')"
        )
    if reason.startswith(("time_limit", "time limit")):
        return f"stopped: time limit {solver.time_limit * 1e3:g} ms (reason '{reason}')"
    return f"stopped: {reason}"


def serve_orientation(solver, point, rpy, result):
    """``(result, note)``: an arm that cannot serve every rotation while holding a position (fewer than six
    joints, :mod:`dhkit.solvers.orientation`) gets its position solved first and the servable part of the
    orientation in the position's null space, when that is the better answer (position within the
    tolerance first, then the smaller orientation error); ``note`` (None for a full arm) says what it serves."""
    from dhkit.model.dh import rpy_matrix
    from dhkit.solvers.orientation import best_pose_answer

    result, served, position_first = best_pose_answer(solver, point, rpy_matrix(*rpy), result)
    if served.full:
        return result, None
    how = ("solved the position first and turned the tool towards the orientation as far as holding the "
           "position allows" if position_first else "the solver's answer weighs both and is the better one")
    left = np.degrees(result.orientation_error)
    if left <= SERVED_DEG:  # the arm cannot serve every orientation, but this one it can
        message = (f"this {solver.robot.n}-joint arm cannot serve every orientation ({served.describe()}); this one "
                   f"it reaches within {left:.2f} deg")
    else:
        message = (f"the asked orientation is not one this {solver.robot.n}-joint arm can control: "
                   f"{served.describe()}; {how} (remaining orientation error {left:.2f} deg)")
    return result, {"full": False, "position_first": bool(position_first), "message": message, **served.to_json()}


@dataclass(frozen=True)
class IKAnswers:
    """Every target's answer: ``results`` (IKResult), ``notes`` (the orientation served, or None), ``ref`` the
    reference's best achievable errors ``(N,)`` [m] (None without it), ``best`` the best known (a verified
    answer may beat the reference), ``records`` the JSON records, ``warning`` why there is no reference."""

    results: list
    notes: list
    ref: np.ndarray | None
    best: np.ndarray | None
    records: list = field(repr=False)
    warning: str | None = None

    @property
    def achieved(self) -> bool:
        """Every answer within the tolerance of its best achievable error (exit code 0)."""
        return all(rec["achieved"] for rec in self.records)


def solve_targets(robot, solver, points: np.ndarray, *, rpy=None, quaternions=None,
                  reference: bool = True) -> IKAnswers:
    """Solve ``points`` ``(N, 3)`` [m] in order (each warm-starts from the previous), asking for ``rpy``
    ``(N, 3)`` [rad] or ``quaternions`` ``(N, 4)`` when given, and judge each answer."""
    _ = robot.workspace  # computed (and cached) here, not inside the first timed solve
    results = [solver.position(p, rpy=None if rpy is None else rpy[i],
                               rotation=None if quaternions is None else quaternions[i]) for i, p in enumerate(points)]
    notes = [None] * len(results)  # an orientation the arm cannot serve: what it serves, and how it solved
    if rpy is not None:
        for i, p in enumerate(points):
            results[i], notes[i] = serve_orientation(solver, p, rpy[i], results[i])
    ref = warning = None
    if reference:
        try:
            ref = best_achievable(robot, points)
        except DHKitError as exc:
            warning = f"no best-achievable reference: {exc}"
    # the reference is an estimate: a solver's own verified answer may beat it, and then that is the best
    best = None if ref is None else np.minimum(ref, [res.error for res in results])
    records = [answer_record(res, None if best is None else best[i]) for i, res in enumerate(results)]
    for rec, p in zip(records, points):  # a target inside a keep-out zone: which one
        inside = zones_containing(robot, p)
        if inside:
            rec["target_in_zones"] = inside
    if rpy is not None:  # the asked orientation beside its orientation_error [rad]
        for rec, angles, note in zip(records, rpy, notes):
            rec["target_rpy"] = [float(a) for a in angles]
            if note is not None:
                rec["orientation"] = note
    if quaternions is not None:  # the asked orientation (normalised) beside its orientation_error [rad]
        for rec, quat in zip(records, quaternions):
            rec["target_quaternion"] = [float(v) for v in quat / np.linalg.norm(quat)]
    return IKAnswers(results, notes, ref, best, records, warning)
