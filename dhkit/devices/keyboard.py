"""Keyboard input in a terminal, for a laptop with no joystick.

A terminal reports key presses (and auto-repeats) but never releases, so the keys act as trims: each
press moves an axis by ``step``, and it stays there until moved back or centred with the space bar.
In position mode that is a stick held in place; in velocity mode a speed that holds until changed.

Keys (see :data:`KEY_HELP`): arrows move the tool in x/y, ``w``/``s`` raise/lower it, ``a``/``d`` drive
the sub-chain (the crane's winch: ``a`` hoists, ``d`` lowers), ``m`` toggles position/velocity mode,
``c`` toggles the chain driven, space centres everything, ``q`` or Esc quits.
"""

from __future__ import annotations

import os
import select
import sys
from dataclasses import dataclass

import numpy as np

from dhkit.control.mapping import ControlInput
from dhkit.devices.profiles import DeviceError

KEY_HELP = (
    ("←/→", "tool -x / +x"),
    ("↑/↓", "tool +y / -y"),
    ("w/s", "tool up / down"),
    ("a/d", "winch (sub-chain) hoist / lower"),
    ("m", "toggle position/velocity mode"),
    ("c", "toggle chain (arm / end effector)"),
    ("space", "centre every axis"),
    ("q, Esc", "quit"),
)

# Escape sequences of the keys we use (xterm and the Linux console agree on these).
SEQUENCES = {
    "\x1b[A": "up",
    "\x1b[B": "down",
    "\x1b[C": "right",
    "\x1b[D": "left",
    "\x1bOA": "up",
    "\x1bOB": "down",
    "\x1bOC": "right",
    "\x1bOD": "left",
}
# key -> (axis index or "sub", direction)
MOVES = {
    "right": (0, 1.0),
    "left": (0, -1.0),
    "up": (1, 1.0),
    "down": (1, -1.0),
    "w": (2, 1.0),
    "s": (2, -1.0),
    "a": ("sub", -1.0),
    "d": ("sub", 1.0),
}


def parse_keys(data: str) -> list[str]:
    """Key names from raw terminal input: ``"\\x1b[Aw"`` -> ``["up", "w"]``; a lone Esc is ``"esc"``."""
    keys, i = [], 0
    while i < len(data):
        for seq, name in SEQUENCES.items():
            if data.startswith(seq, i):
                keys.append(name)
                i += len(seq)
                break
        else:
            ch = data[i]
            i += 1
            if ch == "\x1b":
                # An unknown escape sequence: skip it whole rather than read its bytes as letters.
                if i < len(data) and data[i] in "[O":
                    i += 1
                    while i < len(data) and not data[i].isalpha() and data[i] != "~":
                        i += 1
                    i += 1
                    continue
                keys.append("esc")
            elif ch == " ":
                keys.append("space")
            elif ch == "\x03":
                keys.append("ctrl-c")
            else:
                keys.append(ch.lower())
    return keys


@dataclass
class KeyboardState:
    """The trims the keys set; :meth:`press` applies one key, :meth:`sample` gives the input vector.

    ``sub_joints`` is the number of sub-chain inputs to send (0: none).
    """

    step: float = 0.1
    sub_joints: int = 1
    quit: bool = False

    def __post_init__(self):
        self.axes = np.zeros(3)
        self.sub = np.zeros(max(self.sub_joints, 0))
        self._pulse: set[int] = set()  # buttons pressed since the last sample (one rising edge each)

    def press(self, key: str) -> None:
        if key in MOVES:
            target, direction = MOVES[key]
            if target == "sub":
                if self.sub.size:
                    self.sub[0] = np.clip(self.sub[0] + direction * self.step, -1.0, 1.0)
            else:
                self.axes[target] = np.clip(self.axes[target] + direction * self.step, -1.0, 1.0)
        elif key == "space":
            self.axes[:] = 0.0
            self.sub[:] = 0.0
        elif key == "m":
            self._pulse.add(0)
        elif key == "c":
            self._pulse.add(1)
        elif key in ("q", "esc", "ctrl-c"):
            self.quit = True

    def sample(self) -> ControlInput:
        """The input vector now; a mode/chain key press shows as that button down for one sample."""
        buttons = (0 in self._pulse, 1 in self._pulse)
        self._pulse.clear()
        return ControlInput(
            axes=np.round(self.axes, 6), buttons=buttons, sub=np.round(self.sub, 6) if self.sub.size else None
        )


class TerminalKeyboard:
    """Reads keys from a terminal in cbreak mode without blocking; a callable ``t -> ControlInput``.

    Use as a context manager (or call :meth:`close`): the terminal's settings are restored on exit.
    """

    def __init__(self, stream=None, *, step: float = 0.1, sub_joints: int = 1):
        self.stream = stream if stream is not None else sys.stdin
        try:
            self.fd = self.stream.fileno()
        except (AttributeError, OSError, ValueError):
            raise DeviceError("keyboard input needs a terminal") from None
        if not os.isatty(self.fd):
            raise DeviceError("keyboard input needs a terminal (stdin is not one)")
        import termios
        import tty

        self._termios = termios
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)  # keys arrive one by one, unechoed; Ctrl-C still interrupts
        self.state = KeyboardState(step=step, sub_joints=sub_joints)
        self.description = "keyboard (arrows, w/s, a/d, m, c, space; q quits)"

    def for_robot(self, info: dict) -> TerminalKeyboard:
        """Fit the sub-chain keys to the robot a server's welcome describes (``welcome["robot"]``)."""
        sub = info.get("sub")
        m = int(sub["m"]) if sub else 0
        if m != self.state.sub.size:
            self.state.sub_joints = m
            self.state.sub = np.zeros(m)
        return self

    def poll(self) -> list[str]:
        """Apply every key waiting on the terminal; returns their names."""
        data = b""
        while select.select([self.fd], [], [], 0)[0]:
            chunk = os.read(self.fd, 64)
            if not chunk:
                break
            data += chunk
        keys = parse_keys(data.decode("utf-8", "ignore"))
        for key in keys:
            self.state.press(key)
        return keys

    def __call__(self, t: float) -> ControlInput:
        self.poll()
        return self.state.sample()

    def finished(self, t: float) -> bool:
        return self.state.quit

    def close(self) -> None:
        if self._saved is not None:
            self._termios.tcsetattr(self.fd, self._termios.TCSADRAIN, self._saved)
            self._saved = None

    def __enter__(self) -> TerminalKeyboard:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def terminal_available(stream=None) -> bool:
    """True when ``stream`` (stdin by default) is an interactive terminal."""
    stream = stream if stream is not None else sys.stdin
    try:
        return os.isatty(stream.fileno())
    except (AttributeError, OSError, ValueError):
        return False
