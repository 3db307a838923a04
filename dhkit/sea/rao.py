"""Hydrodynamic RAOs from Capytaine's linear potential-flow BEM (the optional ``rao`` extra).

A hull (a box of given main dimensions, or a mesh file) floats freely in deep water; Capytaine solves
the radiation problems of the six rigid-body motions and the diffraction problem of each heading at
each period, and the equation of motion, per frequency ``w`` and heading::

    [-w^2 (M + A(w)) - i w (B(w) + B_roll) + C] X = F(w, heading)

gives the RAOs ``X`` at the vessel's centre of motion: the origin of the hull's frame on the
waterline (amidships for the box). ``M`` is the vessel's rigid-body inertia (displaced mass, centre
of gravity from the metacentric height ``GM``, radii of gyration ``kxx``, ``kyy``, ``kzz`` about G),
``C`` Capytaine's hydrostatic stiffness of the wetted mesh, ``A``, ``B`` and ``F`` the BEM added mass,
radiation damping and excitation. Potential flow has almost no roll damping (viscous and bilge-keel
damping are what limit a real roll), so ``B_roll = 2 zeta sqrt(C44 (M44 + A44(w_r)))`` is added: a
linear damping of ``zeta`` of critical at the roll natural frequency ``w_r``.

Capytaine's complex amplitudes are ``Re(X e^{-iwt})`` against a wave ``Re(e^{-iwt})`` at the origin;
dhkit's are ``Re(X e^{+iwt})`` (:mod:`dhkit.sea.vessel`), so the table holds their conjugates. Both take
the heading as the direction the waves travel to (0: following seas, 180: head seas).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dhkit.errors import MissingDependencyError
from dhkit.sea.errors import SeaStateError
from dhkit.sea.vessel import RAOTable

G = 9.81  # [m/s^2]
RHO = 1025.0  # [kg/m^3] sea water
DEFAULT_PERIODS = tuple(np.round(np.arange(3.0, 25.01, 0.5), 3))  # [s] the box table's grid
DEFAULT_HEADINGS = tuple(float(h) for h in range(0, 181, 15))  # [deg]


@dataclass(frozen=True)
class HullSpec:
    """The hull and the settings of a BEM run; lengths in m, ``roll_damping`` a fraction of critical.

    ``mesh``: a mesh file (STL, OBJ, GDF, ... as Capytaine reads them; z up, the waterline at z = 0,
    x forward) instead of the box ``length x beam x draft``. ``kxx``, ``kyy``, ``kzz`` default to 0.35 B,
    0.25 L and 0.25 L of the waterline. ``panel_size`` sizes the box's panels; ``lid`` adds an interior
    free-surface lid that removes irregular frequencies."""

    length: float = 90.0
    beam: float = 20.0
    draft: float = 6.5
    gm: float = 2.0
    kxx: float | None = None
    kyy: float | None = None
    kzz: float | None = None
    roll_damping: float = 0.05
    mesh: str | None = None
    panel_size: float = 2.5
    lid: bool = True
    rho: float = RHO

    def __post_init__(self):
        for name in ("length", "beam", "draft", "gm", "panel_size", "rho"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise SeaStateError(f"{value!r} must be a positive number", field=name)
        for name in ("kxx", "kyy", "kzz"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise SeaStateError(f"{value!r} must be a positive radius of gyration [m]", field=name)
        if not (math.isfinite(self.roll_damping) and 0.0 <= self.roll_damping < 1.0):
            raise SeaStateError(f"{self.roll_damping!r} is out of range; valid: 0 to 1 (fraction of critical)",
                                field="roll_damping")
        if self.mesh is None and self.draft >= 0.5 * self.length:
            raise SeaStateError(f"draft {self.draft:g} m is not a ship's (length {self.length:g} m)", field="draft")


@dataclass(frozen=True)
class BEMResult:
    """A BEM run: the RAO table, the figures to check it by (periods [s], times [s]) and Capytaine's
    coefficients at ``omega`` ``(F,)`` [rad/s] in dhkit's convention (e^{+iwt}): ``added_mass`` and
    ``damping`` ``(F, 6, 6)``, ``excitation`` ``(F, H, 6)`` per unit wave amplitude at the table's headings."""

    table: RAOTable
    omega: np.ndarray
    added_mass: np.ndarray
    damping: np.ndarray
    excitation: np.ndarray
    mass_matrix: np.ndarray  # (6, 6) the rigid-body inertia at the centre of motion
    stiffness: np.ndarray  # (6, 6) the hydrostatic stiffness
    panels: int
    heave_period: float  # where the heave RAO lags the heave force by 90 deg in beam seas (nan: not in range)
    heave_estimate: float  # the hydrostatic estimate 2 pi sqrt((rho V + A33) / (rho g Awp)); a box's own V, Awp
    roll_period: float  # the undamped roll natural period (where B_roll is fixed)
    seconds: float


