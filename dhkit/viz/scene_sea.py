"""The view at sea: the vessel drawn as a hull and the sea surface drawn from the plant's own wave record.

The hull is a generic offshore vessel's shape sized from the robot file's ``<mount>`` (length, beam,
deck height) and a draft: vertical sides, a flat bottom with round bilges, a flat transom, a bow that
narrows over the forward fifth and whose keel rises to the stem, and a deckhouse forward. It is for
the picture only (the plant's motion comes from the RAO table).

The sea surface is a modest grid (``SEA_GRID`` x ``SEA_GRID`` vertices) in the vessel's calm frame (x
forward, y to port, z up, the origin at the centre of motion), its heights
``eta(x, y, t) = sum_i a_i cos(w_i t + phi_i - k_i (x cos theta_i + y sin theta_i))`` from the same
components that move the vessel (:meth:`dhkit.sea.spectrum.WaveComponents.surface`), so crests pass
the hull as it heaves and pitches to them. Only the components longer than four grid cells are drawn
(shorter ones would alias on the grid; they carry a few per cent of the variance), the largest of
those that carry 99 % of their variance, and the grid is recomputed and sent at most ``rate`` times a
second (4 Hz), never once per control tick.
"""

from __future__ import annotations

import math
import time

import numpy as np

HULL_COLOR = 0x34495E  # topsides, dark blue-grey
BOTTOM_COLOR = 0x8B2F2F  # antifouling red below the waterline
DECK_COLOR = 0x9A8F7A
HOUSE_COLOR = 0xE8E8E8
SEA_GRID = 48  # vertices per side
SEA_RATE = 4.0  # [Hz] surface updates


