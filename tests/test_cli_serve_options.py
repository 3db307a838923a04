"""`run`, `serve` and `input`: one solver syntax, JSON alone on stdout, input rates the client can keep."""

from __future__ import annotations

import json
import subprocess

from netutil import dhkit_cmd, free_port, wait_listening
from typer.testing import CliRunner

from dhkit_cli.main import app

WAIT = 90.0  # [s] only reached when something is broken


def test_run_json_is_alone_on_stdout_and_takes_solver_parameters():
    result = subprocess.run(
        dhkit_cmd("run", "--robot", "youbot", "--headless", "--duration", "1", "--port", "0", "--json",
                  "--solver", "ga:population_size=10,max_generations=5"),
        capture_output=True, text=True, timeout=WAIT,
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)  # the whole of stdout: `| jq` works
    assert summary["robot"] == "youbot" and summary["inputs"] > 0
    assert "dhkit run" in result.stderr and "with ga" in result.stderr  # the banners went to stderr


def test_serve_takes_the_solver_syntax_of_ik_and_bench():
    port = free_port()
    server = subprocess.Popen(dhkit_cmd("serve", "--robot", "youbot", "--port", str(port),
                                        "--solver", "ga:population_size=10"),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_listening(port, server)
    finally:
        server.terminate()
        out, err = server.communicate(timeout=WAIT)
    assert "with ga at 50 Hz" in out, err
    bad = CliRunner().invoke(app, ["serve", "--robot", "youbot", "--port", "0", "--solver", "ga:population_size=x"])
    assert bad.exit_code == 1 and "population_size" in bad.output and "Traceback" not in bad.output


def test_input_rate_beyond_what_the_client_can_send_is_refused():
    runner = CliRunner()
    for args in (["input", "--rate", "1e9"], ["run", "--robot", "youbot", "--rate", "5000", "--headless"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 1 and "at most 1000 Hz" in result.output, (args, result.output)
