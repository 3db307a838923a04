"""``dhkit serve``, ``dhkit input`` and ``dhkit view --headless`` as a user runs them (real processes)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

from netutil import dhkit_cmd, free_port, wait_listening
from typer.testing import CliRunner

from dhkit_cli.main import app

WAIT = 60.0  # [s] only reached when something is broken


def test_serve_input_view_and_replay(tmp_path: Path):
    port = str(free_port())
    record = tmp_path / "session.jsonl"
    env = {**os.environ, "COLUMNS": "200"}
    server = subprocess.Popen(
        dhkit_cmd("serve", "--robot", "youbot", "--port", port, "--record", str(record)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        wait_listening(int(port), server)
        view = subprocess.Popen(
            dhkit_cmd("view", "--headless", "--port", port, "--duration", "4", "--every", "0.2"),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        csv = tmp_path / "path.csv"
        csv.write_text("t,x,y,z\n0,0,0,0\n0.5,0.1,0,0\n1.0,0.1,0.1,0\n")
        inp = subprocess.run(
            dhkit_cmd("input", "--port", port, "--path", str(csv)),
            capture_output=True,
            text=True,
            timeout=WAIT,
            env=env,
        )
        assert inp.returncode == 0, inp.stderr
        assert "driving youbot" in inp.stdout and "sent" in inp.stdout
        second = subprocess.run(
            dhkit_cmd("input", "--port", port, "--path", "line", "--duration", "0.5", "-q"),
            capture_output=True,
            text=True,
            timeout=WAIT,
            env=env,
        )
        assert second.returncode == 0, second.stderr
        replay = subprocess.run(
            dhkit_cmd("input", str(record), "--device", "replay", "--port", port),
            capture_output=True,
            text=True,
            timeout=WAIT,
            env=env,
        )
        assert replay.returncode == 0, replay.stderr
        assert "replay of" in replay.stdout
        out, err = view.communicate(timeout=WAIT)
        assert view.returncode == 0, err
        assert "dhkit view --headless: youbot" in out and "tool [" in out and "received" in out
    finally:
        server.terminate()
        server.communicate(timeout=WAIT)
    lines = record.read_text().splitlines()
    assert lines and all(line.startswith("{") for line in lines)
    assert any('"kind":"command"' in line for line in lines) and any(
        '"kind":"input"' in line for line in lines
    )


def test_refusals_are_one_red_line():
    runner = CliRunner()
    result = runner.invoke(app, ["serve", "--robot", "youbot", "--host", "0.0.0.0"], env={"DHKIT_TOKEN": ""})
    assert result.exit_code == 1
    assert "--token" in result.output and "Traceback" not in result.output
    port = str(free_port())  # nothing listens there
    result = runner.invoke(app, ["input", "--port", port, "--duration", "0.1"])
    assert result.exit_code == 1 and "cannot connect" in result.output
    result = runner.invoke(app, ["input", "--path", "spiral", "--port", port])
    assert result.exit_code == 1 and "circle, line, figure8" in result.output
