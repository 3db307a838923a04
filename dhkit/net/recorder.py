"""The server's recording: JSON lines, one per input, state, command and event (docs/protocol.md)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from dhkit.errors import InvalidParameterError
from dhkit.jsonable import jsonable


class Recorder:
    """JSON lines, one per input, state, command and event, flushed as written (a crash loses nothing).

    Every line: ``{"t": seconds since the recording started, "kind": ..., ...}``. ``command`` lines
    carry the controller call that produced them (``call``), so :func:`dhkit.devices.replay.replay_commands`
    can re-run it offline and compare.
    """

    def __init__(self, path: str | Path, header: dict):
        self.path = Path(path)
        try:
            # One os.write per line: a process killed (even with SIGKILL) never leaves half a line.
            self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        except OSError as exc:
            raise InvalidParameterError(f"cannot write the recording {self.path}: {exc.strerror}") from None
        self._start = time.monotonic()
        self.write("header", **header)

    def write(self, kind: str, **fields) -> None:
        if self._fd is None:
            return
        line = {"t": round(time.monotonic() - self._start, 6), "kind": kind, **fields}
        os.write(self._fd, (json.dumps(jsonable(line), separators=(",", ":")) + "\n").encode("utf-8"))

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
