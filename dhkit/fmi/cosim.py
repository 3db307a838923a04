"""``dhkit cosim``: an OSP case run in libcosim (libcosimpy) or, step for step, by an FMPy master.

Both engines read the same ``OspSystemStructure.xml``. libcosim's fixed-step algorithm steps every FMU
from the values of the previous communication point (Jacobi): the controller's command reaches the
plant one step later than in dhkit's own loop. The FMPy master steps the controller first and hands
its command to the plant in the same step (Gauss-Seidel), which is exactly ``dhkit sea-report``'s
loop. Either way the plant's outputs become the same record as ``sea-report``'s
(:class:`~dhkit.reports.sea.SeaRun`) and the same summary and plots.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from dhkit.errors import InvalidParameterError, MissingDependencyError
from dhkit.fmi.errors import FmuError
from dhkit.fmi.osp import OSP_NS, SYSTEM_FILE
from dhkit.fmi.variables import DOFS

ENGINES = ("libcosim", "fmpy")
INIT_ITERATIONS = 3  # vessel -> plant -> controller: a chain of three needs three passes


@dataclass(frozen=True)
class Simulator:
    name: str
    source: Path
    initial: dict  # variable -> value (typed)


@dataclass(frozen=True)
class Case:
    """An OSP system structure: step [s], simulators and connections ``(sim, var, sim, var)``."""

    path: Path
    step: float
    simulators: dict[str, Simulator]
    connections: list[tuple[str, str, str, str]]


def read_case(folder: str | Path) -> Case:
    """``folder/OspSystemStructure.xml`` (or the file itself) read; errors are one line."""
    path = Path(folder)
    if path.is_dir():
        path = path / SYSTEM_FILE
    if not path.is_file():
        raise FmuError("no such file", path=str(path))
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise FmuError(f"not XML: {exc}", path=str(path)) from None
    ns = {"o": OSP_NS}
    step = float(root.findtext("o:BaseStepSize", "nan", ns))
    if not (math.isfinite(step) and step > 0):
        raise FmuError("BaseStepSize must be a step > 0 s", path=str(path))
    sims = {}
    for el in root.findall("o:Simulators/o:Simulator", ns):
        initial = {}
        for iv in el.findall("o:InitialValues/o:InitialValue", ns):
            typed = iv[0]
            kind = typed.tag.split("}")[-1]
            raw = typed.get("value")
            initial[iv.get("variable")] = {"Real": float, "Integer": int, "Boolean": lambda x: x == "true",
                                           "String": str}[kind](raw)
        sims[el.get("name")] = Simulator(el.get("name"), path.parent / el.get("source"), initial)
    conns = []
    for c in root.findall("o:Connections/o:VariableConnection", ns):
        a, b = c.findall("o:Variable", ns)
        conns.append((a.get("simulator"), a.get("name"), b.get("simulator"), b.get("name")))
    for name in ("plant", "controller"):
        if name not in sims:
            raise FmuError(f"the case has no simulator '{name}' (dhkit's cases: vessel, plant, controller, input)",
                           path=str(path))
    return Case(path, step, sims, conns)


# ---- engines -----------------------------------------------------------------------------------
class FmpyEngine:
    """The case's FMUs in FMPy, stepped controller first (Gauss-Seidel: dhkit's own loop order)."""

    def __init__(self, case: Case, overrides: dict | None = None):
        from dhkit.fmi.fmpy_run import FmuInstance

        self.case = case
        self.t = 0.0
        self.k = 0
        self.fmus = {}
        try:
            for name, sim in case.simulators.items():
                start = dict(sim.initial)
                start.update((overrides or {}).get(name, {}))
                self.fmus[name] = FmuInstance(sim.source, name=name, start=start, initialize=False)
            self._wires = {}
            for a, va, b, vb in case.connections:
                self._wires.setdefault(a, []).append((va, b, vb))
            for _ in range(INIT_ITERATIONS):  # outputs to inputs in initialisation mode, as libcosim does
                self._transfer(list(self.fmus))
            for fmu in self.fmus.values():
                fmu.exit_initialization()
            self._transfer(list(self.fmus))
        except Exception:
            self.close()
            raise

    def _transfer(self, sources) -> None:
        for a in sources:
            for va, b, vb in self._wires.get(a, []):
                self.fmus[b].set({vb: self.fmus[a].get(va)})

    def read(self, sim: str, names) -> list:
        return [self.fmus[sim].get(n) for n in names]

    def step(self) -> None:
        h = self.case.step
        t = self.k * h
        self.fmus["controller"].step(t, h)
        self._transfer(["controller"])
        for name, fmu in self.fmus.items():
            if name != "controller":
                fmu.step(t, h)
        self._transfer([n for n in self.fmus if n != "controller"] + ["controller"])
        self.k += 1
        self.t = self.k * h

    def close(self) -> None:
        for fmu in self.fmus.values():
            fmu.close()
        self.fmus = {}


class LibcosimEngine:
    """The case in libcosim (libcosimpy), with a last-value observer (and a file observer with ``log_dir``)."""

    def __init__(self, case: Case, overrides: dict | None = None, log_dir: Path | None = None):
        try:
            from libcosimpy.CosimEnums import CosimVariableType
            from libcosimpy.CosimExecution import CosimExecution
            from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
            from libcosimpy.CosimObserver import CosimObserver
        except ImportError:
            raise MissingDependencyError("running an OSP case needs libcosimpy: pip install 'dhkit[fmi]'") from None
        log_output_level(CosimLogLevel.ERROR)
        self.case = case
        for sim in case.simulators.values():
            if not sim.source.is_file():
                raise FmuError("no such FMU (build the case's FMUs: dhkit cosim builds missing ones)",
                               path=str(sim.source))
        try:
            self.ex = CosimExecution.from_osp_config_file(str(case.path))
        except AssertionError as exc:
            raise FmuError(f"libcosim cannot load the case: {' '.join(str(exc).split())}",
                           path=str(case.path)) from None
        self.obs = CosimObserver.create_last_value()
        self.ex.add_observer(self.obs)
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
            self.file_obs = CosimObserver.create_to_dir(str(log_dir))
            self.ex.add_observer(self.file_obs)
        self.index, self.refs, self.types = {}, {}, {}
        for name in case.simulators:
            i = self.ex.slave_index_from_instance_name(name)
            self.index[name] = i
            for v in self.ex.slave_variables(i):
                self.refs[(name, v.name.decode())] = v.reference
                self.types[(name, v.name.decode())] = v.type
        setters = {CosimVariableType.REAL.value: self.ex.real_initial_value,
                   CosimVariableType.INTEGER.value: self.ex.integer_initial_value,
                   CosimVariableType.BOOLEAN.value: self.ex.boolean_initial_value,
                   CosimVariableType.STRING.value: self.ex.string_initial_value}
        for name, values in (overrides or {}).items():
            for var, value in values.items():
                key = (name, var)
                setters[self.types[key]](self.index[name], self.refs[key], value)
        self.k = 0
        self.t = 0.0

    def read(self, sim: str, names) -> list:
        return list(self.obs.last_real_values(self.index[sim], [self.refs[(sim, n)] for n in names]))

    def step(self) -> None:
        if not self.ex.step():
            from libcosimpy._internal import get_last_error_message

            raise FmuError(f"libcosim step at t = {self.t:g} s failed: {get_last_error_message()}",
                           path=str(self.case.path))
        self.k += 1
        self.t = self.k * self.case.step

    def close(self) -> None:
        self.ex = None


def open_engine(engine: str, case: Case, overrides: dict | None = None, log_dir: Path | None = None):
    if engine not in ENGINES:
        raise InvalidParameterError(f"--engine '{engine}' is not one of {', '.join(ENGINES)}")
    if engine == "fmpy":
        return FmpyEngine(case, overrides)
    # libcosim ends the whole process (std::terminate) when an FMU fails in initialisation: initialise the
    # case in FMPy first, so that a bad value is a one-line error (the FMU's own message) instead
    FmpyEngine(case, overrides).close()
    return LibcosimEngine(case, overrides, log_dir)


# ---- one run as sea-report's record ------------------------------------------------------------
def plant_outputs(robot) -> dict[str, list[str]]:
    n, sub = robot.n, robot.end_effector
    m = sub.n if sub is not None else 0
    hook = [f"hook.{a}" for a in "xyz"] if sub is not None else [f"tip.{a}" for a in "xyz"]
    return {"theta": [f"arm.q[{i}]" for i in range(1, n + 1)],
            "qdot": [f"arm.qdot[{i}]" for i in range(1, n + 1)] + [f"sub.qdot[{j}]" for j in range(1, m + 1)],
            "tip": [f"tip.{a}" for a in "xyz"], "hook": hook, "pose": [f"mru.{d}" for d in DOFS],
            "rope": ["rope.length"] if sub is not None else [],
            "swing": ["hook.swing_angle"] if sub is not None and sub.orientation == "world" else []}


def controller_outputs(robot) -> list[str]:
    n, sub = robot.n, robot.end_effector
    m = sub.n if sub is not None else 0
    return ([f"arm.q_cmd[{i}]" for i in range(1, n + 1)] + [f"arm.qdot_cmd[{i}]" for i in range(1, n + 1)]
            + [f"sub.q_cmd[{j}]" for j in range(1, m + 1)] + [f"sub.qdot_cmd[{j}]" for j in range(1, m + 1)]
            + ["ctrl.saturation"])


def run_case(robot, case: Case, *, duration: float, engine: str = "libcosim", compensation: str | None = None,
             settle: float = 0.0, log_dir: Path | None = None, progress=None):
    """Run the case for ``duration`` [s]; ``compensation`` overrides the case's (plant start and controller).
    Returns a :class:`~dhkit.reports.sea.SeaRun` of the plant's outputs after each step (``t >= settle``)."""
    from dhkit.reports.sea import SeaRun, _violations

    if not (math.isfinite(duration) and duration > settle):
        raise InvalidParameterError(f"duration must be more than the {settle:g} s settling time, got {duration}")
    overrides = None
    if compensation is not None:
        overrides = {"controller": {"compensation": compensation}, "plant": {"start": compensation}}
    sim = open_engine(engine, case, overrides, log_dir)
    outs = plant_outputs(robot)
    cmd_names = controller_outputs(robot)
    n, sub = robot.n, robot.end_effector
    m = sub.n if sub is not None else 0
    limits = robot.velocity_limit if sub is None else np.concatenate([robot.velocity_limit, sub.velocity_limit])
    rows = {k: [] for k in (*outs, "t")}
    steps = int(round(duration / case.step))
    violations, previous, before, saturation = 0, None, None, 0.0
    try:
        for k in range(steps):
            sim.step()
            c = np.array(sim.read("controller", cmd_names))
            cmd = SimpleNamespace(q=c[:n], qdot=c[n:2 * n], q_sub=c[2 * n:2 * n + m] if m else None,
                                  qdot_sub=c[2 * n + m:2 * n + 2 * m] if m else None, dt=case.step)
            violations += _violations(robot, cmd, previous, before=before)
            previous, before, saturation = cmd, previous, float(c[-1])
            rows["t"].append(sim.t)
            for key, names in outs.items():
                rows[key].append(sim.read("plant", names) if names else [])
            if progress is not None:
                progress(k + 1, steps)
    finally:
        sim.close()
    t = np.asarray(rows["t"])
    keep = t >= settle - 1e-9
    arr = {k: np.asarray(v, dtype=float)[keep] for k, v in rows.items()}
    rope = arr["rope"][:, 0] if arr["rope"].size else np.zeros(keep.sum())
    swing = arr["swing"][:, 0] if arr["swing"].size else np.zeros(keep.sum())
    label = compensation or case.simulators["controller"].initial.get("compensation", "tip+winch")
    return SeaRun(compensation=label, t=arr["t"], tip=arr["tip"], hook=arr["hook"], pose=arr["pose"], rope=rope,
                  swing=swing, speed_use=np.abs(arr["qdot"]) / limits, theta=arr["theta"], saturation=saturation,
                  limit_violations=violations, stale_ticks=0)


