"""The sway report: standard crane manoeuvres on the MuJoCo plant with each anti-sway method.

Manoeuvres (velocity mode, the operator's tip velocity as a function of time, open loop, on a vessel at
rest): ``slew30`` turns the tip 30 degrees about the slew axis at 3 deg/s and stops; ``luff_out`` moves
the tip 4 m radially outwards at 0.5 m/s and stops; ``figure8`` draws a 10 m x 5 m figure of eight in
the horizontal plane in 40 s and stops. Each at a short (6 m) and a long (24 m) rope. The operator
moves the stick to full speed in ``RAMP`` = 2 s and back (a step drives the plant's servos into their
acceleration limits, a nonlinearity no shaper undoes). The commanded joint speeds stay below 75 % of
the limits (``speed_use`` in the runs): a first figure-8 in 24 s saturated a joint, the crane left the
horizontal plane and the comparison meant nothing, so its time was lengthened on that criterion.

Per run: ``max_swing`` [rad], the largest rope angle from the vertical while the command runs;
``move_time`` [s], from the first command until the tip has stopped (speed below 2 cm/s for good);
``residual_swing`` [rad], the largest rope angle over the two pendulum periods after the tip stopped
(or the run's last two periods if it never did). The shapers are also run tuned for a rope 20 % too
long and 20 % too short (``rope_error`` 0.2 and -0.2), and so is the feedback (its gain uses the length).

Nothing here is tuned on these numbers: the shapers are the textbook formulas for the pendulum
``omega = sqrt(g / L)``, the feedback's damping ratio 0.5 is a choice from theory, and the thresholds
(2 cm/s, two periods) were fixed before the first run.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dhkit.control.controller import Controller
from dhkit.control.mapping import ControlInput, Mapping
from dhkit.control.shaping import METHODS, SHAPERS, AntiSway, SwingMeasurement, has_hanging_hook, pendulum_frequency
from dhkit.errors import InvalidParameterError
from dhkit.jsonable import jsonable
from dhkit.sim.plant import MujocoPlant
from dhkit.solvers.base import make_solver

DEFAULT_DT = 0.05  # [s] the control tick
SOLVE_BUDGET = 5.0  # [s] per solve (the solvers stop long before on their iteration limits)
MANOEUVRES = ("slew30", "luff_out", "figure8")
ROPES = {"short": 6.0, "long": 24.0}  # [m]
ROPE_ERRORS = (-0.2, 0.0, 0.2)
START_OFFSET = np.array([-4.0, 0.0, 6.0])  # [m] from the mapping's centre: the boom up, room to luff out
STOP_SPEED = 0.02  # [m/s] the tip has stopped below this
RESIDUAL_PERIODS = 2.0
TAIL_PERIODS = 4.0  # the run goes on this many periods after the command ends
RAMP = 2.0  # [s] the operator moves the stick to full deflection (and back) in this time
SLEW_RATE = math.radians(3.0)  # [rad/s]
SLEW_ANGLE = math.radians(30.0)
LUFF_SPEED, LUFF_DISTANCE = 0.5, 4.0  # [m/s], [m]
EIGHT_SIZE, EIGHT_TIME = 2.5, 40.0  # [m] half width, [s] (24 s saturated a joint: see the module docstring)
CSV_COLUMNS = ("method", "manoeuvre", "rope", "rope_length", "rope_error", "max_swing", "residual_swing",
               "move_time", "period", "max_swing_deg", "residual_swing_deg")


@dataclass(frozen=True)
class SwayRun:
    """One run: ``t`` ``(T,)`` [s], ``swing`` ``(T,)`` [rad] the rope's angle from the vertical, ``tip``
    ``(T, 3)`` [m] (robot frame), the figures of the module docstring and the command's ``duration`` [s]."""

    method: str
    manoeuvre: str
    rope: str
    rope_length: float
    rope_error: float
    t: np.ndarray
    swing: np.ndarray
    tip: np.ndarray
    duration: float
    max_swing: float
    residual_swing: float
    move_time: float
    limit_violations: int
    speed_use: float  # the largest commanded |qdot| / velocity limit over the run (1: a joint saturated)

    def row(self) -> dict:
        period = 2.0 * math.pi / pendulum_frequency(self.rope_length)
        return {"method": self.method, "manoeuvre": self.manoeuvre, "rope": self.rope,
                "rope_length": self.rope_length, "rope_error": self.rope_error, "max_swing": self.max_swing,
                "residual_swing": self.residual_swing, "move_time": self.move_time, "period": period,
                "max_swing_deg": math.degrees(self.max_swing),
                "residual_swing_deg": math.degrees(self.residual_swing), "limit_violations": self.limit_violations,
                "speed_use": self.speed_use}


