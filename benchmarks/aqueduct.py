"""LMGC90's Aqueduc_PR (321 polyhedra on a plane) with LMGC90's settings, beside LMGC90's figures.

    .venv/bin/python benchmarks/aqueduct.py [--steps 240] [--repeats 3]

Prints ms per step, contacts and sweeps per step, ns per contact-point update, the detection and
solver shares, and the physics check (every block moved < 1 mm, no penetration > 1e-4 m, every
step converged). Results are appended to benchmarks/results/<machine>/aqueduct.csv.
"""
from __future__ import annotations

import argparse
import csv
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import grainbreak
from grainbreak import scenes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_name  # noqa: E402

SCENE = Path(__file__).resolve().parents[1] / "tests" / "data" / "scenes" / "aqueduc_pr.npz"
# LMGC90 on this machine, from tests/data/scenes/README.md (one run, 240 steps).
LMGC90 = {"ms_per_step": 958.0, "contacts": 4148, "sweeps": 226.7, "ns_per_update": 827.0}


def run(path, steps, tolerance=None):
    overrides = {} if tolerance is None else {"tolerance": tolerance, "max_iterations": 100_000}
    world, info = scenes.load_npz(path, **overrides)
    blocks = np.nonzero(~info["fixed"])[0]
    x0 = world.positions[blocks].copy()
    per_step, detect, solve, contacts, sweeps, errors = [], [], [], [], [], []
    unconverged, min_gap = 0, np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        for _ in range(steps):
            t0 = time.perf_counter()
            world.step()
            per_step.append(time.perf_counter() - t0)
            s = world.solver_stats
            detect.append(s["detection_seconds"])
            solve.append(s["solver_seconds"])
            contacts.append(s["contacts"])
            sweeps.append(s["iterations"])
            errors.append(s["error"])
            unconverged += not s["converged"]
            gaps = world.contacts()["gap"]
            if len(gaps):
                min_gap = min(min_gap, float(gaps.min()))
    moved = np.linalg.norm(world.positions[blocks] - x0, axis=1).max()
    updates = float(np.dot(contacts, np.maximum(sweeps, 1)))
    return {
        "ms_per_step": 1e3 * np.mean(per_step), "detect_ms": 1e3 * np.mean(detect),
        "solve_ms": 1e3 * np.mean(solve), "contacts": float(np.mean(contacts)), "sweeps": float(np.mean(sweeps)),
        "ns_per_update": 1e9 * np.sum(solve) / updates, "max_error": float(np.max(errors)),
        "unconverged": unconverged, "max_moved_m": float(moved), "max_penetration_m": float(max(0.0, -min_gap)),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=240)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scene", default=str(SCENE))
    parser.add_argument("--tolerance", type=float, default=None,
                        help="NLGS tolerance on the MODEL.md §6 error (default: the scene's, 1e-4)")
    args = parser.parse_args(argv)
    runs = [run(args.scene, args.steps, args.tolerance) for _ in range(args.repeats)]
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    tolerance = args.tolerance if args.tolerance is not None else 1e-4
    print(f"aqueduct: {args.steps} steps, tolerance {tolerance:g}, median of {args.repeats} runs")
    print(f"{'':28} {'grainbreak':>12} {'LMGC90':>10} {'ratio':>8}")
    for key, label in [("ms_per_step", "ms per step"), ("contacts", "contacts per step"),
                       ("sweeps", "NLGS sweeps per step"), ("ns_per_update", "ns per contact update")]:
        ratio = LMGC90[key] / med[key] if med[key] else float("nan")
        print(f"{label:28} {med[key]:12.2f} {LMGC90[key]:10.1f} {ratio:8.2f}")
    print(f"{'detection ms per step':28} {med['detect_ms']:12.2f}  ({100 * med['detect_ms'] / med['ms_per_step']:.0f}%)")
    print(f"{'solver ms per step':28} {med['solve_ms']:12.2f}  ({100 * med['solve_ms'] / med['ms_per_step']:.0f}%)")
    print(f"physics: max block displacement {med['max_moved_m']:.3e} m (< 1e-3), max penetration "
          f"{med['max_penetration_m']:.3e} m (< 1e-4), unconverged steps {med['unconverged']:.0f}, "
          f"max step error {med['max_error']:.2e}")
    stands = med["max_moved_m"] < 1e-3 and med["max_penetration_m"] < 1e-4 and med["unconverged"] == 0
    print("the aqueduct stands" if stands else "PHYSICS CHECK FAILED")
    out = Path(__file__).resolve().parent / "results" / machine_name() / "aqueduct.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    new = not out.exists()
    with out.open("a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(["date", "steps", "repeats", "tolerance", *med.keys()])
        writer.writerow([time.strftime("%Y-%m-%d %H:%M"), args.steps, args.repeats, tolerance,
                         *(f"{v:.6g}" for v in med.values())])
    return 0 if stands else 1


if __name__ == "__main__":
    sys.exit(main())
