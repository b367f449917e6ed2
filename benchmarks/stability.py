"""Stability stress cases (issue 11 §4), each printing its physical check and its cost.

    .venv/bin/python benchmarks/stability.py [--steps 10000]

So far: a tower of 20 boxes (0.1 m, 1000 kg/m^3) resting on a fixed plane at the World's defaults
(dt 1e-3 here, tolerance 1e-4, 1000 sweeps at most). Target: drift of every box below 1e-6 of its
size over 10^4 steps, every step converged. Results are appended to
benchmarks/results/<machine>/stability.csv.
"""
from __future__ import annotations

import argparse
import csv
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import grainbreak

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_name  # noqa: E402


def tower(steps, n=20, size=0.1, dt=1e-3, criterion=None):
    kwargs = {} if criterion is None else {"criterion": criterion}
    w = grainbreak.World(dt, **kwargs)
    w.add_box((0, 0, -0.5), (2, 2, 0.5), fixed=True)
    for k in range(n):
        w.add_box((0, 0, size / 2 + k * size), (size / 2, size / 2, size / 2), density=1000.0)
    x0 = w.positions[1:].copy()
    sweeps, unconverged = 0, 0
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        for _ in range(steps):
            w.step()
            sweeps += w.solver_stats["iterations"]
            unconverged += not w.solver_stats["converged"]
    seconds = time.perf_counter() - t0
    drift = float(np.linalg.norm(w.positions[1:] - x0, axis=1).max()) / size
    return {"case": f"tower of {n} boxes", "steps": steps, "criterion": criterion or "default",
            "drift_per_size": drift, "unconverged": unconverged, "sweeps_per_step": sweeps / steps,
            "ms_per_step": 1e3 * seconds / steps, "passed": drift < 1e-6 and unconverged == 0}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--criterion", choices=["velocity", "siconos"], default=None)
    args = parser.parse_args(argv)
    results = [tower(args.steps, criterion=args.criterion)]
    out = Path(__file__).resolve().parent / "results" / machine_name() / "stability.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    new = not out.exists()
    with out.open("a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(["date", *results[0].keys()])
        for r in results:
            print(f"{r['case']}: {r['steps']} steps ({r['criterion']} criterion), drift {r['drift_per_size']:.2e} of a "
                  f"box size (< 1e-6), unconverged steps {r['unconverged']}, {r['sweeps_per_step']:.1f} sweeps/step, "
                  f"{r['ms_per_step']:.2f} ms/step (shared machine) -> {'ok' if r['passed'] else 'FAILED'}")
            writer.writerow([time.strftime("%Y-%m-%d %H:%M"), *r.values()])
    return 0 if all(r["passed"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
