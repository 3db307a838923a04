"""One exception tree for dhkit: every error a user can cause is a :class:`DHKitError`."""

from __future__ import annotations


class DHKitError(Exception):
    """Base class of every error dhkit raises on purpose."""


class DHKitWarning(UserWarning):
    """Something dhkit assumed on the user's behalf (a documented default): worth one line, not a stop."""


class SimulationError(DHKitError):
    """The physics plant diverged (a non-finite state, MuJoCo's instability warning): the message names why."""


class RobotFileError(DHKitError):
    """A robot file is malformed: the message names the file, the line, the field and what is valid."""

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None,
                 field: str | None = None) -> None:
        self.path, self.line, self.field, self.reason = path, line, field, message
        where = path or "<robot>"
        if line is not None:
            where = f"{where}:{line}"
        prefix = f"{where}: " + (f"{field}: " if field else "")
        super().__init__(prefix + message)


class URDFImportError(RobotFileError):
    """A URDF cannot become a D-H chain: the message names the file, line, joint or link."""


class RobotNotFoundError(DHKitError):
    """A robot name is neither a shipped robot nor an existing file."""


class InvalidConfigurationError(DHKitError):
    """A joint vector has the wrong shape or a non-finite value."""


class SolverError(DHKitError):
    """A solver was misused or misconfigured."""


class UnknownSolverError(SolverError):
    """No solver is registered under that name."""


class InvalidParameterError(SolverError):
    """A solver or controller parameter is out of its valid range."""


class MissingDependencyError(DHKitError):
    """An optional dependency is not installed; the message names the extra to install."""


class ProtocolError(DHKitError):
    """A network message is malformed: the message names the field and what is valid."""

    def __init__(self, message: str, *, field: str | None = None) -> None:
        self.field, self.reason = field, message
        super().__init__(f"{field}: {message}" if field else message)
