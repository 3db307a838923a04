"""Keyboard input: key parsing, the trim state, and a real terminal (a pseudo-terminal) in cbreak mode."""

from __future__ import annotations

import io
import os
import time

import numpy as np
import pytest

from dhkit.devices.keyboard import KeyboardState, TerminalKeyboard, parse_keys, terminal_available
from dhkit.devices.profiles import DeviceError


def test_parse_keys_understands_arrows_letters_and_escapes():
    assert parse_keys("\x1b[A\x1b[B\x1b[C\x1b[D") == ["up", "down", "right", "left"]
    assert parse_keys("\x1bOA") == ["up"]  # application cursor mode
    assert parse_keys("wS m\x03") == ["w", "s", "space", "m", "ctrl-c"]
    assert parse_keys("\x1b") == ["esc"]
    assert parse_keys("\x1b[5~w") == ["w"]  # an unknown sequence (PgUp) is skipped whole


def test_keys_act_as_trims_and_space_centres():
    state = KeyboardState(step=0.25, sub_joints=1)
    for key in ["right", "right", "up", "w", "s", "s", "a"]:
        state.press(key)
    s = state.sample()
    assert np.allclose(s.axes, [0.5, 0.25, -0.25]) and np.allclose(s.sub, [-0.25])
    for _ in range(10):
        state.press("right")
    assert state.sample().axes[0] == 1.0  # clipped to the unit range
    state.press("space")
    s = state.sample()
    assert np.all(s.axes == 0) and np.all(s.sub == 0)


def test_mode_and_chain_keys_give_one_rising_edge_each():
    state = KeyboardState(sub_joints=0)
    state.press("m")
    assert state.sample().buttons == (True, False)
    assert state.sample().buttons == (False, False)  # released at the next sample
    state.press("c")
    s = state.sample()
    assert s.buttons == (False, True) and s.sub is None
    assert not state.quit
    state.press("q")
    assert state.quit


def test_terminal_keyboard_reads_a_pseudo_terminal_and_restores_it():
    import termios

    master, slave = os.openpty()
    try:
        with open(slave, "rb", buffering=0, closefd=False) as stream:
            before = termios.tcgetattr(slave)
            assert terminal_available(stream)
            with TerminalKeyboard(stream, step=0.5) as keyboard:
                assert not termios.tcgetattr(slave)[3] & termios.ICANON  # cbreak: keys one by one
                os.write(master, b"\x1b[Cw")
                deadline = time.monotonic() + 5.0
                keys: list[str] = []
                while len(keys) < 2 and time.monotonic() < deadline:
                    keys += keyboard.poll()
                    time.sleep(0.01)
                assert keys == ["right", "w"]
                s = keyboard(0.0)
                assert np.allclose(s.axes, [0.5, 0.0, 0.5])
                os.write(master, b"q")
                deadline = time.monotonic() + 5.0
                while not keyboard.finished(0.0) and time.monotonic() < deadline:
                    keyboard(0.0)
                    time.sleep(0.01)
                assert keyboard.finished(0.0)
            assert termios.tcgetattr(slave) == before
    finally:
        os.close(master)
        os.close(slave)


def test_not_a_terminal_is_a_clear_error():
    assert not terminal_available(io.StringIO())
    with pytest.raises(DeviceError, match="keyboard input needs a terminal"):
        TerminalKeyboard(io.StringIO())


def test_keys_drive_the_robot_through_the_server():
    """Keys on a pseudo-terminal -> input client -> server -> headless view: right arrow moves the tool +x."""
    import asyncio

    import dhkit
    from dhkit.net.clients import InputClient, ViewClient
    from dhkit.net.server import ControlServer, ServerConfig

    robot = dhkit.load_robot("youbot")
    master, slave = os.openpty()

    async def main(keyboard):
        server = ControlServer(robot, mode="velocity", config=ServerConfig(port=0))
        host, port = await server.start()
        try:
            async with ViewClient(robot, host, port) as view:
                watch = asyncio.create_task(view.run())
                async with InputClient(host, port) as client:
                    src = keyboard.for_robot(client.welcome["robot"])
                    assert src.state.sub.size == 0  # the youBot has no sub-chain: no 'sub' is sent
                    start = view.tool_position()
                    os.write(master, b"\x1b[C" * 5)  # right arrow x5: half speed along +x
                    await client.run(src, duration=1.5)
                    moved = view.tool_position() - start
                    os.write(master, b" ")
                    await client.run(src, duration=0.3)
                watch.cancel()
                return moved, client.errors
        finally:
            await server.stop()

    try:
        with open(slave, "rb", buffering=0, closefd=False) as stream, TerminalKeyboard(stream) as keyboard:
            moved, errors = asyncio.run(main(keyboard))
    finally:
        os.close(master)
        os.close(slave)
    assert not errors
    assert moved[0] > 0.02 and abs(moved[0]) > 3 * max(abs(moved[1]), abs(moved[2]))
