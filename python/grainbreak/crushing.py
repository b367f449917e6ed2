"""Single-grain crushing (paper §3, Fig. 3; MODEL.md §7): the breakage force of a grain between plates.

**Protocol** (:func:`crush`). The grain (a TetMesh in world coordinates) is used where it is. A
fixed lower plate has its top face at the mesh's lowest z; an upper plate, free along z only
(x, y and rotations locked), has its bottom face at the highest z; both are centred on the mesh's
x-y centre (middle of its bounding box), 3 x the grain's diameter d wide and 2 cm thick by default.
The upper plate is pushed down by F(t) = load_rate x t (the paper's "increasing downward vertical
load"; over step k, t = k dt), plus a force cancelling its weight when ``compensate_plate_weight``
(LMGC90's protocol of issue #8). Every pair (plate-grain, subgrain-subgrain, broken bond points)
has the Coulomb coefficient ``friction``; bonds have c_n = c_t = cohesion.

**Breakage force: a strength, not an impact.** A force-driven plate above a grain that tips or
partly fails falls freely and hits it, and the plate's reaction then peaks at an impact force
that has nothing to do with the grain's strength (issue #8: 427 N with 0.76 N applied). So the
breakage force is the **quasi-static load the grain carried when it first split** into >= 2
fragments (connected sets of subgrains over intact bond points): the applied load F of the split
step, plus the plate's weight when that is not compensated (the force the plate puts on the grain
while it is at rest on it). The raw peak of the reaction up to the split is reported too
(``peak_reaction``), for comparison with the paper's definition ("the grain's reaction on the upper
plate increases and reaches a peak value").

**Failure of a large grain** (``failure_fraction``). The first split is the failure of a grain of
a few subgrains, but for a grain of a thousand it is a chip of a corner (issue #10, docs/design.md,
Studies). With ``failure_fraction`` = f the grain has failed, and "the split" above is, the first
step at which its largest fragment holds less than f of its mass (subgrain masses); the run goes on
through earlier chips. A criterion on a fraction of the grain's mass is the same at every size,
where the first split is not. ``first_split_load`` (the load at the first split, whatever f) and
``largest_fragment`` (its mass fraction at the end) are reported either way.

**Quasi-static bound** (``dynamic``). A run is flagged dynamic when, at any step before the split,
the kinetic energy of the upper plate and the grain exceeds QUASI_STATIC_FALL (1 %) x F_ref x d,
with F_ref = the force on the grain (as above) + the grain's weight: the energy the plate gains by
falling freely through 1 % of the grain's size under that force. Rigid subgrains and rigid bonds do
not move at all while the grain holds, so a quasi-static run has (numerically) zero kinetic energy
until points break; the bound catches grains that tip, or partly fail and let the plate fall, before
they split. Dynamic runs keep their number (the load at the split is still the load the grain
carried) but are flagged, counted in the study's table and drawn apart in the figure.

**Censored runs.** A grain that has not split after ``max_steps`` is censored: ``force`` is NaN,
``censored`` True, and ``held_load`` is the largest load it carried. It is never a breakage force.

**Defaults** (docs/design.md, Crushing, says why and what is measured): load rate
RATE_COEFFICIENT x c x (d / 4 cm)^2 N/s with c in Pa, i.e. LMGC90's 0.015 c N/s for the paper's
4 cm grains; tolerance DEFAULT_TOLERANCE = 1e-6 (at 1e-4 the rigid-bond result is not converged,
issue #8 and benchmarks/crushing_robustness.py); plate density PLATE_DENSITY; max_steps lets the
load reach MAX_LOAD_FACTOR x c d^2 plus the grain's weight; each step's solve starts from the last
step's impulses scaled by the ratio of the force on the grain to come to the last one's
(WARM_START "scaled": under the linear ramp a static grain's impulses grow with that force, so
the guess is already the new solution where the distribution does not change) and stops after
MAX_ITERATIONS sweeps (the steps that reach it sit at NLGS's floor, about 1.05 x the tolerance;
counted in ``unconverged_steps``, the largest error in ``worst_error``); each step's rows are
solved in a seeded random order (``row_order_seed`` ROW_ORDER_SEED; World.row_order_seed: a
permutation drawn from (seed, step), the same on every platform, so a rerun is the same bit for
bit): NLGS stalls at the sweep cap far less often in that order than in the assembly order, which
made the 75 crushes of the paper preset 2.4 x cheaper in CPU at the same tolerance and cap, with
medians within their noise (docs/design.md, Crushing); ``row_order_seed=None`` gives the assembly
order.

**Study** (:class:`CrushingStudy`, :func:`study`, :func:`run_study`; CLI ``grainbreak crush``): grains
of the paper's generator meshed with gmsh in the calling process (workers get the meshes, which
are then stored with the results), each set on its most stable hull face
(:func:`rest_on_stable_face`), crushed at each cohesion in a process pool; results bit-identical
whatever the number of workers. Written as they come: an HDF5 results file (results.py), runs.csv,
then summary.csv and the Fig. 3 PNG.
"""
from __future__ import annotations

import concurrent.futures
import csv
import dataclasses
import math
import multiprocessing
import numbers
import os
import time
from pathlib import Path

import numpy as np

from .grains import diameter as _diameter
from .world import CRITERIA

__all__ = ["CrushResult", "crush", "default_load_rate", "largest_fragment_fraction", "rest_on_stable_face", "CrushingStudy", "StudyTable",
           "study", "run_study", "read_grains", "read_table", "plot_figure", "PRESETS", "PAPER_VALUES", "LMGC90_MEDIANS", "RATE_COEFFICIENT",
           "LMGC90_RATE_COEFFICIENT", "DEFAULT_TOLERANCE", "PLATE_DENSITY", "MAX_LOAD_FACTOR", "QUASI_STATIC_FALL",
           "ROW_ORDER_SEED"]