def _envelope(t: float, duration: float) -> float:
    """The operator's stick: up to full deflection in ``RAMP`` seconds, back to zero in as many at the end."""
    return float(np.clip(min(t, duration - t) / RAMP, 0.0, 1.0))


def manoeuvre_velocity(name: str, start: np.ndarray):
    """``(velocity(t) -> (3,) [m/s], duration [s])`` of a manoeuvre starting with the tip at ``start``."""
    radius = float(np.hypot(start[0], start[1]))
    psi0 = math.atan2(start[1], start[0])
    out = np.array([math.cos(psi0), math.sin(psi0), 0.0])
    if name == "slew30":
        duration = SLEW_ANGLE / SLEW_RATE + RAMP
        state = {"psi": psi0, "t": 0.0}

        def vel(t):
            # the tangent of the arc the slew has reached: the stick's rate integrated so far
            rate = SLEW_RATE * _envelope(t, duration)
            psi = psi0 + SLEW_RATE * _ramp_integral(t, duration)
            state["psi"] = psi
            return radius * rate * np.array([-math.sin(psi), math.cos(psi), 0.0])
    elif name == "luff_out":
        duration = LUFF_DISTANCE / LUFF_SPEED + RAMP

        def vel(t):
            return LUFF_SPEED * _envelope(t, duration) * out
    elif name == "figure8":
        duration = EIGHT_TIME
        w = 2.0 * math.pi / EIGHT_TIME
        side = np.array([-math.sin(psi0), math.cos(psi0), 0.0])

        def vel(t):  # position 2a sin(wt) sideways, a sin(2wt) radially: a figure of eight
            e = _envelope(t, duration)
            return e * 2.0 * EIGHT_SIZE * w * (math.cos(w * t) * side + math.cos(2 * w * t) * out)
    else:
        raise InvalidParameterError(f"manoeuvre '{name}' is not one of {', '.join(MANOEUVRES)}")
    return vel, duration


def _ramp_integral(t: float, duration: float) -> float:
    """``integral_0^t envelope`` [s] (closed form of the trapezoid)."""
    t = min(max(t, 0.0), duration)
    up = min(t, RAMP)
    total = up * up / (2 * RAMP) + max(0.0, min(t, duration - RAMP) - RAMP)
    if t > duration - RAMP:
        a = duration - RAMP
        total += (t - a) - ((t - a) ** 2) / (2 * RAMP)
    return total


def _violations(robot, cmd, tol: float = 1e-9) -> int:
    return int(np.any(cmd.q < robot.lower - tol) or np.any(cmd.q > robot.upper + tol)
               or np.any(np.abs(cmd.qdot) > robot.velocity_limit * (1 + 1e-9) + tol))