def _normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per-vertex normals ``(N, 3)``: area-weighted face normals summed (three.js gets no normals otherwise)."""
    v = vertices[faces]
    face = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    out = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(out, faces[:, k], face)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.where(length > 0, length, 1.0)


def _mesh(g, vertices: np.ndarray, faces: np.ndarray, color=None, normals=None):
    """A Meshcat triangle mesh that carries its vertex normals (smooth Phong shading of the waves)."""
    normals = (_normals(vertices, faces) if normals is None else normals).astype(np.float32)

    class Shaded(g.TriangularMeshGeometry):
        def lower(self, object_data):
            data = super().lower(object_data)
            data["data"]["attributes"]["normal"] = g.pack_numpy_array(normals.T)
            return data

    return Shaded(vertices, faces, color)


def hull_shape(length: float, beam: float, deck: float, draft: float, stations: int = 24):
    """The hull's side and bottom ``(vertices, faces)``, its deck ``(vertices, faces)`` and the waterline
    mask of the side's vertices below z = 0; metres in the vessel frame (x forward, z up at the centre of
    motion)."""
    x = np.linspace(-0.5 * length, 0.5 * length, stations)
    bow = 0.3 * length  # the parallel body ends here; forward of it the hull narrows to the stem
    t = np.clip((x - bow) / (0.5 * length - bow), 0.0, 1.0)
    half = 0.5 * beam * np.maximum(np.sqrt(1.0 - t**2), 0.03)
    keel = -draft * (1.0 - 0.6 * t**2)  # the forefoot rises to the stem
    bilge = np.minimum(0.12 * beam, 0.5 * half)
    # one section per station, port deck edge round the bilges to the starboard deck edge
    angles = np.linspace(0.0, 0.5 * math.pi, 4)
    ring = []
    for s in range(stations):
        port = [(half[s], deck), (half[s], keel[s] + bilge[s])]
        port += [(half[s] - bilge[s] * (1 - math.cos(a)), keel[s] + bilge[s] * (1 - math.sin(a))) for a in angles[1:]]
        ring.append(port + [(-y, z) for y, z in reversed(port)])
    m = len(ring[0])
    vertices = np.array([[x[s], y, z] for s in range(stations) for y, z in ring[s]])
    faces = []
    for s in range(stations - 1):
        for j in range(m - 1):
            a, b, c, d = s * m + j, s * m + j + 1, (s + 1) * m + j + 1, (s + 1) * m + j
            faces += [(a, b, c), (a, c, d)]
    centre = len(vertices)  # the transom: a fan round the stern section's middle
    vertices = np.vstack([vertices, [[x[0], 0.0, 0.5 * (deck + keel[0])]]])
    faces += [(centre, j + 1, j) for j in range(m - 1)]
    deck_v = np.array([[x[s], sy * half[s], deck] for s in range(stations) for sy in (1.0, -1.0)])
    deck_f = [(2 * s, 2 * s + 1, 2 * s + 3) for s in range(stations - 1)]
    deck_f += [(2 * s, 2 * s + 3, 2 * s + 2) for s in range(stations - 1)]
    return (vertices, np.array(faces)), (deck_v, np.array(deck_f))


class SeaScene:
    """The hull (under ``<root>/vessel``, which the caller moves with the vessel) and the sea surface
    (``<root>/sea``) of one robot's mount; :meth:`update` redraws the surface at ``rate`` at most."""

    def __init__(self, vis, path, mount, waves=None, *, extent: float | None = None, grid: int = SEA_GRID,
                 rate: float = SEA_RATE, draft: float = 6.5):
        self.vis, self.path, self.mount, self.waves = vis, path, mount, waves
        self.extent = extent or 3.0 * mount.length
        self.grid, self.period, self.draft = grid, 1.0 / rate, draft
        self._drawn_at = -math.inf
        self.updates = 0
        self.seconds = 0.0  # [s] spent computing and sending surfaces (the drawing's cost)
        axis = np.linspace(-0.5 * self.extent, 0.5 * self.extent, grid)
        self._x, self._y = np.meshgrid(axis, axis)
        n = grid
        idx = np.arange(n * n).reshape(n, n)
        a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
        self._faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        self._drawn = None
        if waves is not None:  # drawable components: four cells per wavelength at least, and of those
            cell = self.extent / (grid - 1)  # the largest that carry 99 % of the variance (the drawing's cost)
            k = waves.omega**2 / 9.81
            energy = np.where(2 * math.pi / k >= 4 * cell, waves.amplitude**2, 0.0)
            order = np.argsort(-energy)
            count = int(np.searchsorted(np.cumsum(energy[order]), 0.99 * energy.sum())) + 1
            keep = order[:count]
            d, k = waves.directions[keep], k[keep]
            # the grid is a tensor product: exp(-i k (x cos + y sin)) = exp(-i k x cos) exp(-i k y sin),
            # so a surface is one (grid x n) @ (n x grid) product instead of grid^2 n cosines
            ex = np.exp(-1j * np.multiply.outer(axis, k * np.cos(d)))  # (grid, n)
            self._ex = (np.ascontiguousarray(ex.real.T), np.ascontiguousarray(ex.imag.T))  # (n, grid) each
            self._ey = np.exp(-1j * np.multiply.outer(axis, k * np.sin(d)))
            self._keep = keep

    def build(self) -> None:
        import meshcat.geometry as g

        mount, vis = self.mount, self.vis
        vis["/Grid"].set_property("visible", False)  # the sea is the floor; the grid would hide its waves
        (hv, hf), (dv, df) = hull_shape(mount.length, mount.beam, mount.deck, self.draft)
        colors = np.where((hv[:, 2] < 0.0)[:, None], _rgb(BOTTOM_COLOR), _rgb(HULL_COLOR))
        vis[self.path("vessel", "hull")].set_object(_mesh(g, hv, hf, colors),
                                                   g.MeshPhongMaterial(vertexColors=True, reflectivity=0.2))
        vis[self.path("vessel", "hull")].set_transform(np.eye(4))
        vis[self.path("vessel", "deck")].set_object(_mesh(g, dv, df), g.MeshPhongMaterial(color=DECK_COLOR,
                                                                                         reflectivity=0.1))
        house = np.array([0.34 * mount.length, 0.0, mount.deck + 0.05 * mount.length])  # a deckhouse forward
        vis[self.path("vessel", "house")].set_object(g.Box([0.12 * mount.length, 0.7 * mount.beam,
                                                            0.1 * mount.length]),
                                                     g.MeshPhongMaterial(color=HOUSE_COLOR, reflectivity=0.3))
        vis[self.path("vessel", "house")].set_transform(_translate(house))
        self._drawn_at, self._drawn = -math.inf, None
        self.update(0.0 if self.waves is not None else None, force=True)

    def offset(self, elevation: float) -> float:
        """The surface node's height [m]: a flat sea (no wave record) is moved to ``elevation``; a drawn
        wave record carries its heights in the grid."""
        return float(elevation) if self.waves is None else 0.0

    def update(self, t: float | None, *, force: bool = False) -> bool:
        """Redraw the wave surface at plant time ``t`` [s], at most ``rate`` times a second of wall time
        unless ``force`` (a flat sea is drawn once). True if it drew."""
        now = time.monotonic()
        if self._drawn is not None and (self.waves is None or t is None):
            return False
        if not force and now - self._drawn_at < self.period:
            return False
        import meshcat.geometry as g

        self._drawn_at = now
        if self.waves is None or t is None:
            z = np.zeros(self._x.shape)
        else:
            w, keep = self.waves, self._keep
            c = w.amplitude[keep] * np.exp(1j * (w.omega[keep] * float(t) + w.phase[keep]))
            ec = self._ey * c  # real products: a complex one here is 100x slower (threaded zgemm on a busy machine)
            z = ec.real @ self._ex[0] - ec.imag @ self._ex[1]  # z[j, i] at (x_i, y_j), as meshgrid lays them out
        vertices = np.stack([self._x.ravel(), self._y.ravel(), z.ravel()], 1).astype(np.float32)
        dz_dy, dz_dx = np.gradient(z, self._y[:, 0], self._x[0])
        normals = np.stack([-dz_dx.ravel(), -dz_dy.ravel(), np.ones(z.size)], 1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        shade = np.clip(0.5 + z.ravel() / (2.5 * max(float(np.abs(z).max()), 0.25)), 0.0, 1.0)[:, None]
        colors = (1 - shade) * _rgb(0x0B3D66) + shade * _rgb(0x5FA8D3)  # troughs deep blue, crests light
        self.vis[self.path("sea")].set_object(
            _mesh(g, vertices, self._faces, colors.astype(np.float32), normals),
            g.MeshPhongMaterial(vertexColors=True, opacity=0.85, transparent=True, reflectivity=0.4, shininess=60),
        )
        self._drawn = "waves" if self.waves is not None and t is not None else "flat"
        self.updates += 1
        self.seconds += time.monotonic() - now
        return True


def _rgb(color: int) -> np.ndarray:
    return np.array([(color >> 16) & 255, (color >> 8) & 255, color & 255], dtype=float) / 255.0


def _translate(p) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = p
    return m
