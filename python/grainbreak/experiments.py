"""The experiments a study (grainbreak.study) can run (registered there by name).

- ``crushing``: one grain of the paper's generator crushed between two plates (paper §3): its
  breakage force, or the load it held when it did not split (censored).
- ``weibull_strength``: a synthetic crushing with a known answer (Weibull strengths with a
  power-law size effect, no simulation): for tests, demos and checking a study's analysis.

Each is a function ``params dict -> result dict`` with documented parameter defaults
(CRUSHING_DEFAULTS, WEIBULL_STRENGTH_DEFAULTS). Result keys shared by strength experiments, read
by the size_effect report: ``size`` (m, the grain's largest dimension as generated), ``force``
(N, the breakage force; NaN when censored), ``censored`` (bool), ``held`` (N, the force reached:
the breakage force, or for a censored grain the largest load it survived).
"""
from __future__ import annotations

import math
import os
import signal
import time

import numpy as np

__all__ = ["crushing_run", "weibull_strength", "CRUSHING_DEFAULTS", "WEIBULL_STRENGTH_DEFAULTS"]

# Parameters of the crushing experiment and their defaults (units in the comments).
CRUSHING_DEFAULTS = {
    "size": 0.04,              # m, the grain's largest dimension (generator's max_size)
    "elongation": 1.0,         # r_max / r_min of the generator
    "vertex_range": [8, 14],   # the generator's vertex count, uniform in this range (paper §4, Fig. 3's grains)
    "n_subgrains": 12,         # target subgrain count (gmsh gives the closest it can) ...
    "subgrain_volume": None,   # m^3: ... or subgrains of this mean volume: the target count is the
                               # grain's volume / subgrain_volume (more subgrains in larger grains)
    "cohesion": 1e5,           # Pa, c_n = c_t
    "load_rate": None,         # N/s, None: crushing's default
    "dt": 2e-5,                # s
    "density": 2700.0,         # kg/m^3
    "friction": 0.5,           # Coulomb coefficient of every pair
    "tolerance": None,         # NLGS tolerance, None: crushing's default
    "max_iterations": None,    # NLGS sweep limit per step (unconverged steps are counted), None: crushing's
    "max_steps": None,         # steps before a grain that has not split is censored (None: crushing's default)
    "plate_density": None,     # kg/m^3 of the upper plate (None: crushing's default)
    "young_modulus": None,     # Pa: elastic-brittle bonds (None: rigid bonds, crushing's default)
    "breaking": "status",      # bond breaking rule, "status" (LMGC90's) or "motion" (crushing.crush)
    "failure_fraction": None,  # None: the grain fails at its first split; f in (0, 1]: when its largest
                               # fragment holds less than f of its mass (crushing.crush; scales with size)
    "row_order_seed": None,    # None: crush's default (crushing.ROW_ORDER_SEED, the same seed for every run);
                               # an integer: that seed (rows shuffled every step, crushing.crush)
    "rigid_fragments": False,  # True: each intact fragment solved as one rigid body (crushing.crush)
    "criterion": "siconos",    # NLGS stopping criterion (crushing.CRITERION: the stored studies' setting,
                               # not the World's default "velocity")
    "polish": False,           # the World's stick polish (crushing.POLISH: off, as the studies ran)
    "seed": 0,                 # grain shape: the same seed gives the same shape, scaled, at every size
}
_MESH_KEYS = ("size", "elongation", "vertex_range", "n_subgrains", "subgrain_volume", "seed")


def _mesh_here(p):
    from ._core import convex_hull, mass_properties
    from .grains import oedometer_grains
    from .meshing import mesh_polyhedron

    vertices = oedometer_grains(1, p["size"], p["elongation"], tuple(p["vertex_range"]), seed=p["seed"])[0]
    target = p["n_subgrains"]
    if p["subgrain_volume"] is not None:
        volume = mass_properties(*convex_hull(vertices, "grain"))[0]
        target = max(1, round(volume / p["subgrain_volume"]))
    return mesh_polyhedron(vertices, target, what=f"grain of seed {p['seed']}, size {p['size']} m")