def _capytaine():
    try:
        import capytaine as cpt
    except ImportError:
        raise MissingDependencyError("dhkit rao needs Capytaine: pip install 'dhkit[rao]'") from None
    return cpt


def _hull_mesh(cpt, spec: HullSpec):
    """The wetted hull's mesh, its lid (or None) and the waterline's length and beam [m]."""
    if spec.mesh is None:
        n = [max(low, math.ceil(size / spec.panel_size)) for low, size in zip((4, 2, 1), (spec.length, spec.beam,
                                                                                         spec.draft))]
        n[0] += n[0] % 2  # even along x and y: the reflection symmetry halves the mesh there
        n[1] += n[1] % 2
        mesh = cpt.mesh_parallelepiped(size=(spec.length, spec.beam, spec.draft), center=(0, 0, -0.5 * spec.draft),
                                       resolution=tuple(n), missing_sides={"top"}, reflection_symmetry=True)
        lid = None
        if spec.lid:  # the quarter at x, y < 0 mirrored as the hull is (xOz of yOz), or Capytaine drops the symmetry
            quarter = cpt.mesh_rectangle(size=(0.5 * spec.length, 0.5 * spec.beam), normal=(0, 0, -1),
                                         center=(-0.25 * spec.length, -0.25 * spec.beam, -1e-3 * spec.draft),
                                         resolution=(n[0] // 2 - 1, n[1] // 2))
            # n/2 - 1 along x: a lid whose panel edges line up with the bottom's fails in Capytaine 3.0's
            # symmetric matrix assembly (a reshape error, or NaN in the Green function)
            lid = cpt.ReflectionSymmetricMesh(cpt.ReflectionSymmetricMesh(quarter, plane="yOz"), plane="xOz")
        return mesh, lid, spec.length, spec.beam
    path = Path(spec.mesh)
    if not path.is_file():
        raise SeaStateError("no such mesh file", path=str(path))
    try:
        full = cpt.load_mesh(str(path))
    except Exception as exc:  # Capytaine, meshio and trimesh raise anything from a bad file
        raise SeaStateError(f"Capytaine cannot read it: {' '.join(str(exc).split())[:200]}", path=str(path)) from None
    mesh = full.immersed_part()
    if mesh.nb_faces == 0:
        raise SeaStateError("no part of the mesh is below z = 0 (the waterline)", path=str(path))
    v = mesh.vertices
    water = v[np.abs(v[:, 2]) < 1e-6 * max(1.0, float(np.ptp(v[:, 0])))]
    span = np.ptp(water if len(water) >= 3 else v, axis=0)
    lid = mesh.generate_lid(z=-1e-3 * float(np.ptp(v[:, 2]))) if spec.lid else None
    return mesh, lid, float(span[0]), float(span[1])


def _inertia(mass: float, cog: np.ndarray, radii: tuple[float, float, float]) -> np.ndarray:
    """The 6x6 rigid-body inertia at the origin of a body of ``mass`` with centre of gravity ``cog`` (3,)."""
    m = np.zeros((6, 6))
    m[:3, :3] = mass * np.eye(3)
    x, y, z = cog
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    m[:3, 3:] = -mass * skew  # m (a + alpha x r_G)
    m[3:, :3] = mass * skew
    m[3:, 3:] = mass * np.diag(np.square(radii)) + mass * (np.dot(cog, cog) * np.eye(3) - np.outer(cog, cog))
    return m


def _crossing(x: np.ndarray, y: np.ndarray, level: float) -> float:
    """The first ``x`` where ``y`` crosses ``level``, linear between samples; nan if it does not."""
    i = np.nonzero(np.diff(np.sign(y - level)) != 0)[0]
    if not len(i):
        return math.nan
    i = int(i[0])
    return float(x[i] + (level - y[i]) * (x[i + 1] - x[i]) / (y[i + 1] - y[i]))


def _natural(omega: np.ndarray, mass: float, added: np.ndarray, stiffness: float) -> float:
    """The frequency [rad/s] where ``-w^2 (mass + added(w)) + stiffness`` changes sign (fixed point otherwise)."""
    w = _crossing(omega, -omega**2 * (mass + added) + stiffness, 0.0)
    if math.isfinite(w):
        return w
    w = math.sqrt(stiffness / (mass + added[0]))
    for _ in range(20):
        w = math.sqrt(stiffness / (mass + float(np.interp(w, omega, added))))
    return w


def compute_rao(spec: HullSpec, periods=DEFAULT_PERIODS, headings_deg=DEFAULT_HEADINGS,
                progress: Callable[[int, int], None] | None = None) -> BEMResult:
    """Run Capytaine for ``spec`` at ``periods`` [s] and ``headings_deg`` [0..180 deg]; see the module docstring.
    ``progress(done, total)`` is called after each frequency."""
    cpt = _capytaine()
    periods = np.asarray(periods, dtype=float)
    headings = np.asarray(headings_deg, dtype=float)
    if periods.size < 2 or np.any(~np.isfinite(periods)) or np.any(periods <= 0) or len(set(periods)) < periods.size:
        raise SeaStateError("need two or more distinct positive periods [s]", field="periods")
    if (headings.size < 1 or np.any(~np.isfinite(headings)) or np.any((headings < 0) | (headings > 180))
            or len(set(headings)) < headings.size):
        raise SeaStateError("need distinct headings within 0..180 deg (larger ones mirror the table)", field="headings")
    started = time.monotonic()
    mesh, lid, length, beam = _hull_mesh(cpt, spec)
    probe = cpt.FloatingBody(mesh=mesh, center_of_mass=(0.0, 0.0, 0.0))
    volume = float(probe.disp_volume)
    centre_b = np.asarray(probe.center_of_buoyancy, dtype=float)
    cog = np.array([centre_b[0], 0.0, centre_b[2] + float(probe.transversal_metacentric_radius) - spec.gm])
    mass = spec.rho * volume
    body = cpt.FloatingBody(mesh=mesh, lid_mesh=lid, dofs=cpt.rigid_body_dofs(rotation_center=(0.0, 0.0, 0.0)),
                            center_of_mass=tuple(cog), mass=mass, name="hull")
    stiffness = body.compute_hydrostatic_stiffness(rho=spec.rho, g=G)
    radii = (spec.kxx or 0.35 * beam, spec.kyy or 0.25 * length, spec.kzz or 0.25 * length)
    inertia = _inertia(mass, cog, radii)

    omega = np.sort(2 * np.pi / periods)
    dofs = list(body.dofs)
    added, damping = np.empty((omega.size, 6, 6)), np.empty((omega.size, 6, 6))
    force = np.empty((omega.size, headings.size, 6), dtype=complex)
    solver = cpt.BEMSolver()
    for f, w in enumerate(omega):  # one frequency at a time: its results (sources, potentials) are dropped
        problems = [cpt.RadiationProblem(body=body, radiating_dof=d, omega=w, rho=spec.rho, g=G) for d in dofs]
        problems += [cpt.DiffractionProblem(body=body, wave_direction=b, omega=w, rho=spec.rho, g=G)
                     for b in np.radians(headings)]
        data = cpt.assemble_dataset(solver.solve_all(problems, progress_bar=False))
        data = data.sel(radiating_dof=dofs, influenced_dof=dofs).isel(omega=0)
        added[f] = data["added_mass"].transpose("influenced_dof", "radiating_dof").values
        damping[f] = data["radiation_damping"].transpose("influenced_dof", "radiating_dof").values
        force[f] = data["excitation_force"].sel(wave_direction=np.radians(headings)).transpose(
            "wave_direction", "influenced_dof").values
        if progress is not None:
            progress(f + 1, omega.size)
    failed = sorted({round(2 * math.pi / w, 3) for f, w in enumerate(omega)
                     if not (np.all(np.isfinite(added[f])) and np.all(np.isfinite(force[f])))})
    if failed:
        raise SeaStateError(f"Capytaine could not solve the periods {failed} s on this mesh; try another "
                            "--panel-size or --no-lid", field="mesh")
    c = stiffness.sel(influenced_dof=dofs, radiating_dof=dofs).values

    w_roll = _natural(omega, inertia[3, 3], added[:, 3, 3], c[3, 3])
    a44 = float(np.interp(w_roll, omega, added[:, 3, 3]))
    extra = np.zeros((6, 6))
    extra[3, 3] = 2.0 * spec.roll_damping * math.sqrt(c[3, 3] * (inertia[3, 3] + a44))
    rao = np.empty((headings.size, omega.size, 6), dtype=complex)
    for f, w in enumerate(omega):
        h = -(w**2) * (inertia + added[f]) - 1j * w * (damping[f] + extra) + c
        rao[:, f, :] = np.conj(np.linalg.solve(h, force[f].T).T)  # e^{-iwt} -> dhkit's e^{+iwt}
    if spec.mesh is None:  # the box's own volume and water plane: a check of Capytaine's hydrostatics too
        volume, area = spec.length * spec.beam * spec.draft, spec.length * spec.beam
    else:
        area = float(probe.waterplane_area)
    estimate = 2 * math.pi / _natural(omega, spec.rho * volume, added[:, 2, 2], spec.rho * G * area)
    beam_seas = int(np.argmin(np.abs(headings - 90.0)))
    lag = np.unwrap(np.angle(rao[beam_seas, :, 2] / np.conj(force[:, beam_seas, 2])))  # X3 / F3 in e^{+iwt}
    w_heave = _crossing(omega, lag, -0.5 * math.pi)  # a resonance lags its force by 90 deg
    source = _source(cpt.__version__, spec, body, length, beam, cog, radii, extra[3, 3], w_roll, periods, headings)
    order = np.argsort(headings)
    table = RAOTable(np.radians(headings[order]), omega, rao[order], source)
    return BEMResult(table=table, omega=omega, added_mass=added, damping=damping + extra,
                     excitation=np.conj(force[:, order]), mass_matrix=inertia, stiffness=c,
                     panels=int(body.mesh.nb_faces), heave_period=2 * math.pi / w_heave,
                     heave_estimate=estimate, roll_period=2 * math.pi / w_roll, seconds=time.monotonic() - started)


def _source(version, spec, body, length, beam, cog, radii, b44, w_roll, periods, headings) -> str:
    """The CSV's first line: what computed the table and with which settings."""
    hull = (f"mesh {Path(spec.mesh).name} (immersed part; waterline {length:.4g} m x {beam:.4g} m)" if spec.mesh
            else f"box hull {spec.length:g} m x {spec.beam:g} m x {spec.draft:g} m draft")
    lid = body.lid_mesh.nb_faces if body.lid_mesh is not None else 0
    return (
        f"Capytaine {version} linear potential-flow BEM (dhkit rao, dhkit.sea.rao.compute_rao): {hull}, "
        f"{body.mesh.nb_faces} hull panels (panel size {spec.panel_size:g} m) + {lid} lid panels, deep water, "
        f"rho {spec.rho:g} kg/m^3, free floating; RAOs at the centre of motion (origin on the waterline); "
        f"GM {spec.gm:g} m (G at z = {cog[2]:.3f} m), radii of gyration kxx {radii[0]:.3g} m, kyy {radii[1]:.3g} m, "
        f"kzz {radii[2]:.3g} m about G; roll damping {100 * spec.roll_damping:g} % of critical added as linear "
        f"damping B44 = {b44:.4g} N m s at the roll natural period {2 * math.pi / w_roll:.2f} s; periods "
        f"{periods.min():g}-{periods.max():g} s ({periods.size}), headings {headings.min():g}-{headings.max():g} deg "
        f"({headings.size})"
    )
