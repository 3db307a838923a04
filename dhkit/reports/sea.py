"""The sea report: the control loop on the MuJoCo plant in a sea state, compensation off, tip, tip+winch.

For each compensation mode the same seeded vessel motion drives the plant; the operator holds a
neutral stick (position mode: the tip should stay at the mapping's centre ``x_w``, earth-fixed; the
winch at its starting length). Compensation efficiency per axis is ``1 - std(compensated) /
std(off)`` of the earth-frame tip and hook (the hook only on a robot with one); where the
uncompensated motion's std is below ``EFFICIENCY_FLOOR`` the ratio means nothing (a calm sea, an
axis the waves do not move) and the efficiency is ``None`` (n/a), as it is for the off run itself.
The first ``settle`` seconds (the hook starts hanging still while the sea is already running) are
left out of the statistics and the files. Spectra are Welch PSD estimates in [m^2/Hz].
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dhkit.control.compensation import MODES, Compensator
from dhkit.control.controller import Controller
from dhkit.control.mapping import ControlInput
from dhkit.errors import InvalidParameterError
from dhkit.jsonable import jsonable
from dhkit.sea.spectrum import SeaState, wave_components
from dhkit.sea.vessel import RAOTable, VesselMotion, VesselState, default_rao
from dhkit.sim.plant import MujocoPlant

DEFAULT_DT = 0.05  # [s] 20 Hz, the control loop's tick
SETTLE = 10.0  # [s]
MAX_DURATION = 3600.0  # [s] simulated per run (3 runs of it take about as long again to compute)
EFFICIENCY_FLOOR = 0.005  # [m] std of the uncompensated motion below which an efficiency is n/a
AXES = ("tip_x", "tip_y", "tip_z", "hook_z")
NO_MOTION_PSD = 1e-20  # [m^2/Hz] a PSD peak below this is float noise (amplitudes of 1e-10 m)
SPECTRUM_SEGMENT = 60.0  # [s] the shortest Welch segment: a resolution of 1/60 Hz for waves of 0.05-0.3 Hz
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
    estimate_error: np.ndarray | None = None  # (T, 6) the compensator's vessel pose less the true one
    mru_error: np.ndarray | None = None  # (T, 6) the MRU's latest sample (at the centre of motion) less the truth
    bound_hook_z: float | None = None  # [m] the hook residual the MRU's in-band error alone forces (std)
    authority_min: float = 1.0  # the lowest compensation authority (dhkit.control.authority) of the run


def _violations(robot, cmd, previous=None, tol: float = 1e-9, before=None) -> int:
    """1 if ``cmd`` leaves a position or speed limit, or changes speed from the ``previous`` command faster
    than an acceleration limit allows, or (with the command ``before`` that) changes that change faster than a
    jerk limit allows (what is commanded must be what the joints can do), else 0."""
    bad = int(np.any(cmd.q < robot.lower - tol) or np.any(cmd.q > robot.upper + tol)
              or np.any(np.abs(cmd.qdot) > robot.velocity_limit * (1 + 1e-9) + tol))
    sub = robot.end_effector
    if sub is not None and cmd.q_sub is not None:
        bad |= int(np.any(cmd.q_sub < sub.lower - tol) or np.any(cmd.q_sub > sub.upper + tol)
                   or np.any(np.abs(cmd.qdot_sub) > sub.velocity_limit * (1 + 1e-9) + tol))
    chains = ((robot, "qdot"),) if sub is None else ((robot, "qdot"), (sub, "qdot_sub"))
    for chain, key in chains:
        now, last = getattr(cmd, key), None if previous is None else getattr(previous, key)
        if now is None or last is None:
            continue
        bad |= int(np.any(np.abs(now - last) > chain.acceleration_limit * cmd.dt * (1 + 1e-6) + tol))
        first = None if before is None else getattr(before, key)
        if first is not None and chain.jerk_limited:
            change = (now - last) - (last - first)  # the speed's second difference: jerk * dt^2
            bad |= int(np.any(np.abs(change) > chain.jerk_limit * cmd.dt ** 2 * (1 + 1e-6) + tol))
    return bad


def starting_pose(robot, ctrl, compensation: str, vessel0: VesselState, *, rope: float | None = None,
                  estimator="wave"):
    """Where a run starts: ``(q0, q_sub0, compensator)``. The arm at the mapping's centre ``x_w`` (with
    compensation on, already running: the tip on its earth-fixed point for the vessel's state ``vessel0``
    at t = 0), the sub-chain at the mapping's centre (``rope`` [m] replaces its first joint). Solved with
    ``ctrl``'s solver, as the run goes on (the FMUs start the same way: dhkit.fmi)."""
    x_w = ctrl.mapping.x_w
    q0 = ctrl.solver.position(x_w, q_seed=robot.home).q
    q_sub0 = None
    if robot.end_effector is not None:
        q_sub0 = np.array(ctrl.mapping.sub_center, dtype=float)
        if rope is not None:
            q_sub0[0] = rope
    comp = Compensator(robot, mode=compensation, frame="vessel" if compensation == "off" else "earth",
                       estimator=estimator)
    if comp.enabled:  # compensation is already running when the record starts: the tip on its earth-fixed point
        comp.update(vessel0, 0.0)
        q0 = ctrl.solver.position(comp.target(x_w, 0.0, 0.0), q_seed=q0).q
        comp.reset()
    return q0, q_sub0, comp


