"""Device profiles: how a joystick's raw axes, hats and buttons become the input vector (``profiles.toml``).

A :class:`DeviceProfile` (from ``profiles.toml``, see its header) maps a device's raw
:class:`RawState` (SDL axes in ``[-1, 1]``, hats, buttons) to a
:class:`~dhkit.control.mapping.ControlInput`: axes ``x, y, z`` (``roll, pitch, yaw`` when the profile has
them), the sub-chain inputs, and the two switches (mode = button 0, chain = button 1 of the input
vector). Nothing here opens a device (that is :mod:`dhkit.devices.joystick`).
"""

from __future__ import annotations

from collections.abc import Mapping as MappingABC
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from dhkit.control.mapping import ControlInput
from dhkit.errors import DHKitError

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - 3.10
    import tomli as tomllib  # type: ignore[no-redef]

AXIS_TARGETS = ("x", "y", "z")
ORIENTATION_TARGETS = ("roll", "pitch", "yaw")
BINDING_KEYS = {"axis", "hat", "component", "buttons", "invert", "dead_zone", "sensitivity", "min"}
PROFILE_KEYS = {
    "description",
    "match",
    "dead_zone",
    "expo",
    "sensitivity",
    "mode_button",
    "chain_button",
    "orientation_button",
    "gain",
    "axes",
    "orientation",
    "sub",
}


class DeviceError(DHKitError):
    """An input device is missing, cannot be opened, or its profile is malformed."""


# ---- raw state and profiles -----------------------------------------------------------------------------


@dataclass(frozen=True)
class RawState:
    """What a device reports at one instant. Shapes: ``axes`` ``(a,)`` in [-1, 1]; ``hats`` ``(h, 2)``."""

    axes: tuple[float, ...]
    buttons: tuple[bool, ...]
    hats: tuple[tuple[int, int], ...] = ()


@dataclass(frozen=True)
class Binding:
    """One input-vector component read from one device source (see ``profiles.toml``)."""

    axis: int | None = None
    hat: int | None = None
    component: str = "y"
    buttons: tuple[int, int] | None = None
    invert: bool = False
    dead_zone: float | None = None
    sensitivity: float | None = None
    min: float = 0.0  # only for the gain binding: the factor at the bottom of its travel

    @property
    def digital(self) -> bool:
        return self.axis is None

    def raw(self, state: RawState) -> float:
        """The source's value in [-1, 1] (0 when the device has no such axis, hat or button)."""
        if self.axis is not None:
            value = state.axes[self.axis] if self.axis < len(state.axes) else 0.0
        elif self.hat is not None:
            hat = state.hats[self.hat] if self.hat < len(state.hats) else (0, 0)
            value = float(hat[0] if self.component == "x" else hat[1])
        else:
            plus, minus = self.buttons

            def pressed(i: int) -> bool:
                return i < len(state.buttons) and state.buttons[i]

            value = float(pressed(plus)) - float(pressed(minus))
        return -value if self.invert else value


def _shape(value: float, dead_zone: float, expo: float) -> float:
    """Dead zone rescaled so that full travel still gives 1, then an expo curve for fine control."""
    magnitude = abs(value)
    if magnitude <= dead_zone:
        return 0.0
    v = min(1.0, (magnitude - dead_zone) / (1.0 - dead_zone))
    v = (1.0 - expo) * v + expo * v**3
    return float(np.copysign(v, value))


