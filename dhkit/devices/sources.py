"""Which input a live run takes (``auto``: a joystick, the keyboard or the scripted demo), the device opened, and
the scripted demo.

``dhkit run`` and ``dhkit input --device script`` build their scripted source here, sized from the
server's welcome (its mapping and robot), with one rule for the default period.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import replace

import numpy as np

DEVICES = ("auto", "joystick", "keyboard", "script")


def choose_device(requested: str, *, keyboard: bool = True) -> tuple[str, str]:
    """``auto`` -> a joystick if one is attached, else the keyboard on a terminal (unless ``keyboard`` is
    false), else the scripted demo. Returns ``(device, why)``."""
    if requested != "auto":
        return requested, "as asked"
    from dhkit.devices.joystick import joystick_available
    from dhkit.devices.keyboard import terminal_available

    if joystick_available():
        return "joystick", "a joystick is attached"
    if keyboard and terminal_available():
        return "keyboard", "no joystick attached; this is a terminal"
    if not keyboard:
        return "script", "no joystick attached (keyboard not wanted)"
    return "script", "no joystick attached and no terminal"


@contextmanager
def open_device(device: str, *, robot=None, joystick_index: int = 0, profile: str | None = None,
                profiles_file: str | None = None, step: float = 0.1, option: str = "--input",
                on_keyboard: Callable[[], None] | None = None):
    """A source ``t -> ControlInput`` for ``joystick`` or ``keyboard``; closed on exit (terminal restored).

    Yields the source; its ``description`` says what it is. A device that cannot open says which
    other ``option`` values to use (``--input`` for ``dhkit run``, ``--device`` for ``dhkit input``).
    ``on_keyboard()`` is called once the keyboard is open (to show its keys).
    """
    from dhkit.devices.profiles import DeviceError

    if device == "joystick":
        from dhkit.devices.joystick import JoystickSource

        try:
            source = JoystickSource.open(joystick_index, profile=profile, profiles_file=profiles_file)
        except DeviceError as exc:
            raise DeviceError(f"{exc}, or use {option} keyboard or {option} script") from None
        try:
            yield source
        finally:
            source.close()
    elif device == "keyboard":
        from dhkit.devices.keyboard import TerminalKeyboard

        sub = robot.end_effector.n if robot is not None and robot.end_effector is not None else 0
        try:
            keyboard = TerminalKeyboard(step=step, sub_joints=sub)
        except DeviceError as exc:
            raise DeviceError(f"{exc}; use {option} script or {option} joystick") from None
        with keyboard as source:
            if on_keyboard is not None:
                on_keyboard()
            yield source
    else:
        from dhkit.errors import InvalidParameterError

        raise InvalidParameterError(f"device '{device}' is not one of joystick, keyboard")


class DemoSource:
    """The scripted demo: a path for the arm and, on a robot with a sub-chain, a slow swing of it
    (the crane's hook going up and down) so that every part of the view moves."""

    def __init__(self, path, sub_joints: int, period: float, sub_swing=None):
        self.path, self.sub_joints, self.period = path, sub_joints, period
        # (rest, amplitude) of the position-mode swing in stick units: around the sub-chain's home, by half
        # the room to its nearer limit (at most a tenth of its range), so a crane's hook stays near where
        # the robot file parks it (above the deck) instead of sweeping the whole rope.
        self.sub_swing = sub_swing
        self.description = getattr(path, "description", "a scripted path")

    @staticmethod
    def swing_for(sub: dict, mapping: dict):
        """``(rest, amplitude)`` in stick units for a welcome's ``robot.sub`` and ``mapping``."""
        home = np.asarray(sub["home"], dtype=float)
        lower, upper = np.asarray(sub["lower"], dtype=float), np.asarray(sub["upper"], dtype=float)
        center = np.asarray(mapping["sub_center"], dtype=float)
        span = np.maximum(np.asarray(mapping["sub_span"], dtype=float), 1e-12)
        room = 0.5 * np.minimum(np.minimum(home - lower, upper - home), 0.2 * (upper - lower))
        return (home - center) / span, room / span

    def __call__(self, t: float):
        s = self.path(t)
        if self.sub_joints:
            # Position mode: a swing about the sub-chain's home (the crane's rope 3..7 m, the hook above
            # the deck); velocity mode: a cosine of its speed, so the hook oscillates rather than drifts.
            phase = 2 * np.pi * t / (1.5 * self.period)
            rest, amplitude = self.sub_swing
            v = 0.3 * np.cos(phase) if s.mode == "velocity" else rest + amplitude * np.sin(phase)
            s = replace(s, sub=np.clip(np.broadcast_to(v, (self.sub_joints,)), -1.0, 1.0))
        return s

    def finished(self, t: float) -> bool:
        return self.path.finished(t)


def scripted_source(welcome: dict, *, path: str, mode: str, radius: float, period: float | None,
                    duration: float | None, swing_hook: bool = True) -> DemoSource:
    """The scripted ``path`` (a named path or a CSV file) sized from the server's ``welcome``.

    ``period`` None: the robot's comfortable period, at least 8 s
    (:func:`dhkit.devices.script.default_period`). With ``swing_hook`` a robot's sub-chain swings too.
    """
    from dhkit.devices.script import PATHS, default_period, make_path

    m = welcome["mapping"]
    kind = path if path in PATHS else "circle"
    p = period if period is not None else default_period(radius, m["k_p"], m["k_v"], mode, kind)
    sub = welcome["robot"].get("sub") if swing_hook else None
    source = DemoSource(
        make_path(path, mode=mode, radius=radius, period=p, duration=duration), int(sub["m"]) if sub else 0, p,
        DemoSource.swing_for(sub, m) if sub else None,
    )
    source.description = (
        f"the scripted {path} ({mode} mode, radius {radius:g}, period {p:.1f} s" + (", hook swinging)" if sub else ")")
        if path in PATHS
        else f"the CSV path {path} ({mode} mode)"
    )
    return source