def axes_of(robot) -> tuple[str, ...]:
    """The axes an efficiency is given for: the tip's three, and ``hook_z`` where there is a hook."""
    return AXES if robot.end_effector is not None else AXES[:3]


def check_duration(duration: float, settle: float = SETTLE) -> None:
    """Refuse a run length outside (``settle``, ``MAX_DURATION``] [s], or a ``settle`` below 0: the error says
    the bounds."""
    if not (math.isfinite(settle) and settle >= 0):
        raise InvalidParameterError(f"settle must be a finite value >= 0 s, got {settle:g}")
    if not (math.isfinite(duration) and settle < duration <= MAX_DURATION):
        raise InvalidParameterError(f"duration must be more than the {settle:g} s settling time and at most "
                                    f"{MAX_DURATION:g} s per run, got {duration:g}")


def run_at_sea(robot, sea: SeaState, *, compensation: str, duration: float, seed: int, dt: float = DEFAULT_DT,
               rao: RAOTable | None = None, motion=None, solver: str = "dls", rope: float | None = None,
               mru_dropout: tuple[float, float] | None = None, mode: str = "position", mru=None,
               estimator="wave", progress: Callable[[float], None] | None = None, settle: float = SETTLE) -> SeaRun:
    """One run of the loop without sockets. ``motion`` overrides the sea (e.g. a replayed MRU log);
    ``mru_dropout`` ``(start, end)`` [s] silences the MRU (the stale test); ``mode`` the controller's
    (``position``: the stick holds the tip at ``x_w``; ``velocity``: a released stick, so only the
    compensation's feed-forward moves the arm); ``mru`` the sensor model the plant reports through (an
    :class:`~dhkit.sea.mru.MRUSpec`; None: the exact pose each tick); ``estimator`` the compensator's
    (``"wave"``, or None for the latest pose as received); ``progress(t)`` after each tick, ``t`` [s]
    simulated; ``settle`` [s] left out of the record at the start."""
    if compensation not in MODES:
        raise InvalidParameterError(f"compensation '{compensation}' is not one of {', '.join(MODES)}")
    if robot.mount is None:
        raise InvalidParameterError(f"robot '{robot.name}' has no <mount>: it stands on fixed ground, not at sea")
    check_duration(duration, settle)
    motion = motion if motion is not None else VesselMotion(wave_components(sea, seed), rao)
    ctrl = Controller(robot, solver, mode=mode)
    # A simulated run: the solver's budget is its own CPU time, so a busy machine does not change the answer
    # (on the wall clock, another process's work cut the solves short and the figures fell with the load).
    ctrl.solver.clock = time.thread_time
    sub = robot.end_effector
    pose, velocity, _ = motion.at(0.0)
    q0, q_sub0, comp = starting_pose(robot, ctrl, compensation, VesselState(0.0, pose, velocity), rope=rope,
                                     estimator=estimator)
    plant = MujocoPlant(robot, vessel=motion, q0=q0, q_sub0=q_sub0, mru=mru)
    ctrl.set_compensation(comp)
    ctrl.sync(plant.theta, plant.theta_sub)
    neutral = ControlInput(axes=np.zeros(3))
    limits = robot.velocity_limit if sub is None else np.concatenate([robot.velocity_limit, sub.velocity_limit])
    rows: dict[str, list] = {k: [] for k in ("t", "tip", "hook", "pose", "rope", "swing", "use", "theta", "est",
                                             "raw", "truth", "truth_v")}
    violations, previous, before = 0, None, None
    for _ in range(int(round(duration / dt))):
        st = plant.state()
        silent = mru_dropout is not None and mru_dropout[0] <= st.t < mru_dropout[1]
        samples = plant.mru_samples()
        if not silent:
            for sample in samples:
                ctrl.receive_vessel(sample)
        rows["truth"].append(st.vessel.pose)
        rows["truth_v"].append(st.vessel.velocity)
        if comp._received is not None:  # what the compensator believes now, and the MRU's latest sample
            rows["est"].append(comp.vessel_pose(ctrl._t) - st.vessel.pose)
            rows["raw"].append(comp._centre(comp._pose) - st.vessel.pose)
        else:
            rows["est"].append(np.full(6, np.nan))
            rows["raw"].append(np.full(6, np.nan))
        cmd = ctrl.step(neutral, st.theta, dt, theta_sub_a=st.theta_sub)
        violations += _violations(robot, cmd, previous, before=before)
        previous, before = cmd, previous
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
        if progress is not None:
            progress(st.t)
    keep = np.asarray(rows["t"]) >= settle
    bound = None
    if mru is not None and comp.mode == "tip+winch":
        bound = in_band_bound(robot, mru, np.asarray(rows["t"]) - dt, np.asarray(rows["truth"]),
                              np.asarray(rows["truth_v"]), np.asarray(rows["theta"]), dt, keep)
    arr = {k: np.asarray(v)[keep] for k, v in rows.items()}
    return SeaRun(compensation=compensation, t=arr["t"], tip=arr["tip"], hook=arr["hook"], pose=arr["pose"],
                  rope=arr["rope"], swing=arr["swing"], speed_use=arr["use"], theta=arr["theta"],
                  saturation=comp.saturation, limit_violations=violations, stale_ticks=comp.stale_ticks,
                  estimate_error=_wrap_angles(arr["est"]), mru_error=_wrap_angles(arr["raw"]), bound_hook_z=bound,
                  authority_min=comp.authority.lowest if comp.enabled else 1.0)


