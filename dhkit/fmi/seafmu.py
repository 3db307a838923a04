"""A third-party vessel FMU as the vessel motion under the plant (``--sea fmu=FILE.fmu[,map=...]``).

The FMU (FMI 2.0 co-simulation) is stepped through FMPy to each time the plant asks for; its outputs
give the six motions. ``map`` names them, ``DOF:OUTPUT`` pairs joined by ``;``::

    fmu=ship.fmu,map=heave:z;roll:phi;pitch:theta;heave_rate:zdot

DOF is one of surge, sway, heave, roll, pitch, yaw, each optionally with ``_rate`` (its derivative) or
``_acc`` (its second derivative). Unmapped names default to dhkit's own (``vessel.heave``,
``vessel.heave_rate``, ``vessel.heave_acc``: what ``dhkit fmu --part vessel`` writes). The six poses
must exist; a rate or acceleration the FMU lacks is taken from the pose by differences over the step.
Declared units must be SI: m, m/s, m/s2 for surge, sway, heave; rad, rad/s, rad/s2 for the rotations
(an output with no unit is taken as SI). The FMU's parameters are left at their start values.
"""

from __future__ import annotations

import numpy as np

from dhkit.errors import InvalidParameterError
from dhkit.fmi.errors import FmuError
from dhkit.fmi.variables import DOFS, ROTATION

SUFFIXES = ("", "_rate", "_acc")


def parse_spec(text: str) -> tuple[str, dict[str, str]]:
    """``fmu=FILE[,map=DOF:NAME;...]`` -> ``(file, {dhkit name: FMU output})``."""
    path, mapping = None, {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        key = key.strip().lower()
        if key == "fmu" and sep:
            path = value.strip()
        elif key == "map" and sep:
            for pair in filter(None, (p.strip() for p in value.split(";"))):
                dof, colon, name = pair.partition(":")
                dof = dof.strip()
                if not colon or not name.strip():
                    raise InvalidParameterError(f"--sea map: '{pair}' is not DOF:OUTPUT")
                if dof.split("_")[0] not in DOFS or dof not in [d + s for d in DOFS for s in SUFFIXES]:
                    raise InvalidParameterError(f"--sea map: '{dof}' is not one of surge, sway, heave, roll, pitch, "
                                                "yaw (optionally with _rate or _acc)")
                mapping[dof] = name.strip()
        else:
            raise InvalidParameterError(f"--sea: '{part}' is not fmu=FILE or map=DOF:OUTPUT;...")
    if not path:
        raise InvalidParameterError("--sea: missing fmu=FILE.fmu")
    return path, mapping


def _unit_ok(unit: str | None, rotation: bool, order: int) -> bool:
    if unit in (None, ""):
        return True
    base = "rad" if rotation else "m"
    return unit == base + ("", "/s", "/s2")[order] or (order == 2 and unit == base + "/s^2")


class FmuMotion:
    """``at(t) -> (pose (6,), velocity (6,), acceleration (6,))`` from a vessel FMU; times must not go back."""

    def __init__(self, path: str, mapping: dict[str, str] | None = None):
        from dhkit.fmi.fmpy_run import FmuInstance, read_description

        md = read_description(path)
        outputs = {v.name: v for v in md.modelVariables if v.causality == "output"}
        names = {d + s: (mapping or {}).get(d + s, f"vessel.{d}{s}") for d in DOFS for s in SUFFIXES}
        self._have = {}
        for key, name in names.items():
            dof, _, suffix = key.partition("_")
            order = {"": 0, "rate": 1, "acc": 2}[suffix]
            var = outputs.get(name)
            if var is None:
                if order == 0:
                    raise FmuError(f"has no output '{name}' for {dof} (map it: --sea fmu={path},map={dof}:NAME)",
                                   path=path)
                continue
            if var.type != "Real":
                raise FmuError(f"output '{name}' ({key}) is {var.type}, not Real", path=path)
            rot = ROTATION[DOFS.index(dof)]
            if not _unit_ok(var.unit, rot, order):
                want = ("rad" if rot else "m") + ("", "/s", "/s2")[order]
                raise FmuError(f"output '{name}' ({key}) has unit '{var.unit}'; dhkit needs {want}", path=path)
            self._have[key] = name
        self.source = f"vessel FMU {path}"
        self.path = path
        self._keys = list(self._have)
        self._open = lambda: FmuInstance(path, name="vessel")
        self.fmu = None
        self._restart()

    def _restart(self) -> None:
        """A new instance at t = 0 (a run that starts again, e.g. sea-report's next compensation mode)."""
        if self.fmu is not None:
            self.fmu.close()
        self.fmu = self._open()
        self._read = self.fmu.reals([self._have[k] for k in self._keys])
        self.t = 0.0
        self._last = self._sample()
        self._prev = None

    def _sample(self):
        values = dict(zip(self._keys, self._read()))
        pose = np.array([values[d] for d in DOFS])
        vel = np.array([values.get(d + "_rate", np.nan) for d in DOFS])
        acc = np.array([values.get(d + "_acc", np.nan) for d in DOFS])
        return pose, vel, acc

    def at(self, t: float):
        t = float(t)
        if t < 0:
            raise InvalidParameterError(f"the vessel FMU starts at t = 0 s, asked for {t:g} s")
        if t < self.t - 1e-12:  # FMUs only go forward: start again and step to t
            self._restart()
        if t > self.t + 1e-12:
            before = (self.t, *self._last)
            self.fmu.step(self.t, t - self.t)
            self.t = t
            self._prev, self._last = before, self._sample()
        pose, vel, acc = (a.copy() for a in self._last)
        if self._prev is not None:
            t0, p0, v0, _ = self._prev
            h = self.t - t0
            vel = np.where(np.isnan(vel), (pose - p0) / h, vel)
            v_prev = np.where(np.isnan(v0), vel, v0)
            acc = np.where(np.isnan(acc), (vel - v_prev) / h, acc)
        return pose, np.nan_to_num(vel), np.nan_to_num(acc)

    def close(self) -> None:
        self.fmu.close()


def motion_from_spec(text: str) -> FmuMotion:
    path, mapping = parse_spec(text)
    return FmuMotion(path, mapping)
