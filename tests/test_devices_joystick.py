"""Joystick input through the real pygame path: SDL's virtual joystick, driven through ctypes.

pygame links a private copy of libSDL2 (``pygame.libs/`` in wheels); loading that same file with
ctypes gives the very library instance pygame uses, so a joystick attached here is one pygame sees.
"""

from __future__ import annotations

import ctypes
import glob
import os

import numpy as np
import pytest

from dhkit.devices.joystick import JoystickSource, list_devices
from dhkit.devices.profiles import (
    Binding,
    DeviceError,
    DeviceProfile,
    RawState,
    load_profiles,
    parse_profiles,
    profile_for,
)

AXIS_MAX = 32767
HAT_UP, HAT_RIGHT, HAT_DOWN, HAT_LEFT = 0x01, 0x02, 0x04, 0x08


class _Desc(ctypes.Structure):
    """``SDL_VirtualJoystickDesc`` (SDL 2.24+, version 1)."""

    _fields_ = [
        ("version", ctypes.c_uint16),
        ("type", ctypes.c_uint16),
        ("naxes", ctypes.c_uint16),
        ("nbuttons", ctypes.c_uint16),
        ("nhats", ctypes.c_uint16),
        ("vendor_id", ctypes.c_uint16),
        ("product_id", ctypes.c_uint16),
        ("padding", ctypes.c_uint16),
        ("button_mask", ctypes.c_uint32),
        ("axis_mask", ctypes.c_uint32),
        ("name", ctypes.c_char_p),
        ("userdata", ctypes.c_void_p),
    ] + [
        (n, ctypes.c_void_p)
        for n in ("Update", "SetPlayerIndex", "Rumble", "RumbleTriggers", "SetLED", "SendEffect")
    ]


def find_libsdl(pygame) -> str | None:
    """The libSDL2 file pygame loaded: its wheel's private copy, else the system's."""
    base = os.path.dirname(pygame.__file__)
    for pattern in (
        os.path.join(base, os.pardir, "pygame.libs", "libSDL2-2*.so*"),
        os.path.join(base, "libSDL2-2*.so*"),
        os.path.join(base, ".libs", "libSDL2-2*.so*"),
    ):
        found = sorted(glob.glob(pattern))
        if found:
            return found[0]
    return None


class VirtualJoystick:
    """One attached virtual joystick; set its axes, buttons and hats, then :meth:`detach`."""

    def __init__(
        self,
        pygame,
        name: str = "Logitech Extreme 3D Pro",
        axes: int = 4,
        buttons: int = 12,
        hats: int = 1,
        vendor: int = 0x046D,
        product: int = 0xC215,
    ):
        path = find_libsdl(pygame)
        if path is None:
            raise RuntimeError("pygame's libSDL2 not found next to pygame")
        self.sdl = sdl = ctypes.CDLL(path)
        sdl.SDL_JoystickAttachVirtualEx.argtypes = [ctypes.POINTER(_Desc)]
        sdl.SDL_JoystickAttachVirtualEx.restype = ctypes.c_int
        sdl.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickOpen.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickOpen.restype = ctypes.c_void_p
        sdl.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
        sdl.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
        sdl.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
        sdl.SDL_JoystickSetVirtualHat.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
        sdl.SDL_GetError.restype = ctypes.c_char_p
        self._name = name.encode()  # kept alive: SDL copies it, but only at attach time
        desc = _Desc(
            version=1,
            type=1,
            naxes=axes,
            nbuttons=buttons,
            nhats=hats,
            vendor_id=vendor,
            product_id=product,
            name=self._name,
        )
        self.index = sdl.SDL_JoystickAttachVirtualEx(ctypes.byref(desc))
        if self.index < 0:
            raise RuntimeError(f"SDL_JoystickAttachVirtualEx failed: {sdl.SDL_GetError().decode()}")
        # Our own handle: SDL keeps one joystick object per device, shared with pygame's.
        self.handle = sdl.SDL_JoystickOpen(self.index)
        if not self.handle:
            raise RuntimeError(f"SDL_JoystickOpen failed: {sdl.SDL_GetError().decode()}")
        pygame.event.pump()

    def axis(self, i: int, value: float) -> None:
        """Set axis ``i`` to ``value`` in [-1, 1]."""
        raw = int(round(max(-1.0, min(1.0, value)) * AXIS_MAX)) if value > -1.0 else -32768
        assert self.sdl.SDL_JoystickSetVirtualAxis(self.handle, i, raw) == 0

    def button(self, i: int, pressed: bool) -> None:
        assert self.sdl.SDL_JoystickSetVirtualButton(self.handle, i, int(pressed)) == 0

    def hat(self, i: int, value: int) -> None:
        assert self.sdl.SDL_JoystickSetVirtualHat(self.handle, i, value) == 0

    def center(self) -> None:
        for i in range(4):
            self.axis(i, 0.0)

    def detach(self) -> None:
        self.sdl.SDL_JoystickClose(self.handle)
        self.sdl.SDL_JoystickDetachVirtual(self.index)


