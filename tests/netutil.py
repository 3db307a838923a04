"""Helpers shared by the network tests: bounded runs, servers on ephemeral ports, CLI processes."""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys
import time

from dhkit.net.server import ControlServer, ServerConfig


def run(coro, timeout: float = 60.0):
    """Run ``coro`` to completion; the bound is only reached when something is broken."""
    return asyncio.run(asyncio.wait_for(coro, timeout))


def server_for(robot, **config) -> ControlServer:
    """A ``dls`` server for ``robot`` on an ephemeral port unless ``port`` is given."""
    config.setdefault("port", 0)
    return ControlServer(robot, solver="dls", config=ServerConfig(**config))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dhkit_cmd(*args) -> list[str]:
    """The command line of ``dhkit ARGS`` with this interpreter."""
    return [sys.executable, "-m", "dhkit_cli.main", *args]


def wait_listening(port: int, proc: subprocess.Popen, wait: float = 60.0) -> None:
    """Wait until something listens on ``port``; fail with ``proc``'s output if it died first."""
    deadline = time.monotonic() + wait
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "dhkit serve did not start"
            time.sleep(0.1)
