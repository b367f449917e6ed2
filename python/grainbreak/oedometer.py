"""The oedometer (paper §4, MODEL.md §7): deposition of breakable grains, then uniaxial compression.

One run = one cohesion = one HDF5 results file (:mod:`grainbreak.results`), written as it goes:

1. **Sample.** ``n_grains`` grains of the paper's generator (:func:`grains.oedometer_grains`), each
   meshed with gmsh into a target drawn uniformly in ``subgrain_range`` (the counts gmsh reaches
   are reported as a histogram), turned at random and placed without overlap above the box on a
   lattice of cubic cells of side ``cell_factor x max_size`` (each larger than a grain, whose
   diameter is ``max_size``), with a random offset inside the cell's margin.
2. **Deposition** under gravity of the grains as **rigid whole grains** (one convex body each: a
   grain is the convex hull its subgrains fill, so its mass, inertia and surface are the same).
   This is how deposition keeps the bonds intact: there are none yet, and it is ~10 times cheaper
   (one body per grain instead of ~10 bonded subgrains). The sample is at rest when, over the last
   ``rest_window`` s, the kinetic energy stayed below ``rest_energy`` x (total weight x
   ``max_size``) and the sample height (highest vertex above the floor) changed at less than
   ``rest_height_rate`` x ``max_size`` per second. Each grain is then replaced by its subgrains
   at the grain's pose, bonded on every shared face (:meth:`World.add_grain`). What deposition
   would have broken is reported by a **weight check**: the bonded sample is loaded by its own
   weight for ``weight_check_steps`` steps at the run's cohesion and the bond points that break
   are counted (``sample`` attributes ``weight_check_broken``); the state before the check is then
   restored, so the compression starts from intact grains. (The check measures the static load of
   the column, not the impacts of the fall, which whole-grain deposition does not model.)
3. **Compression**, gravity off (paper §4), a rigid top plate laid on the highest grain.
   ``control="stress"`` (default, both presets): a load ramp sigma(t) = ``stress_start`` x
   10^(t / ``stress_decade_time``) (each decade of Fig. 5's log axis takes the same time) applied
   through a servo: the plate's imposed speed is ``plate_speed`` x clip(1 - sigma_top / sigma(t),
   0, 1), with sigma_top the plate's reaction over the last step. The plate follows the ramp,
   holds still while the sample carries more than the ramp, and never moves faster than
   ``plate_speed``. Why not a free plate under a force: with rigid grains the sample deforms only
   by rearrangement and breakage, which under a load are collapses nothing slows down (at 1e8 Pa
   the quick preset's 0.3 kg plate would accelerate at 4e6 m/s^2 and pass through the grains
   within a step). Why not a constant speed (``control="strain"``, offered): once the rigid
   packing can neither rearrange nor break, an imposed speed has no solution, the reaction grows
   without bound and the steps stop converging (docs/design.md, crushing); the servo stops there.
   ``control="stress_implicit"`` (offered) solves the same law inside the step: the plate is free in
   z with mass sigma(t) A dt / ``plate_speed`` under the force sigma(t) A, so that it ends the step
   at ``plate_speed`` x (1 - R / (sigma(t) A)), R the step's reaction (a problem that always has a
   solution). Measured: it converges no more loaded steps than the explicit servo (NLGS slows with
   the heavy plate, and a loaded step does not converge even with the plate held still;
   docs/design.md, Oedometer).
   The run stops once sigma_v at the top (averaged over an output interval) reaches
   ``max_stress``, or at ``max_strain``. (With rigid grains the sample yields at the servo's
   largest speed until it jams, so sigma_top lags the ramp until then.)

Parameters the paper does not give are chosen here and documented on :class:`OedometerParameters`
(friction, density, speed, dt, tolerance). Results file layout: see :func:`run`.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import numbers
import time as _time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import granulometry, results
from ._core import ConvergenceWarning
from .world import CRITERIA  # the oedometer names "siconos" for both of its Worlds

__all__ = ["OedometerParameters", "PRESETS", "preset", "make_sample", "deposit", "run", "resume",
           "void_ratio", "state_hash", "read_curves", "CSV_COLUMNS"]

EXPERIMENT = "oedometer"

#: Compression controls: "strain" (constant plate speed), "stress" (load ramp through the explicit
#: servo), "stress_implicit" (the same ramp and law, solved inside each step: a plate of finite mass).
CONTROLS = ("strain", "stress", "stress_implicit")
#: Subgrain masses in compression: "exact" (each its own) or "equal" (a grain's mean, a conditioning experiment).
SUBGRAIN_MASSES = ("exact", "equal")

#: Columns of the curves CSV (MODEL.md §7), in order.
CSV_COLUMNS = ("step", "time", "strain_v", "stress_v_top", "stress_v_bottom", "void_ratio", "bonds_remaining",
               "fragments", "breakage_ratio", "breakage_ratio_fractal", "displacement", "height",
               "stress_applied", "sweeps", "unconverged", "solver_error", "contacts", "bond_points")
#: Curves smoothed by the running median (the paper's "median values"), stored beside the raw ones.
SMOOTHED = ("strain_v", "stress_v_top", "stress_v_bottom", "void_ratio", "bonds_remaining", "breakage_ratio",
            "breakage_ratio_fractal")


@dataclass
class OedometerParameters:
    """Every setting of an oedometer run (SI units). Defaults are the paper preset (§4).

    Sample (paper §4): ``n_grains`` (855), ``max_size`` 2 r_max (m, 0.04), ``elongation`` (1),
    ``vertex_range`` (8, 14) vertices, ``subgrain_range`` (8, 12) tetrahedra per grain (gmsh's target,
    drawn per grain), ``box`` inner section Lx, Ly (m, 0.30 x 0.30), ``seed``.
    Not in the paper, chosen: ``density`` 2600 kg/m^3 (quartz/granite rock); ``friction`` 0.5
    between subgrains (contacts and broken bond points), a usual rock-on-rock value; ``plate_friction``
    0.5 between grains and the floor / top plate (as grain on grain); ``wall_friction`` 0 on the four
    side walls (an ideal, lubricated oedometer: side friction would carry part of the load, and
    sigma_v at top and bottom would differ by it).
    Deposition: ``cell_factor`` 1.1 (lattice cell side / max_size), ``max_layers`` 60 (of the lattice:
    more grains than fit is a ValueError), ``deposition_dt`` 2e-4 s, ``deposition_tolerance`` 1e-4
    and ``deposition_max_iterations`` 2000 (few sweeps needed: rigid whole grains), ``deposition_criterion``
    "siconos" and ``deposition_polish`` False (the solver settings the stored samples were deposited
    with; the World's defaults, "velocity" with the polish, would deposit another sample),
    ``rest_energy`` 1e-5, ``rest_height_rate`` 0.01 /s, ``rest_window`` 0.05 s, ``max_deposition_time``
    5 s (a ValueError if the sample is not at rest by then), ``weight_check_steps`` 20.
    Compression: ``cohesion`` c_n = c_t (Pa), ``control`` "stress" (servo-driven load ramp, default)
    | "strain" (constant speed) | "stress_implicit" (the servo's law solved inside each step, a plate of
    mass sigma(t) A dt / plate_speed); ``plate_speed`` 0.02 m/s, the strain control's speed and the servo's
    largest (inertial number I = (v/H) d sqrt(rho/sigma) <= 5e-3 at 1 kPa, 5e-4 at 100 kPa on the
    paper sample); ``stress_start`` 1e2 Pa, ``stress_decade_time`` 0.2 s; ``plate_thickness`` 0.01 m,
    ``plate_density`` 2600 kg/m^3; ``max_strain`` 0.4 and ``max_stress`` 1e8 Pa (stop at whichever
    comes first); ``dt`` 1e-3 s (plate travel per step <= 20 um, 1/20 of the default alert
    distance); ``tolerance`` 1e-3 and ``max_iterations`` 300 (NLGS, MODEL.md §6; a step that
    reaches the limit is kept and counted in the ``unconverged`` column, its error in ``solver_error``); ``criterion``
    "siconos" (Siconos' normalised error, with which the stored curves were computed; not the World's
    default) or "velocity" (every point's velocity residual below ``tolerance`` x ``reference_speed``, None:
    ``plate_speed``); ``polish`` False (the World's stick polish; with bonds it does not apply, but a sample
    whose bonds are all broken would use it); ``solver_method`` "nlgs" or "hybrid" (World.set_solver);
    ``breaking``: the World's breaking rule (None: the World's default); ``young_modulus`` (Pa): elastic-brittle bonds
    (World.add_grain; None: rigid bonds, the paper's model); ``rigid_fragments``: the compression World's
    rigid-fragment step (World(..., rigid_fragments=True): an intact grain is one rigid body, its bonds
    from a per-grain problem; docs/design.md, Rigid fragments; False, the default: the coupled step);
    ``subgrain_mass`` "exact" (default) | "equal" (every subgrain of a grain given its grain's mean subgrain
    mass, inertia scaled with it: a conditioning experiment, docs/design.md, Oedometer); ``threads`` 1: threads
    of each step's contact detection and assembly in both Worlds (World.threads; 0: every core; every count gives
    the same bits, so it changes only the speed; 1 by default, as a study already runs one process per core).
    Output: a row every ``output_every`` steps; GSD snapshot every ``gsd_every`` rows; VTK frame
    every ``vtk_every`` rows (default 50; 0: none; written by the command line beside the file); checkpoint every ``checkpoint_every`` steps; running median
    over ``median_window`` rows; ``fractal_dimension`` D of Einav's fractal final state (the extra
    column breakage_ratio_fractal; None: NaN).
    """

    preset: str = "paper"
    n_grains: int = 855
    max_size: float = 0.04
    elongation: float = 1.0
    vertex_range: tuple = (8, 14)
    subgrain_range: tuple = (8, 12)
    box: tuple = (0.30, 0.30)
    seed: int = 1
    density: float = 2600.0
    friction: float = 0.5
    plate_friction: float = 0.5
    wall_friction: float = 0.0
    cell_factor: float = 1.1
    max_layers: int = 60
    deposition_dt: float = 2e-4
    deposition_tolerance: float = 1e-4
    deposition_max_iterations: int = 2000
    deposition_criterion: str = "siconos"
    deposition_polish: bool = False
    rest_energy: float = 1e-5
    rest_height_rate: float = 0.01
    rest_window: float = 0.05
    max_deposition_time: float = 5.0
    weight_check_steps: int = 20
    cohesion: float = 1e7
    control: str = "stress"
    plate_speed: float = 0.02
    stress_start: float = 1e2
    stress_decade_time: float = 0.2
    plate_thickness: float = 0.01
    plate_density: float = 2600.0
    max_strain: float = 0.4
    max_stress: float = 1e8
    dt: float = 1e-3
    tolerance: float = 1e-3
    max_iterations: int = 300
    breaking: str | None = None
    criterion: str = "siconos"
    polish: bool = False
    reference_speed: float | None = None
    solver_method: str = "nlgs"
    young_modulus: float | None = None
    rigid_fragments: bool = False
    subgrain_mass: str = "exact"
    threads: int = 1
    output_every: int = 10
    gsd_every: int = 10
    vtk_every: int = 50
    checkpoint_every: int = 500
    median_window: int = 11
    fractal_dimension: float | None = 2.5

    def __post_init__(self):
        self.vertex_range = tuple(self.vertex_range)
        self.subgrain_range = tuple(self.subgrain_range)
        self.box = tuple(self.box)
        self.validate()

    def validate(self):
        """ValueError naming the parameter for anything out of range."""
        def positive(name, minimum=0.0, strict=True):
            v = getattr(self, name)
            ok = (isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
                  and (v > minimum if strict else v >= minimum))
            if not ok:
                raise ValueError(f"oedometer parameter {name} must be a finite number {'>' if strict else '>='} "
                                 f"{minimum:g}, got {v!r}")

        def integer(name, minimum):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < minimum:
                raise ValueError(f"oedometer parameter {name} must be an integer >= {minimum}, got {v!r}")

        for name in ("max_size", "density", "deposition_dt", "rest_energy", "rest_height_rate", "rest_window",
                     "max_deposition_time", "deposition_tolerance", "cohesion", "plate_speed", "stress_start", "stress_decade_time",
                     "plate_thickness", "plate_density", "max_strain", "max_stress", "dt", "tolerance"):
            positive(name)
        for name in ("friction", "plate_friction", "wall_friction"):
            positive(name, strict=False)
        positive("elongation", 1.0, strict=False)
        positive("cell_factor", 1.0)
        if self.max_strain >= 1:
            raise ValueError(f"oedometer parameter max_strain must be < 1, got {self.max_strain!r}")
        for name, minimum in (("n_grains", 1), ("max_iterations", 1), ("output_every", 1), ("gsd_every", 1),
                              ("vtk_every", 0), ("checkpoint_every", 1), ("median_window", 1), ("max_layers", 1),
                              ("weight_check_steps", 0), ("deposition_max_iterations", 1)):
            integer(name, minimum)
        if self.median_window % 2 == 0:
            raise ValueError(f"oedometer parameter median_window must be odd, got {self.median_window}")
        if self.control not in CONTROLS:
            raise ValueError(f"oedometer parameter control must be one of {', '.join(map(repr, CONTROLS))}, "
                             f"got {self.control!r}")
        if len(self.box) != 2 or not all(isinstance(b, numbers.Real) and math.isfinite(b) and b > 0 for b in self.box):
            raise ValueError(f"oedometer parameter box must be (Lx, Ly) in m, finite and > 0, got {self.box!r}")
        if min(self.box) <= self.max_size * self.cell_factor:
            raise ValueError(f"oedometer parameter box {self.box} m: the grains (max_size {self.max_size} m, "
                             f"cells of {self.cell_factor * self.max_size:.4g} m) are larger than the box")
        cell = self.cell_factor * self.max_size
        per_layer = int(self.box[0] // cell) * int(self.box[1] // cell)
        if -(-self.n_grains // per_layer) > self.max_layers:
            raise ValueError(f"oedometer parameter n_grains = {self.n_grains}: more grains than fit in max_layers = "
                             f"{self.max_layers} layers of {per_layer} placement cells above the box {self.box} m")
        for name in ("vertex_range", "subgrain_range"):
            lo_hi = getattr(self, name)
            if len(lo_hi) != 2 or not all(isinstance(v, numbers.Integral) for v in lo_hi) or lo_hi[0] > lo_hi[1] \
                    or lo_hi[0] < 1:
                raise ValueError(f"oedometer parameter {name} must be (low, high) integers with 1 <= low <= high, "
                                 f"got {lo_hi!r}")
        for name in ("criterion", "deposition_criterion"):
            if getattr(self, name) not in CRITERIA:
                raise ValueError(f"oedometer parameter {name} must be 'siconos' or 'velocity', got {getattr(self, name)!r}")
        for name in ("rigid_fragments", "polish", "deposition_polish"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"oedometer parameter {name} must be True or False, got {getattr(self, name)!r}")
        if not (isinstance(self.threads, numbers.Integral) and not isinstance(self.threads, bool)
                and 0 <= self.threads <= 256):
            raise ValueError(f"oedometer parameter threads must be an integer in [0, 256] (0: every core), "
                             f"got {self.threads!r}")
        if self.subgrain_mass not in SUBGRAIN_MASSES:
            raise ValueError(f"oedometer parameter subgrain_mass must be 'exact' or 'equal', got {self.subgrain_mass!r}")
        if self.solver_method not in ("nlgs", "hybrid"):
            raise ValueError(f"oedometer parameter solver_method must be 'nlgs' or 'hybrid', got {self.solver_method!r}")
        if self.reference_speed is not None and not (isinstance(self.reference_speed, numbers.Real)
                                                     and math.isfinite(self.reference_speed) and self.reference_speed > 0):
            raise ValueError(f"oedometer parameter reference_speed must be a finite number > 0 (m/s) or None, "
                             f"got {self.reference_speed!r}")
        if self.young_modulus is not None and not (math.isfinite(self.young_modulus) and self.young_modulus > 0):
            raise ValueError(f"oedometer parameter young_modulus must be a finite number > 0 or None, "
                             f"got {self.young_modulus!r}")
        if self.fractal_dimension is not None and not (0 < self.fractal_dimension < 3):
            raise ValueError(f"oedometer parameter fractal_dimension must be in (0, 3) or None, "
                             f"got {self.fractal_dimension!r}")

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)


#: Presets. "paper": paper §4 (855 grains, 30 x 30 cm). "medium": 40 grains of the same kind in a
#: box scaled by (40/855)^(1/3) = 0.36 (11 x 11 cm), a ramp to 2 MPa at 0.25 s per decade, at most
#: 150 sweeps per step (about 5 min per cohesion here). "quick": 24 grains in 9 x 9 cm (scale
#: (24/855)^(1/3) = 0.30), dt 2e-3 s, to strain 0.35: all three cohesions in a few minutes.
#: "tiny": 10 grains in 7 x 7 cm, a fast plate, up to 20 kPa, for tests.
PRESETS = {
    "paper": {},
    "quick": dict(n_grains=24, box=(0.09, 0.09), dt=2e-3, stress_decade_time=0.25, max_stress=2e6,
                  max_strain=0.35, max_iterations=150, checkpoint_every=200, output_every=5, gsd_every=10,
                  vtk_every=20),
    "medium": dict(n_grains=40, box=(0.11, 0.11), stress_decade_time=0.25, max_stress=2e6, max_iterations=150,
                   checkpoint_every=200, output_every=5, gsd_every=10, vtk_every=20),
    "tiny": dict(n_grains=10, box=(0.07, 0.07), subgrain_range=(4, 6), plate_speed=0.05, stress_decade_time=0.05,
                 max_stress=2e4, max_strain=0.15, output_every=5, gsd_every=4, checkpoint_every=40, weight_check_steps=5, max_deposition_time=3.0),
}


def preset(name, **overrides):
    """OedometerParameters of a preset ("paper", "quick", "tiny") with overrides."""
    if name not in PRESETS:
        raise ValueError(f"unknown oedometer preset {name!r}; choose one of {sorted(PRESETS)}")
    return OedometerParameters(preset=name, **{**PRESETS[name], **overrides})


# --- measures ---------------------------------------------------------------------------------


def void_ratio(lx, ly, height, solid_volume):
    """e = (Lx Ly H - V_s) / V_s (MODEL.md §7)."""
    return (lx * ly * height - solid_volume) / solid_volume


def state_hash(world):
    """SHA-256 (hex) of a World's whole mutable state (World.state()): equal hashes, equal states."""
    digest = hashlib.sha256()
    for key, value in sorted(world.state().items()):
        digest.update(key.encode())
        digest.update(np.ascontiguousarray(value).tobytes())
    return digest.hexdigest()


