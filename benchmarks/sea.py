"""The crane at sea: the plant's real-time factor, and compensation efficiency per axis in three sea states.

Part 1 steps the MuJoCo plant of each shipped robot (the crane on its vessel in a sea, the others on
fixed ground) and prints simulated seconds per wall-clock second at the default timestep. Part 2 runs
``dhkit sea-report``'s loop (no sockets) at Hs 1, 2.5 and 4 m (Tp 7, 9 and 11 s) and prints the
efficiency ``1 - std(compensated) / std(off)`` per axis with the share of saturated ticks. Part 3 repeats
part 2's hook and tip figures on more seeds (``--more-seeds``). Part 4 (``--headings``) is the graceful
degradation table: every wave heading 0-180 deg (every 30) x the three sea states x three report seeds,
tip+winch against off: hook_z efficiency (never below 0 %: compensation never moves the hook more than
none), the hook's max swing against off's, limit violations (always 0) and the lowest compensation
authority (dhkit/control/authority.py), with the cells that fail the goal counted.

Seeds: the compensation's constants (``ACCEL_SHARE``, ``CATCH_UP`` in dhkit/control/compensation.py, and
the report starting with the crane on its compensated target) and the authority's (SHARE, RELEASE, ...)
were chosen on seeds 0-19 (the tune set); 101, 202, 303 and 201-205 (the defaults here) were not looked at
while choosing them.
Run: ``.venv/bin/python benchmarks/sea.py [--duration 120] [--seed 101] [--more-seeds 201,202,203,204,205]
[--headings 0,30,60,90,120,150,180] [--heading-seeds 101,202,303] [--heading-duration 120] [--jobs 2]``
(``--headings ''`` skips part 4, ``--only-headings`` runs only it).
Tuning (``--tune``): part 4 on the tune set only (``--tune-seeds`` within 0-19, ``--tune-seas``), with the
authority's constants set for the run (``--set FLOOR=0.7``, repeatable), and one line of the worst figures;
the report seeds are for the table printed once at the end.
The MRU table (hook_z against latency, noise, bias and the vendor presets; issue 21):
``.venv/bin/python benchmarks/sea.py mru [--seeds 101,201,202] [--duration 120] [--rows 0,1,5]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from dhkit.model.robot import load_robot, shipped_robots
from dhkit.reports.sea import AXES, EFFICIENCY_FLOOR, efficiency_text, run_at_sea, sea_report
from dhkit.sea.spectrum import SeaState, wave_components
from dhkit.sea.vessel import VesselMotion, named_rao
from dhkit.sim.mjcf import DEFAULT_TIMESTEP
from dhkit.sim.plant import MujocoPlant

SEAS = ((1.0, 7.0), (2.5, 9.0), (4.0, 11.0))


def _off_figures(hs: float, tp: float, heading: float, seed: int, duration: float, rao_name: str | None) -> dict:
    """The off run's figures of one cell (they do not depend on the compensation's code: ``--off-cache``)."""
    rao = None if rao_name is None else named_rao(rao_name)
    off = run_at_sea(load_robot("knuckle"), SeaState(hs, tp, heading=math.radians(heading)), compensation="off",
                     duration=duration, seed=seed, rao=rao)
    return {"hook_z_std": float(off.hook[:, 2].std()), "swing": float(np.degrees(off.swing.max())),
            "violations": off.limit_violations}


def heading_cell(args: tuple) -> dict:
    """One cell of part 4: tip+winch against off at one heading, sea state and seed (``off``: its figures
    from a cache, or None to run it)."""
    hs, tp, heading, seed, duration, rao_name, off = args
    off = off or _off_figures(hs, tp, heading, seed, duration, rao_name)
    rao = None if rao_name is None else named_rao(rao_name)
    on = run_at_sea(load_robot("knuckle"), SeaState(hs, tp, heading=math.radians(heading)),
                    compensation="tip+winch", duration=duration, seed=seed, rao=rao)
    base = off["hook_z_std"]
    hook_z = None if base < EFFICIENCY_FLOOR else 1.0 - float(on.hook[:, 2].std()) / base
    return {"hs": hs, "tp": tp, "heading": heading, "seed": seed, "hook_z": hook_z,
            "swing": float(np.degrees(on.swing.max())), "swing_off": off["swing"], "authority": on.authority_min,
            "violations": on.limit_violations + off["violations"], "saturation": on.saturation, "off": off}


def _cache_key(hs, tp, heading, seed, duration, rao_name) -> str:
    return f"{hs:g}/{tp:g}/{heading}/{seed}/{duration:g}/{rao_name or 'box'}"


def _set_constants(settings: dict[str, float]) -> None:
    """The tune mode's ``--set NAME=VALUE``: the authority's constants in this process (a pool's workers)."""
    from dhkit.control import authority

    for name, value in settings.items():
        if not hasattr(authority, name):
            raise SystemExit(f"--set: dhkit.control.authority has no constant {name}")
        setattr(authority, name, value)


def heading_table(console: Console, headings: list[int], seeds: list[int], duration: float, jobs: int,
                  rao_name: str | None = None, off_cache: str | None = None, seas=SEAS,
                  settings: dict[str, float] | None = None) -> list[dict]:
    cache = json.loads(Path(off_cache).read_text()) if off_cache and Path(off_cache).exists() else {}
    cells = [(hs, tp, h, k, duration, rao_name, cache.get(_cache_key(hs, tp, h, k, duration, rao_name)))
             for hs, tp in seas for h in headings for k in seeds]
    cells.sort(key=lambda c: -c[0])  # the largest seas first; each cell is printed (stderr) as it is done
    results = []
    with ProcessPoolExecutor(max_workers=jobs, initializer=_set_constants, initargs=(settings or {},)) as pool:
        for r in pool.map(heading_cell, cells):
            results.append(r)
            print(f"Hs {r['hs']:g} heading {r['heading']} seed {r['seed']}: hook_z {efficiency_text(r['hook_z'])}, "
                  f"swing {r['swing']:.1f} (off {r['swing_off']:.1f}) deg, authority {r['authority']:.2f}, "
                  f"{r['violations']} violations", file=sys.stderr, flush=True)
    if off_cache:
        for r in results:
            cache[_cache_key(r["hs"], r["tp"], r["heading"], r["seed"], duration, rao_name)] = r["off"]
        Path(off_cache).write_text(json.dumps(cache, indent=1) + "\n")
    table = Table(title=f"knuckle, tip+winch vs off by wave heading ({duration:g} s per run, seeds "
                        f"{', '.join(map(str, seeds))}, RAO {rao_name or 'box'}): hook_z efficiency / max swing "
                        "(off's) / lowest authority")
    for col in ("Hs [m]", "Tp [s]", "heading", *(f"seed {k}" for k in seeds)):
        table.add_column(col, justify="right")
    bad = 0
    for hs, tp in seas:
        for h in headings:
            row = [r for r in results if r["hs"] == hs and r["heading"] == h]
            cells_txt = []
            for r in row:
                fail = (r["hook_z"] is not None and r["hook_z"] < 0) or r["swing"] > r["swing_off"] + 1e-9 \
                    or r["violations"] > 0
                bad += int(fail)
                txt = (f"{efficiency_text(r['hook_z'])} / {r['swing']:.1f}° ({r['swing_off']:.1f}°) / "
                       f"{r['authority']:.2f}" + (f" / {r['violations']} viol." if r["violations"] else ""))
                cells_txt.append(f"[red]{txt}[/]" if fail else txt)
            table.add_row(f"{hs:g}", f"{tp:g}", f"{h}°", *cells_txt)
    console.print(table)
    console.print(f"goal: hook_z >= 0 %, max swing <= off's, 0 limit violations in every cell; "
                  f"{bad} of {len(results)} cells miss it (red)")
    if settings is not None:  # the tune mode's one line: how far the worst cells are from the goal
        z = [r["hook_z"] for r in results if r["hook_z"] is not None]
        excess = [r["swing"] - r["swing_off"] for r in results]
        console.print(f"tune {settings}: {bad} miss; hook_z min {100 * min(z):.1f} % mean {100 * np.mean(z):.1f} %; "
                      f"swing - off's max {max(excess):+.1f} deg, sum of excess "
                      f"{sum(max(e, 0) for e in excess):.1f} deg; violations {sum(r['violations'] for r in results)}")
    return results


def real_time_factor(robot, seconds: float, seed: int) -> float:
    motion = VesselMotion(wave_components(SeaState(2.5, 9.0), seed)) if robot.mount is not None else None
    plant = MujocoPlant(robot, vessel=motion)
    plant.advance(0.5)  # caches, first steps
    start = time.perf_counter()
    plant.advance(seconds)
    return seconds / (time.perf_counter() - start)


def more_seeds(console: Console, robot, seeds: list[int], duration: float, rao=None) -> None:
    more = Table(title=f"knuckle, more seeds ({duration:g} s per run): efficiency tip_z / hook_z (saturation), "
                       "compensation tip+winch; off: std of hook_z")
    for col in ("Hs [m]", "Tp [s]", *(f"seed {k}" for k in seeds)):
        more.add_column(col, justify="right")
    for hs, tp in SEAS:
        cells = []
        for k in seeds:
            summary = sea_report(robot, SeaState(hs, tp), duration=duration, seed=k, modes=("off", "tip+winch"),
                                 rao=rao)
            off, on = summary["runs"]
            e = on["efficiency"]
            cells.append(f"{efficiency_text(e['tip_z'])} / {efficiency_text(e['hook_z'])} "
                         f"({100 * on['saturation']:.1f} %); "
                         f"off {off['std']['hook_z']:.2f} m")
        more.add_row(f"{hs:g}", f"{tp:g}", *cells)
    console.print(more)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds per compensation run")
    ap.add_argument("--seed", type=int, default=101, help="wave seed (the tests use others)")
    ap.add_argument("--more-seeds", default="201,202,203,204,205",
                    help="comma-separated seeds for part 3 (empty: skip); not the tune set 0-19")
    ap.add_argument("--rtf-seconds", type=float, default=20.0, help="simulated seconds for the real-time factor")
    ap.add_argument("--rao", default=None, help="bem: the shipped Capytaine table, box, or an RAO CSV (default: box)")
    ap.add_argument("--headings", default="0,30,60,90,120,150,180", help="part 4's wave headings [deg] (empty: skip)")
    ap.add_argument("--heading-seeds", default="101,202,303", help="part 4's report seeds (not the tune set 0-19)")
    ap.add_argument("--heading-duration", type=float, default=120.0, help="simulated seconds per part 4 run")
    ap.add_argument("--jobs", type=int, default=2, help="processes for part 4")
    ap.add_argument("--only-headings", action="store_true", help="run part 4 only")
    ap.add_argument("--tune", action="store_true",
                    help="part 4 only, on the tune set (--tune-seeds, within 0-19; never the report seeds)")
    ap.add_argument("--tune-seeds", default="0,1,2,3", help="the tune mode's seeds (from 0-19)")
    ap.add_argument("--tune-seas", default="2.5,4", help="the tune mode's Hs [m] (of 1, 2.5, 4)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="tune mode: a constant of dhkit/control/authority.py for this run (repeatable)")
    ap.add_argument("--off-cache", default=None,
                    help="a JSON file of part 4's off runs, read and written (they do not depend on the compensation)")
    args = ap.parse_args()
    rao = None if args.rao is None else named_rao(args.rao)
    console = Console(width=150)
    headings = [int(x) for x in args.headings.split(",") if x.strip()]
    if args.tune:
        seeds = [int(x) for x in args.tune_seeds.split(",") if x.strip()]
        if any(not 0 <= k <= 19 for k in seeds):
            raise SystemExit("--tune-seeds: the tune set is seeds 0-19")
        wanted = {float(x) for x in args.tune_seas.split(",") if x.strip()}
        settings = {}
        for item in args.set:
            name, _, value = item.partition("=")
            settings[name.strip()] = float(value)
        heading_table(console, headings, seeds, args.heading_duration, args.jobs, args.rao, args.off_cache,
                      seas=tuple(s for s in SEAS if s[0] in wanted), settings=settings)
        return
    if args.only_headings:
        heading_table(console, headings, [int(x) for x in args.heading_seeds.split(",")], args.heading_duration,
                      args.jobs, args.rao, args.off_cache)
        return

    rtf = Table(title=f"MuJoCo plant, timestep {DEFAULT_TIMESTEP * 1000:g} ms (shared CPU: indicative)")
    for col in ("robot", "base", "real-time factor", "goal"):
        rtf.add_column(col, justify="right")
    for name in shipped_robots():
        robot = load_robot(name)
        factor = real_time_factor(robot, args.rtf_seconds, args.seed)
        base = "vessel, Hs 2.5 m" if robot.mount is not None else "fixed ground"
        rtf.add_row(name, base, f"{factor:.1f}x", ">= 20x" if name == "knuckle" else "")
    console.print(rtf)

    eff = Table(title=f"knuckle: compensation efficiency, {args.duration:g} s per run, seed {args.seed}, "
                      f"heading 150°, dt 0.05 s, RAOs: {(rao.source if rao else 'shipped (Capytaine BEM)')[:40]}")
    for col in ("Hs [m]", "Tp [s]", "compensation", *(f"{a}" for a in AXES), "saturation", "limit viol.",
                "max swing"):
        eff.add_column(col, justify="right")
    robot = load_robot("knuckle")
    for hs, tp in SEAS:
        summary = sea_report(robot, SeaState(hs, tp), duration=args.duration, seed=args.seed, rao=rao)
        for run in summary["runs"]:
            if run["compensation"] == "off":
                std = run["std"]
                eff.add_row(f"{hs:g}", f"{tp:g}", "off (std)", *(f"{std[a]:.3f} m" for a in AXES), "-",
                            str(run["limit_violations"]), f"{run['swing_max_deg']:.1f}°")
                continue
            e = run["efficiency"]
            eff.add_row(f"{hs:g}", f"{tp:g}", run["compensation"], *(efficiency_text(e[a]) for a in AXES),
                        f"{100 * run['saturation']:.1f} %", str(run["limit_violations"]),
                        f"{run['swing_max_deg']:.1f}°")
    console.print(eff)
    console.print("goal: hook_z >= 95 % at Hs 2.5 m, Tp 9 s; tip horizontal as far as the joint speeds allow")

    seeds = [int(x) for x in args.more_seeds.split(",") if x.strip()]
    if seeds:
        more_seeds(console, robot, seeds, args.duration, rao)
    if headings:
        heading_table(console, headings, [int(x) for x in args.heading_seeds.split(",")], args.heading_duration,
                      args.jobs, args.rao, args.off_cache)


# ---- the MRU: hook_z against the sensor's latency, noise, bias and the vendor presets (issue 21) ----------
MRU_ROWS = (
    ("exact pose (no MRU model)", None),
    ("perfect", "perfect"),
    ("latency 20 ms", "latency=0.02"),
    ("latency 50 ms", "latency=0.05"),
    ("latency 100 ms", "latency=0.1"),
    ("white 2 cm + 0.02 deg", "heave_noise=0.02,angle_noise=0.02"),
    ("white 5 cm + 0.02 deg", "heave_noise=0.05,angle_noise=0.02"),
    ("heave gain +5 %", "heave_gain=0.05"),
    ("heave bias 5 cm, 60 s", "heave_bias=0.05"),
    ("mru5", "mru5"),
    ("mru5plus", "mru5plus"),
    ("mrue", "mrue"),
)


def mru_table(console: Console, seeds: list[int], duration: float, rows=MRU_ROWS) -> None:
    """knuckle, Hs 2.5 m / Tp 9 s, tip+winch: hook_z efficiency per MRU model, with the WaveEstimator
    (dhkit.control.estimator) on the compensator's input; the in-band bound for models with in-band error."""
    from dhkit.reports.sea import run_at_sea
    from dhkit.sea.mru import MRUSpec

    robot = load_robot("knuckle")
    sea = SeaState(2.5, 9.0)
    off = {k: run_at_sea(robot, sea, compensation="off", duration=duration, seed=k) for k in seeds}
    table = Table(title=f"knuckle, Hs 2.5 m / Tp 9 s, tip+winch, {duration:g} s per record, seeds "
                        f"{','.join(map(str, seeds))}: hook_z against the MRU (estimator: wave)")
    for col in ("MRU", "hook_z", "saturation", "limit viol.", "hook std", "in-band bound", "std / bound",
                "est. heave err", "MRU heave err"):
        table.add_column(col, justify="right")
    for label, text in rows:
        spec = MRUSpec.parse(text) if text else None
        eff, sat, viol, hook, bound, est, raw = [], [], 0, [], [], [], []
        for k in seeds:
            run = run_at_sea(robot, sea, compensation="tip+winch", duration=duration, seed=k,
                             mru=None if spec is None else replace(spec, seed=k))
            off_std = off[k].hook[:, 2].std()
            hook.append(run.hook[:, 2].std())
            eff.append(1.0 - hook[-1] / off_std)
            sat.append(run.saturation)
            viol += run.limit_violations
            bound.append(run.bound_hook_z or 0.0)
            est.append(run.estimate_error[:, 2].std())
            raw.append(run.mru_error[:, 2].std())
        b = sum(bound) / len(bound)
        h = sum(hook) / len(hook)
        table.add_row(label, f"{100 * sum(eff) / len(eff):.1f} %", f"{100 * max(sat):.1f} %", str(viol),
                      f"{100 * h:.2f} cm", f"{100 * b:.2f} cm" if b > 1e-6 else "-",
                      f"{h / b:.2f}" if b > 1e-6 else "-", f"{1000 * sum(est) / len(est):.1f} mm",
                      f"{1000 * sum(raw) / len(raw):.1f} mm")
    console.print(table)
    console.print("goals: noise rows within 1 point of 'perfect' and saturation <= 5 %; latency rows within 0.5 "
                  "point; mru5 hook std <= 1.1 x bound, saturation <= 10 %. Saturation: the worst seed.")


def mru_main() -> None:
    ap = argparse.ArgumentParser(description="hook_z against the MRU model (issue 21)")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--seeds", default="101")
    ap.add_argument("--rows", default="", help="comma-separated row numbers (0-based) to run; empty: all")
    args = ap.parse_args(sys.argv[2:])
    rows = MRU_ROWS if not args.rows else tuple(MRU_ROWS[int(i)] for i in args.rows.split(","))
    console = Console(width=170)
    robot = load_robot("knuckle")
    for text in (None, "mru5"):
        motion = VesselMotion(wave_components(SeaState(2.5, 9.0), 101))
        plant = MujocoPlant(robot, vessel=motion, mru=text)
        plant.advance(0.5)
        start, cpu = time.perf_counter(), time.process_time()
        for _ in range(400):  # 20 s in control ticks, every MRU sample taken as the report's loop does
            plant.advance(0.05)
            plant.mru_samples()
        console.print(f"plant real-time factor, MRU {text or 'none'}: {20.0 / (time.perf_counter() - start):.1f}x "
                      f"wall, {20.0 / (time.process_time() - cpu):.1f}x of this process's CPU time (shared machine; "
                      "goal >= 20x)")
    mru_table(console, [int(x) for x in args.seeds.split(",") if x.strip()], args.duration, rows)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "mru":
        mru_main()
    else:
        main()