@dataclass(frozen=True)
class DeviceProfile:
    """How one kind of device drives the input vector. Indices are SDL's (0-based)."""

    name: str
    description: str = ""
    match: tuple[str, ...] = ()
    dead_zone: float = 0.1
    expo: float = 0.0
    sensitivity: float = 1.0
    mode_button: int | None = 0
    chain_button: int | None = 1
    orientation_button: int | None = None
    gain: Binding | None = None
    axes: dict[str, Binding] = field(default_factory=dict)
    orientation: dict[str, Binding] = field(default_factory=dict)
    sub: tuple[Binding, ...] = ()

    def matches(self, device_name: str) -> bool:
        lowered = device_name.lower()
        return any(m.lower() in lowered for m in self.match)

    def value(self, binding: Binding | None, state: RawState, gain: float = 1.0) -> float:
        if binding is None:
            return 0.0
        dead = self.dead_zone if binding.dead_zone is None else binding.dead_zone
        sens = self.sensitivity if binding.sensitivity is None else binding.sensitivity
        shaped = _shape(binding.raw(state), 0.0 if binding.digital else dead, 0.0 if binding.digital else self.expo)
        return float(np.clip(shaped * sens * gain, -1.0, 1.0))

    def gain_factor(self, state: RawState) -> float:
        """The live speed factor in ``[gain.min, 1]`` from the gain axis (1 without one)."""
        if self.gain is None:
            return 1.0
        travel = 0.5 * (self.gain.raw(state) + 1.0)  # [-1, 1] -> [0, 1]
        return float(self.gain.min + (1.0 - self.gain.min) * np.clip(travel, 0.0, 1.0))

    def apply(self, state: RawState) -> ControlInput:
        """The input vector for one raw state."""
        gain = self.gain_factor(state)
        turning = (
            self.orientation_button is not None
            and self.orientation
            and self.orientation_button < len(state.buttons)
            and state.buttons[self.orientation_button]
        )
        if turning:  # the stick turns the tool and leaves its position alone
            xyz = [0.0, 0.0, 0.0]
        else:
            xyz = [self.value(self.axes.get(k), state, gain) for k in AXIS_TARGETS]
        axes = xyz
        if self.orientation:
            held = self.orientation_button is None or turning
            axes = xyz + [
                self.value(self.orientation.get(k), state, gain) if held else 0.0 for k in ORIENTATION_TARGETS
            ]
        sub = None
        if self.sub:
            values = [self.value(b, state, gain) for b in self.sub]
            digital = all(b.digital for b in self.sub)
            # A released hat has no position to stand for: send nothing, so the sub-chain holds.
            sub = None if digital and not any(values) else np.array(values)

        def pressed(i: int | None) -> bool:
            return i is not None and i < len(state.buttons) and state.buttons[i]

        return ControlInput(
            axes=np.array(axes), buttons=(pressed(self.mode_button), pressed(self.chain_button)), sub=sub
        )


def _known_keys(data, valid, where: str) -> None:
    """A table's keys all ``valid``, else one error naming the unknown ones and the valid ones."""
    unknown = set(data) - set(valid)
    if unknown:
        raise DeviceError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; valid: {', '.join(sorted(valid))}")


def _binding(data, where: str) -> Binding:
    if not isinstance(data, MappingABC):
        raise DeviceError(f"{where}: a binding is a table like {{ axis = 0 }}, got {data!r}")
    _known_keys(data, BINDING_KEYS, where)
    sources = [k for k in ("axis", "hat", "buttons") if k in data]
    if len(sources) != 1:
        raise DeviceError(f"{where}: needs exactly one of axis, hat, buttons; got {sources or 'none'}")
    try:
        buttons = data.get("buttons")
        if buttons is not None:
            buttons = tuple(int(b) for b in buttons)
            if len(buttons) != 2:
                raise DeviceError(f"{where}: buttons = [plus, minus] takes two indices, got {list(buttons)}")
        binding = Binding(
            axis=None if data.get("axis") is None else int(data["axis"]),
            hat=None if data.get("hat") is None else int(data["hat"]),
            component=str(data.get("component", "y")),
            buttons=buttons,
            invert=bool(data.get("invert", False)),
            dead_zone=None if data.get("dead_zone") is None else float(data["dead_zone"]),
            sensitivity=None if data.get("sensitivity") is None else float(data["sensitivity"]),
            min=float(data.get("min", 0.0)),
        )
    except (TypeError, ValueError) as exc:
        raise DeviceError(f"{where}: {exc}") from None
    if binding.component not in ("x", "y"):
        raise DeviceError(f"{where}: component '{binding.component}' is not one of x, y")
    for index in (binding.axis, binding.hat, *(binding.buttons or ())):
        if index is not None and index < 0:
            raise DeviceError(f"{where}: indices are >= 0 (SDL counts from 0), got {index}")
    if binding.dead_zone is not None and not 0 <= binding.dead_zone < 1:
        raise DeviceError(f"{where}: dead_zone must be in [0, 1), got {binding.dead_zone}")
    if not 0 <= binding.min <= 1:
        raise DeviceError(f"{where}: min must be in [0, 1], got {binding.min}")
    return binding


