"""Ctrl-C and SIGTERM stop every long-running command (serve, view, input, run) promptly, whatever its
options (issue 15, item 2). Real processes on 127.0.0.1; the waits are bounds for a broken build (a
process that ignores the signal fails the test instead of hanging it), not timing assertions."""

from __future__ import annotations

import signal

import pytest
from netutil import Lines, free_port, start_cli, stop, wait_listening
from typer.testing import CliRunner

from dhkit_cli.main import app

BOUND = 10.0  # [s] far above the one second promised; only a process that ignores the signal reaches it


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_every_long_running_command_stops_on_a_signal(signum):
    port = str(free_port())
    procs = {}
    try:
        procs["serve"] = start_cli("serve", "--robot", "youbot", "--port", port, "--rate", "1000", "--deadman", "60")
        wait_listening(int(port), procs["serve"])
        procs["view"] = start_cli("view", "--headless", "--port", port)
        procs["input"] = start_cli("input", "--port", port, "--path", "circle", "--rate", "1000")
        procs["run"] = start_cli("run", "--robot", "scara", "--headless", "--port", "0", "--rate", "1000")
        lines = {name: Lines(p) for name, p in procs.items()}
        lines["view"].wait_for("dhkit view --headless")
        lines["input"].wait_for("driving youbot")
        lines["run"].wait_for("input:")
        for name in ("view", "input", "run", "serve"):  # the clients first: the server's going is another test
            procs[name].send_signal(signum)
            procs[name].wait(timeout=BOUND)
        for name, p in procs.items():
            err = p.stderr.read()
            assert "Traceback" not in err, (name, err)
            expected = (0, 128 + signal.SIGINT) if signum == signal.SIGINT else (128 + signal.SIGTERM,)
            assert p.returncode in expected, (name, p.returncode, err)
    finally:
        for p in procs.values():
            stop(p)


def test_a_rate_the_loop_cannot_keep_is_refused_with_the_limit():
    runner = CliRunner()
    for args in (["serve", "--robot", "youbot"], ["input"], ["run", "--robot", "youbot", "--headless"]):
        result = runner.invoke(app, [*args, "--rate", "1e9"])
        assert result.exit_code == 1, (args, result.output)
        assert "at most 1000 Hz" in result.output and "Traceback" not in result.output
