"""The keep-out zone value (``<keepout>`` in the robot file): its shape in the base frame and its signed distance.

Everything is in the robot's **base frame**: the frame :meth:`Robot.fk` answers in (where ``<base>`` places
D-H frame 0), SI units. A ``frame="vessel"`` zone is converted once, at load, through the ``<mount>``
(base <- vessel = the mount's placement inverted): it is rigid with the base, so it never moves in the base
frame, at sea or not. A zone is a convex set (box, finite cylinder along its z, half-space); the checks of
the robot's capsules against it are :class:`dhkit.model.geometry.KeepOut`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Zone:
    """One keep-out zone in the base frame [m].

    ``type`` ``box``: ``center``, full ``size`` (3,) along ``axes`` (3, 3) (columns: the zone's x, y, z in the
    base frame; identity for ``frame="base"``, the vessel's axes for ``frame="vessel"``). ``cylinder``:
    ``center``, ``radius``, ``length`` along the zone's z (``axes[:, 2]``). ``halfspace``: the point
    ``center`` and the unit ``normal`` pointing **out** of the zone (into free space): the zone is the side
    the normal points away from. ``line`` is its line in the robot file (0 when built by hand).
    """

    name: str
    type: str
    frame: str
    center: np.ndarray
    axes: np.ndarray = field(default_factory=lambda: np.eye(3))
    size: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: float = 0.0
    length: float = 0.0
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    applies: str = "all"  # "all", "arm" (the arm's links only) or "hook" (the sub-chain's rope and hook only)
    line: int = 0

    def __post_init__(self):
        for name in ("center", "axes", "size", "normal"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def thickness(self) -> float:
        """The zone's smallest extent [m] (inf for a half-space): what a motion must not jump over."""
        if self.type == "box":
            return float(self.size.min())
        if self.type == "cylinder":
            return float(min(2.0 * self.radius, self.length))
        return math.inf

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance [m] of ``points (..., 3)`` (base frame) to the zone: negative inside (the compiled
        core's, :func:`dhkit.model.keepout_core.signed_distances`)."""
        from dhkit.model.keepout_arrays import writable
        from dhkit.model.keepout_core import signed_distances

        p = np.asarray(points, dtype=float)
        flat = writable(p, (-1, 3))
        out = np.empty(flat.shape[0])
        signed_distances(*self._packed.args[:5], 0, flat, out)
        return out.reshape(p.shape[:-1])[()]

    @cached_property
    def _packed(self):
        """This zone as the compiled core takes it (:class:`~dhkit.model.keepout_arrays.PackedZones`)."""
        from dhkit.model.keepout_arrays import PackedZones, warm_up

        warm_up()
        return PackedZones.of([self])

    def describe(self) -> dict:
        """A JSON-able summary (base frame, SI)."""
        out = {"name": self.name, "type": self.type, "frame": self.frame, "applies": self.applies,
               "center": self.center.tolist()}
        if self.type == "box":
            out["size"] = self.size.tolist()
        elif self.type == "cylinder":
            out["radius"], out["length"] = self.radius, self.length
        else:
            out["normal"] = self.normal.tolist()
        return out


__all__ = ["Zone"]
