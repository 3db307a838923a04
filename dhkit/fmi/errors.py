"""Errors of the FMI layer: an FMU that cannot be read, is not co-simulation, lacks a variable, ..."""

from __future__ import annotations

from dhkit.errors import DHKitError


class FmuError(DHKitError):
    """An FMU is unusable; the message names the file and what is wrong, on one line."""

    def __init__(self, message: str, *, path: str | None = None) -> None:
        self.path, self.reason = path, message
        super().__init__(f"{path}: {message}" if path else message)
