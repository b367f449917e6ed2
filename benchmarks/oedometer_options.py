"""Each convergence option's effect on the quick oedometer (issue 9 §1), measured separately.

    python benchmarks/oedometer_options.py [--seed 1] [--cohesion 1e5] [--strain 0.2] [--only NAME ...]
        [--sample RESULTS]

One deposited quick sample is compressed to ``--strain`` with the preset's settings and with one
change at a time. Per option: steps, mean sweeps per step (all; loaded: sigma_v top > 1 kPa),
steps that reached the sweep limit (all; loaded; with rigid fragments a step's sweeps are the
global problem's plus its fallbacks' and it is unconverged when either is), CPU seconds (time.process_time: the machine is
shared), and sigma_v top / remaining bonds at the end (median of the last 50 steps). Appends to
benchmarks/results/intel-xeon-processor-2cpu/oedometer_options.csv.
"""
from __future__ import annotations

import argparse
import csv
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from grainbreak import ConvergenceWarning, oedometer

OUT = Path(__file__).parent / "results" / "intel-xeon-processor-2cpu" / "oedometer_options.csv"
#: name -> overrides of the quick preset.
OPTIONS = {
    "preset (limit 150)": {},
    "limit 3000": dict(max_iterations=3000),
    "half dt": dict(dt=1e-3),
    "strain control": dict(control="strain"),
    "elastic bonds E 5e10": dict(young_modulus=5e10),
    "elastic bonds E 5e8": dict(young_modulus=5e8),
    "velocity criterion 1e-2 V": dict(criterion="velocity", tolerance=1e-2),
    "velocity criterion 1e-2 V, limit 3000": dict(criterion="velocity", tolerance=1e-2, max_iterations=3000),
    "implicit servo": dict(control="stress_implicit"),
    "implicit servo, limit 3000": dict(control="stress_implicit", max_iterations=3000),
    "equal subgrain masses": dict(subgrain_mass="equal"),
    "equal subgrain masses, limit 3000": dict(subgrain_mass="equal", max_iterations=3000),
    "rigid fragments": dict(rigid_fragments=True),
    "rigid fragments, limit 3000": dict(rigid_fragments=True, max_iterations=3000),
    "implicit servo, rigid fragments": dict(control="stress_implicit", rigid_fragments=True),
    "implicit servo, rigid fragments, limit 3000": dict(control="stress_implicit", rigid_fragments=True,
                                                        max_iterations=3000),
}


def compression_steps(params, world, info):
    """Steps a compression World (oedometer._compression_world's world and info) under oedometer's
    plate control, without end; yields (strain, stress_top in Pa) after each step.
    ConvergenceWarnings are silenced."""
    plate = info["plate"]
    area = params.box[0] * params.box[1]
    last = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        while True:
            oedometer._drive_plate(world, params, plate, last)
            world.step()
            last = world.reaction(plate)[2] / area
            strain = (info["top"] - (world.positions[plate][2] - 0.5 * params.plate_thickness)) / info["top"]
            yield strain, last


def compress(params, sample, max_strain):
    world, info = oedometer._compression_world(params, sample["deposited"])
    n_points = len(world.bonds()["intact"])
    log = {k: [] for k in ("strain", "stress", "sweeps", "converged", "intact")}
    cpu = time.process_time()
    for strain, last in compression_steps(params, world, info):
        s = world.solver_stats
        for key, value in (("strain", strain), ("stress", last), ("sweeps", s["iterations"] + s["fallback_sweeps"]),
                           ("converged", s["converged"]), ("intact", world.bonds()["intact"].sum() / n_points)):
            log[key].append(value)
        if strain >= max_strain:
            break
    return time.process_time() - cpu, {k: np.array(v) for k, v in log.items()}


def add_sample_arguments(ap):
    """--seed, --cohesion and --sample, shared by the oedometer diagnostics (this script,
    oedometer_plate_speed.py, oedometer_rigid_failures.py)."""
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cohesion", type=float, default=1e5)
    ap.add_argument("--sample", default=None, help="compress the deposited sample of this results file (no deposition)")


def sample_of(args, params):
    """The deposited sample of ``--sample``, or a sample deposited anew for ``params``."""
    return oedometer.load_sample(args.sample) if args.sample else oedometer.prepare_sample(params)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_sample_arguments(ap)
    ap.add_argument("--strain", type=float, default=0.2)
    ap.add_argument("--only", nargs="+", default=None, choices=list(OPTIONS))
    args = ap.parse_args(argv)
    sample = sample_of(args, oedometer.preset("quick", seed=args.seed))
    new = not OUT.exists()
    with OUT.open("a", newline="") as f:
        writer = None
        for name, overrides in OPTIONS.items():
            if args.only is not None and name not in args.only:
                continue
            params = oedometer.preset("quick", seed=args.seed, cohesion=args.cohesion, **overrides)
            cpu, log = compress(params, sample, args.strain)
            loaded = log["stress"] > 1e3
            tail = slice(-50, None)
            row = {"date": time.strftime("%Y-%m-%dT%H:%M:%S"), "option": name, "seed": args.seed,
                   "cohesion": args.cohesion, "to_strain": args.strain, "steps": len(log["sweeps"]),
                   "sweeps_per_step": round(float(log["sweeps"].mean()), 1),
                   "loaded_sweeps_per_step": round(float(log["sweeps"][loaded].mean()), 1) if loaded.any() else 0.0,
                   "unconverged_steps": int((~log["converged"]).sum()), "loaded_steps": int(loaded.sum()),
                   "unconverged_loaded_steps": int((~log["converged"][loaded]).sum()), "cpu_s": round(cpu, 1),
                   "stress_kpa_end": round(float(np.median(log["stress"][tail])) / 1e3, 3),
                   "bonds_pct_end": round(100 * float(log["intact"][-1]), 2)}
            print(", ".join(f"{k} {v}" for k, v in row.items()), flush=True)
            if writer is None:
                writer = csv.DictWriter(f, fieldnames=list(row))
                if new:
                    writer.writeheader()
            writer.writerow(row)
            f.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
