"""Recordings of ``dhkit serve --record FILE``: read them, play their inputs back, re-run their commands.

A recording is JSON lines (see :class:`dhkit.net.server.Recorder` and docs/protocol.md). Two uses:

- :class:`ReplaySource` plays the recorded inputs with their original timing, as an input device
  (``dhkit input --device replay FILE``);
- :func:`replay_commands` re-runs every recorded controller call offline, with no sockets and no
  clock, so a recording can be checked to reproduce its commands.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dhkit.control.mapping import ControlInput, Mapping
from dhkit.errors import DHKitError


class RecordingError(DHKitError):
    """A recording file cannot be read: the message names the file and the line."""


def read_recording(path: str | Path) -> list[dict]:
    """Every record of a recording, in order. A truncated last line (a crash mid-write) is skipped."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read the recording ({exc.strerror})") from None
    records = []
    for i, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            if i == len(lines):  # the process died while writing it; everything before is intact
                break
            raise RecordingError(f"{path}:{i}: not a JSON line ({exc.msg})") from None
        if not isinstance(rec, dict) or "kind" not in rec or "t" not in rec:
            raise RecordingError(f"{path}:{i}: a record is an object with 't' and 'kind'")
        records.append(rec)
    if not records or records[0]["kind"] != "header":
        raise RecordingError(f"{path}:1: not a dhkit recording (no header line)")
    return records


def _control_input(fields: dict) -> ControlInput:
    return ControlInput(
        axes=fields.get("axes", []),
        buttons=tuple(fields.get("buttons", [])),
        sub=fields.get("sub"),
        mode=fields.get("mode"),
        chain=fields.get("chain"),
    )


@dataclass(frozen=True)
class ReplaySource:
    """The recorded inputs as a source ``t -> ControlInput`` (the input at or before ``t``)."""

    times: np.ndarray  # (N,) [s] from the first input
    inputs: tuple[ControlInput, ...]
    path: str = ""

    @classmethod
    def from_file(cls, path: str | Path) -> ReplaySource:
        records = [r for r in read_recording(path) if r["kind"] == "input"]
        if not records:
            raise RecordingError(f"{path}: the recording has no input records")
        t0 = records[0]["t"]
        return cls(np.array([r["t"] - t0 for r in records]), tuple(_control_input(r) for r in records), str(path))

    def __call__(self, t: float) -> ControlInput:
        i = max(0, int(np.searchsorted(self.times, t, side="right")) - 1)
        return self.inputs[i]

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def finished(self, t: float) -> bool:
        return t > self.times[-1]

    @property
    def description(self) -> str:
        return f"replay of {self.path} ({len(self.inputs)} inputs, {self.duration:.1f} s)"


def header(records: list[dict]) -> dict:
    return records[0]


def replay_commands(records: list[dict], controller) -> list[tuple[dict, object]]:
    """Re-run every recorded controller call on ``controller``; returns ``(recorded message, Command)`` pairs.

    ``controller`` must be built like the server's (same robot, solver and seed, mode and mapping of
    the header); mapping changes and view re-syncs are replayed where they happened. Stale repeats
    (a solver overrun) did not come from the controller and are skipped.
    """
    out = []
    for rec in records:
        kind = rec["kind"]
        if kind == "sync":
            controller.sync(rec["theta_a"], rec.get("theta_sub_a"))
        elif kind == "mapping":
            controller.set_mapping(Mapping(**rec["mapping"]))
        elif kind == "command" and rec.get("call"):
            call = rec["call"]
            if call["kind"] == "hold":
                cmd = controller.hold(call["theta_a"], call["dt"], call["reason"], theta_sub_a=call.get("theta_sub_a"))
            else:
                cmd = controller.step(
                    _control_input(call["input"]),
                    call["theta_a"],
                    call["dt"],
                    theta_sub_a=call.get("theta_sub_a"),
                )
            out.append((rec["command"], cmd))
    return out