def run_manoeuvre(robot, method: str, manoeuvre: str, *, rope: str = "short", rope_error: float = 0.0,
                  dt: float = DEFAULT_DT, solver: str = "dls", tail_periods: float = TAIL_PERIODS,
                  rope_length: float | None = None, mode: str = "position") -> SwayRun:
    """One manoeuvre with one anti-sway method on the plant (no sockets).

    ``mode`` ``"position"`` (the default): the operator's axes carry the path's position ``x_ds(t)`` (a
    scripted client); ``"velocity"``: its velocity (see docs/reports.md for why position is the default)."""
    if method not in METHODS:
        raise InvalidParameterError(f"anti-sway '{method}' is not one of {', '.join(METHODS)}")
    if not has_hanging_hook(robot):
        raise InvalidParameterError(f"robot '{robot.name}' has no hanging hook: nothing sways")
    if rope not in ROPES:
        raise InvalidParameterError(f"rope '{rope}' is not one of {', '.join(ROPES)}")
    if not (math.isfinite(rope_error) and -0.5 < rope_error < 1.0):
        raise InvalidParameterError(f"rope_error must be in (-0.5, 1), got {rope_error}")
    length = ROPES[rope] if rope_length is None else float(rope_length)
    mapping = Mapping.for_robot(robot)
    mapping = replace(mapping, k_v=np.full(3, 4.0))  # axes scaled so the manoeuvres fit in [-1, 1]
    if mode not in ("position", "velocity"):
        raise InvalidParameterError(f"mode '{mode}' is not one of position, velocity")
    # a generous solve budget: the runs depend on iteration counts, never on how busy the CPU is
    ctrl = Controller(robot, make_solver(solver, robot, time_limit=SOLVE_BUDGET), mapping, mode=mode,
                      time_budget=SOLVE_BUDGET)
    start = mapping.x_w + START_OFFSET
    q0 = ctrl.solver.position(start, q_seed=robot.home).q
    start = robot.fk(q0)[:3, 3]
    q_sub0 = np.array(mapping.sub_center, dtype=float)
    q_sub0[0] = length
    plant = MujocoPlant(robot, q0=q0, q_sub0=q_sub0)
    sway = AntiSway(method, length_scale=1.0 + rope_error)
    ctrl.set_anti_sway(sway)
    ctrl.sync(plant.theta, plant.theta_sub)
    vel, duration = manoeuvre_velocity(manoeuvre, start)
    period = 2.0 * math.pi / pendulum_frequency(length)
    total = duration + tail_periods * period
    ts, swing, tips = [], [], []
    violations, speed_use = 0, 0.0
    x = start.copy()
    for k in range(int(round(total / dt))):
        t = k * dt
        st = plant.state()
        ctrl.receive_swing(SwingMeasurement.from_plant(st))
        v = vel(t + 0.5 * dt) if t < duration - 1e-9 else np.zeros(3)
        x = x + v * dt  # the path's position at the end of this tick
        axes = (x - mapping.x_w) / mapping.k_p if mode == "position" else v / mapping.k_v
        cmd = ctrl.step(ControlInput(axes=axes), st.theta, dt, theta_sub_a=st.theta_sub)
        violations += _violations(robot, cmd)
        speed_use = max(speed_use, float(np.max(np.abs(cmd.qdot) / robot.velocity_limit)))
        plant.step(cmd, dt)
        st = plant.state()
        ts.append(t + dt)
        swing.append(st.swing_angle)
        tips.append(plant.tool_position())
    t_arr, sw, tip = np.asarray(ts), np.asarray(swing), np.asarray(tips)
    speed = np.linalg.norm(np.diff(tip, axis=0), axis=1) / dt
    moving = np.nonzero(speed >= STOP_SPEED)[0]
    stopped_at = float(t_arr[moving[-1] + 1]) if moving.size else float(t_arr[0])
    window = (t_arr > stopped_at) & (t_arr <= stopped_at + RESIDUAL_PERIODS * period)
    if stopped_at > t_arr[-1] - RESIDUAL_PERIODS * period:  # never stopped for long: the last two periods
        window = t_arr > t_arr[-1] - RESIDUAL_PERIODS * period
    during = t_arr <= duration
    return SwayRun(method=method, manoeuvre=manoeuvre, rope=rope, rope_length=length, rope_error=rope_error,
                   t=t_arr, swing=sw, tip=tip, duration=duration, max_swing=float(sw[during].max()),
                   residual_swing=float(sw[window].max()), move_time=stopped_at, limit_violations=violations,
                   speed_use=speed_use)


def plan(methods=METHODS, manoeuvres=MANOEUVRES, ropes=tuple(ROPES), rope_errors=ROPE_ERRORS):
    """The runs ``(method, manoeuvre, rope, rope error)``: shapers and feedback at each rope error, off once."""
    for manoeuvre in manoeuvres:
        for rope in ropes:
            for method in methods:
                errors = rope_errors if method in SHAPERS or method == "feedback" else (0.0,)
                for err in errors:
                    yield method, manoeuvre, rope, err


def goals(rows: list[dict]) -> list[dict]:
    """Per method, manoeuvre, rope and rope error: the residual's reduction against ``off`` and the move-time
    penalty in periods, with the issue's goals (90 % at the nominal rope, 70 % with 20 % error for ZVD and
    EI, a penalty of at most one period)."""
    off = {(r["manoeuvre"], r["rope"]): r for r in rows if r["method"] == "off"}
    out = []
    for r in rows:
        base = off.get((r["manoeuvre"], r["rope"]))
        if r["method"] == "off" or base is None:
            continue
        reduction = 1.0 - r["residual_swing"] / max(base["residual_swing"], 1e-12)
        penalty = (r["move_time"] - base["move_time"]) / r["period"]
        need = 0.9 if r["rope_error"] == 0 else (0.7 if r["method"] in ("zvd", "ei") else None)
        out.append({"method": r["method"], "manoeuvre": r["manoeuvre"], "rope": r["rope"],
                    "rope_error": r["rope_error"], "residual_reduction": reduction, "move_time_penalty_periods":
                    penalty, "goal_reduction": need,
                    "met": (need is None or reduction >= need) and penalty <= 1.0})
    return out