def _wrap_angles(err: np.ndarray) -> np.ndarray:
    out = np.array(err, dtype=float)
    out[:, 3:] = np.remainder(out[:, 3:] + math.pi, 2 * math.pi) - math.pi
    return out


def in_band_bound(robot, spec, t, pose, velocity, theta, dt: float, keep) -> float:
    """The std [m] of the hook-height error that the MRU's in-band error alone forces (gain, band-limited
    error, bias, heave filter, lever-arm error; no white noise, no latency): the earth height of the tip
    (``theta`` ``(T, n)``) on the vessel as the unit reports it, less on the true vessel ``pose``
    ``(T, 6)``. The winch holds the hook from that height, so the hook moves by the same amount."""
    import dataclasses

    from dhkit.model.dh import pose as placement
    from dhkit.sea.mru import MRU, centre_of_motion

    unit = MRU(dataclasses.replace(spec, rate=1.0 / dt))  # the same seeded errors, the filter at the tick rate
    reported, _ = unit.deterministic(np.asarray(t, float), pose, velocity)
    believed = centre_of_motion(reported, spec.reported_lever)
    mount = robot.mount.placement
    tips = np.c_[robot.fk_batch(np.asarray(theta, float)), np.ones(len(theta))]
    err = np.array([(placement(b[:3], b[3:]) @ mount @ x)[2] - (placement(p[:3], p[3:]) @ mount @ x)[2]
                    for b, p, x in zip(believed, pose, tips)])
    return float(err[keep].std())


def _std(r: SeaRun) -> dict[str, float]:
    """std [m] of the earth-frame tip x, y, z and hook z."""
    return {"tip_x": float(r.tip[:, 0].std()), "tip_y": float(r.tip[:, 1].std()), "tip_z": float(r.tip[:, 2].std()),
            "hook_z": float(r.hook[:, 2].std())}


def efficiency(run: SeaRun, off: SeaRun, axes=AXES) -> dict[str, float | None]:
    """``1 - std(run) / std(off)`` per axis (earth frame); ``None`` (n/a) for the off run itself and where
    ``std(off)`` is below ``EFFICIENCY_FLOOR``, since a ratio of two near-zero motions means nothing."""
    mine, base = _std(run), _std(off)
    return {a: None if run.compensation == "off" or base[a] < EFFICIENCY_FLOOR else 1.0 - mine[a] / base[a]
            for a in axes}


def efficiency_text(value: float | None) -> str:
    """An efficiency for a table: ``87.3 %``, or ``n/a``."""
    return "n/a" if value is None else f"{100 * value:.1f} %"


