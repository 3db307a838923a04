"""Joysticks through pygame (SDL2): listing, opening and reading them, and :class:`JoystickSource`.

:class:`JoystickSource` reads a joystick through a device profile (:mod:`dhkit.devices.profiles`) and is
a callable ``t -> ControlInput`` like the scripted paths, so the input client streams it the same way.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dhkit.control.mapping import ControlInput
from dhkit.devices.profiles import DeviceError, DeviceProfile, RawState, load_profiles, profile_for
from dhkit.errors import MissingDependencyError

log = logging.getLogger(__name__)


# ---- pygame ----------------------------------------------------------------------------------------------


def _pygame():
    """pygame, initialised for joysticks only (no window, no sound)."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    # Joystick events must arrive while the process has no window with focus.
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    try:
        import pygame
    except ImportError as exc:
        raise MissingDependencyError(f"joystick input needs pygame ({exc}); pip install 'dhkit[joystick]'") from None
    if not pygame.display.get_init():
        pygame.display.init()  # the event queue (and so joystick updates) needs the video subsystem
    pygame.joystick.init()
    return pygame


@dataclass(frozen=True)
class DeviceInfo:
    """A joystick SDL sees."""

    index: int
    name: str
    guid: str
    axes: int
    buttons: int
    hats: int
    profile: str

    def to_json(self) -> dict:
        return {
            "index": self.index,
            "name": self.name,
            "guid": self.guid,
            "axes": self.axes,
            "buttons": self.buttons,
            "hats": self.hats,
            "profile": self.profile,
        }


def list_devices(profiles: dict[str, DeviceProfile] | None = None) -> list[DeviceInfo]:
    """Every joystick SDL sees now, with the profile that would drive it."""
    pygame = _pygame()
    profiles = profiles or load_profiles()
    pygame.event.pump()
    out = []
    for i in range(pygame.joystick.get_count()):
        js = pygame.joystick.Joystick(i)
        out.append(
            DeviceInfo(
                i,
                js.get_name(),
                js.get_guid(),
                js.get_numaxes(),
                js.get_numbuttons(),
                js.get_numhats(),
                profile_for(js.get_name(), profiles).name,
            )
        )
    return out


def joystick_available() -> bool:
    """True when pygame is installed and SDL sees at least one joystick."""
    try:
        pygame = _pygame()
    except MissingDependencyError:
        return False
    pygame.event.pump()
    return pygame.joystick.get_count() > 0


class Joystick:
    """One open joystick: :meth:`read` pumps SDL's events and returns its :class:`RawState`."""

    def __init__(self, index: int = 0):
        self._pg = pygame = _pygame()
        pygame.event.pump()
        count = pygame.joystick.get_count()
        if count == 0:
            raise DeviceError("no joystick found (SDL sees none); plug one in")
        if not 0 <= index < count:
            raise DeviceError(f"joystick index {index} does not exist; SDL sees {count} (0..{count - 1})")
        self._js = pygame.joystick.Joystick(index)
        self._js.init()
        self.index = index
        self.name = self._js.get_name()
        self.instance_id = self._js.get_instance_id()
        self.removed = False

    def read(self) -> RawState:
        """The state now; :class:`DeviceError` once the device is unplugged (SDL would report zeros)."""
        pygame = self._pg
        pygame.event.pump()
        for event in pygame.event.get(pygame.JOYDEVICEREMOVED):
            if getattr(event, "instance_id", None) == self.instance_id:
                self.removed = True
        if self.removed:
            # Stopping the input is the safe reaction: the server's dead man then holds the robot,
            # whereas zeros would send it back to x_w in position mode.
            raise DeviceError(f"joystick '{self.name}' was disconnected")
        js = self._js
        return RawState(
            axes=tuple(float(js.get_axis(i)) for i in range(js.get_numaxes())),
            buttons=tuple(bool(js.get_button(i)) for i in range(js.get_numbuttons())),
            hats=tuple(tuple(js.get_hat(i)) for i in range(js.get_numhats())),
        )

    def close(self) -> None:
        try:
            self._js.quit()
        except Exception:  # pygame raises if SDL is already shut down; nothing left to close
            pass


def fit_sub(s: ControlInput, m: int | None) -> ControlInput:
    """``s`` with its sub-chain inputs cut or zero-padded to ``m`` (none when ``m == 0``; as is if None).

    The server accepts ``sub`` only with exactly as many values as its robot's sub-chain has joints.
    """
    if m is None or s.sub is None or s.sub.size == m:
        return s
    if m == 0:
        return replace(s, sub=None)
    sub = np.zeros(m)
    sub[: min(m, s.sub.size)] = s.sub[:m]
    return replace(s, sub=sub)


class JoystickSource:
    """A callable ``t -> ControlInput`` reading a joystick through a profile; it never finishes.

    ``sub_joints`` (set by :meth:`for_robot` from the server's welcome) fits the sub-chain inputs to
    the robot driven.
    """

    def __init__(self, joystick: Joystick, profile: DeviceProfile, sub_joints: int | None = None):
        self.joystick = joystick
        self.profile = profile
        self.sub_joints = sub_joints
        self.last_raw: RawState | None = None

    def for_robot(self, info: dict) -> JoystickSource:
        """Fit to the robot a server's welcome describes (``info = welcome["robot"]``); returns self."""
        sub = info.get("sub")
        self.sub_joints = int(sub["m"]) if sub else 0
        return self

    @classmethod
    def open(cls, index: int = 0, *, profile: str | None = None, profiles_file: str | Path | None = None):
        js = Joystick(index)
        chosen = profile_for(js.name, load_profiles(profiles_file), profile)
        log.info("joystick %d '%s' with profile '%s'", index, js.name, chosen.name)
        return cls(js, chosen)

    def __call__(self, t: float) -> ControlInput:
        self.last_raw = self.joystick.read()
        return fit_sub(self.profile.apply(self.last_raw), self.sub_joints)

    def finished(self, t: float) -> bool:
        return False

    @property
    def description(self) -> str:
        return f"joystick '{self.joystick.name}' (profile {self.profile.name})"

    def close(self) -> None:
        self.joystick.close()