def sway_report(robot, *, methods=METHODS, manoeuvres=MANOEUVRES, ropes=tuple(ROPES), dt: float = DEFAULT_DT,
                solver: str = "dls", out: str | Path | None = None, progress=None,
                rope_errors=ROPE_ERRORS) -> dict:
    """Every run, the summary (``summary.json``'s content) and, with ``out``, the files.

    ``rope_errors``: the tunings of shapers and feedback (``(0.0,)``: nominal only, the quick report);
    ``progress(done, total)`` after each run.
    """
    for m in methods:
        if m not in METHODS:
            raise InvalidParameterError(f"anti-sway '{m}' is not one of {', '.join(METHODS)}")
    runs_planned = list(plan(methods, manoeuvres, ropes, rope_errors))
    runs = []
    for i, (method, manoeuvre, rope, err) in enumerate(runs_planned):
        runs.append(run_manoeuvre(robot, method, manoeuvre, rope=rope, rope_error=err, dt=dt, solver=solver))
        if progress is not None:
            progress(i + 1, len(runs_planned))
    rows = [r.row() for r in runs]
    summary = {"robot": robot.name, "dt_s": dt, "solver": solver, "ropes_m": {k: ROPES[k] for k in ropes},
               "stop_speed_m_s": STOP_SPEED, "residual_periods": RESIDUAL_PERIODS, "runs": rows,
               "goals": goals(rows)}
    if out is not None:
        write_files(Path(out), summary, runs)
    return summary


def write_files(out: Path, summary: dict, runs: list[SwayRun]) -> None:
    """``summary.json``, ``runs.csv``, ``timeseries.csv``, ``sway.png`` and ``report.html``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2) + "\n")
    with open(out / "runs.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in summary["runs"]:
            w.writerow([r[c] if isinstance(r[c], str) else f"{r[c]:.6g}" for c in CSV_COLUMNS])
    with open(out / "timeseries.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("method", "manoeuvre", "rope", "rope_error", "t", "swing_angle", "tip_x", "tip_y", "tip_z"))
        for r in runs:
            for i in range(r.t.size):
                w.writerow([r.method, r.manoeuvre, r.rope, f"{r.rope_error:g}", f"{r.t[i]:.3f}", f"{r.swing[i]:.6f}",
                            *(f"{v:.4f}" for v in r.tip[i])])
    png = plot_swing(runs, out / "sway.png", summary["robot"])
    _html(out / "report.html", summary, png)


def plot_swing(runs: list[SwayRun], path: Path, robot: str) -> Path:
    """Swing angle against time per method (nominal tuning), one panel per manoeuvre and rope."""
    from dhkit.reports.plots import _figure, _save

    cases = sorted({(r.manoeuvre, r.rope) for r in runs}, key=lambda c: (MANOEUVRES.index(c[0]), c[1] != "short"))
    fig = _figure(12.0, 2.6 * max(1, len(cases)))
    axes = np.atleast_1d(fig.subplots(len(cases), 1, squeeze=False)[:, 0])
    for ax, (manoeuvre, rope) in zip(axes, cases):
        for r in runs:
            if (r.manoeuvre, r.rope) == (manoeuvre, rope) and r.rope_error == 0.0:
                ax.plot(r.t, np.degrees(r.swing), lw=1.0, label=r.method)
        done = next(r.duration for r in runs if (r.manoeuvre, r.rope) == (manoeuvre, rope))
        ax.axvline(done, color="0.5", ls=":", lw=0.8)
        length = next(r.rope_length for r in runs if (r.manoeuvre, r.rope) == (manoeuvre, rope))
        ax.set_title(f"{manoeuvre}, {rope} rope ({length:g} m); dotted: the operator's command ends", fontsize=9)
        ax.set_ylabel("swing [deg]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncol=5, frameon=False)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{robot}: rope angle from the vertical, per anti-sway method (tuned for the true rope)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _html(path: Path, summary: dict, png: Path) -> None:
    from dhkit.reports.html import _write, image_tag, page, table

    cols = [("method", "method"), ("manoeuvre", "manoeuvre"), ("rope", "rope"), ("rope_error", "rope error"),
            ("max_swing_deg", "max swing [deg]"), ("residual_swing_deg", "residual swing [deg]"),
            ("move_time", "move time [s]"), ("period", "period [s]")]
    gcols = [("method", "method"), ("manoeuvre", "manoeuvre"), ("rope", "rope"), ("rope_error", "rope error"),
             ("residual_reduction", "residual vs off"), ("move_time_penalty_periods", "move-time penalty [periods]"),
             ("goal_reduction", "goal"), ("met", "met")]
    body = ["<p class='note'>Velocity-mode manoeuvres on the MuJoCo plant (vessel at rest). Residual swing: the "
            "largest rope angle in the two periods after the tip stopped. Shapers tuned from the textbook formulas; "
            "rope error: the shaper tuned for a rope that much longer (+) or shorter (−).</p>",
            image_tag(png, "swing against time"), "<h2>Runs</h2>", table(summary["runs"], cols),
            "<h2>Against the goals</h2>", table(summary["goals"], gcols)]
    _write(path, page(f"dhkit sway report: {summary['robot']}", f"tick {summary['dt_s']:g} s, solver "
                      f"{summary['solver']}", body))
