"""The crane in co-simulation: the knuckle case (vessel + plant + controller + input FMUs) in libcosim and
by dhkit's FMPy master, against dhkit's in-process loop (sea-report's run_at_sea), at 20 ms steps, Hs 2.5 m.

Prints, per engine: simulated seconds per wall-clock second (real-time factor) and per CPU second of this
process (all FMUs run in it), the wall and CPU time per co-simulation step, and the CPU overhead per step
over the in-process loop (CPU time: on a shared machine the wall clock also counts the others' work). The
set-up (building the FMUs, loading them, the controller's first solves) is left out: each engine runs
``--short`` and ``--duration`` seconds and the difference is timed. The goal (issue 23): libcosim >= 10x
real time on a 2-core machine. Timings on a shared machine are noisy: compare the ratios.
Run: ``.venv/bin/python benchmarks/cosim.py [--duration 30] [--short 2] [--seed 1]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

import dhkit.reports.sea as sea_module
from dhkit.fmi.cosim import read_case, run_case
from dhkit.fmi.osp import build_case_fmus, system_structure
from dhkit.model.robot import load_robot
from dhkit.sea.spectrum import SeaState

STEP = 0.02  # [s]
HS, TP = 2.5, 9.0


def timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds of the long run")
    ap.add_argument("--short", type=float, default=2.0, help="simulated seconds of the short run (set-up)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--zones-only", action="store_true", help="only the knuckle as shipped (with its zones)")
    args = ap.parse_args()
    console = Console()
    knuckle = load_robot("knuckle")
    robots = [("knuckle", knuckle)]
    if not args.zones_only:
        # the same crane without its keep-out zones: what the keep-out stage costs in every engine
        bare = Path(tempfile.mkdtemp(prefix="dhkit_cosim_bench_")) / "knuckle-no-zones.xml"
        text = Path(knuckle.path).read_text()
        bare.write_text("\n".join(ln for ln in text.splitlines() if "<keepout " not in ln) + "\n")
        robots.append(("knuckle, keep-out zones removed", load_robot(str(bare))))
    for label, robot in robots:
        table(console, label, robot, args)


def table(console, label, robot, args) -> None:
    folder = Path(tempfile.mkdtemp(prefix="dhkit_cosim_bench_"))
    build_case_fmus(folder, robot)
    (folder / "OspSystemStructure.xml").write_text(system_structure(robot, step=STEP, hs=HS, tp=TP, seed=args.seed))
    case = read_case(folder)

    def in_process(d):
        return lambda: sea_module.run_at_sea(robot, SeaState(HS, TP), compensation="tip+winch", duration=d,
                                             seed=args.seed, dt=STEP, settle=0.0)  # from t = 0, as cosim records

    def cosim(engine, d):
        return lambda: run_case(robot, case, duration=d, engine=engine, compensation="tip+winch")

    rows = {}
    for name, make in (("in-process loop", in_process), ("libcosim (OSP)", lambda d: cosim("libcosim", d)),
                       ("FMPy master", lambda d: cosim("fmpy", d))):
        short = timed(make(args.short))
        long = timed(make(args.duration))
        span = args.duration - args.short
        wall, cpu = long[0] - short[0], long[1] - short[1]
        steps = span / STEP
        rows[name] = (span / wall, span / cpu, 1e3 * wall / steps, 1e3 * cpu / steps)
    base = rows["in-process loop"][3]
    t = Table(title=f"{label} at sea, Hs {HS:g} m, Tp {TP:g} s, seed {args.seed}, {STEP * 1e3:g} ms steps, "
                    f"{args.duration - args.short:g} s simulated (shared 2-core machine)")
    for col in ("engine", "real-time factor (wall)", "sim s per CPU s", "wall per step", "CPU per step",
                "CPU overhead per step"):
        t.add_column(col, justify="right")
    for name, (rtf, per_cpu, per_step, cpu_step) in rows.items():
        t.add_row(name, f"{rtf:.2f}x", f"{per_cpu:.2f}x", f"{per_step:.2f} ms", f"{cpu_step:.2f} ms",
                  "-" if name.startswith("in-process") else f"{cpu_step - base:+.2f} ms")
    console.print(t)
    goal = rows["libcosim (OSP)"][0]
    console.print(f"goal: libcosim >= 10x real time: {'met' if goal >= 10 else 'NOT met'} ({goal:.2f}x)")


if __name__ == "__main__":
    main()