def grain_mesh(params):
    """The grain of a crushing run (a TetMesh in the generator's frame): the paper's generator's
    grain of the seed (grains.oedometer_grains(1, size, elongation, vertex_range, seed=seed): for
    a given seed the same shape, scaled, at every size), meshed with gmsh into
    about n_subgrains tetrahedra, or volume / subgrain_volume, in a gmsh session of its own. The
    mesh is the same whatever the process did before (docs/design.md, Determinism: it was not while
    the convex hull came in CGAL's heap-dependent order, and runs were meshed in a fresh process)."""
    return _mesh_here({**CRUSHING_DEFAULTS, **params})


def crushing_run(params):
    """Crushes one generated grain set on its most stable face (see CRUSHING_DEFAULTS) with
    crushing.crush; returns size, n_subgrains, force, censored, held (the breakage force, or the
    largest load a censored grain held) and crush()'s other scalars, its trace as arrays."""
    from . import crushing

    p = {**CRUSHING_DEFAULTS, **params}
    mesh = grain_mesh(p)
    out = {"size": float(p["size"]), "n_subgrains": int(mesh.n_tets)}
    options = {k: p[k] for k in ("dt", "density", "friction", "breaking", "tolerance", "max_iterations", "max_steps",
                                 "plate_density", "young_modulus", "failure_fraction", "row_order_seed",
                                 "criterion", "polish")
               if p[k] is not None}
    if p["rigid_fragments"]:
        options["rigid_fragments"] = True
    result = crushing.crush(crushing.rest_on_stable_face(mesh), p["cohesion"], p["load_rate"], **options).to_dict()
    trace = result.pop("trace", None) or {}
    out.update({k: v for k, v in result.items() if isinstance(v, (bool, int, float, str))})
    out.update({f"trace_{k}": np.asarray(v) for k, v in trace.items()})
    censored = bool(result["censored"])
    out.update(censored=censored, held=float(result["held_load"] if censored else result["force"]))
    out["seconds"] = result["seconds"]
    return out


# Parameters of the synthetic strength experiment and their defaults.
WEIBULL_STRENGTH_DEFAULTS = {
    "size": 0.04,           # m, grain size d
    "modulus": 5.0,         # Weibull modulus m of the strength sigma = F / d^2
    "scale": 1e6,           # Pa, Weibull scale of sigma at reference_size
    "reference_size": 0.04,  # m
    "exponent": None,       # d log(scale) / d log(d); None: -3 / modulus (Weibull's volume scaling)
    "censor_above": None,   # N: a grain whose force would exceed it holds (censored at this load)
    "fail_seeds": [],       # seeds whose run raises (to test failures) ...
    "kill_seeds": [],       # ... or kills its own worker process (SIGKILL: tests of the pools) ...
    "fail_while": "",       # ... while this file exists (if given): a failure that a retry can mend
    "sleep": 0.0,           # s of wall time per run (to test interruptions)
    "seed": 0,              # the same seed draws the same quantile at every size (paired)
}


def weibull_strength(params):
    """sigma = scale (d / reference_size)^exponent (-ln u)^(1 / modulus), u uniform from the seed
    (so the survival probability is exactly Weibull at each size); force = sigma d^2."""
    p = {**WEIBULL_STRENGTH_DEFAULTS, **params}
    failing = not p["fail_while"] or os.path.exists(p["fail_while"])
    if p["seed"] in p["fail_seeds"] and failing:
        raise RuntimeError(f"weibull_strength: seed {p['seed']} is in fail_seeds")
    if p["seed"] in p["kill_seeds"] and failing:
        os.kill(os.getpid(), signal.SIGKILL)
    if p["sleep"]:
        time.sleep(p["sleep"])
    d, m = float(p["size"]), float(p["modulus"])
    exponent = -3.0 / m if p["exponent"] is None else float(p["exponent"])
    u = np.random.default_rng(p["seed"]).uniform()
    sigma = p["scale"] * (d / p["reference_size"]) ** exponent * (-math.log(u)) ** (1.0 / m)
    force = sigma * d * d
    censored = p["censor_above"] is not None and force > p["censor_above"]
    held = float(p["censor_above"]) if censored else force
    return {"size": d, "force": math.nan if censored else force, "censored": bool(censored), "held": held,
            "quantile": u}