#: LMGC90's load rate in issue #8: 0.015 x c N/s (c in Pa), i.e. m^2/s, for the 4 cm grains.
LMGC90_RATE_COEFFICIENT = 0.015
#: Default load rate: RATE_COEFFICIENT x c x (d / REFERENCE_SIZE)^2 N/s (c in Pa, d the grain's diameter).
#: Halving it moves each grain's force by a median over the 15 grains of 23-36 % (per cohesion)
#: with rigid bonds in the default shuffled row order (16-32 % in the assembly order on earlier
#: meshes; docs/design.md, Crushing): not the <= 10 % sought, and no more than other changes of the
#: solver's path (the row-order seeds, the sweep cap, the warm start) do at the same rate.
RATE_COEFFICIENT = 0.015
REFERENCE_SIZE = 0.04
#: Default density of the upper plate (kg/m^3): a 12 x 12 x 2 cm plate of 2.9 g, about one subgrain's
#: mass. Quasi-statically the plate's mass does not matter (its weight is compensated), but a plate
#: 20 x heavier than the grain (2700 kg/m^3) slows NLGS by the mass ratio (docs/design.md, Crushing).
PLATE_DENSITY = 10.0
#: Default NLGS tolerance of a crush (MODEL.md §6 error).
DEFAULT_TOLERANCE = 1e-6
#: Stopping criterion of a crush's NLGS solves (MODEL.md §6): Siconos' normalised error, with which
#: DEFAULT_TOLERANCE was calibrated and Fig. 3 produced; named here because the World's default is now
#: the velocity criterion (docs/design.md, Stillness).
CRITERION = "siconos"
#: The World's stick polish in a crush: off, as Fig. 3 was produced (a bonded grain's rows make it not
#: applicable while a bond point is active; the World's default is on).
POLISH = False
#: Default max_steps: enough for the load to reach MAX_LOAD_FACTOR x c d^2 (+ the grain's weight).
MAX_LOAD_FACTOR = 20.0
#: Kinetic energy bound of a quasi-static run, as a fraction of F_ref x d (see the module docstring).
QUASI_STATIC_FALL = 0.01
#: Steps between two kinetic-energy checks (a free fall of the plate lasts hundreds of steps).
KINETIC_CHECK_EVERY = 10
#: Warm starts of a crush (crush's warm_start) and the default.
WARM_STARTS = ("scaled", "previous")
WARM_START = "scaled"
#: Sweep limit of a crush's NLGS solves (unconverged steps are counted, not warned). A step that
#: reaches it has stalled near 1.05 x the tolerance (measured: the error after 100, 300, 1000, 2000
#: and 5000 sweeps was the same to 2 %); 5000 instead cost 2 x the CPU (docs/design.md, Crushing).
MAX_ITERATIONS = 500
#: Default row order of a crush's solves: each step's rows in the random order World.row_order_seed
#: draws from (this seed, the step); None would be the assembly order. The study draws one seed per
#: run from (its seed, grain, cohesion) instead (CrushingStudy.shuffle_rows).
ROW_ORDER_SEED = 0

#: Which impulses of a crush's rigid bonds the breaking rule reads (World(..., bond_impulses=...)):
#: "solver" (NLGS's, path-dependent on a hyperstatic grain) or "least_norm" (docs/design.md, Bonds).
BOND_IMPULSES_RULES = ("solver", "least_norm")
BOND_IMPULSES = "solver"

#: The paper's two quoted breakage forces (§3 text: "increases from 13N to 1500N"), N by cohesion in Pa.
PAPER_VALUES = {1e3: 13.0, 1e7: 1500.0}
#: LMGC90 itself on the same protocol (issue #8): median breakage force, N by cohesion in Pa.
LMGC90_MEDIANS = {1e3: 0.08, 1e4: 41.0, 1e5: 593.0, 1e6: 5125.0, 1e7: 32534.0}

_TRACE_COLUMNS = ("step", "time", "load", "upper", "lower", "displacement", "kinetic", "largest", "error", "sweeps")


def _solver_settings(criterion, polish):
    """ValueError naming the parameter unless criterion is a World's and polish a bool."""
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    if not isinstance(polish, (bool, np.bool_)):
        raise ValueError(f"polish must be True or False, got {polish!r}")


