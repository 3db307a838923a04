"""Replaying a recording: every line validated (file:line), each input sent once at its recorded time,
another robot's recording refused."""

from __future__ import annotations

import json
import re
import subprocess

import numpy as np
import pytest
from netutil import dhkit_cmd, free_port, run, server_for, wait_listening
from typer.testing import CliRunner

import dhkit
from dhkit.devices.replay import RecordingError, ReplaySource
from dhkit.model.fingerprint import fingerprint
from dhkit.net.clients import InputClient
from dhkit_cli.main import app


def write_recording(path, robot, inputs, dt=0.02):
    """A recording as ``dhkit serve --record`` writes it: a header, then input lines at ``k * dt``."""
    info = {"name": robot.name, "fingerprint": fingerprint(robot.spec), "n": robot.n}
    lines = [{"t": 0.0, "kind": "header", "version": 1, "robot": info, "solver": "dls"}]
    for k, fields in enumerate(inputs):
        lines.append({"t": round(0.5 + k * dt, 6), "kind": "input", "seq": k + 1, "buttons": [], **fields})
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))
    return path


@pytest.mark.parametrize("axes, message", [
    (["a", 0, 0], "input.axes[0]: \"a\" is not a number; refused"),
    ([5, 0, 0], "input.axes[0]: 5 is outside [-1, 1]; refused"),
    ("xyz", "input.axes: must be a list"),
])
def test_a_bad_input_line_is_refused_with_file_and_line(tmp_path, youbot, axes, message):
    path = write_recording(tmp_path / "r.jsonl", youbot, [{"axes": [0, 0, 0]}, {"axes": axes}])
    with pytest.raises(RecordingError) as info:
        ReplaySource.from_file(path)
    assert str(info.value).startswith(f"{path}:3: ") and message in str(info.value)


def test_bad_buttons_mode_and_time_are_refused(tmp_path, youbot):
    for fields, message in (({"axes": [0], "buttons": [2]}, "input.buttons[0]"),
                            ({"axes": [0], "mode": "fast"}, "input.mode"),
                            ({"axes": [0], "sub": [0, 1.5]}, "input.sub[1]: 1.5 is outside")):
        path = write_recording(tmp_path / "r.jsonl", youbot, [fields])
        with pytest.raises(RecordingError, match=":2: " + re.escape(message)):
            ReplaySource.from_file(path)


def test_the_cli_says_file_line_not_a_traceback(tmp_path, youbot):
    path = write_recording(tmp_path / "r.jsonl", youbot, [{"axes": ["a", 0, 0]}])
    result = CliRunner().invoke(app, ["input", str(path), "--device", "replay", "--port", str(free_port())])
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert f"{path}:2: input.axes[0]" in " ".join(result.output.split())


def test_play_sends_each_input_once_on_the_recorded_schedule(tmp_path, youbot):
    """A clock that wakes every sleep 7 ms late: each input still goes once, in order, at most one
    late wake-up behind its recorded time (the lateness never adds up)."""
    n = 200
    path = write_recording(tmp_path / "r.jsonl", youbot, [{"axes": [k / n, 0, 0]} for k in range(n)])
    source = ReplaySource.from_file(path)
    now = [100.0]
    sent: list[tuple[float, float]] = []

    async def sleep(delay):
        now[0] += delay + 0.007

    async def send(s):
        sent.append((now[0], float(s.axes[0])))

    count = run(source.play(send, clock=lambda: now[0], sleep=sleep))
    assert count == n and [a for _, a in sent] == [k / n for k in range(n)]
    late = np.array([t for t, _ in sent]) - (100.0 + source.times)
    assert late.min() >= 0 and late.max() <= 0.007 + 1e-9


def test_replay_through_a_server_is_exact(tmp_path, youbot):
    """Played to a recording server, the inputs arrive once each, in the recorded order."""
    n = 60
    original = write_recording(tmp_path / "r.jsonl", youbot, [{"axes": [k / n, -k / n, 0.0]} for k in range(n)])
    source = ReplaySource.from_file(original)
    again = tmp_path / "again.jsonl"

    async def main():
        server = server_for(youbot, record=str(again))
        host, port = await server.start()
        try:
            async with InputClient(host, port) as client:
                source.check_robot(client.welcome["robot"])
                return await source.play(client.send)
        finally:
            await server.stop()

    assert run(main()) == n
    replayed = ReplaySource.from_file(again)
    np.testing.assert_allclose([s.axes[0] for s in replayed.inputs], [k / n for k in range(n)])


def test_another_robots_recording_is_refused_and_the_refusal_says_what(tmp_path, youbot, knuckle):
    from dhkit.net.robot_wire import robot_info

    source = ReplaySource.from_file(write_recording(tmp_path / "r.jsonl", youbot, [{"axes": [0, 0, 0]}]))
    source.check_robot(robot_info(youbot))
    with pytest.raises(RecordingError, match="recorded with robot 'youbot'.*the server drives 'knuckle'"):
        source.check_robot(robot_info(knuckle))
    port = free_port()
    server = subprocess.Popen(dhkit_cmd("serve", "--robot", "knuckle", "--port", str(port)),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_listening(port, server)
        result = subprocess.run(dhkit_cmd("input", str(source.path), "--device", "replay", "--port", str(port)),
                                capture_output=True, text=True, timeout=60)
    finally:
        server.terminate()
        server.wait(timeout=30)
    assert result.returncode == 1, result.stderr
    assert "refused to replay another robot's inputs" in " ".join(result.stderr.split())


def test_a_recording_without_a_robot_cannot_be_checked(tmp_path):
    path = tmp_path / "r.jsonl"
    path.write_text('{"t": 0, "kind": "header"}\n{"t": 0.1, "kind": "input", "axes": [0]}\n')
    with pytest.raises(RecordingError, match="names no robot"):
        ReplaySource.from_file(path).check_robot({"name": "youbot", "fingerprint": "x"})
    assert dhkit.load_robot("youbot").n == 5
