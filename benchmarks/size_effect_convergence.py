"""Does any crush() setting make the size study's large grains converge (issue #10)? For one grain
of the study per size (examples/size_effect.toml's fixed parameters, --sizes, --seed), the first --steps
steps of its crush under each setting (SETTINGS) of crush()'s tolerance, warm_start, max_iterations
(sweep budget), row_order_seed (rows shuffled every step), rigid_fragments (each intact fragment one
rigid body) and young_modulus (elastic-brittle bonds), and of the World's solver method ("hybrid":
NLGS, then semismooth Newton; not a crush() option, so set here on the World that crush() builds).
The settings not named are BASE's, given explicitly (crushing's defaults may change).
Per setting: steps converged (the step's error <= tolerance), median error over all steps and over
the last tenth, sweeps per step (NLGS sweeps plus Newton iterations; with rigid fragments the global
problem's, the fallbacks' NLGS sweeps in their own column, with the steps that had a fallback),
CPU s per step (time.process_time of the crush; the machine is shared, the sweeps are not).
Written to size_effect_convergence.csv as each setting finishes (--append: after the file's rows).

  cd benchmarks && nice ../.venv/bin/python size_effect_convergence.py --sizes 0.04,0.08 --steps 60
  (--settings NAME,...: a subset of SETTINGS; the 5000-sweep ones cost about 10 x the others, the
  rigid ones at 8 cm ~40 CPU s a step, the hybrid ones at 8 cm 5-10 CPU s a step)
  nice ../.venv/bin/python size_effect_convergence.py --append --settings elastic --sizes 0.08
"""
from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from grainbreak import crushing, scenes, study
from grainbreak.experiments import CRUSHING_DEFAULTS, grain_mesh

from machine import machine_name

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "size_effect.toml"
#: Rows shuffled every step: the seed of World.row_order_seed.
SHUFFLE = {"row_order_seed": 1}
#: name -> crush() keywords (the others at crushing's defaults, given explicitly in measure()), and
#: "solver": the World's solver method.
SETTINGS = {
    "default": {},
    "tol1e-4": {"tolerance": 1e-4},
    "previous": {"warm_start": "previous"},
    "tol1e-4_previous": {"tolerance": 1e-4, "warm_start": "previous"},
    "tol1e-4_sweeps5000": {"tolerance": 1e-4, "max_iterations": 5000},
    "shuffled": SHUFFLE,
    "tol1e-4_shuffled": {"tolerance": 1e-4, **SHUFFLE},
    "tol1e-4_shuffled_sweeps5000": {"tolerance": 1e-4, "max_iterations": 5000, **SHUFFLE},
    "rigid": {"rigid_fragments": True},
    "tol1e-4_rigid": {"tolerance": 1e-4, "rigid_fragments": True},
    "tol1e-4_rigid_sweeps5000": {"tolerance": 1e-4, "max_iterations": 5000, "rigid_fragments": True},
    "rigid_shuffled": {"rigid_fragments": True, **SHUFFLE},
    "tol1e-4_rigid_shuffled": {"tolerance": 1e-4, "rigid_fragments": True, **SHUFFLE},
    "hybrid": {"solver": "hybrid"},
    "tol1e-4_hybrid": {"tolerance": 1e-4, "solver": "hybrid"},
    "tol1e-4_hybrid_sweeps5000": {"tolerance": 1e-4, "max_iterations": 5000, "solver": "hybrid"},
    "elastic": {"young_modulus": 1e9},
    "tol1e-4_elastic": {"tolerance": 1e-4, "young_modulus": 1e9},
    "tol1e-4_elastic_sweeps5000": {"tolerance": 1e-4, "max_iterations": 5000, "young_modulus": 1e9},
    "tol1e-4_elastic_shuffled": {"tolerance": 1e-4, "young_modulus": 1e9, **SHUFFLE},
    "tol1e-4_elastic_shuffled_sweeps5000": {"tolerance": 1e-4, "max_iterations": 5000, "young_modulus": 1e9, **SHUFFLE},
}
COLUMNS = ("setting", "size_m", "seed", "subgrains", "tolerance", "max_iterations", "warm_start", "row_order_seed",
           "rigid_fragments", "young_modulus", "solver", "steps", "converged_steps", "median_error", "median_error_last_tenth",
           "sweeps_per_step", "fallback_steps", "fallback_sweeps_per_step", "cpu_per_step")