def _positive(name, value, allow_none=False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _failure_fraction(value):
    """crush's failure_fraction: None, or a number in (0, 1] (a ValueError otherwise)."""
    if value is not None and not 0 < _positive("failure_fraction", value) <= 1:
        raise ValueError(f"failure_fraction must be None or in (0, 1], got {value!r}")


def _bond_impulses(value):
    """crush's bond_impulses: one of BOND_IMPULSES_RULES (a ValueError otherwise)."""
    if value not in BOND_IMPULSES_RULES:
        raise ValueError(f"bond_impulses must be one of {BOND_IMPULSES_RULES}, got {value!r}")


def _vector3(name, value, positive=False):
    try:
        v = np.asarray(value, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers, got {value!r}") from None
    if not np.isfinite(v).all() or (positive and not (v > 0).all()):
        raise ValueError(f"{name} must be 3 finite numbers{' > 0' if positive else ''}, got {value!r}")
    return v


def _check_mesh(mesh, what="mesh"):
    from .meshing import TetMesh

    if not isinstance(mesh, TetMesh):
        raise ValueError(f"{what}: expected a grainbreak.meshing.TetMesh, got {type(mesh).__name__}")
    return mesh


def default_load_rate(mesh, cohesion):
    """The default load rate (N/s) for a grain: RATE_COEFFICIENT x cohesion x (d / 4 cm)^2, d the
    mesh's diameter (m), cohesion in Pa. Proportional to the cohesion, so that the equations of a
    crush without gravity are the same at every cohesion up to a scale of the forces."""
    d = _diameter(_check_mesh(mesh).points)
    return RATE_COEFFICIENT * _positive("cohesion", cohesion) * (d / REFERENCE_SIZE) ** 2


@dataclasses.dataclass
class CrushResult:
    """One crush. Forces in N (compressive, > 0), lengths in m, times in s.

    force: the breakage force (NaN when censored); applied_at_split: F at the split step (NaN when
    censored); held_load: the largest force the grain carried without splitting; peak_reaction:
    largest upward reaction on the upper plate up to the split (or the end); split_step (-1 when
    censored), steps run; fragments of the grain and broken_fraction of its bond points at the
    end; unconverged_steps: steps that hit the sweep limit, worst_error: the largest solver error
    (MODEL.md §6) of any step, relative like the tolerance; dynamic: the quasi-static bound was
    exceeded before the split (max_kinetic_ratio: the largest KE / (F_ref d) seen); censored;
    load_rate (N/s); seconds (wall) and cpu_seconds of the run; sweeps (total NLGS sweeps).
    first_split_load: the force on the grain at its first split into >= 2 fragments (NaN if none;
    the breakage force when failure_fraction is None); largest_fragment: the largest fragment's
    fraction of the grain's mass at the end (1 if whole). least_norm_unsolved: steps whose
    least-norm bond impulses did not converge, so that the solver's were read (bond_impulses).
    trace: every ``trace_every`` steps and at every step where the grain's fragments changed,
    columns step, time, load (F), upper (upward reaction on the upper plate), lower (downward
    reaction on the lower plate), displacement (the upper plate's drop), kinetic (KE of the plate
    and grain, J), largest (the largest fragment's mass fraction), error and sweeps (the step's
    NLGS error, MODEL.md §6, and sweeps: a step is converged where error <= the tolerance).
    """

    force: float
    applied_at_split: float
    held_load: float
    peak_reaction: float
    split_step: int
    steps: int
    fragments: int
    broken_fraction: float
    unconverged_steps: int
    worst_error: float
    dynamic: bool
    max_kinetic_ratio: float
    censored: bool
    load_rate: float
    seconds: float
    cpu_seconds: float
    sweeps: int
    first_split_load: float = math.nan
    largest_fragment: float = 1.0
    least_norm_unsolved: int = 0
    trace: dict = dataclasses.field(repr=False, default_factory=dict)

    def to_dict(self):
        """Plain dict of every field (trace: dict of numpy arrays)."""
        return dataclasses.asdict(self)


def crush(mesh, cohesion, load_rate=None, *, dt=2e-5, density=2700.0, friction=0.5, plate_half_extents=None,
          plate_density=PLATE_DENSITY, compensate_plate_weight=True, gravity=(0.0, 0.0, -9.81), tolerance=None,
          failure_fraction=None,
          max_steps=None, breaking="status", trace_every=20, row_order_seed=ROW_ORDER_SEED, young_modulus=None,
          max_iterations=MAX_ITERATIONS, max_load_factor=MAX_LOAD_FACTOR, warm_start=WARM_START,
          rigid_fragments=False, bond_impulses=BOND_IMPULSES, criterion=CRITERION, polish=POLISH):
    """Crushes a grain between two plates (module docstring: protocol, breakage force, bounds).

    mesh: TetMesh in world coordinates (m), used where it is. cohesion: c_n = c_t (Pa).
    load_rate: dF/dt (N/s), default default_load_rate(mesh, cohesion). dt: step (s).
    density: the subgrains' (kg/m^3). friction: Coulomb coefficient of every pair.
    plate_half_extents: (3,) m, default (1.5 d, 1.5 d, 0.01). plate_density (kg/m^3).
    compensate_plate_weight: push the plate up by its weight. gravity (m/s^2).
    tolerance: NLGS tolerance, default DEFAULT_TOLERANCE. max_steps: default enough to reach
    max_load_factor x c d^2 plus the grain's weight. breaking: the bond rule, "status" (LMGC90's,
    the default) or "motion". trace_every: steps between trace rows. row_order_seed: an integer
    >= 0 (default ROW_ORDER_SEED): solve each step's rows in the random order World.row_order_seed
    draws from (seed, step), deterministic (the same seed gives the same run bit for bit); None:
    in assembly order (the fixed order of earlier versions). young_modulus: Pa,
    elastic-brittle bonds (World.add_grain) instead of rigid ones, when the World offers them.
    failure_fraction: None (the grain fails at its first split) or f in (0, 1]: it fails when its
    largest fragment holds less than f of its mass (module docstring).
    warm_start: how each step's solve starts from the last step's impulses (WARM_STARTS):
    "scaled" (the default) multiplies them by the ratio of the force on the grain to come to the
    last one's (World.warm_start_scale), "previous" takes them as they are.
    rigid_fragments: the World's rigid-fragment step (an intact grain solved as one rigid body, its
    bonds by a per-grain problem: docs/design.md, Rigid fragments); default False, the coupled step.
    bond_impulses: which impulses of the rigid bonds the breaking rule reads (BOND_IMPULSES_RULES,
    World(..., bond_impulses=...)): "solver" (NLGS's) or "least_norm" (the unique least-norm ones
    with the step's velocities: docs/design.md, Bonds); default BOND_IMPULSES.
    criterion, polish: the World's stopping criterion ("siconos" or "velocity") and stick polish
    (defaults CRITERION and POLISH: Siconos' error, no polish, the settings of Fig. 3).
    Returns a :class:`CrushResult`.
    """
    from .scenes import grain_crushing

    mesh = _check_mesh(mesh)
    cohesion = _positive("cohesion", cohesion)
    d = _diameter(mesh.points)
    load_rate = default_load_rate(mesh, cohesion) if load_rate is None else _positive("load_rate", load_rate)
    dt = _positive("dt", dt)
    density = _positive("density", density)
    plate_density = _positive("plate_density", plate_density)
    if isinstance(friction, bool) or not isinstance(friction, numbers.Real) or not (0 <= friction < math.inf):
        raise ValueError(f"friction must be a finite number >= 0, got {friction!r}")
    half = (np.array([1.5 * d, 1.5 * d, 0.01]) if plate_half_extents is None
            else _vector3("plate_half_extents", plate_half_extents, positive=True))
    g = _vector3("gravity", gravity)
    tolerance = DEFAULT_TOLERANCE if tolerance is None else _positive("tolerance", tolerance)
    if breaking not in ("status", "motion"):
        raise ValueError(f"breaking must be 'status' or 'motion', got {breaking!r}")
    _failure_fraction(failure_fraction)
    _bond_impulses(bond_impulses)
    if isinstance(trace_every, bool) or not isinstance(trace_every, numbers.Integral) or trace_every < 1:
        raise ValueError(f"trace_every must be an integer >= 1, got {trace_every!r}")
    grain_weight = density * mesh.volume * float(np.linalg.norm(g))
    if max_steps is None:
        max_load_factor = _positive("max_load_factor", max_load_factor)
        max_steps = int(math.ceil((max_load_factor * cohesion * d * d + grain_weight) / (load_rate * dt)))
    elif isinstance(max_steps, bool) or not isinstance(max_steps, numbers.Integral) or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")

    if young_modulus is not None:
        young_modulus = _positive("young_modulus", young_modulus)
    if warm_start not in WARM_STARTS:
        raise ValueError(f"warm_start must be one of {WARM_STARTS}, got {warm_start!r}")
    _solver_settings(criterion, polish)
    world, grain, lower, upper = grain_crushing(
        mesh, cohesion, dt=dt, density=density, friction=friction, plate_half_extents=half, plate_density=plate_density,
        gravity=tuple(g), tolerance=tolerance, max_iterations=max_iterations, breaking=breaking,
        row_order_seed=row_order_seed, young_modulus=young_modulus, rigid_fragments=bool(rigid_fragments),
        bond_impulses=bond_impulses, criterion=criterion, polish=bool(polish))
    scaled = warm_start == "scaled"
    plate_weight = float(world.masses[upper]) * -g[2]
    compensation = plate_weight if compensate_plate_weight else 0.0
    carried_extra = 0.0 if compensate_plate_weight else plate_weight  # on the grain besides F

    bodies = np.r_[upper, grain]
    kinetic_bodies = [int(b) for b in bodies]
    masses = np.asarray(world.masses)[grain]
    largest, first_split_load = 1.0, math.nan
    z0 = float(world.positions[upper][2])
    n_points = len(world.bonds()["intact"])

    trace = {k: [] for k in _TRACE_COLUMNS}
    peak = held = 0.0
    split_step, applied_at_split = -1, math.nan
    unconverged = sweeps = least_norm_unsolved = 0
    worst_error = 0.0
    max_ratio = 0.0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    steps = 0
    carried = carried_extra + grain_weight  # on the grain besides F (the lower plate carries it)
    k = 0
    while k < max_steps:
        # The steps up to the next one that Python looks at (a kinetic-energy check, a trace row,
        # the last step) run in C++ (World.step_ramp), which stops early after a step where bond
        # points broke: the same steps, forces and warm starts as one world.step() per step.
        end = min(max_steps, (k // KINETIC_CHECK_EVERY + 1) * KINETIC_CHECK_EVERY, (k // trace_every + 1) * trace_every)
        block = world.step_ramp(upper, load_rate, k + 1, end, offset=(0.0, 0.0, compensation), carried=carried,
                                scale_warm_start=scaled, kinetic_bodies=kinetic_bodies)
        if block["last_step"] > k + 1:  # the steps before the block's last one held
            held = load_rate * (block["last_step"] - 1) * dt + carried_extra
        k = steps = block["last_step"]
        load = load_rate * k * dt
        unconverged += block["unconverged"]
        least_norm_unsolved += block["least_norm_unsolved"]
        worst_error = max(worst_error, block["worst_error"])
        sweeps += block["sweeps"]
        peak = max(peak, block["peak_reaction"])
        changed = False
        if block["broken_points"] > 0:  # fragments change only when bond points break
            labels = world.fragment_labels()[grain]
            fraction = largest_fragment_fraction(labels, masses)
            changed, largest = fraction != largest, fraction
            if math.isnan(first_split_load) and len(np.unique(labels)) >= 2:
                first_split_load = load + carried_extra
        split = not math.isnan(first_split_load) and (failure_fraction is None or largest < failure_fraction)
        kinetic = None  # world.kinetic_energy(bodies) of this step, once evaluated
        if not split and k % KINETIC_CHECK_EVERY == 0:
            f_ref = load + carried_extra + grain_weight
            # The exact (numpy) energy only where its bound could raise the largest ratio: the max is
            # the same as evaluating it at every check.
            if block["kinetic_bound"] / (f_ref * d) > max_ratio:
                kinetic = world.kinetic_energy(bodies)
                max_ratio = max(max_ratio, kinetic / (f_ref * d))
        if split or changed or k % trace_every == 0:
            trace["step"].append(k)
            trace["time"].append(world.time)
            trace["load"].append(load)
            trace["upper"].append(float(world.reaction(upper)[2]))
            trace["lower"].append(-float(world.reaction(lower)[2]))
            trace["displacement"].append(z0 - float(world.positions[upper][2]))
            trace["kinetic"].append(world.kinetic_energy(bodies) if kinetic is None else kinetic)
            trace["largest"].append(largest)
            stats = world.solver_stats  # of step k, the block's last
            trace["error"].append(stats["error"])
            trace["sweeps"].append(stats["iterations"])
        if split:
            split_step, applied_at_split = k, load
            break
        held = load + carried_extra
    intact = world.bonds()["intact"]
    censored = split_step < 0
    return CrushResult(
        force=math.nan if censored else applied_at_split + carried_extra,
        applied_at_split=applied_at_split, held_load=held, peak_reaction=peak, split_step=split_step, steps=steps,
        fragments=len(np.unique(world.fragment_labels()[grain])),
        broken_fraction=float(1.0 - intact.mean()) if n_points else 0.0, unconverged_steps=unconverged,
        worst_error=worst_error,
        dynamic=bool(max_ratio > QUASI_STATIC_FALL), max_kinetic_ratio=max_ratio, censored=censored,
        load_rate=load_rate, seconds=time.perf_counter() - wall0, cpu_seconds=time.process_time() - cpu0,
        sweeps=sweeps, first_split_load=first_split_load, largest_fragment=largest,
        least_norm_unsolved=least_norm_unsolved, trace={k: np.asarray(v, dtype=np.int64 if k in ("step", "sweeps") else float) for k, v in trace.items()})


def largest_fragment_fraction(labels, masses):
    """The largest fragment's fraction of the total mass: labels (#S) the fragment of each subgrain,
    masses (#S) their masses."""
    _, fragment = np.unique(np.asarray(labels), return_inverse=True)
    masses = np.asarray(masses, dtype=float)
    return float(np.bincount(fragment.ravel(), weights=masses).max() / masses.sum())


def rest_on_stable_face(mesh):
    """The grain set on its most stable hull face, as on a press: a rotated copy of the TetMesh.

    The most stable face is the one whose support polygon contains the projection of the centre
    of mass (of the uniform mesh) with the largest margin (distance to the polygon's nearest edge).
    The grain is turned so that face looks down (outward normal -z), its centre of mass at
    x = y = 0 and its lowest point at z = 0.
    """
    from . import _core
    from .meshing import TetMesh, mesh_mass_properties

    mesh = _check_mesh(mesh)
    _, centre, _ = mesh_mass_properties(mesh)
    shape = _core.convex_shape(np.ascontiguousarray(mesh.points), "grain")
    vertices, best, best_margin = shape["vertices"], None, -math.inf
    for face, n, offset in zip(shape["faces"], shape["normals"], shape["offsets"]):
        p = centre - (n @ centre - offset) * n  # the centre of mass projected on the face's plane
        polygon = vertices[np.asarray(face)]
        edges = np.roll(polygon, -1, axis=0) - polygon
        inward = np.cross(n, edges)  # CCW seen from outside: the inside is to the left
        margin = float(np.min(((p - polygon) * inward).sum(axis=1) / np.linalg.norm(inward, axis=1)))
        if margin > best_margin:
            best, best_margin = n, margin
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(best, down)
    s, c = np.linalg.norm(axis), float(best @ down)
    if s < 1e-12:
        rotation = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = axis / s
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rotation = np.eye(3) + s * kx + (1 - c) * kx @ kx
    points = (mesh.points - centre) @ rotation.T
    points[:, 2] -= points[:, 2].min()
    return TetMesh(points, mesh.tets)


# ---------------------------------------------------------------------------------------------
# The study: Fig. 3


@dataclasses.dataclass(frozen=True)
class CrushingStudy:
    """Parameters of the Fig. 3 study (defaults: the paper's preset).

    Grains: n_grains of grains.oedometer_grains (max_size m, elongation, vertex_range, seed), meshed
    by gmsh into about n_subgrains tetrahedra, each set on its most stable face (stable_face).
    cohesions: Pa (c_n = c_t). rate_coefficient: load rate = rate_coefficient x c x (d / 4 cm)^2
    N/s (m^2/s; None: RATE_COEFFICIENT); fixed_load_rate: N/s at every cohesion instead (not
    scaled with c). dt (s), tolerance (None: DEFAULT_TOLERANCE), breaking rule, density and
    plate_density (kg/m^3), friction, gravity (m/s^2), compensate_plate_weight, max_load_factor
    (max_steps reaches max_load_factor x c d^2), shuffle_rows (default True: each run solves its
    rows in a random order, World.row_order_seed, its seed drawn from (seed, grain index, cohesion
    value), so a run is the same whatever other grains or cohesions the study has; False: the
    assembly order), failure_fraction (crush's; None: the first split), young_modulus (Pa:
    elastic-brittle bonds; None: rigid), trace_every (steps), rigid_fragments (the World's
    rigid-fragment step; False: the coupled step, the default), bond_impulses (crush's), criterion and polish
    (the World's stopping criterion and stick polish; CRITERION "siconos" and POLISH False, as Fig. 3 was produced,
    not the World's defaults).
    """

    n_grains: int = 15
    cohesions: tuple = (1e3, 1e4, 1e5, 1e6, 1e7)
    seed: int = 0
    max_size: float = 0.04
    elongation: float = 1.0
    vertex_range: tuple = (8, 14)
    n_subgrains: int = 12
    stable_face: bool = True
    rate_coefficient: float | None = None
    fixed_load_rate: float | None = None
    dt: float = 2e-5
    tolerance: float | None = None
    breaking: str = "status"
    density: float = 2700.0
    plate_density: float = PLATE_DENSITY
    friction: float = 0.5
    gravity: tuple = (0.0, 0.0, -9.81)
    compensate_plate_weight: bool = True
    max_load_factor: float = MAX_LOAD_FACTOR
    shuffle_rows: bool = True
    failure_fraction: float | None = None
    young_modulus: float | None = None
    trace_every: int = 20
    warm_start: str = WARM_START
    max_iterations: int = MAX_ITERATIONS
    rigid_fragments: bool = False
    bond_impulses: str = BOND_IMPULSES
    criterion: str = CRITERION
    polish: bool = POLISH

    def __post_init__(self):
        _check_cohesions(self.cohesions)
        if isinstance(self.n_grains, bool) or not isinstance(self.n_grains, numbers.Integral) or self.n_grains < 1:
            raise ValueError(f"n_grains must be an integer >= 1, got {self.n_grains!r}")
        _positive("rate_coefficient", self.rate_coefficient, allow_none=True)
        _positive("fixed_load_rate", self.fixed_load_rate, allow_none=True)
        _positive("dt", self.dt)
        _positive("tolerance", self.tolerance, allow_none=True)
        _positive("max_load_factor", self.max_load_factor)
        _positive("young_modulus", self.young_modulus, allow_none=True)
        _failure_fraction(self.failure_fraction)
        _bond_impulses(self.bond_impulses)
        if self.breaking not in ("status", "motion"):
            raise ValueError(f"breaking must be 'status' or 'motion', got {self.breaking!r}")
        if self.warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start must be one of {WARM_STARTS}, got {self.warm_start!r}")
        _solver_settings(self.criterion, self.polish)
        object.__setattr__(self, "cohesions", tuple(float(c) for c in self.cohesions))
        object.__setattr__(self, "gravity", tuple(float(x) for x in _vector3("gravity", self.gravity)))
        object.__setattr__(self, "vertex_range", tuple(int(x) for x in self.vertex_range))

    @classmethod
    def preset(cls, name, **overrides):
        """The parameters of a preset ("paper" or "quick", see PRESETS), with overrides."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}: choose one of {sorted(PRESETS)}")
        return cls(**{**PRESETS[name], **overrides})

    def load_rate(self, mesh, cohesion):
        """The load rate (N/s) of a run."""
        if self.fixed_load_rate is not None:
            return self.fixed_load_rate
        coefficient = RATE_COEFFICIENT if self.rate_coefficient is None else self.rate_coefficient
        return default_load_rate(mesh, cohesion) * coefficient / RATE_COEFFICIENT

    def grains(self):
        """The study's grains: a list of TetMesh (meshed in this process, in order; set on their
        most stable face when stable_face)."""
        from .grains import oedometer_grains
        from .meshing import mesh_polyhedra

        vertices = oedometer_grains(self.n_grains, self.max_size, self.elongation, self.vertex_range, seed=self.seed)
        meshes = mesh_polyhedra(vertices, self.n_subgrains)
        return [rest_on_stable_face(m) for m in meshes] if self.stable_face else meshes


#: Presets of the study. paper: Fig. 3 (15 grains, 1 ... 1e4 kPa); quick: 3 grains at two cohesions,
#: elongation 1.5 (gmsh meshes the paper's cospherical grains of elongation 1 differently from one
#: process to the next; these it meshes the same way every time, so the preset is reproducible),
#: tolerance 1e-4 and 4 x the default load rate: a smoke test of the pipeline, not converged numbers.
PRESETS = {
    "paper": {},
    "quick": {"n_grains": 3, "cohesions": (1e4, 1e6), "elongation": 1.5, "tolerance": 1e-4, "rate_coefficient": 0.06},
}


def _check_cohesions(cohesions):
    try:
        values = [c for c in cohesions]
    except TypeError:
        raise ValueError(f"cohesions must be a sequence of numbers (Pa), got {cohesions!r}") from None
    if not values:
        raise ValueError("cohesions: the list is empty")
    for c in values:
        _positive(f"cohesion {c!r}", c)
    return [float(c) for c in values]


def _run_one(job):
    """One run in a worker: (index, grain, cohesion index, points, tets, kwargs) -> (index, result dict)."""
    from .meshing import TetMesh

    index, grain, j, points, tets, kwargs = job
    return index, crush(TetMesh(points, tets), **kwargs).to_dict()


_RUN_COLUMNS = ("grain", "cohesion", "subgrains", "force", "applied_at_split", "held_load", "peak_reaction",
                "split_step", "steps", "fragments", "broken_fraction", "unconverged_steps", "worst_error", "dynamic",
                "max_kinetic_ratio", "censored", "load_rate", "sweeps", "first_split_load", "largest_fragment", "seconds",
                "cpu_seconds")
#: Columns of the summary table (per cohesion; statistics over the runs that split, std with ddof = 1).
SUMMARY_COLUMNS = ("cohesion", "n", "n_split", "n_censored", "n_dynamic", "mean", "std", "median", "min", "max")


@dataclasses.dataclass
class StudyTable:
    """The study's table. runs: dict of columns (numpy arrays), one row per run, ordered by cohesion
    then grain (_RUN_COLUMNS; seconds and cpu_seconds are the only columns that vary between
    identical runs). summary: dict of SUMMARY_COLUMNS, one row per cohesion. parameters: the
    CrushingStudy."""

    runs: dict
    summary: dict
    parameters: CrushingStudy

    def medians(self):
        """{cohesion (Pa): median breakage force (N) of the runs that split}."""
        return dict(zip(self.summary["cohesion"].tolist(), self.summary["median"].tolist()))

    def write_csv(self, path):
        _write_csv(path, SUMMARY_COLUMNS, [dict(zip(SUMMARY_COLUMNS, r)) for r in zip(*(self.summary[c] for c in SUMMARY_COLUMNS))])


def _write_csv(path, columns, rows, mode="w"):
    with open(path, mode, newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        if mode == "w":
            writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v) for k, v in row.items()})


def summarize(runs):
    """Per cohesion: n, n_split, n_censored, n_dynamic and the statistics of the split runs' force."""
    cohesions = np.unique(runs["cohesion"])
    out = {k: [] for k in SUMMARY_COLUMNS}
    for c in cohesions:
        sel = runs["cohesion"] == c
        forces = runs["force"][sel & ~runs["censored"]]
        out["cohesion"].append(c)
        out["n"].append(int(sel.sum()))
        out["n_split"].append(len(forces))
        out["n_censored"].append(int(runs["censored"][sel].sum()))
        out["n_dynamic"].append(int(runs["dynamic"][sel].sum()))
        has = len(forces) > 0
        out["mean"].append(float(np.mean(forces)) if has else math.nan)
        out["std"].append(float(np.std(forces, ddof=1)) if len(forces) > 1 else math.nan)
        out["median"].append(float(np.median(forces)) if has else math.nan)
        out["min"].append(float(np.min(forces)) if has else math.nan)
        out["max"].append(float(np.max(forces)) if has else math.nan)
    return {k: np.asarray(v) for k, v in out.items()}


def _run_seed(seed, grain, cohesion):
    """A run's row-order seed, from the study's seed, the grain's index and the cohesion (its float64 bits)."""
    bits = int(np.float64(cohesion).view(np.uint64))
    return int(np.random.SeedSequence([seed, grain, bits]).generate_state(1, dtype=np.uint32)[0])


def study(grains, cohesions, parameters=None, *, workers=None, output=None, progress=True):
    """Crushes every grain at every cohesion: a :class:`StudyTable`.

    grains: a list of TetMesh (crushed where they are; CrushingStudy.grains() makes and places the
    paper's). cohesions: Pa. parameters: a CrushingStudy for the protocol's settings (its grain and
    cohesion fields are recorded, not used; default CrushingStudy()). workers: processes (default:
    every core; 1 runs in this process; the workers are spawned, so a script that calls study
    with workers > 1 needs the ``if __name__ == "__main__":`` guard). output: a folder for results.h5, runs.csv (both written as
    runs finish), summary.csv and fig3.png, or None. progress: a tqdm bar with ETA.
    """
    parameters = CrushingStudy() if parameters is None else parameters
    grains = list(grains)
    if not grains:
        raise ValueError("grains: the list is empty")
    for i, g in enumerate(grains):
        _check_mesh(g, f"grain {i}")
    cohesions = _check_cohesions(cohesions)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    p = parameters
    jobs = []
    for j, c in enumerate(cohesions):
        for i, g in enumerate(grains):
            kwargs = dict(cohesion=c, load_rate=p.load_rate(g, c), dt=p.dt, density=p.density, friction=p.friction,
                          plate_density=p.plate_density, compensate_plate_weight=p.compensate_plate_weight,
                          gravity=p.gravity, tolerance=p.tolerance, breaking=p.breaking, trace_every=p.trace_every,
                          row_order_seed=_run_seed(p.seed, i, c) if p.shuffle_rows else None,
                          young_modulus=p.young_modulus, max_load_factor=p.max_load_factor, warm_start=p.warm_start,
                          max_iterations=p.max_iterations, rigid_fragments=p.rigid_fragments, bond_impulses=p.bond_impulses,
                          failure_fraction=p.failure_fraction, criterion=p.criterion, polish=p.polish)
            jobs.append((len(jobs), i, j, np.array(g.points), np.array(g.tets), kwargs))
    results = [None] * len(jobs)
    writer = _StudyWriter(output, p, grains, cohesions) if output is not None else None
    try:
        for index, result in _execute(jobs, workers, progress):
            results[index] = result
            if writer:
                writer.add(jobs[index], result)
    finally:
        if writer:
            writer.close()
    runs = {k: [] for k in _RUN_COLUMNS}
    for (index, i, j, _, tets, _), r in zip(jobs, results):
        row = {**r, "grain": i, "cohesion": cohesions[j], "subgrains": len(tets)}
        for k in _RUN_COLUMNS:
            runs[k].append(row[k])
    runs = {k: np.asarray(v) for k, v in runs.items()}
    table = StudyTable(runs=runs, summary=summarize(runs), parameters=p)
    if output is not None:
        table.write_csv(Path(output) / "summary.csv")
        plot_figure(table, Path(output) / "fig3.png")
    return table


def _execute(jobs, workers, progress):
    """Runs the jobs (in a process pool when workers > 1), yielding (index, result dict) as they finish."""
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc="crushes", unit="run", disable=not progress, smoothing=0.1)
    try:
        if workers == 1:
            for job in jobs:
                yield _run_one(job)
                bar.update()
            return
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=context) as pool:
            futures = [pool.submit(_run_one, job) for job in jobs]
            try:
                for future in concurrent.futures.as_completed(futures):
                    yield future.result()
                    bar.update()
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    finally:
        bar.close()


class _StudyWriter:
    """Writes a study's results as they come: results.h5 (results.py) and runs.csv."""

    def __init__(self, output, parameters, grains, cohesions):
        from .results import ResultsFile

        self.output = Path(output)
        self.h5 = ResultsFile(self.output / "results.h5", "crushing", parameters)
        self.h5.h5.attrs["seed"] = parameters.seed
        self.h5.h5.attrs["cohesions"] = np.asarray(cohesions)
        for i, g in enumerate(grains):
            self.h5.write(f"grains/{i}", points=g.points, tets=g.tets, attrs={"subgrains": g.n_tets})
        self.csv = self.output / "runs.csv"
        _write_csv(self.csv, _RUN_COLUMNS, [])

    def add(self, job, result):
        index, i, j, _, tets, kwargs = job
        row = {k: result[k] for k in _RUN_COLUMNS if k in result}
        row.update(grain=i, cohesion=kwargs["cohesion"], subgrains=len(tets))
        self.h5.append("runs", **{k: row[k] for k in _RUN_COLUMNS})
        self.h5.write(f"traces/grain{i}_cohesion{j}", **result["trace"], attrs={"grain": i, "cohesion": kwargs["cohesion"]})
        _write_csv(self.csv, _RUN_COLUMNS, [row], mode="a")

    def close(self):
        self.h5.close()


def plot_figure(table, path, title=None):
    """Fig. 3: breakage force against cohesion (log axes), each run, mean +- std of the split runs,
    censored runs at the load they held, the paper's two quoted values and LMGC90's medians."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs, s = table.runs, table.summary
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    kpa = runs["cohesion"] / 1e3
    ok = ~runs["censored"]
    positive = ok & (runs["force"] > 0)
    ax.scatter(kpa[positive & ~runs["dynamic"]], runs["force"][positive & ~runs["dynamic"]], s=12, color="0.55",
               alpha=0.7, label="each run (quasi-static)", zorder=2)
    if (positive & runs["dynamic"]).any():
        ax.scatter(kpa[positive & runs["dynamic"]], runs["force"][positive & runs["dynamic"]], s=14, marker="x",
                   color="tab:orange", label="each run, flagged dynamic", zorder=2)
    if runs["censored"].any():
        c = runs["censored"]
        ax.scatter(kpa[c], runs["held_load"][c], s=22, marker="^", facecolors="none", edgecolors="tab:red",
                   label="censored: load held, no split", zorder=2)
    mean, std = s["mean"], np.nan_to_num(s["std"])
    # Log axes: where mean - std <= 0 the lower bar stops at the weakest run instead.
    lower = np.where(mean - std > 0, std, mean - s["min"])
    ax.errorbar(s["cohesion"] / 1e3, mean, yerr=[lower, std], fmt="o-", color="tab:blue", capsize=4,
                label="grainbreak: mean ± std", zorder=3)
    ax.plot(s["cohesion"] / 1e3, s["median"], "s--", color="tab:blue", mfc="none", label="grainbreak: median", zorder=3)
    lm = np.array(sorted(LMGC90_MEDIANS.items()))
    ax.plot(lm[:, 0] / 1e3, lm[:, 1], "D:", color="k", mfc="none", label="LMGC90, same protocol, issue #8 (median)")
    pv = np.array(sorted(PAPER_VALUES.items()))
    ax.plot(pv[:, 0] / 1e3, pv[:, 1], "*", color="tab:red", markersize=14, label="paper §3 text: 13 N, 1500 N")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("intra-granular cohesion (kPa)")
    ax.set_ylabel("breakage force (N)")
    p = table.parameters
    n = len(np.unique(runs["grain"]))
    bonds = "rigid bonds" if p.young_modulus is None else f"elastic bonds E = {p.young_modulus:g} Pa"
    tolerance = DEFAULT_TOLERANCE if p.tolerance is None else p.tolerance
    ax.set_title(title or f"Single-grain crushing: {n} grains per cohesion, {bonds}, {p.breaking} rule, "
                 f"tolerance {tolerance:g}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def read_table(path):
    """The StudyTable of a crushing results file (the runs that finished, in table order)."""
    from .results import open_results, read_parameters, read_series

    with open_results(path, "crushing") as h5:
        parameters = CrushingStudy(**{k: tuple(v) if isinstance(v, list) else v for k, v in read_parameters(h5).items()})
        runs = read_series(h5, "runs")
    order = np.lexsort((runs["grain"], runs["cohesion"]))
    # Files written before a column existed (worst_error) read it as NaN.
    runs = {k: np.asarray(runs[k])[order] if k in runs else np.full(len(order), np.nan) for k in _RUN_COLUMNS}
    return StudyTable(runs=runs, summary=summarize(runs), parameters=parameters)


def read_grains(path):
    """The grains (list of TetMesh, as crushed) stored in a crushing results file: to crush the
    same meshes again (e.g. meshes of an earlier version, or made one session per grain, docs/grains.md)."""
    from .meshing import TetMesh
    from .results import open_results

    with open_results(path, "crushing") as h5:
        if "grains" not in h5:
            raise ValueError(f"{path}: no grains in this results file")
        return [TetMesh(h5[f"grains/{i}/points"][()], h5[f"grains/{i}/tets"][()]) for i in range(len(h5["grains"]))]


def run_study(parameters, output=None, *, workers=None, progress=True, grains=None):
    """The whole study from its parameters: makes the grains (or takes ``grains``, a list of
    TetMesh crushed where they are, e.g. read_grains of an earlier results file), crushes them
    (study), writes the files into output when given. Returns the StudyTable."""
    if grains is None:
        grains = parameters.grains()
    return study(grains, parameters.cohesions, parameters, workers=workers, output=output, progress=progress)