def sea_report(robot, sea: SeaState, *, duration: float = 300.0, seed: int = 1, dt: float = DEFAULT_DT,
               rao: RAOTable | None = None, motion=None, modes=MODES, out: str | Path | None = None,
               mode: str = "position", mru=None, estimator="wave",
               progress: Callable[[str, float], None] | None = None) -> dict:
    """All three runs, the summary (``summary.json``'s content) and, with ``out``, the files.

    ``mru``: the sensor model (an MRUSpec or its text; None: the exact pose, the ``perfect`` preset's
    figures); ``progress(compensation, t)`` after each tick of each run, ``t`` [s] simulated in that run.
    """
    from dhkit.sea.mru import MRUSpec

    check_duration(duration)
    spec = MRUSpec.parse(mru) if isinstance(mru, str) else mru
    runs = {m: run_at_sea(robot, sea, compensation=m, duration=duration, seed=seed, dt=dt, rao=rao, motion=motion,
                          mode=mode, mru=spec, estimator=estimator,
                          progress=None if progress is None else (lambda t, m=m: progress(m, t)))
            for m in modes}
    source = motion.source if hasattr(motion, "source") else (rao or default_rao()).source
    summary = summarize(robot, sea, runs, seed=seed, duration=duration, dt=dt, mode=mode, vessel_source=source,
                        mru=spec, estimator=estimator)
    if out is not None:
        write_files(Path(out), summary, runs)
    return summary


def summarize(robot, sea: SeaState, runs: dict[str, SeaRun], *, seed: int, duration: float, dt: float, mode: str,
              vessel_source: str, settle: float = SETTLE, mru=None, estimator="wave") -> dict:
    """``summary.json``'s content for ``runs`` (efficiency against the ``off`` run, when there is one);
    ``mru`` the MRUSpec the runs' plant reported through (None: the exact pose)."""
    from dhkit.sea.mru import PRESETS

    off = runs.get("off")
    axes = axes_of(robot)
    hook = robot.end_effector is not None
    summary_runs = []
    for m, r in runs.items():
        eff = efficiency(r, off, axes) if off is not None else {}
        std = _std(r)
        summary_runs.append({
            "compensation": m,
            "efficiency": eff,
            "saturation": r.saturation,  # speed or acceleration limit reached
            "limit_violations": r.limit_violations,
            "stale_ticks": r.stale_ticks,
            "authority_min": r.authority_min,  # 1: full compensation throughout; less: it backed off (graceful)
            "std": {a: std[a] for a in axes},
            "speed_use_max": float(r.speed_use.max()) if r.speed_use.size else 0.0,
            "speed_use_mean": float(r.speed_use.mean()) if r.speed_use.size else 0.0,
            "swing_max_deg": float(np.degrees(r.swing.max())) if hook and r.swing.size else None,
            "swing_rms_deg": float(np.degrees(np.sqrt(np.mean(r.swing**2)))) if hook and r.swing.size else None,
            "estimator_error": _error_block(r.estimate_error),
            "mru_error": _error_block(r.mru_error),
            "mru_bound_hook_z_m": r.bound_hook_z,
        })
    summary = {
        "robot": robot.name,
        "sea": {"hs": sea.hs, "tp": sea.tp, "gamma": sea.gamma, "heading_deg": math.degrees(sea.heading),
                "spreading": sea.spreading},
        "seed": seed, "duration_s": duration, "dt_s": dt, "settle_s": settle, "mode": mode,
        "axes": list(axes), "hook": hook, "efficiency_floor_m": EFFICIENCY_FLOOR,
        "vessel_source": vessel_source,
        "mru": (mru or PRESETS["perfect"]).describe() | ({} if mru is not None else {"name": "exact"}),
        "estimator": "wave (dhkit.control.estimator.WaveEstimator)" if estimator == "wave" else str(estimator),
        "runs": summary_runs,
    }
    return summary