def virtual_joystick_or_skip(**kwargs) -> VirtualJoystick:
    """A virtual joystick, or a skip saying why there cannot be one (no pygame, SDL too old)."""
    pytest.importorskip("pygame")
    from dhkit.devices.joystick import _pygame

    pygame = _pygame()
    try:
        return VirtualJoystick(pygame, **kwargs)
    except (RuntimeError, AttributeError) as exc:  # AttributeError: an SDL without virtual joysticks
        pytest.skip(f"no SDL virtual joystick: {exc}")


@pytest.fixture()
def vjoy():
    js = virtual_joystick_or_skip()
    yield js
    js.detach()


# ---- profiles ---------------------------------------------------------------------------------------------


def test_shipped_profiles_parse_and_cover_the_devices():
    profiles = load_profiles()
    assert {"extreme3dpro", "gamepad", "spacemouse", "generic"} <= set(profiles)
    x3d = profiles["extreme3dpro"]
    assert set(x3d.axes) == {"x", "y", "z"} and x3d.gain is not None and len(x3d.sub) == 1
    assert profiles["spacemouse"].orientation.keys() == {"roll", "pitch", "yaw"}
    assert profile_for("Logitech Extreme 3D Pro", profiles).name == "extreme3dpro"
    assert profile_for("Xbox 360 Controller", profiles).name == "gamepad"
    assert profile_for("3Dconnexion SpaceMouse Pro", profiles).name == "spacemouse"
    assert profile_for("Thrustmaster T.16000M", profiles).name == "generic"
    assert profile_for("anything", profiles, "gamepad").name == "gamepad"
    with pytest.raises(DeviceError, match="no device profile 'nope'; profiles: extreme3dpro"):
        profile_for("anything", profiles, "nope")


