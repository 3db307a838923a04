"""The keep-out zones in the view: translucent in the base frame, the one that stopped the last command lit red."""

from __future__ import annotations

import numpy as np

from dhkit.viz.scene_shapes import z_to_y

ZONE_COLOR = 0x9B59D0  # keep-out zones, translucent violet (no link yellow); the one that stopped a command lit red
ZONE_LIT_COLOR = 0xE0001B
ZONE_OPACITY, ZONE_LIT_OPACITY = 0.22, 0.6


def zone_geometry(zone, reach: float):
    """``(make, placement (4, 4))`` of a keep-out zone in the base frame: ``make(meshcat.geometry)`` builds
    the Meshcat geometry. A half-space is drawn as a slab 2.5 reaches square and 1 % of the reach thick,
    just inside its plane."""
    place = np.eye(4)
    place[:3, :3] = zone.axes
    place[:3, 3] = zone.center
    if zone.type == "box":
        return (lambda g: g.Box(zone.size.tolist())), place
    if zone.type == "cylinder":
        return (lambda g: g.Cylinder(zone.length, zone.radius)), z_to_y(place)
    n = zone.normal
    z = n / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    slab = np.eye(4)
    slab[:3, 0], slab[:3, 1], slab[:3, 2] = x, np.cross(z, x), z
    thick = 0.01 * reach
    slab[:3, 3] = zone.center - z * 0.5 * thick
    side = 2.5 * reach
    return (lambda g: g.Box([side, side, thick])), slab


def zone_material(g, lit: bool):
    color, opacity = (ZONE_LIT_COLOR, ZONE_LIT_OPACITY) if lit else (ZONE_COLOR, ZONE_OPACITY)
    return g.MeshLambertMaterial(color=color, opacity=opacity, transparent=True, depthWrite=False)



class ZoneScene:
    """The robot file's keep-out zones (base frame) under ``path("zones", name)``; at most one lit."""

    def __init__(self, vis, path, zones, reach: float):
        self.vis, self.path, self.reach = vis, path, float(reach)
        self.zones = {z.name: z for z in zones}
        self.lit: str | None = None

    def build(self) -> None:
        """Draw every zone, none lit."""
        import meshcat.geometry as g

        self.lit = None
        for zone in self.zones.values():
            geometry, place = zone_geometry(zone, self.reach)
            node = self.vis[self.path("zones", zone.name)]
            node.set_object(geometry(g), zone_material(g, lit=False))
            node.set_transform(place)

    def light(self, name: str | None) -> None:
        """Light zone ``name`` (the one that stopped the last command); ``None`` puts every zone back."""
        import meshcat.geometry as g

        if name == self.lit:
            return
        for which, lit in ((self.lit, False), (name, True)):
            if which in self.zones:
                geometry, _ = zone_geometry(self.zones[which], self.reach)
                self.vis[self.path("zones", which)].set_object(geometry(g), zone_material(g, lit=lit))
        self.lit = name


__all__ = ["ZONE_COLOR", "ZONE_LIT_COLOR", "ZoneScene", "zone_geometry", "zone_material"]