def _error_block(err: np.ndarray | None) -> dict | None:
    """Std of a pose error ``(T, 6)`` per dof: translations [m], angles [deg]."""
    if err is None or not np.isfinite(err).all(axis=1).any():
        return None
    err = err[np.isfinite(err).all(axis=1)]
    std = err.std(axis=0)
    names = ("surge_m", "sway_m", "heave_m", "roll_deg", "pitch_deg", "yaw_deg")
    return {k: float(v if i < 3 else math.degrees(v)) for i, (k, v) in enumerate(zip(names, std))}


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

    from dhkit.reports.spectra import welch_psd

    getters = {"tip_x": lambda r: r.tip[:, 0], "tip_y": lambda r: r.tip[:, 1], "tip_z": lambda r: r.tip[:, 2],
               "hook_z": lambda r: r.hook[:, 2]}
    series = [(a, getters[a]) for a in summary.get("axes", AXES)]
    fig, axes = plt.subplots(len(series), 2, figsize=(12, 2.75 * len(series) + 0.5), squeeze=False)
    # tip and tip+winch move the tip alike (the winch only moves the hook): dashes let both lines show
    styles = {"off": dict(ls="-", lw=0.9), "tip": dict(ls="-", lw=2.2, alpha=0.6), "tip+winch": dict(ls="--", lw=1.0)}
    for row, (name, get) in enumerate(series):
        peak = swing = 0.0
        for m, r in runs.items():
            x = get(r)
            style = styles.get(m, dict(lw=0.9))
            axes[row, 0].plot(r.t, x - x.mean(), label=m, **style)
            swing = max(swing, float(np.abs(x - x.mean()).max()) if x.size else 0.0)
            if x.size > 16:
                step = r.t[1] - r.t[0]  # segments of a quarter of the run, at least SPECTRUM_SEGMENT
                f, p = welch_psd(x, step, segment=max(x.size // 4, int(round(SPECTRUM_SEGMENT / step))))
                if p[1:].max() > 0:
                    axes[row, 1].semilogy(f[1:], p[1:], label=m, **style)
                peak = max(peak, float(p[1:].max()))
        axes[row, 0].set_ylabel(f"{name} - mean [m]")
        axes[row, 1].set_ylabel(f"{name} PSD [m²/Hz]")
        axes[row, 1].set_xlim(0, 0.5)
        if swing < 1e-6:  # no motion (a calm sea): a fixed scale, not matplotlib's guess at a flat line
            axes[row, 0].set_ylim(-1e-3, 1e-3)
        if peak > NO_MOTION_PSD:  # eight decades below the strongest line (99.99 % efficiency)
            axes[row, 1].set_ylim(peak * 1e-8, peak * 3)
        else:  # float noise (a calm sea): no spectrum to show
            for line in list(axes[row, 1].get_lines()):
                line.remove()
            axes[row, 1].set_yscale("linear")
            axes[row, 1].set_ylim(0, 1)
            axes[row, 1].text(0.5, 0.5, "no motion", ha="center", va="center", transform=axes[row, 1].transAxes)
        off = runs.get("off")
        if off is not None and _std(off)[name] < EFFICIENCY_FLOOR:
            axes[row, 0].text(0.01, 0.97, f"off: std {1000 * _std(off)[name]:.2g} mm < "
                              f"{1000 * EFFICIENCY_FLOOR:g} mm, efficiency n/a", ha="left", va="top", fontsize=8,
                              transform=axes[row, 0].transAxes)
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
    axes = summary.get("axes", AXES)
    hook = summary.get("hook", True)
    rows = []
    for r in summary["runs"]:
        eff = r["efficiency"]
        cells = [r["compensation"], *(efficiency_text(eff.get(a)) for a in axes), f"{100 * r['saturation']:.1f} %",
                 r["limit_violations"]] + ([f"{r['swing_max_deg']:.2f}°"] if hook else [])
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    head = "".join(f"<th>{h}</th>" for h in ["compensation", *(f"efficiency {a}" for a in axes), "saturation",
                                             "limit violations"] + (["max swing"] if hook else []))
    sea = summary["sea"]
    path.write_text(f"""<!doctype html><html><head><meta charset="utf-8"><title>dhkit sea report</title>
<style>body{{font-family:sans-serif;margin:2em}}td,th{{padding:4px 10px;border-bottom:1px solid #ccc}}</style></head>
<body><h1>{html.escape(summary['robot'])} at sea</h1>
<p>Hs {sea['hs']:g} m, Tp {sea['tp']:g} s, JONSWAP gamma {sea['gamma']:g}, heading {sea['heading_deg']:.0f}°,
seed {summary['seed']}, {summary['duration_s']:g} s at dt {summary['dt_s']:g} s (first {summary['settle_s']:g} s left
out). Vessel: {html.escape(str(summary['vessel_source']))[:400]}</p>
<p>Efficiency = 1 - std(compensated) / std(off), earth frame; n/a for the off run and where the off run's
std is below {1000 * summary.get('efficiency_floor_m', EFFICIENCY_FLOOR):g} mm (a ratio of two near-zero motions
means nothing). Spectra: Welch PSD estimates.</p>
<table><tr>{head}</tr>{''.join(rows)}</table>
<img src="data:image/png;base64,{img}" style="max-width:100%"></body></html>
""")
