"""The sea report: the control loop on the MuJoCo plant in a sea state, compensation off, tip, tip+winch.

For each compensation mode the same seeded vessel motion drives the plant; the operator holds a
neutral stick (position mode: the tip should stay at the mapping's centre ``x_w``, earth-fixed; the
winch at its starting length). Compensation efficiency per axis is ``1 - std(compensated) /
std(off)`` of the earth-frame tip and hook. The first ``settle`` seconds (the hook starts hanging
still while the sea is already running) are left out of the statistics and the files.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dhkit.control.compensation import MODES, Compensator
from dhkit.control.controller import Controller
from dhkit.control.mapping import ControlInput
from dhkit.errors import InvalidParameterError
from dhkit.jsonable import jsonable
from dhkit.sea.spectrum import SeaState, wave_components
from dhkit.sea.vessel import RAOTable, VesselMotion
from dhkit.sim.plant import MujocoPlant

DEFAULT_DT = 0.05  # [s] 20 Hz, the control loop's tick
SETTLE = 10.0  # [s]
AXES = ("tip_x", "tip_y", "tip_z", "hook_z")
TIMESERIES_COLUMNS = ("t", "compensation", "tip_x", "tip_y", "tip_z", "hook_x", "hook_y", "hook_z",
                      "heave", "roll", "pitch", "rope", "swing_angle")


@dataclass(frozen=True)
class SeaRun:
    """One run: ``t`` ``(T,)`` [s], earth-frame ``tip``/``hook`` ``(T, 3)`` [m], vessel ``pose`` ``(T, 6)``,
    ``rope`` ``(T,)`` [m], ``swing`` ``(T,)`` [rad], ``speed_use`` ``(T, n+m)`` |qdot| / limit."""

    compensation: str
    t: np.ndarray
    tip: np.ndarray
    hook: np.ndarray
    pose: np.ndarray
    rope: np.ndarray
    swing: np.ndarray
    speed_use: np.ndarray
    theta: np.ndarray  # (T, n) the arm's joints read from the plant [rad, m]
    saturation: float
    limit_violations: int
    stale_ticks: int
    authority_min: float = 1.0  # the lowest compensation authority (dhkit.control.authority) of the run


def _violations(robot, cmd, previous=None, tol: float = 1e-9) -> int:
    """1 if ``cmd`` leaves a position or speed limit, or changes speed from the ``previous`` command faster
    than an acceleration limit allows (what is commanded must be what the joints can do), else 0."""
    bad = int(np.any(cmd.q < robot.lower - tol) or np.any(cmd.q > robot.upper + tol)
              or np.any(np.abs(cmd.qdot) > robot.velocity_limit * (1 + 1e-9) + tol))
    sub = robot.end_effector
    if sub is not None and cmd.q_sub is not None:
        bad |= int(np.any(cmd.q_sub < sub.lower - tol) or np.any(cmd.q_sub > sub.upper + tol)
                   or np.any(np.abs(cmd.qdot_sub) > sub.velocity_limit * (1 + 1e-9) + tol))
    if previous is not None:
        bad |= int(np.any(np.abs(cmd.qdot - previous.qdot) > robot.acceleration_limit * cmd.dt * (1 + 1e-6) + tol))
        if sub is not None and cmd.qdot_sub is not None and previous.qdot_sub is not None:
            bad |= int(np.any(np.abs(cmd.qdot_sub - previous.qdot_sub)
                              > sub.acceleration_limit * cmd.dt * (1 + 1e-6) + tol))
    return bad


def run_at_sea(robot, sea: SeaState, *, compensation: str, duration: float, seed: int, dt: float = DEFAULT_DT,
               rao: RAOTable | None = None, motion=None, solver: str = "dls", rope: float | None = None,
               mru_dropout: tuple[float, float] | None = None, mode: str = "position",
               settle: float = SETTLE) -> SeaRun:
    """One run of the loop without sockets. ``motion`` overrides the sea (e.g. a replayed MRU log);
    ``mru_dropout`` ``(start, end)`` [s] silences the MRU (the stale test); ``mode`` the controller's
    (``position``: the stick holds the tip at ``x_w``; ``velocity``: a released stick, so only the
    compensation's feed-forward moves the arm); ``settle`` [s] left out of the record at the start."""
    if compensation not in MODES:
        raise InvalidParameterError(f"compensation '{compensation}' is not one of {', '.join(MODES)}")
    if robot.mount is None:
        raise InvalidParameterError(f"robot '{robot.name}' has no <mount>: it stands on fixed ground, not at sea")
    if not (math.isfinite(duration) and duration > settle >= 0):
        raise InvalidParameterError(f"duration must be more than the {settle:g} s settling time, got {duration}")
    motion = motion if motion is not None else VesselMotion(wave_components(sea, seed), rao)
    ctrl = Controller(robot, solver, mode=mode)
    x_w = ctrl.mapping.x_w
    q0 = ctrl.solver.position(x_w, q_seed=robot.home).q
    sub = robot.end_effector
    q_sub0 = None
    if sub is not None:
        q_sub0 = np.array(ctrl.mapping.sub_center, dtype=float)
        if rope is not None:
            q_sub0[0] = rope
    plant = MujocoPlant(robot, vessel=motion, q0=q0, q_sub0=q_sub0)
    comp = Compensator(robot, mode=compensation, frame="vessel" if compensation == "off" else "earth")
    if comp.enabled:  # compensation is already running when the record starts: the tip on its earth-fixed point
        comp.update(plant.mru(), 0.0)
        q0 = ctrl.solver.position(comp.target(x_w, 0.0, 0.0), q_seed=q0).q
        plant = MujocoPlant(robot, vessel=motion, q0=q0, q_sub0=q_sub0)
        comp.reset()
    ctrl.set_compensation(comp)
    ctrl.sync(plant.theta, plant.theta_sub)
    neutral = ControlInput(axes=np.zeros(3))
    limits = robot.velocity_limit if sub is None else np.concatenate([robot.velocity_limit, sub.velocity_limit])
    rows: dict[str, list] = {k: [] for k in ("t", "tip", "hook", "pose", "rope", "swing", "use", "theta")}
    violations, previous = 0, None
    for _ in range(int(round(duration / dt))):
        st = plant.state()
        silent = mru_dropout is not None and mru_dropout[0] <= st.t < mru_dropout[1]
        if not silent:
            ctrl.receive_vessel(st.vessel)
        cmd = ctrl.step(neutral, st.theta, dt, theta_sub_a=st.theta_sub)
        violations += _violations(robot, cmd, previous)
        previous = cmd
        plant.step(cmd, dt)
        st = plant.state()
        qdot = st.thetadot if sub is None else np.concatenate([st.thetadot, st.thetadot_sub])
        rows["t"].append(st.t)
        rows["tip"].append(st.tip)
        rows["hook"].append(st.hook if st.hook is not None else st.tip)
        rows["pose"].append(st.vessel.pose)
        rows["rope"].append(st.rope_length if st.rope_length is not None else 0.0)
        rows["swing"].append(st.swing_angle if st.swing_angle is not None else 0.0)
        rows["use"].append(np.abs(qdot) / limits)
        rows["theta"].append(st.theta)
    keep = np.asarray(rows["t"]) >= settle
    arr = {k: np.asarray(v)[keep] for k, v in rows.items()}
    return SeaRun(compensation=compensation, t=arr["t"], tip=arr["tip"], hook=arr["hook"], pose=arr["pose"],
                  rope=arr["rope"], swing=arr["swing"], speed_use=arr["use"], theta=arr["theta"],
                  saturation=comp.saturation, limit_violations=violations, stale_ticks=comp.stale_ticks,
                  authority_min=comp.authority.lowest if comp.enabled else 1.0)


def efficiency(run: SeaRun, off: SeaRun) -> dict[str, float]:
    """``1 - std(run) / std(off)`` per axis (earth frame): tip x, y, z and hook z."""
    def std(r: SeaRun):
        return np.array([r.tip[:, 0].std(), r.tip[:, 1].std(), r.tip[:, 2].std(), r.hook[:, 2].std()])

    ratio = std(run) / np.maximum(std(off), 1e-12)
    return {k: float(1.0 - v) for k, v in zip(AXES, ratio)}


def sea_report(robot, sea: SeaState, *, duration: float = 300.0, seed: int = 1, dt: float = DEFAULT_DT,
               rao: RAOTable | None = None, motion=None, modes=MODES, out: str | Path | None = None,
               mode: str = "position") -> dict:
    """All three runs, the summary (``summary.json``'s content) and, with ``out``, the files."""
    runs = {m: run_at_sea(robot, sea, compensation=m, duration=duration, seed=seed, dt=dt, rao=rao, motion=motion,
                          mode=mode)
            for m in modes}
    off = runs.get("off")
    summary_runs = []
    for m, r in runs.items():
        eff = efficiency(r, off) if off is not None else {}
        summary_runs.append({
            "compensation": m,
            "efficiency": eff,
            "saturation": r.saturation,  # speed or acceleration limit reached
            "limit_violations": r.limit_violations,
            "stale_ticks": r.stale_ticks,
            "authority_min": r.authority_min,  # 1: full compensation throughout; less: it backed off (graceful)
            "std": {"tip_x": float(r.tip[:, 0].std()), "tip_y": float(r.tip[:, 1].std()),
                    "tip_z": float(r.tip[:, 2].std()), "hook_z": float(r.hook[:, 2].std())},
            "speed_use_max": float(r.speed_use.max()) if r.speed_use.size else 0.0,
            "speed_use_mean": float(r.speed_use.mean()) if r.speed_use.size else 0.0,
            "swing_max_deg": float(np.degrees(r.swing.max())) if r.swing.size else 0.0,
            "swing_rms_deg": float(np.degrees(np.sqrt(np.mean(r.swing**2)))) if r.swing.size else 0.0,
        })
    summary = {
        "robot": robot.name,
        "sea": {"hs": sea.hs, "tp": sea.tp, "gamma": sea.gamma, "heading_deg": math.degrees(sea.heading)},
        "seed": seed, "duration_s": duration, "dt_s": dt, "settle_s": SETTLE, "mode": mode,
        "vessel_source": (motion.source if hasattr(motion, "source")
                          else (rao.source if rao is not None else "default RAO table")),
        "runs": summary_runs,
    }
    if out is not None:
        write_files(Path(out), summary, runs)
    return summary


def write_files(out: Path, summary: dict, runs: dict[str, SeaRun]) -> None:
    """``summary.json``, ``timeseries.csv``, ``sea.png`` (time series and spectra) and ``report.html``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2) + "\n")
    with open(out / "timeseries.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TIMESERIES_COLUMNS)
        for m, r in runs.items():
            for i in range(r.t.size):
                w.writerow([f"{r.t[i]:.3f}", m, *(f"{v:.5f}" for v in r.tip[i]), *(f"{v:.5f}" for v in r.hook[i]),
                            f"{r.pose[i, 2]:.5f}", f"{math.degrees(r.pose[i, 3]):.4f}",
                            f"{math.degrees(r.pose[i, 4]):.4f}", f"{r.rope[i]:.4f}",
                            f"{math.degrees(r.swing[i]):.4f}"])
    _plot(out / "sea.png", summary, runs)
    _html(out / "report.html", summary, out / "sea.png")


def _plot(path: Path, summary: dict, runs: dict[str, SeaRun]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 2, figsize=(12, 11))
    series = [("tip_x", lambda r: r.tip[:, 0]), ("tip_y", lambda r: r.tip[:, 1]), ("tip_z", lambda r: r.tip[:, 2]),
              ("hook_z", lambda r: r.hook[:, 2])]
    # tip and tip+winch move the tip alike (the winch only moves the hook): dashes let both lines show
    styles = {"off": dict(ls="-", lw=0.9), "tip": dict(ls="-", lw=2.2, alpha=0.6), "tip+winch": dict(ls="--", lw=1.0)}
    for row, (name, get) in enumerate(series):
        peak = 0.0
        for m, r in runs.items():
            x = get(r)
            style = styles.get(m, dict(lw=0.9))
            axes[row, 0].plot(r.t, x - x.mean(), label=m, **style)
            if x.size > 16:
                f = np.fft.rfftfreq(x.size, r.t[1] - r.t[0])
                p = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size))) ** 2
                axes[row, 1].semilogy(f[1:], p[1:] + 1e-12, label=m, **style)
                peak = max(peak, float(p[1:].max()))
        axes[row, 0].set_ylabel(f"{name} - mean [m]")
        axes[row, 1].set_ylabel(f"{name} power [m² s]")
        axes[row, 1].set_xlim(0, 0.5)
        if peak > 0:  # eight decades below the strongest line (99.99 % efficiency); a 1e-12 floor squeezes the rest
            axes[row, 1].set_ylim(peak * 1e-8, peak * 3)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("f [Hz]")
    axes[0, 0].legend(loc="upper right")
    sea = summary["sea"]
    fig.suptitle(f"{summary['robot']} at sea: Hs {sea['hs']:g} m, Tp {sea['tp']:g} s, heading "
                 f"{sea['heading_deg']:.0f}°, seed {summary['seed']} (earth frame)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _html(path: Path, summary: dict, png: Path) -> None:
    import base64
    import html

    img = base64.b64encode(png.read_bytes()).decode()
    rows = []
    for r in summary["runs"]:
        eff = r["efficiency"]
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in [
            r["compensation"], *(f"{100 * eff.get(a, float('nan')):.1f} %" for a in AXES),
            f"{100 * r['saturation']:.1f} %", r["limit_violations"], f"{r['swing_max_deg']:.2f}°"]) + "</tr>")
    head = "".join(f"<th>{h}</th>" for h in ["compensation", *(f"efficiency {a}" for a in AXES), "saturation",
                                             "limit violations", "max swing"])
    sea = summary["sea"]
    path.write_text(f"""<!doctype html><html><head><meta charset="utf-8"><title>dhkit sea report</title>
<style>body{{font-family:sans-serif;margin:2em}}td,th{{padding:4px 10px;border-bottom:1px solid #ccc}}</style></head>
<body><h1>{html.escape(summary['robot'])} at sea</h1>
<p>Hs {sea['hs']:g} m, Tp {sea['tp']:g} s, JONSWAP gamma {sea['gamma']:g}, heading {sea['heading_deg']:.0f}°,
seed {summary['seed']}, {summary['duration_s']:g} s at dt {summary['dt_s']:g} s (first {summary['settle_s']:g} s left
out). Vessel: {html.escape(str(summary['vessel_source']))[:400]}</p>
<p>Efficiency = 1 - std(compensated) / std(off), earth frame.</p>
<table><tr>{head}</tr>{''.join(rows)}</table>
<img src="data:image/png;base64,{img}" style="max-width:100%"></body></html>
""")
