"""``dhkit run``: server, view and input on one machine; input choice, clean shutdown, SIGTERM."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from typer.testing import CliRunner

from dhkit_cli.main import app
from tests.procutil import children, read_after

DHKIT = [sys.executable, "-m", "dhkit_cli.main"]


def test_run_headless_scripted_for_a_while_and_says_which_input():
    result = CliRunner().invoke(
        app,
        ["run", "--robot", "youbot", "--headless", "--duration", "1.5", "--port", "0", "--json", "--quiet"],
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output[result.output.index("{") :])
    assert summary["input"] == "script"
    assert summary["why"] == "no joystick attached and no terminal"
    assert summary["inputs"] > 20 and summary["stats"]["ticks"] > 20 and summary["stats"]["errors"] == 0
    assert "input: the scripted figure8" in result.output


def test_run_refuses_an_unknown_input_and_a_public_address_without_token():
    runner = CliRunner()
    bad = runner.invoke(
        app, ["run", "--robot", "youbot", "--input", "mouse", "--headless", "--duration", "1"]
    )
    assert bad.exit_code == 1 and "not one of auto, joystick, keyboard, script" in bad.output
    public = runner.invoke(
        app,
        ["run", "--robot", "youbot", "--host", "0.0.0.0", "--headless", "--duration", "1", "--port", "0"],
        env={"DHKIT_TOKEN": ""},
    )
    assert public.exit_code == 1 and "--token" in public.output


@pytest.mark.skipif(not os.path.exists("/proc"), reason="needs Linux /proc")
def test_run_prints_the_meshcat_url_and_sigterm_leaves_nothing_behind():
    env = dict(os.environ, COLUMNS="200")
    proc = subprocess.Popen(
        DHKIT + ["run", "--robot", "scara", "--port", "0", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        url, lines = read_after(proc, "Meshcat view:")
        assert url and url.startswith("http://127.0.0.1:"), "".join(lines)
        servers = children(proc.pid)
        assert servers, "no Meshcat server process"
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 128 + signal.SIGTERM
        for pid in servers:
            assert not os.path.exists(f"/proc/{pid}") or open(f"/proc/{pid}/stat").read().split()[2] == "Z"
    finally:
        proc.kill()
        proc.wait()


def test_auto_picks_script_without_joystick_or_when_the_keyboard_is_not_wanted(monkeypatch):
    from dhkit.devices import sources as live

    monkeypatch.setattr("dhkit.devices.joystick.joystick_available", lambda: False)
    monkeypatch.setattr("dhkit.devices.keyboard.terminal_available", lambda stream=None: True)
    assert live.choose_device("auto") == ("keyboard", "no joystick attached; this is a terminal")
    assert live.choose_device("auto", keyboard=False)[0] == "script"
    assert live.choose_device("joystick") == ("joystick", "as asked")
    monkeypatch.setattr("dhkit.devices.joystick.joystick_available", lambda: True)
    assert live.choose_device("auto") == ("joystick", "a joystick is attached")
