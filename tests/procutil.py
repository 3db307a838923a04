"""Test helpers for child processes: their children read from /proc, whether a pid lives, a line awaited."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


def interruptible() -> None:
    """``preexec_fn`` for a child that a test stops with SIGINT as Ctrl-C does: a test run started in the
    background (``cmd &`` in a script) ignores SIGINT, its children inherit that, and Python then installs no
    KeyboardInterrupt handler, so the signal would be lost whatever the code under test does."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def children(parent: int) -> set[int]:
    """Pids of the processes whose parent is ``parent`` (from /proc)."""
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == parent:
                out.add(int(entry.name))
    return out


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def read_after(proc: subprocess.Popen, marker: str, timeout: float = 60.0) -> tuple[str | None, list[str]]:
    """``(the rest of the first stdout line holding marker, stripped; or None, the lines read)``: a CLI's
    banner, e.g. ``Meshcat view: URL``. Gives up when the output ends or after ``timeout`` [s]."""
    lines = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if marker in line:
            return line.split(marker)[1].strip(), lines
    return None, lines
