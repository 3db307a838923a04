"""Recordings of ``dhkit serve --record FILE``: read them, play their inputs back, re-run their commands.

A recording is JSON lines (see :class:`dhkit.net.recorder.Recorder` and docs/protocol.md). Two uses:

- :class:`ReplaySource` plays the recorded inputs with their original timing, as an input device
  (``dhkit input --device replay FILE``): :meth:`ReplaySource.play` sends every recorded input exactly
  once, each at its recorded time after the start (scheduled on a monotonic clock, never by adding
  up sleeps), and :meth:`ReplaySource.check_robot` refuses a server that drives another robot;
- :func:`replay_commands` re-runs every recorded controller call offline, with no sockets and no
  clock, so a recording can be checked to reproduce its commands.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dhkit.control.mapping import CHAINS, MODES, ControlInput, Mapping
from dhkit.errors import DHKitError

MAX_AXES = 16  # the protocol's bounds (docs/protocol.md): a recording holds what a server accepted
MAX_BUTTONS = 32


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


def _numbers(value, name: str, where: str, *, required: bool) -> list[float] | None:
    """A list of finite numbers in [-1, 1] (an input's ``axes`` or ``sub``), or a RecordingError."""
    if value is None:
        if required:
            raise RecordingError(f"{where}: input.{name}: missing (a list of numbers in [-1, 1])")
        return None
    if not isinstance(value, list) or len(value) > MAX_AXES:
        raise RecordingError(f"{where}: input.{name}: must be a list of at most {MAX_AXES} numbers in [-1, 1]")
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise RecordingError(f"{where}: input.{name}[{i}]: {json.dumps(v)} is not a number; refused")
        if not (math.isfinite(v) and -1.0 <= v <= 1.0):
            raise RecordingError(f"{where}: input.{name}[{i}]: {v} is outside [-1, 1]; refused")
    return [float(v) for v in value]


def parse_input_record(rec: dict, where: str) -> ControlInput:
    """The :class:`ControlInput` of one recorded ``input`` line, checked as the server checks a live one.

    ``where`` is ``file:line`` for the message. Nothing is clipped or dropped: a bad value is refused.
    """
    axes = _numbers(rec.get("axes"), "axes", where, required=True)
    sub = _numbers(rec.get("sub"), "sub", where, required=False)
    buttons = rec.get("buttons", [])
    if not isinstance(buttons, list) or len(buttons) > MAX_BUTTONS:
        raise RecordingError(f"{where}: input.buttons: must be a list of at most {MAX_BUTTONS} true/false or 0/1")
    for i, b in enumerate(buttons):
        if not (isinstance(b, bool) or (type(b) is int and b in (0, 1))):
            raise RecordingError(f"{where}: input.buttons[{i}]: {json.dumps(b)} is not true/false or 0/1; refused")
    for name, valid in (("mode", MODES), ("chain", CHAINS)):
        value = rec.get(name)
        if value is not None and value not in valid:
            raise RecordingError(
                f"{where}: input.{name}: {json.dumps(value)} is not one of {', '.join(valid)}; refused"
            )
    return ControlInput(
        axes=np.array(axes),
        buttons=tuple(bool(b) for b in buttons),
        sub=None if sub is None else np.array(sub),
        mode=rec.get("mode"),
        chain=rec.get("chain"),
    )


@dataclass(frozen=True)
class ReplaySource:
    """The recorded inputs: ``times`` ``(N,)`` [s] from the first input, each input once.

    As a source ``t -> ControlInput`` it gives the input at or before ``t``; :meth:`play` sends each
    input exactly once at its recorded time (what ``dhkit input --device replay`` does).
    """

    times: np.ndarray  # (N,) [s] from the first input
    inputs: tuple[ControlInput, ...]
    path: str = ""
    robot: dict | None = None  # the header's robot (name, fingerprint, ...), if it has one

    @classmethod
    def from_file(cls, path: str | Path) -> ReplaySource:
        """Read and check a recording: every input line is validated and errors say ``file:line``."""
        path = Path(path)
        records = read_recording(path)
        times, inputs = [], []
        line_of = _line_numbers(path)
        for index, rec in enumerate(records):
            if rec["kind"] != "input":
                continue
            where = f"{path}:{line_of[index]}"
            t = rec["t"]
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
                raise RecordingError(f"{where}: t: {json.dumps(t)} is not a finite time in seconds; refused")
            if times and t < times[-1]:
                raise RecordingError(f"{where}: t: {t} s is before the previous input's {times[-1]} s; refused")
            times.append(float(t))
            inputs.append(parse_input_record(rec, where))
        if not inputs:
            raise RecordingError(f"{path}: the recording has no input records")
        robot = records[0].get("robot")
        return cls(
            np.array(times) - times[0], tuple(inputs), str(path), robot if isinstance(robot, dict) else None
        )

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

    def check_robot(self, server_robot: dict) -> None:
        """Refuse to play onto a server whose robot (``welcome["robot"]``) is not the recording's.

        The fingerprint (:func:`dhkit.model.fingerprint.fingerprint`) decides when both sides have one,
        else the name; a recording without a robot in its header cannot be checked and is refused.
        """
        rec = self.robot
        if not rec or not (rec.get("fingerprint") or rec.get("name")):
            raise RecordingError(
                f"{self.path}:1: the header names no robot, so it cannot be checked against the server's; refused"
            )
        mine, theirs = rec.get("fingerprint"), server_robot.get("fingerprint")
        same = mine == theirs if mine and theirs else rec.get("name") == server_robot.get("name")
        if not same:
            raise RecordingError(
                f"{self.path}:1: recorded with robot '{rec.get('name')}' (fingerprint {mine}); the server drives "
                f"'{server_robot.get('name')}' (fingerprint {theirs}): refused to replay another robot's inputs"
            )

    async def play(
        self,
        send: Callable[[ControlInput], Awaitable[object]],
        *,
        duration: float | None = None,
        stop: Callable[[], bool] = lambda: False,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], Awaitable[object]] = asyncio.sleep,
        on_sent: Callable[[float, ControlInput], None] | None = None,
    ) -> int:
        """Send every input once, in order, input ``i`` at ``start + times[i]`` on ``clock``.

        Each due time is measured from the one start, so a late wake-up delays one input and never the
        rest (no accumulated sleep). ``duration`` [s] stops before the first input due later; ``stop()``
        is asked before each send. Returns the count sent.
        """
        start = clock()
        count = 0
        for t, s in zip(self.times, self.inputs):
            if duration is not None and t > duration:
                break
            delay = start + float(t) - clock()
            if delay > 0:
                await sleep(delay)
            if stop():
                break
            await send(s)
            count += 1
            if on_sent is not None:
                on_sent(float(t), s)
        return count


def _line_numbers(path: Path) -> list[int]:
    """The file line of each record :func:`read_recording` returns (blank lines are skipped there)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    return [i for i, line in enumerate(lines, start=1) if line.strip()]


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