def test_user_profile_file_overrides_and_is_tried_first(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[profiles.mystick]\nmatch = ["logitech"]\naxes.x = { axis = 1 }\n')
    profiles = load_profiles(path)
    assert profile_for("Logitech Extreme 3D Pro", profiles).name == "mystick"
    assert "extreme3dpro" in profiles


@pytest.mark.parametrize(
    "text, message",
    [
        ("[profiles.a]\nbogus = 1\n", r"\[profiles.a\]: unknown key\(s\) bogus"),
        ("[profiles.a]\naxes.w = { axis = 0 }\n", r"axes: unknown target\(s\) w; valid: x, y, z"),
        (
            "[profiles.a]\naxes.x = { axis = 0, hat = 1 }\n",
            r"axes.x: needs exactly one of axis, hat, buttons",
        ),
        ("[profiles.a]\naxes.x = { axis = -1 }\n", r"axes.x: indices are >= 0"),
        ("[profiles.a]\naxes.x = { hat = 0, component = 'z' }\n", r"component 'z' is not one of x, y"),
        ("[profiles.a]\ndead_zone = 1.5\n", r"dead_zone must be in \[0, 1\)"),
        ("[profiles.a]\naxes.x = { buttons = [1] }\n", r"buttons = \[plus, minus\] takes two indices"),
        ("[profiles.a\n", r"not valid TOML"),
        ("x = 1\n", r"needs at least one \[profiles.NAME\] table"),
    ],
)
def test_malformed_profiles_say_where_and_what_is_valid(text, message):
    with pytest.raises(DeviceError, match=message):
        parse_profiles(text, "my.toml")


def test_dead_zone_expo_sensitivity_inversion_and_gain():
    profile = DeviceProfile(
        name="t",
        dead_zone=0.1,
        expo=0.0,
        sensitivity=1.0,
        axes={"x": Binding(axis=0), "y": Binding(axis=1, invert=True), "z": Binding(axis=2, sensitivity=2.0)},
        gain=Binding(axis=3, invert=True, min=0.2),
    )
    full = (0.0, 0.0, 0.0, -1.0)  # throttle forward: full gain
    assert np.allclose(profile.apply(RawState(axes=(0.05, -0.05, 0.0) + full[3:], buttons=())).axes, 0.0)
    s = profile.apply(RawState(axes=(0.55, -1.0, 0.3, -1.0), buttons=()))
    assert s.axes[0] == pytest.approx(0.5)  # (0.55 - 0.1) / 0.9: the dead zone is rescaled away
    assert s.axes[1] == pytest.approx(1.0)  # inverted: SDL's stick forward is -1
    assert s.axes[2] == pytest.approx(2.0 * (0.3 - 0.1) / 0.9)
    slow = profile.apply(RawState(axes=(1.0, 0.0, 0.0, 1.0), buttons=()))
    assert slow.axes[0] == pytest.approx(0.2)  # throttle back: the gain's minimum
    expo = DeviceProfile(name="e", dead_zone=0.0, expo=1.0, axes={"x": Binding(axis=0)})
    assert expo.apply(RawState(axes=(0.5,), buttons=())).axes[0] == pytest.approx(0.125)
    assert expo.apply(RawState(axes=(-1.0,), buttons=())).axes[0] == pytest.approx(-1.0)


def test_buttons_hats_and_orientation_hold():
    profile = load_profiles()["extreme3dpro"]
    buttons = [False] * 12
    buttons[1] = True  # the thumb button: mode
    s = profile.apply(RawState(axes=(0.5, 0.0, 0.0, -1.0), buttons=tuple(buttons), hats=((0, 1),)))
    assert s.buttons == (True, False)
    assert s.sub is not None and s.sub[0] == pytest.approx(-1.0)  # hat up hoists: the rope shortens
    assert s.axes.size == 6 and s.axes[0] > 0 and np.all(s.axes[3:] == 0)
    released = profile.apply(RawState(axes=(0.0,) * 4, buttons=(False,) * 12, hats=((0, 0),)))
    assert released.sub is None  # a released hat sends nothing: the winch holds
    trigger = [False] * 12
    trigger[0] = True
    turning = profile.apply(RawState(axes=(0.5, 0.0, 0.0, -1.0), buttons=tuple(trigger), hats=((0, 0),)))
    assert np.all(turning.axes[:3] == 0) and turning.axes[3] > 0  # the trigger makes the stick roll
    pair = DeviceProfile(name="p", axes={"z": Binding(buttons=(4, 5))})
    assert pair.apply(RawState(axes=(), buttons=(False,) * 4 + (True, False))).axes[2] == 1.0
    assert pair.apply(RawState(axes=(), buttons=())).axes[2] == 0.0  # missing buttons read as released


# ---- the real pygame path --------------------------------------------------------------------------


def test_list_devices_sees_the_virtual_extreme_3d_pro(vjoy):
    found = [d for d in list_devices() if d.index == vjoy.index]
    assert found, "pygame does not see the virtual joystick"
    info = found[0]
    assert (info.name, info.axes, info.buttons, info.hats) == ("Logitech Extreme 3D Pro", 4, 12, 1)
    assert info.profile == "extreme3dpro"
    assert info.to_json()["profile"] == "extreme3dpro"


def test_joystick_source_reads_axes_hat_and_buttons_through_pygame(vjoy):
    source = JoystickSource.open(vjoy.index)
    try:
        assert source.profile.name == "extreme3dpro"
        vjoy.axis(3, -1.0)  # throttle forward: full speed
        vjoy.axis(0, 1.0)
        vjoy.axis(1, -1.0)  # stick pushed forward
        s = source(0.0)
        assert s.axes[0] == pytest.approx(1.0, abs=1e-3) and s.axes[1] == pytest.approx(1.0, abs=1e-3)
        assert s.axes[2] == 0.0 and s.sub is None and s.buttons == (False, False)
        vjoy.axis(0, 0.0)
        vjoy.axis(1, 0.0)
        vjoy.hat(0, HAT_UP)
        vjoy.button(2, True)  # labelled 3: the chain button
        s = source(0.1)
        assert np.allclose(s.axes[:3], 0.0) and s.sub[0] == pytest.approx(-1.0) and s.buttons == (False, True)
        vjoy.axis(3, 1.0)  # throttle back: the gain's minimum
        vjoy.axis(0, 1.0)
        assert source(0.2).axes[0] == pytest.approx(0.2, abs=1e-3)
        assert source.last_raw is not None and len(source.last_raw.axes) == 4
        assert not source.finished(1e9)
    finally:
        source.close()


def test_input_list_shows_the_virtual_joystick_and_its_axes(vjoy, monkeypatch):
    from typer.testing import CliRunner

    from dhkit_cli.commands import serve
    from dhkit_cli.main import app

    monkeypatch.setattr(serve.console, "width", 200)  # made at import: COLUMNS below comes too late for it

    vjoy.axis(0, 0.5)
    result = CliRunner().invoke(app, ["input", "--list"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "Logitech Extreme 3D Pro" in result.output and "extreme3dpro" in result.output, result.output
    assert "+0.50" in result.output  # the axes as they are now
    vjoy.axis(0, 0.0)


def test_the_joystick_drives_the_robot_through_the_server(vjoy):
    """Virtual stick -> pygame -> profile -> input client -> server -> headless view: the tool moves +x."""
    import asyncio

    import dhkit
    from dhkit.net.clients import InputClient, ViewClient
    from dhkit.net.server import ControlServer, ServerConfig

    robot = dhkit.load_robot("knuckle")
    source = JoystickSource.open(vjoy.index)

    async def main():
        server = ControlServer(robot, mode="velocity", config=ServerConfig(port=0))
        host, port = await server.start()
        try:
            async with ViewClient(robot, host, port) as view:
                watch = asyncio.create_task(view.run())
                async with InputClient(host, port) as client:
                    src = source.for_robot(client.welcome["robot"])
                    start = view.tool_position()
                    vjoy.axis(3, -1.0)  # full speed
                    vjoy.axis(0, 1.0)  # stick right: +x
                    await client.run(src, duration=1.5)
                    moved = view.tool_position() - start
                    vjoy.axis(0, 0.0)
                    vjoy.hat(0, HAT_DOWN)  # lower the hook
                    rope = view.actuators.theta_sub[0]
                    await client.run(src, duration=1.0)
                    lowered = view.actuators.theta_sub[0] - rope
                    vjoy.hat(0, 0)
                watch.cancel()
                return moved, lowered, client.errors
        finally:
            await server.stop()

    try:
        moved, lowered, errors = asyncio.run(main())
    finally:
        source.close()
    assert not errors
    assert moved[0] > 0.2 and abs(moved[0]) > 3 * max(abs(moved[1]), abs(moved[2]))
    assert lowered > 0.3  # [m] of rope paid out at up to 1 m/s


def test_an_unplugged_joystick_stops_the_input_instead_of_sending_zeros():
    js = virtual_joystick_or_skip(name="Unplugged Stick")
    source = JoystickSource.open(js.index)
    try:
        js.axis(0, 1.0)
        assert source(0.0).axes[0] > 0.5
        js.detach()
        with pytest.raises(DeviceError, match="joystick 'Unplugged Stick' was disconnected"):
            source(0.1)
    finally:
        source.close()


def test_input_list_live_follows_the_axes(vjoy):
    from rich.console import Console

    from dhkit_cli.commands import live

    record = Console(record=True, width=200, force_terminal=False)
    original = live.console
    live.console = record
    try:
        vjoy.axis(1, -0.75)
        live.list_input_devices(live=True, duration=0.3)
    finally:
        live.console = original
        vjoy.axis(1, 0.0)
    text = record.export_text()
    assert "Move the sticks" in text and "Logitech Extreme 3D Pro" in text and "-0.75" in text
