"""One FMU instance run through FMPy: opened and checked, instantiated, stepped, read and written by name.

Errors (a broken zip, not co-simulation, an instantiation that fails) are one-line :class:`FmuError`;
the FMU's own log messages (e.g. a pythonfmu FMU's Python exception) are kept and quoted.
"""

from __future__ import annotations

import shutil
import weakref
import zipfile
from pathlib import Path

from dhkit.errors import MissingDependencyError
from dhkit.fmi.errors import FmuError


def _fmpy():
    try:
        import fmpy
    except ImportError:
        raise MissingDependencyError("running FMUs needs FMPy: pip install 'dhkit[fmi]'") from None
    return fmpy


def read_description(path: str | Path):
    """The FMU's model description (FMPy's), or a one-line :class:`FmuError`."""
    fmpy = _fmpy()
    path = str(path)
    if not Path(path).is_file():
        raise FmuError("no such file", path=path)
    if not zipfile.is_zipfile(path):
        raise FmuError("not an FMU: not a zip file", path=path)
    try:
        with zipfile.ZipFile(path) as z:
            if "modelDescription.xml" not in z.namelist():
                raise FmuError("not an FMU: no modelDescription.xml in the zip", path=path)
            bad = z.testzip()
            if bad is not None:
                raise FmuError(f"broken zip: {bad} is damaged", path=path)
        md = fmpy.read_model_description(path)
    except FmuError:
        raise
    except Exception as exc:  # FMPy's parser and zipfile say what is wrong; keep it to one line
        raise FmuError(f"cannot read the model description: {' '.join(str(exc).split())}", path=path) from None
    if md.fmiVersion != "2.0":
        raise FmuError(f"FMI version {md.fmiVersion}; dhkit runs FMI 2.0 FMUs", path=path)
    if md.coSimulation is None:
        raise FmuError("not a co-simulation FMU (model exchange only); dhkit needs FMI 2.0 co-simulation", path=path)
    return md


def validation_problems(path: str | Path) -> list[str]:
    """FMPy's validation of the FMU: a list of problems (empty: none)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(str(path)))


class FmuInstance:
    """A co-simulation instance of the FMU at ``path``: ``start`` values by name set before initialisation."""

    def __init__(self, path: str | Path, *, name: str = "instance", start: dict | None = None, t0: float = 0.0,
                 initialize: bool = True):
        fmpy = _fmpy()
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.simulation import calloc, free

        self.path = str(path)
        self.md = read_description(path)
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[str] = []
        self._dead = False  # after an error the FMU may take no further call (FMI 2.0: fmi2Error, fmi2Fatal)

        def logger(component, instance, status, category, message):
            self.messages.append(message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message))

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = callbacks  # ctypes must keep them alive
        self._unzip = fmpy.extract(self.path)
        self._cleanup = weakref.finalize(self, shutil.rmtree, self._unzip, True)  # also if never closed
        try:
            self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._unzip,
                                 modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
            self.fmu.instantiate(callbacks=callbacks, loggingOn=True)
        except Exception as exc:
            raise FmuError(f"cannot instantiate: {self._why(exc)}", path=self.path) from None
        try:
            self.fmu.setupExperiment(startTime=t0)
            self.set(start or {})
            self.fmu.enterInitializationMode()
        except Exception as exc:
            self._dead = True
            raise FmuError(f"initialisation failed: {self._why(exc)}", path=self.path) from None
        if initialize:
            self.exit_initialization()

    def exit_initialization(self) -> None:
        """Leave initialisation mode (after setting inputs there, as a master that iterates does)."""
        try:
            self.fmu.exitInitializationMode()
        except Exception as exc:
            self._dead = True
            raise FmuError(f"initialisation failed: {self._why(exc)}", path=self.path) from None

    def _why(self, exc: Exception) -> str:
        said = " ".join(" ".join(self.messages[-1:]).split())
        return said or " ".join(str(exc).split())

    def refs(self, names) -> list[int]:
        try:
            return [self.variables[n].valueReference for n in names]
        except KeyError as exc:
            raise FmuError(f"has no variable '{exc.args[0]}'", path=self.path) from None

    def set(self, values: dict) -> None:
        """Set variables by name (Real, Integer, Boolean or String, after the model description)."""
        for name, value in values.items():
            vr = self.refs([name])
            kind = self.variables[name].type
            if kind == "Real":
                self.fmu.setReal(vr, [float(value)])
            elif kind in ("Integer", "Enumeration"):
                self.fmu.setInteger(vr, [int(value)])
            elif kind == "Boolean":
                self.fmu.setBoolean(vr, [bool(value)])
            else:
                self.fmu.setString(vr, [str(value)])

    def reals(self, names):
        """A fast reader of Real variables ``names``: ``read() -> list[float]``."""
        vr = self.refs(names)
        return lambda: self.fmu.getReal(vr)

    def real_writer(self, names):
        """A fast writer of Real variables ``names``: ``write(values)``."""
        vr = self.refs(names)
        return lambda values: self.fmu.setReal(vr, [float(x) for x in values])

    def get(self, name: str):
        kind = self.variables[name].type
        vr = self.refs([name])
        read = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean,
                "String": self.fmu.getString}.get(kind, self.fmu.getInteger)
        return read(vr)[0]

    def step(self, t: float, h: float) -> None:
        try:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except Exception as exc:
            self._dead = True
            raise FmuError(f"step at t = {t:g} s failed: {self._why(exc)}", path=self.path) from None

    def close(self) -> None:
        if not self._cleanup.alive:
            return
        if self._dead:  # no call into a failed FMU (pythonfmu's crashes); its files still go
            self._cleanup()
            return
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        except Exception:  # pragma: no cover - an FMU that cannot terminate: free what we can
            pass
        self._cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
