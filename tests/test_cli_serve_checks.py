"""`dhkit serve/input/view/run` as a new user runs them: bad options refused up front with one line,
clean Ctrl-C, JSON alone on stdout, the server going away, option names in hints, unwrapped lines."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from netutil import free_port, wait_listening
from typer.testing import CliRunner

import dhkit
from dhkit.control import Mapping
from dhkit.devices.script import default_period, suggested_period
from dhkit_cli.main import app

WAIT = 60.0  # [s] only reached when something is broken
DHKIT = [sys.executable, "-m", "dhkit_cli.main"]


BAD = [
    (["input", "--rate", "0"], "--rate"),
    (["input", "--rate", "-5"], "--rate"),
    (["input", "--rate", "nan"], "--rate"),
    (["input", "--port", "99999"], "--port"),
    (["input", "--port", "0"], "--port"),
    (["input", "--duration", "-1"], "--duration"),
    (["input", "--duration", "nan"], "--duration"),
    (["input", "--period", "0"], "--period"),
    (["view", "--meshcat-port", "99999"], "--meshcat-port"),
    (["view", "--headless", "--duration", "-1"], "--duration"),
    (["view", "--headless", "--lag", "-1"], "--lag"),
    (["view", "--headless", "--every", "0"], "--every"),
    (["serve", "--robot", "youbot", "--port", "99999"], "--port"),
    (["serve", "--robot", "youbot", "--rate", "0"], "--rate"),
    (["run", "--robot", "youbot", "--headless", "--lag", "-1"], "--lag"),
    (["run", "--robot", "youbot", "--headless", "--duration", "-1"], "--duration"),
    (["run", "--robot", "youbot", "--headless", "--duration", "nan"], "--duration"),
    (["run", "--robot", "youbot", "--headless", "--period", "0"], "--period"),
    (["run", "--robot", "youbot", "--headless", "--radius", "2"], "radius"),
    (["run", "--robot", "youbot", "--headless", "--path", "nope"], "circle, line, figure8"),
    (["run", "--robot", "youbot", "--headless", "--mode", "fast"], "--mode"),
    (["run", "--robot", "youbot", "--headless", "--port", "99999"], "--port"),
]


@pytest.mark.parametrize(("args", "names"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_options_are_refused_before_anything_starts(args, names):
    # Nothing listens on the port: a check after connecting would say "cannot connect" instead.
    port = [] if "--port" in args else ["--port", str(free_port())]
    result = CliRunner().invoke(app, [*args, *port])
    assert result.exit_code == 1, result.output
    assert names in result.output and "Traceback" not in result.output
    assert "cannot connect" not in result.output
    for started in ("dhkit run:", "is driving", "Meshcat view", "dhkit serve:"):
        assert started not in result.output


@pytest.mark.parametrize("device", ["keyboard", "joystick"])
def test_device_hints_name_the_option_of_the_command(device, monkeypatch):
    monkeypatch.setenv("SDL_JOYSTICK_DEVICE", "/nonexistent")  # no virtual joystick here
    runner = CliRunner()  # stdin is not a terminal; no joystick on this machine
    run = runner.invoke(app, ["run", "--robot", "youbot", "--headless", "--port", "0", "--input", device])
    if device == "joystick" and run.exit_code == 0:
        pytest.skip("a joystick is attached")
    assert run.exit_code == 1 and "--input script" in run.output and "--device" not in run.output
    assert "dhkit run:" not in run.output  # the device is opened before the server starts
    inp = runner.invoke(app, ["input", "--device", device, "--port", str(free_port())])
    assert inp.exit_code == 1 and "--device script" in inp.output and "--input" not in inp.output


def test_run_json_is_alone_on_stdout():
    proc = subprocess.run(
        [*DHKIT, "run", "--robot", "youbot", "--headless", "--duration", "1", "--port", "0", "--json"],
        capture_output=True,
        text=True,
        timeout=WAIT,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)  # the whole of stdout: no banner before it
    assert summary["robot"] == "youbot" and summary["inputs"] > 0
    assert "dhkit run: youbot" in proc.stderr and "input: the scripted figure8" in proc.stderr
    assert "driving again" not in proc.stderr  # nothing had stopped


def test_a_second_ctrl_c_during_shutdown_prints_no_traceback():
    """`timeout -s INT` signals the process and then its group: two SIGINTs back to back."""
    proc = subprocess.Popen(
        [*DHKIT, "run", "--robot", "knuckle", "--headless", "--no-keyboard", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + WAIT
        while not proc.stdout.readline().startswith("input:"):
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        os.kill(proc.pid, signal.SIGINT)
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=WAIT)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "Traceback" not in err and "Exception in callback" not in err, err
    assert "stopped" in err and proc.returncode == 0


def test_clients_say_when_the_server_goes_away_and_lines_do_not_wrap():
    port = str(free_port())
    env = {**os.environ, "COLUMNS": "40"}  # narrow: a hard-wrapping console would split the lines
    server = subprocess.Popen(
        [*DHKIT, "serve", "--robot", "knuckle", "--port", port],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    clients = []
    try:
        wait_listening(int(port), server)
        view = subprocess.Popen(
            [*DHKIT, "view", "--headless", "--port", port, "--every", "0.5"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        clients.append(view)
        inp = subprocess.Popen(
            [*DHKIT, "input", "--port", port],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        clients.append(inp)
        deadline = time.monotonic() + WAIT
        view_banner = view.stdout.readline()  # the view is connected
        assert view_banner.startswith("dhkit view --headless: knuckle"), view.communicate()
        banner = inp.stdout.readline()
        while "t " not in inp.stdout.readline():  # the input is streaming
            assert inp.poll() is None and time.monotonic() < deadline, inp.communicate()
        server.send_signal(signal.SIGTERM)
        server.communicate(timeout=WAIT)
        view_out, view_err = view.communicate(timeout=WAIT)
        _, inp_err = inp.communicate(timeout=WAIT)
    finally:
        for p in (server, *clients):
            if p.poll() is None:
                p.kill()
    assert server.returncode == 143
    for rc, err in ((view.returncode, view_err), (inp.returncode, inp_err)):
        assert rc == 1 and "stopped and closed the connection" in err and "Traceback" not in err, err
    assert "received" in view_out and view_banner.rstrip().endswith("Hz)"), view_banner
    # One line per status, however narrow the terminal is said to be.
    assert banner.startswith("dhkit input: driving knuckle") and banner.rstrip().endswith("s)"), banner
    assert all(line.startswith(("#", "dhkit", "server", "received")) for line in view_out.splitlines())
    # `dhkit input`'s default period is the shared rule.
    m = Mapping.for_robot(dhkit.load_robot("knuckle"))
    assert f"period {default_period(0.25, m.k_p, m.k_v, 'position', 'circle'):.1f} s" in banner


def test_run_and_input_share_the_default_period():
    from dhkit.devices.sources import scripted_source

    knuckle = dhkit.load_robot("knuckle")
    m = Mapping.for_robot(knuckle)
    from dhkit.jsonable import jsonable
    from dhkit.net.robot_wire import robot_info

    welcome = {"mapping": m.to_json(), "robot": jsonable(robot_info(knuckle))}  # as the server's welcome has it
    source = scripted_source(welcome, path="figure8", mode="position", radius=0.15, period=None, duration=None)
    expected = default_period(0.15, m.k_p, m.k_v, "position", "figure8")
    assert source.period == pytest.approx(expected)
    assert expected == pytest.approx(suggested_period(0.15, m.k_p, m.k_v, "position", "figure8")) and expected > 40
    assert default_period(0.01, m.k_p, m.k_v) == 8.0  # never faster than 8 s