def parse_profile(name: str, data, where: str = "profiles") -> DeviceProfile:
    """A :class:`DeviceProfile` from one ``[profiles.NAME]`` table; errors name the file and the key."""
    where = f"{where}: [profiles.{name}]"
    if not isinstance(data, MappingABC):
        raise DeviceError(f"{where}: must be a table")
    _known_keys(data, PROFILE_KEYS, where)

    def table(key: str, valid: tuple[str, ...]) -> dict[str, Binding]:
        part = data.get(key, {})
        if not isinstance(part, MappingABC):
            raise DeviceError(f"{where}: {key} must be a table of bindings")
        bad = set(part) - set(valid)
        if bad:
            raise DeviceError(f"{where}: {key}: unknown target(s) {', '.join(sorted(bad))}; valid: {', '.join(valid)}")
        return {k: _binding(v, f"{where}: {key}.{k}") for k, v in part.items()}

    sub = data.get("sub", [])
    if not isinstance(sub, list):
        raise DeviceError(f"{where}: sub must be a list of bindings, one per sub-chain joint")
    try:
        profile = DeviceProfile(
            name=name,
            description=str(data.get("description", "")),
            match=tuple(str(m) for m in data.get("match", [])),
            dead_zone=float(data.get("dead_zone", 0.1)),
            expo=float(data.get("expo", 0.0)),
            sensitivity=float(data.get("sensitivity", 1.0)),
            mode_button=None if data.get("mode_button") is None else int(data["mode_button"]),
            chain_button=None if data.get("chain_button") is None else int(data["chain_button"]),
            orientation_button=None if data.get("orientation_button") is None else int(data["orientation_button"]),
            gain=None if data.get("gain") is None else _binding(data["gain"], f"{where}: gain"),
            axes=table("axes", AXIS_TARGETS),
            orientation=table("orientation", ORIENTATION_TARGETS),
            sub=tuple(_binding(b, f"{where}: sub[{i}]") for i, b in enumerate(sub)),
        )
    except (TypeError, ValueError) as exc:
        raise DeviceError(f"{where}: {exc}") from None
    if not 0 <= profile.dead_zone < 1:
        raise DeviceError(f"{where}: dead_zone must be in [0, 1), got {profile.dead_zone}")
    if not 0 <= profile.expo <= 1:
        raise DeviceError(f"{where}: expo must be in [0, 1], got {profile.expo}")
    if not profile.sensitivity > 0:
        raise DeviceError(f"{where}: sensitivity must be > 0, got {profile.sensitivity}")
    return profile


def parse_profiles(text: str, where: str = "profiles") -> dict[str, DeviceProfile]:
    """Profiles from TOML text, in file order."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DeviceError(f"{where}: not valid TOML: {exc}") from None
    profiles = data.get("profiles")
    if not isinstance(profiles, MappingABC) or not profiles:
        raise DeviceError(f"{where}: needs at least one [profiles.NAME] table")
    return {name: parse_profile(name, body, where) for name, body in profiles.items()}


def load_profiles(extra: str | Path | None = None) -> dict[str, DeviceProfile]:
    """The shipped profiles, then those of ``extra`` (a TOML file) added or overriding by name.

    A file's profiles are tried before the shipped ones when matching device names.
    """
    shipped = parse_profiles(
        (resources.files("dhkit.devices") / "profiles.toml").read_text(encoding="utf-8"),
        "dhkit/devices/profiles.toml",
    )
    if extra is None:
        return shipped
    path = Path(extra)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DeviceError(f"{path}: cannot read the device profiles ({exc.strerror})") from None
    own = parse_profiles(text, str(path))
    return {**own, **{k: v for k, v in shipped.items() if k not in own}}


def profile_for(device_name: str, profiles: dict[str, DeviceProfile], name: str | None = None) -> DeviceProfile:
    """The profile named ``name``, else the first whose ``match`` fits ``device_name``, else ``generic``."""
    if name is not None:
        if name not in profiles:
            raise DeviceError(f"no device profile '{name}'; profiles: {', '.join(profiles)}")
        return profiles[name]
    for profile in profiles.values():
        if profile.matches(device_name):
            return profile
    return profiles.get("generic") or next(iter(profiles.values()))