class _Watched:
    """The World of a crush, seen through: sets its solver method and adds up, after each
    step_ramp block (one step with trace_every=1), the rigid-fragment fallbacks of its last step."""

    def __init__(self, world, method):
        self._world = world
        self.fallback_steps = self.fallback_sweeps = 0
        if method is not None:
            world.set_solver(method=method)

    def step_ramp(self, *args, **kwargs):
        block = self._world.step_ramp(*args, **kwargs)
        stats = self._world.solver_stats
        self.fallback_steps += stats["fallback_clusters"] > 0
        self.fallback_sweeps += stats["fallback_sweeps"]
        return block

    def __getattr__(self, name):
        return getattr(self._world, name)


#: crush()'s settings that the benchmark varies, at the values of the first convergence measurement
#: (given explicitly: crushing's defaults may change).
BASE = {"tolerance": 1e-6, "max_iterations": 500, "warm_start": "scaled", "row_order_seed": None,
        "rigid_fragments": False, "young_modulus": None}


def crush_watched(mesh, cohesion, solver=None, **options):
    """crush() with the World's solver method set (None: the World's default, NLGS); returns the
    result and the World's watcher (its fallback counts)."""
    watched = []

    def build(*args, **kwargs):
        world, *bodies = original(*args, **kwargs)
        watched.append(_Watched(world, solver))
        return (watched[-1], *bodies)

    original = scenes.grain_crushing
    scenes.grain_crushing = build
    try:
        result = crushing.crush(mesh, cohesion, **options)
    finally:
        scenes.grain_crushing = original
    return result, watched[0]


def measure(mesh, fixed, steps, name):
    options = {**BASE, **SETTINGS[name]}
    solver = options.pop("solver", "nlgs")
    t = time.process_time()
    r, world = crush_watched(mesh, fixed["cohesion"], solver=solver, max_steps=steps, trace_every=1,
                             failure_fraction=fixed.get("failure_fraction"), **options)
    cpu = time.process_time() - t
    error = r.trace["error"]
    return {"setting": name, "subgrains": mesh.n_tets, **options, "solver": solver, "steps": r.steps,
            "converged_steps": int((error <= options["tolerance"]).sum()), "median_error": float(np.median(error)),
            "median_error_last_tenth": float(np.median(error[-max(1, len(error) // 10):])),
            "sweeps_per_step": r.sweeps / r.steps, "fallback_steps": world.fallback_steps,
            "fallback_sweeps_per_step": world.fallback_sweeps / r.steps, "cpu_per_step": cpu / r.steps}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--study", default=str(EXAMPLE))
    parser.add_argument("--sizes", default="0.04,0.08", help="grain sizes (m), comma-separated")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--settings", default=",".join(SETTINGS))
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / machine_name()))
    parser.add_argument("--append", action="store_true", help="add rows to the CSV instead of replacing it")
    args = parser.parse_args()
    unknown = set(args.settings.split(",")) - set(SETTINGS)
    if unknown:
        parser.error(f"unknown settings {sorted(unknown)}; known: {', '.join(SETTINGS)}")
    fixed = study.load(args.study).fixed
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "size_effect_convergence.csv"
    old = []
    if args.append and path.exists():
        with open(path, newline="") as f:
            old = list(csv.DictReader(f))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, COLUMNS, lineterminator="\n", restval="")
        writer.writeheader()
        for row in old:
            row = {k: row.get(k, "") for k in COLUMNS}
            if not row["solver"]:  # a row of the first version: NLGS, coupled, rows in order
                row.update(rigid_fragments=False, solver="nlgs")
            writer.writerow(row)
        f.flush()
        for size in map(float, args.sizes.split(",")):
            params = {**CRUSHING_DEFAULTS, **fixed, "size": size, "seed": args.seed}
            mesh = crushing.rest_on_stable_face(grain_mesh(params))
            for name in args.settings.split(","):
                row = {"size_m": size, "seed": args.seed, **measure(mesh, fixed, args.steps, name)}
                writer.writerow(row)
                f.flush()
                print(" ".join(f"{k}={row[k]:.4g}" if isinstance(row[k], float) else f"{k}={row[k]}" for k in COLUMNS),
                      flush=True)
    print(path)


if __name__ == "__main__":
    main()