# --- sample -----------------------------------------------------------------------------------


def _random_rotation(rng):
    from .scenes import rotation_matrix

    return rotation_matrix(rng.normal(size=4))


def make_sample(params):
    """Grains, meshes and their lattice placement above the box (no World yet).

    Returns a dict: ``meshes`` (list of TetMesh, placed: world coordinates), ``counts`` (#subgrains
    per grain), ``histogram`` ({count: grains}), ``lattice`` (nx, ny, layers, cell side m).
    ValueError if the box cannot hold one cell per grain in a layer.
    """
    from .grains import oedometer_grains
    from .meshing import TetMesh, gmsh_session, mesh_polyhedron

    lx, ly = params.box
    cell = params.cell_factor * params.max_size
    nx, ny = int(lx // cell), int(ly // cell)
    if nx < 1 or ny < 1:
        raise ValueError(f"oedometer: box {params.box} m holds no lattice cell of {cell:.4g} m (grains too large)")
    layers = -(-params.n_grains // (nx * ny))
    rng = np.random.default_rng(params.seed)
    grains = oedometer_grains(params.n_grains, params.max_size, params.elongation, params.vertex_range, seed=rng)
    targets = rng.integers(params.subgrain_range[0], params.subgrain_range[1] + 1, size=params.n_grains)
    meshes = []
    margin = 0.5 * (cell - params.max_size)
    with gmsh_session():
        for i, (vertices, target) in enumerate(zip(grains, targets)):
            mesh = mesh_polyhedron(vertices, int(target), what=f"oedometer grain {i}")
            layer, k = divmod(i, nx * ny)
            ix, iy = divmod(k, ny)
            center = np.array([(ix - (nx - 1) / 2) * cell, (iy - (ny - 1) / 2) * cell,
                               (layer + 0.5) * cell + 0.5 * params.max_size])
            center[:2] += rng.uniform(-margin, margin, 2) * 0.9
            rotation = _random_rotation(rng)
            # The grain's centre (its generation-frame origin) is within r_max of every vertex.
            meshes.append(TetMesh(mesh.points @ rotation.T + center, mesh.tets))
    counts = np.array([m.n_tets for m in meshes])
    values, freq = np.unique(counts, return_counts=True)
    return {"meshes": meshes, "counts": counts, "histogram": dict(zip(map(int, values), map(int, freq))),
            "lattice": (nx, ny, layers, cell)}


def _breaking(params):
    return {} if params.breaking is None else {"breaking": params.breaking}


def _materials(world, params):
    world.set_pair_friction("grain", "grain", params.friction)
    world.set_pair_friction("grain", "wall", params.wall_friction)
    world.set_pair_friction("grain", "plate", params.plate_friction)


def _box(world, params, height):
    from .scenes import open_box

    return open_box(world, (params.box[0], params.box[1], height), params.max_size, material="wall",
                    floor_material="plate")


def _deposition_world(params, meshes):
    """The deposition World: the box, walls up to the column's top, one rigid convex body per grain
    (the hull of its mesh: the same polyhedron, mass and inertia as its bonded subgrains)."""
    from .world import World

    g = 9.81
    column_top = max(float(m.points[:, 2].max()) for m in meshes)
    # Alert: at least twice the largest fall per step (a grain dropped from the column's top).
    alert = max(0.025 * params.max_size, 2.0 * math.sqrt(2 * g * column_top) * params.deposition_dt)
    world = World(params.deposition_dt, gravity=(0, 0, -g), friction=params.friction, alert=alert,
                  tolerance=params.deposition_tolerance, max_iterations=params.deposition_max_iterations,
                  criterion=params.deposition_criterion, polish=bool(params.deposition_polish),
                  threads=int(params.threads))
    _materials(world, params)
    walls = _box(world, params, column_top + params.max_size)
    bodies = [world.add_polyhedron(m.points, params.density, material="grain") for m in meshes]
    return world, np.asarray(bodies, dtype=np.int64), walls


def _sample_height(world, bodies):
    return max(float(world.body_vertices(int(i))[:, 2].max()) for i in bodies)


def _rigid_motion(world, bodies, p0, q0, meshes):
    """The placed meshes moved with their grain bodies' rigid motion since (p0, q0)."""
    from .meshing import TetMesh
    from .scenes import rotation_matrix

    out = []
    p1, q1 = world.positions, world.orientations
    for k, i in enumerate(bodies):
        rotation = rotation_matrix(q1[i]) @ rotation_matrix(q0[k]).T
        out.append(TetMesh((meshes[k].points - p0[k]) @ rotation.T + p1[i], meshes[k].tets))
    return out


def _compression_world(params, meshes):
    """The compression World (gravity off): floor, 4 walls, the top plate on the highest grain,
    then every grain's subgrains bonded on their shared faces. Returns (world, info)."""
    from .world import World

    top = max(float(m.points[:, 2].max()) for m in meshes)
    world = World(params.dt, gravity=(0.0, 0.0, 0.0), friction=params.friction, tolerance=params.tolerance,
                  max_iterations=params.max_iterations, criterion=params.criterion, polish=bool(params.polish),
                  reference_speed=params.reference_speed if params.reference_speed is not None else params.plate_speed,
                  rigid_fragments=bool(params.rigid_fragments), threads=int(params.threads), **_breaking(params))
    if params.solver_method != "nlgs":
        world.set_solver(method=params.solver_method)
    _materials(world, params)
    walls = _box(world, params, top + 2 * params.max_size)
    lx, ly = params.box
    t = params.plate_thickness
    # A hair narrower than the box, so that it never rubs on the walls.
    plate = world.add_box((0.0, 0.0, top + 0.5 * t), (0.5 * lx * (1 - 1e-4), 0.5 * ly * (1 - 1e-4), 0.5 * t),
                          density=params.plate_density, material="plate")
    grains = [world.add_grain(m, params.density, params.cohesion, material="grain",
                              young_modulus=params.young_modulus)[1] for m in meshes]
    if params.subgrain_mass == "equal":
        # Every subgrain of a grain gets the grain's mean subgrain mass (inertia scaled with it).
        for g in grains:
            mean = float(world.masses[g].mean())
            for i in g:
                world.set_mass(int(i), mean)
    subgrains = np.concatenate(grains)
    return world, {"floor": walls[0], "walls": walls, "plate": plate, "subgrains": subgrains, "top": top,
                   "grain_of": np.repeat(np.arange(len(grains)), [len(g) for g in grains])}


def _drive_plate(world, params, plate, stress_top=0.0):
    """Drives the plate for the next step: an imposed speed, constant (strain control) or the servo's
    plate_speed x clip(1 - stress_top / sigma(t), 0, 1) (stress control); or the implicit servo
    (stress_implicit): the plate free in z, of mass M = F dt / plate_speed under the force F =
    sigma(t) A, so that its velocity after the step is plate_speed x (1 - R / F), R the step's reaction."""
    speed = params.plate_speed
    if params.control == "stress_implicit":
        force = applied_stress(params, world.time) * params.box[0] * params.box[1]
        world.set_mass(plate, force * params.dt / speed)
        world.impose_velocity(plate, linear=(0.0, 0.0, None), angular=(0.0, 0.0, 0.0))
        # The force that makes the free velocity -plate_speed whatever the last step's velocity v_z:
        # v_z - dt F' / M = -plate_speed.
        world.apply_force(plate, (0.0, 0.0, -force * (1.0 + float(world.velocities[plate][2]) / speed)))
        return
    if params.control == "stress":
        speed *= min(1.0, max(0.0, 1.0 - stress_top / applied_stress(params, world.time)))
    world.impose_velocity(plate, linear=(0.0, 0.0, -speed), angular=(0.0, 0.0, 0.0))


def applied_stress(params, t):
    """The stress control's load per unit area at time t of the compression (Pa)."""
    return params.stress_start * 10.0 ** (t / params.stress_decade_time)


# --- results file -----------------------------------------------------------------------------


def _store_meshes(rf, name, meshes, attrs=None):
    offsets = np.cumsum([0] + [len(m.points) for m in meshes])
    tet_offsets = np.cumsum([0] + [len(m.tets) for m in meshes])
    rf.write(name, attrs=attrs, points=np.concatenate([m.points for m in meshes]),
             point_offsets=offsets, tets=np.concatenate([m.tets for m in meshes]), tet_offsets=tet_offsets)


def _load_meshes(h5, name):
    from .meshing import TetMesh

    g = h5[name]
    points, po, tets, to = g["points"][()], g["point_offsets"][()], g["tets"][()], g["tet_offsets"][()]
    return [TetMesh(points[po[k]:po[k + 1]], tets[to[k]:to[k + 1]]) for k in range(len(po) - 1)]


def _write_checkpoint(rf, world, phase, loop):
    """Writes the whole state into one of two alternating groups; ``complete`` is set last, so a
    kill while writing leaves the other, older checkpoint usable."""
    h5 = rf.h5
    serials = [h5[n].attrs.get("serial", -1) for n in ("checkpoint_0", "checkpoint_1") if n in h5]
    serial = (max(serials) + 1) if serials else 0
    name = f"checkpoint_{serial % 2}"
    rf.delete(name)
    group = h5.create_group(name)
    for key, value in world.state().items():
        group.create_dataset(key, data=np.asarray(value))
    group.attrs["phase"] = phase
    group.attrs["loop"] = json.dumps(loop)
    group.attrs["serial"] = serial
    h5.flush()
    group.attrs["complete"] = True
    h5.flush()


def _last_checkpoint(h5):
    best = None
    for name in ("checkpoint_0", "checkpoint_1"):
        if name in h5 and h5[name].attrs.get("complete", False):
            if best is None or h5[name].attrs["serial"] > h5[best].attrs["serial"]:
                best = name
    if best is None:
        return None
    g = h5[best]
    state = {}
    for key, ds in g.items():
        value = ds[()]
        state[key] = value.item() if np.ndim(value) == 0 else value
    return g.attrs["phase"], json.loads(g.attrs["loop"]), state


# --- the run ----------------------------------------------------------------------------------


class _Quiet:
    """Counts ConvergenceWarnings instead of printing them."""

    def __enter__(self):
        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("ignore", ConvergenceWarning)
        return self

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


def _progress(total, desc, enabled):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="step", dynamic_ncols=True, leave=True, mininterval=1.0)


def deposit(params, rf, meshes, loop=None, state=None, progress=False):
    """Deposits the placed grains (rigid whole grains) until at rest; appends the ``deposition``
    series (step, time, kinetic_energy J, height m) and checkpoints. Returns the deposited meshes
    and a report dict."""
    world, bodies, _ = _deposition_world(params, meshes)
    p0, q0 = world.positions[bodies].copy(), world.orientations[bodies].copy()
    weight = float(world.masses[bodies].sum()) * 9.81
    window = max(1, int(round(params.rest_window / (params.output_every * params.deposition_dt))))
    if loop is None:
        loop = {"rows": 0, "recent": []}  # recent: the rows the rest test looks at
        _write_checkpoint(rf, world, "deposition", loop)
    else:
        world.restore(state)
        rf.truncate("deposition", loop["rows"])
    history = loop["recent"]
    max_steps = int(math.ceil(params.max_deposition_time / params.deposition_dt))
    bar = _progress(max_steps, "deposition", progress)
    if bar is not None:
        bar.update(world.step_count)
    at_rest = False
    with _Quiet():
        while world.step_count < max_steps:
            world.step(params.output_every)
            energy = world.kinetic_energy(bodies)
            height = _sample_height(world, bodies)
            history.append((world.step_count, world.time, energy, height))
            del history[:-window - 1]
            loop["rows"] += 1
            rf.append("deposition", step=world.step_count, time=world.time, kinetic_energy=energy, height=height)
            if bar is not None:
                bar.update(params.output_every)
                bar.set_postfix_str(f"height {100 * height:.1f} cm, E_k {energy:.2e} J", refresh=False)
            if len(history) > window:
                recent = np.array(history)
                rate = abs(recent[-1, 3] - recent[0, 3]) / (recent[-1, 1] - recent[0, 1])
                if recent[:, 2].max() < params.rest_energy * weight * params.max_size and \
                        rate < params.rest_height_rate * params.max_size:
                    at_rest = True
                    break
            if world.step_count % params.checkpoint_every < params.output_every:
                _write_checkpoint(rf, world, "deposition", loop)
    if bar is not None:
        bar.close()
    if not at_rest:
        raise ValueError(f"oedometer deposition: the sample is not at rest after max_deposition_time = "
                         f"{params.max_deposition_time} s (kinetic energy {history[-1][2]:.3g} J); raise it")
    deposited = _rigid_motion(world, bodies, p0, q0, meshes)
    height = _sample_height(world, bodies)
    # Overlap left by the deposition: the deepest contact gap.
    gaps = world.contacts()["gap"]
    report = {"steps": int(world.step_count), "time": float(world.time), "height": height,
              "kinetic_energy": float(history[-1][2]), "deepest_overlap": float(max(0.0, -gaps.min()) if len(gaps) else 0.0)}
    return deposited, report


def _fragments_gsd(world, subgrains):
    f = world.fragments(subgrains)
    return f["size"], f["mass"], len(f["size"])


def run(params, path, *, progress=False, vtk_dir=None, sample=None, resume_from=None):
    """Runs one oedometer test and writes its results file ``path`` (HDF5) and ``<path>.csv``.

    sample: a dict from :func:`prepare_sample` to reuse (one deposition for several cohesions);
    resume_from: internal (use :func:`resume`). Returns a summary dict.

    File layout: root attributes experiment "oedometer", parameters (JSON), grainbreak_version,
    seed (in parameters); ``sample/placed`` (meshes above the box), ``sample/deposited`` (after
    deposition; attributes height, deepest_overlap, weight_check_broken, histogram of subgrain
    counts), series ``deposition`` and ``curves`` (CSV_COLUMNS, one row per output interval),
    ``curves_median`` (running medians of SMOOTHED, written at the end; ``grainbreak plot``
    recomputes them for a killed run), ``gsd/NNNNN`` (fragment size m and mass kg, attributes
    step, strain_v, stress_v_top), ``checkpoint_0|1`` (World.state() and loop counters),
    ``final`` (subgrain vertices and fragment labels; attribute state_sha256).
    """
    t_start = _time.perf_counter()
    if resume_from is None:
        rf = results.ResultsFile(path, EXPERIMENT, params)
        if sample is None:
            sample = prepare_sample(params, rf, progress=progress)
        else:
            _store_sample(rf, sample)
        phase, loop, state = "compression", None, None
    else:
        rf, phase, loop, state = resume_from
        if phase == "deposition":
            placed = _load_meshes(rf.h5, "sample/placed")
            deposited, report = deposit(params, rf, placed, loop, state, progress=progress)
            sample = {"placed": placed, "deposited": deposited, "report": report,
                      "histogram": json.loads(rf.h5["sample/placed"].attrs["histogram"])}
            _store_sample(rf, sample, placed_too=False)
            loop, state = None, None
        else:
            sample = {"deposited": _load_meshes(rf.h5, "sample/deposited")}
    try:
        summary = _compress(params, rf, sample["deposited"], loop, state, progress, vtk_dir, Path(path))
    finally:
        rf.close()
    summary["wall_seconds"] = _time.perf_counter() - t_start
    return summary


def prepare_sample(params, rf=None, progress=False):
    """Generates, meshes, places and deposits the sample; stores it in ``rf`` if given."""
    made = make_sample(params)
    if rf is None:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            with results.ResultsFile(Path(tmp) / "deposition.h5", EXPERIMENT, params) as scratch:
                _store_meshes(scratch, "sample/placed", made["meshes"], {"histogram": json.dumps(made["histogram"])})
                deposited, report = deposit(params, scratch, made["meshes"], progress=progress)
                series = results.read_series(scratch.h5, "deposition")
    else:
        _store_meshes(rf, "sample/placed", made["meshes"], {"histogram": json.dumps(made["histogram"])})
        deposited, report = deposit(params, rf, made["meshes"], progress=progress)
    sample = {"placed": made["meshes"], "deposited": deposited, "report": report, "histogram": made["histogram"]}
    if rf is None:
        sample["deposition"] = series
    else:
        _store_sample(rf, sample, placed_too=False)
    return sample


def load_sample(path):
    """The deposited sample of an oedometer results file, to compress it again (another cohesion,
    other compression settings): the dict :func:`run` takes as ``sample``. gmsh's meshes depend on
    the process (see meshing.mesh_polyhedron), so this is the way to compress one sample twice."""
    with results.open_results(path, EXPERIMENT) as h5:
        if "sample/deposited" not in h5:
            raise ValueError(f"{path}: no deposited sample in this results file (killed during deposition?)")
        attrs = dict(h5["sample/deposited"].attrs)
        report = {k: float(attrs[k]) for k in ("steps", "time", "height", "kinetic_energy", "deepest_overlap")}
        report["steps"] = int(report["steps"])
        return {"placed": _load_meshes(h5, "sample/placed"), "deposited": _load_meshes(h5, "sample/deposited"),
                "report": report, "histogram": {int(k): v for k, v in json.loads(attrs["histogram"]).items()},
                "deposition": results.read_series(h5, "deposition")}


def _store_sample(rf, sample, placed_too=True):
    if placed_too:
        _store_meshes(rf, "sample/placed", sample["placed"], {"histogram": json.dumps(sample["histogram"])})
    if "deposition" not in rf.h5 and "deposition" in sample:
        rf.write("deposition", **sample["deposition"])
    attrs = {k: v for k, v in sample["report"].items()}
    attrs["histogram"] = json.dumps(sample["histogram"])
    _store_meshes(rf, "sample/deposited", sample["deposited"], attrs)
    rf.delete("checkpoint_0")
    rf.delete("checkpoint_1")


def _compress(params, rf, meshes, loop, state, progress, vtk_dir, path):
    from .vtk import VtkSeries

    world, info = _compression_world(params, meshes)
    plate, floor, subgrains = info["plate"], info["floor"], info["subgrains"]
    _drive_plate(world, params, plate)
    lx, ly = params.box
    area = lx * ly
    t = params.plate_thickness
    plate_z0 = info["top"] + 0.5 * t
    height0 = info["top"]  # the floor is at z = 0
    solid = float(world.volumes[subgrains].sum())
    masses = world.masses[subgrains]
    n_points = len(world.bonds()["intact"])
    final = (granulometry.volume_equivalent_diameter(world.volumes[subgrains]), masses)
    initial_gsd = _fragments_gsd(world, subgrains)[:2]
    deposited = rf.h5["sample/deposited"]
    if loop is None:
        # What deposition would have broken: the bonded sample under its own weight.
        before = world.state()
        world.impose_velocity(plate, linear=(0.0, 0.0, 0.0), angular=(0.0, 0.0, 0.0))
        for i in subgrains:
            world.apply_force(int(i), (0.0, 0.0, -9.81 * float(world.masses[i])))
        with _Quiet():
            world.step(params.weight_check_steps)
        broken = int(n_points - world.bonds()["intact"].sum())
        world.restore(before)
        deposited.attrs["weight_check_broken"] = broken
        deposited.attrs["weight_check_steps"] = params.weight_check_steps
        deposited.attrs["bond_points"] = n_points
        deposited.attrs["solid_volume"] = solid
        deposited.attrs["void_ratio"] = void_ratio(lx, ly, height0, solid)
        loop = {"rows": 0, "gsd": 0, "vtk_times": [], "intact": n_points, "stress_last": 0.0}
        _write_checkpoint(rf, world, "compression", loop)
    else:
        world.restore(state)
        rf.truncate("curves", loop["rows"])
        for name in list(rf.h5.get("gsd", {}).keys()):
            if int(name) >= loop["gsd"]:
                rf.delete(f"gsd/{name}")
        for name in ("curves_median", "final"):
            rf.delete(name)
    vtk = None
    if params.vtk_every and vtk_dir is not None:
        vtk = VtkSeries(vtk_dir, "oedometer")
        vtk.resume(loop["vtk_times"])
        if not loop["vtk_times"]:
            vtk.write(world)
            loop["vtk_times"] = vtk.times
    # The bar's length: the steps to max_strain at the plate's largest speed (a lower bound).
    total = int(math.ceil(params.max_strain * height0 / (params.plate_speed * params.dt)))
    bar = _progress(total, f"compression c={params.cohesion:.0e} Pa", progress)
    if bar is not None:
        bar.update(world.step_count)
    wall = _time.perf_counter()
    done = False
    stress_top = 0.0
    with _Quiet():
        while not done:
            top = bottom = sweeps = error = 0.0
            unconverged = 0
            for _ in range(params.output_every):
                _drive_plate(world, params, plate, loop["stress_last"])
                world.step()
                loop["stress_last"] = world.reaction(plate)[2] / area
                s = world.solver_stats
                sweeps += s["iterations"]
                unconverged += not s["converged"]
                error = max(error, s["error"])
                top += world.reaction(plate)[2]
                bottom -= world.reaction(floor)[2]
            n = params.output_every
            stress_top, stress_bottom = top / (n * area), bottom / (n * area)
            z = world.positions[plate][2]
            height = z - 0.5 * t
            strain = (height0 - height) / height0
            intact = int(world.bonds()["intact"].sum())
            sizes, gmass, count = _fragments_gsd(world, subgrains)
            br = granulometry.breakage_ratio(initial_gsd, (sizes, gmass), final).ratio
            brf = (granulometry.breakage_ratio(initial_gsd, (sizes, gmass), fractal_dimension=params.fractal_dimension,
                                               d_min=float(final[0].min())).ratio
                   if params.fractal_dimension is not None else math.nan)
            row = dict(step=world.step_count, time=world.time, strain_v=strain, stress_v_top=stress_top,
                       stress_v_bottom=stress_bottom, void_ratio=void_ratio(lx, ly, height, solid),
                       bonds_remaining=intact / n_points if n_points else 1.0, fragments=count, breakage_ratio=br,
                       breakage_ratio_fractal=brf, displacement=plate_z0 - z, height=height,
                       stress_applied=applied_stress(params, world.time) if params.control != "strain"
                       else math.nan, sweeps=sweeps / n, unconverged=unconverged, solver_error=error, contacts=s["contacts"],
                       bond_points=s["bond_points"])
            if intact > loop["intact"]:
                raise RuntimeError(f"oedometer: intact bond points grew from {loop['intact']} to {intact}")
            loop["intact"] = intact
            rf.append("curves", **row)
            loop["rows"] += 1
            if loop["rows"] % params.gsd_every == 0:
                rf.write(f"gsd/{loop['gsd']:05d}", attrs={"step": world.step_count, "strain_v": strain,
                                                          "stress_v_top": stress_top}, size=sizes, mass=gmass)
                loop["gsd"] += 1
            if vtk is not None and loop["rows"] % params.vtk_every == 0:
                vtk.write(world)
                loop["vtk_times"] = vtk.times
            done = strain >= params.max_strain or stress_top >= params.max_stress
            if bar is not None:
                ms = 1e3 * (_time.perf_counter() - wall) / n
                wall = _time.perf_counter()
                bar.update(n)
                bar.set_postfix_str(f"sigma_v {stress_top / 1e3:.3g} kPa, strain {strain:.3f}, "
                                    f"{ms:.0f} ms/step, {sweeps / n:.0f} sweeps", refresh=False)
            if not done and world.step_count % params.checkpoint_every < n:
                _write_checkpoint(rf, world, "compression", loop)
    if bar is not None:
        bar.close()
    # The final snapshot, the smoothed curves, the CSV.
    if loop["rows"] % params.gsd_every != 0:
        rf.write(f"gsd/{loop['gsd']:05d}", attrs={"step": world.step_count, "strain_v": strain,
                                                  "stress_v_top": stress_top}, size=sizes, mass=gmass)
    rf.write("gsd_final_state", size=final[0], mass=final[1])
    rf.write("gsd_initial", size=initial_gsd[0], mass=initial_gsd[1])
    digest = state_hash(world)
    rf.write("final", attrs={"state_sha256": digest, "steps": world.step_count},
             tet_vertices=np.stack([world.body_vertices(int(i)) for i in subgrains]),
             fragment=world.fragment_labels()[subgrains])
    curves = results.read_series(rf.h5, "curves")
    rf.write("curves_median", attrs={"window": params.median_window},
             **{k: granulometry.running_median(np.nan_to_num(curves[k]), params.median_window) for k in SMOOTHED})
    write_csv(curves, path.with_suffix(".csv"), params.median_window)
    rf.h5.attrs["completed"] = True
    rf.flush()
    last = {k: float(v[-1]) for k, v in curves.items()}
    return {"path": str(path), "state_sha256": digest, "steps": int(world.step_count), "rows": loop["rows"],
            "final": last, "height0": height0, "solid_volume": solid, "bond_points": n_points,
            "weight_check_broken": int(deposited.attrs["weight_check_broken"])}


def write_csv(curves, path, window):
    """The curves CSV: CSV_COLUMNS, then ``<name>_median`` for the smoothed columns."""
    columns = [curves[c] for c in CSV_COLUMNS]
    names = list(CSV_COLUMNS)
    for c in SMOOTHED:
        columns.append(granulometry.running_median(np.nan_to_num(curves[c]), window))
        names.append(c + "_median")
    table = np.column_stack(columns)
    np.savetxt(path, table, delimiter=",", header=",".join(names), comments="", fmt="%.10g")
    return path


def read_curves(path):
    """(parameters, curves dict) of an oedometer results file (ValueError if it is not one)."""
    with results.open_results(path, EXPERIMENT) as h5:
        if "curves" not in h5:
            raise ValueError(f"{path}: an oedometer results file without curves (killed before compressing)")
        return json.loads(h5.attrs["parameters"]), results.read_series(h5, "curves")


def parameters_from_file(path):
    """The OedometerParameters stored in a results file."""
    stored = results.read_parameters(path)
    names = {f.name for f in dataclasses.fields(OedometerParameters)}
    return OedometerParameters(**{k: v for k, v in stored.items() if k in names})


def resume(path, *, progress=False, vtk_dir=None):
    """Continues the run of results file ``path`` from its last checkpoint (bit-identical to an
    uninterrupted run). A file with no checkpoint yet is run again from its parameters."""
    path = Path(path)
    with results.open_results(path, EXPERIMENT):
        pass
    params = parameters_from_file(path)
    rf = results.ResultsFile(path, EXPERIMENT, mode="a")
    found = _last_checkpoint(rf.h5)
    if found is None or (found[0] == "deposition" and "sample/placed" not in rf.h5):
        rf.close()
        return run(params, path, progress=progress, vtk_dir=vtk_dir)
    if rf.h5.attrs.get("completed", False):
        rf.close()
        raise ValueError(f"{path}: this run is complete; nothing to resume")
    phase, loop, state = found
    return run(params, path, progress=progress, vtk_dir=vtk_dir, resume_from=(rf, phase, loop, state))


#: Meaning and unit of every parameter (the command line's --help).
HELP = {
    "n_grains": "number of grains (paper: 855)",
    "max_size": "largest grain dimension 2 r_max, m (paper: 0.04)",
    "elongation": "grain elongation r_max / r_min, >= 1 (paper: 1)",
    "vertex_range": "vertices per grain, low high (paper: 8 14)",
    "subgrain_range": "target tetrahedra per grain, low high (paper: 8 12; gmsh reaches the closest it can)",
    "box": "inner section of the box Lx Ly, m (paper: 0.30 0.30)",
    "seed": "random seed of the grains and their placement",
    "density": "subgrain density, kg/m^3 (not in the paper: 2600, rock)",
    "friction": "Coulomb friction between subgrains (contacts and broken bonds) (not in the paper: 0.5)",
    "plate_friction": "friction grain-floor and grain-top plate (not in the paper: 0.5)",
    "wall_friction": "friction grain-side walls (0: an ideal lubricated oedometer)",
    "cell_factor": "placement lattice cell side / max_size, > 1",
    "max_layers": "most layers of the placement lattice (more grains than fit: an error)",
    "deposition_dt": "time step of the deposition, s",
    "deposition_tolerance": "NLGS tolerance of the deposition",
    "deposition_max_iterations": "NLGS sweep limit per step of the deposition",
    "deposition_criterion": "NLGS stopping criterion of the deposition: siconos (the default here, not the World's) "
                            "or velocity (World(criterion=...))",
    "deposition_polish": "the World's stick polish in the deposition (default: off, not the World's default)",
    "rest_energy": "at rest when the kinetic energy < this x weight x max_size ...",
    "rest_height_rate": "... and the sample height changes by < this x max_size per s ...",
    "rest_window": "... over this window, s",
    "max_deposition_time": "deposition gives up after this simulated time, s",
    "weight_check_steps": "steps of the check of what the sample's own weight breaks",
    "cohesion": "intra-granular cohesion c_n = c_t, Pa (paper: 1e3, 1e5, 1e7)",
    "control": "compression control: strain (imposed plate speed), stress (load ramp through a servo on the last "
               "step's reaction) or stress_implicit (the same servo solved inside the step: a plate of mass "
               "sigma(t) A dt / plate_speed under the force sigma(t) A)",
    "plate_speed": "top plate speed (strain control) or its largest speed (stress control's servo), m/s",
    "stress_start": "stress control: load at the start of the ramp, Pa",
    "stress_decade_time": "stress control: simulated time per decade of load, s",
    "plate_thickness": "top plate thickness, m",
    "plate_density": "top plate density, kg/m^3 (its velocity is imposed: no effect on the motion)",
    "max_strain": "stop at this vertical strain",
    "max_stress": "stop at this vertical stress (top plate), Pa",
    "dt": "time step of the compression, s",
    "tolerance": "NLGS tolerance (MODEL.md §6)",
    "max_iterations": "NLGS sweep limit per step",
    "breaking": "bond breaking rule of the World (default: the World's)",
    "criterion": "NLGS stopping criterion: siconos (Siconos' normalised error, the default here, not the World's) "
                 "or velocity (every point's velocity residual <= tolerance x reference_speed)",
    "polish": "the World's stick polish in the compression (default: off, not the World's default)",
    "subgrain_mass": "compression: exact (each subgrain's own mass) or equal (every subgrain of a grain given the "
                     "grain's mean subgrain mass, inertia scaled with it: a conditioning experiment)",
    "reference_speed": "velocity criterion's reference speed V, m/s (default: plate_speed)",
    "threads": "threads of each step's contact detection and assembly (0: every core; every count gives the "
               "same bits; default 1)",
    "solver_method": "nlgs (sweeps, the default) or hybrid (NLGS + semismooth Newton; measured 20 CPU s per "
                     "loaded quick step: docs/design.md, Oedometer)",
    "young_modulus": "Young's modulus of elastic-brittle bonds, Pa (default: rigid bonds, the paper's model)",
    "rigid_fragments": "solve each intact grain as one rigid body, its bonds from a per-grain problem "
                       "(World(..., rigid_fragments=True); default: the coupled step)",
    "output_every": "steps per output row (stresses are averaged over it)",
    "gsd_every": "output rows per grain size distribution snapshot",
    "vtk_every": "output rows per VTK frame (0: none)",
    "checkpoint_every": "steps per checkpoint",
    "median_window": "running median window, output rows (odd)",
    "fractal_dimension": "fractal dimension D of Einav's fractal final state (extra B_r column)",
}