def cosim_report(robot, folder: str | Path, *, duration: float, engine: str = "libcosim", out: str | Path | None = None,
                 settle: float | None = None, progress=None) -> dict:
    """The case run with compensation off and as the case says; summary and files as ``sea-report``'s."""
    from dhkit.reports.sea import SETTLE, summarize, write_files
    from dhkit.sea.spectrum import SeaState

    case = read_case(folder)
    settle = min(SETTLE, duration / 2) if settle is None else settle
    mode = case.simulators["controller"].initial.get("compensation", "tip+winch")
    modes = ["off"] if mode == "off" else ["off", mode]
    total = len(modes)
    runs = {}
    for i, m in enumerate(modes):
        step = None if progress is None else (lambda k, n, i=i: progress(i * n + k, total * n))
        runs[m] = run_case(robot, case, duration=duration, engine=engine, compensation=m, settle=settle,
                           log_dir=Path(out) / f"observer-{m}" if out is not None and engine == "libcosim" else None,
                           progress=step)
    ves = case.simulators.get("vessel")
    iv = ves.initial if ves is not None else {}
    sea = SeaState(iv.get("sea.hs", 2.5), iv.get("sea.tp", 9.0), heading=iv.get("sea.heading", math.radians(150)))
    summary = summarize(robot, sea, runs, seed=int(iv.get("sea.seed", 1)), duration=duration, dt=case.step,
                        mode=case.simulators["controller"].initial.get("mode", "position"),
                        vessel_source=f"co-simulation in {engine} of {case.path}", settle=settle)
    summary["engine"] = engine
    if out is not None:
        write_files(Path(out), summary, runs)
    return summary
