"""What one run of the size-effect study costs at each grain size (issue #10 §2), and the projection
for the whole study, without running it.

For each size: one grain (the study's seed) crushed with the study file's fixed parameters
(examples/size_effect.toml: cohesion, subgrain volume, failure criterion, crushing's defaults),
at most --steps steps (0: to the grain's failure or censoring). Printed and written, one row per
size: subgrains, steps run, whether the cap stopped it, the first split's load and step, the
failure (force, step) if reached, CPU seconds of the crush (time.process_time of the worker's
crush; the meshing apart), NLGS sweeps, and per step: CPU s and sweeps. Machine-
independent counts (steps, sweeps) come with every time: the development machine is shared.

Projection: a run costs (CPU s per step) x (steps to failure); steps to failure lie between the
first split (what a capped run bounds from below) and max_steps (a censored grain: the load
reaches crushing.MAX_LOAD_FACTOR c d^2, the same number of steps at every size since the load
rate grows as d^2). Both ends are printed for the study's grains per size.

  nice .venv/bin/python benchmarks/size_effect_cost.py --steps 0.02=3000,0.04=200,0.08=20
  (--study FILE: another study file; --seed N; --out FOLDER for size_effect_cost.csv; --sizes 0.02,0.04:
  a subset of the study's sizes; --set KEY=VALUE: a crushing parameter over the study file's, the
  value in TOML, e.g. --set rigid_fragments=true --set row_order_seed=1 --csv size_effect_cost_rigid.csv)
"""
from __future__ import annotations

import argparse
import csv
import math
import time
import tomllib
from pathlib import Path

from grainbreak import crushing, study
from grainbreak.experiments import CRUSHING_DEFAULTS, crushing_run, grain_mesh

from machine import machine_name

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "size_effect.toml"
COLUMNS = ("size_m", "seed", "subgrains", "steps", "capped", "max_steps", "first_split_load_N", "first_split_step",
           "failed", "force_N", "failure_step", "largest_fragment", "cpu_seconds", "mesh_cpu_seconds", "sweeps",
           "unconverged_steps", "cpu_per_step", "sweeps_per_step")


def steps_cap(text):
    caps = {}
    for item in filter(None, text.split(",")):
        size, _, steps = item.partition("=")
        caps[float(size)] = int(steps)
    return caps


def setting(text):
    """KEY=VALUE (VALUE in TOML) -> (key, value)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key.strip(), tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError as e:
        raise argparse.ArgumentTypeError(f"{text!r}: the value is not TOML ({e})") from None


def max_steps_of(params, mesh):
    """crush()'s default max_steps for this grain (module docstring of crushing)."""
    from grainbreak.grains import diameter

    d = diameter(mesh.points)
    c = params["cohesion"]
    rate = crushing.default_load_rate(mesh, c) if params.get("load_rate") is None else params["load_rate"]
    weight = params.get("density", CRUSHING_DEFAULTS["density"]) * mesh.volume * 9.81
    return int(math.ceil((crushing.MAX_LOAD_FACTOR * c * d * d + weight) / (rate * params.get("dt", 2e-5))))


def measure(fixed, size, seed, cap):
    params = {**CRUSHING_DEFAULTS, **fixed, "size": size, "seed": seed}
    before = time.process_time()
    mesh = grain_mesh(params)
    mesh_cpu = time.process_time() - before
    full = max_steps_of(params, crushing.rest_on_stable_face(mesh))
    run_params = {**fixed, "size": size, "seed": seed}
    if cap:
        run_params["max_steps"] = min(cap, full)
    r = crushing_run(run_params)
    capped = bool(cap) and r["steps"] >= min(cap, full) and r["censored"] and cap < full
    first_step = -1
    if not math.isnan(r.get("first_split_load", math.nan)):
        first_step = round((r["first_split_load"]) / (r["load_rate"] * params["dt"]))
    return {"size_m": size, "seed": seed, "subgrains": r["n_subgrains"], "steps": r["steps"], "capped": capped,
            "max_steps": full, "first_split_load_N": r.get("first_split_load", math.nan), "first_split_step": first_step,
            "failed": not r["censored"], "force_N": r["force"], "failure_step": r["split_step"],
            "largest_fragment": r.get("largest_fragment", math.nan), "cpu_seconds": r["cpu_seconds"],
            "mesh_cpu_seconds": mesh_cpu, "sweeps": r["sweeps"], "unconverged_steps": r["unconverged_steps"],
            "cpu_per_step": r["cpu_seconds"] / r["steps"], "sweeps_per_step": r["sweeps"] / r["steps"]}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--study", default=str(EXAMPLE), help="the study file (default examples/size_effect.toml)")
    parser.add_argument("--steps", type=steps_cap, default=steps_cap("0.02=3000,0.04=200,0.08=20"),
                        help="SIZE=STEPS,...: at most STEPS steps per size (0: no cap)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / machine_name()))
    parser.add_argument("--sizes", help="SIZE,...: these of the study's sizes only (m)")
    parser.add_argument("--set", type=setting, action="append", default=[], metavar="KEY=VALUE",
                        help="a crushing parameter over the study file's fixed ones (VALUE in TOML)")
    parser.add_argument("--csv", default="size_effect_cost.csv", help="the CSV's name in --out")
    args = parser.parse_args()
    s = study.load(args.study)
    sizes = s.grid["size"] if args.sizes is None else [float(x) for x in args.sizes.split(",")]
    unknown = [k for k, _ in args.set if k not in CRUSHING_DEFAULTS]
    if unknown:
        parser.error(f"--set: unknown crushing parameters {unknown}")
    fixed = {**s.fixed, **dict(args.set)}
    grains = len(s.seeds)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / args.csv
    rows = []
    t0 = time.perf_counter()
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, COLUMNS, lineterminator="\n")
        writer.writeheader()
        for size in sizes:
            row = measure(fixed, size, args.seed, args.steps.get(size, 0))
            rows.append(row)
            writer.writerow(row)
            f.flush()
            print(" ".join(f"{k}={row[k]:.4g}" if isinstance(row[k], float) else f"{k}={row[k]}" for k in COLUMNS),
                  flush=True)
    print(f"\n{path} ({time.perf_counter() - t0:.0f} s wall)\nprojection for {grains} grains per size "
          f"(CPU hours, one core; low: failure at the first split step, high: every grain censored at max_steps):")
    low = high = 0.0
    for row in rows:
        first = row["failure_step"] if row["failed"] else max(row["first_split_step"], row["steps"])
        lo, hi = grains * row["cpu_per_step"] * first / 3600, grains * row["cpu_per_step"] * row["max_steps"] / 3600
        low, high = low + lo, high + hi
        print(f"  {100 * row['size_m']:g} cm ({row['subgrains']} subgrains): {row['cpu_per_step']:.3g} CPU s/step, "
              f"{row['sweeps_per_step']:.0f} sweeps/step; {lo:.3g} .. {hi:.3g} h")
    print(f"  study: {low:.3g} .. {high:.3g} CPU h")


if __name__ == "__main__":
    main()
