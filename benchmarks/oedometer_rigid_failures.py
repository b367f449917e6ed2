"""Which loaded steps of a rigid-fragment oedometer run fail, and why (issue 9 §1).

    python benchmarks/oedometer_rigid_failures.py [--sample RESULTS] [--seed 1] [--cohesion 1e5]
        [--limit 3000] [--strain 0.2] [--out CSV]

The quick preset with ``rigid_fragments=True`` and sweep limit ``--limit`` is compressed to
``--strain`` with oedometer_options' stepping loop (the explicit servo), from the deposited sample of
``--sample`` (main's stored one: no new gmsh meshes) or a freshly deposited one. Every step's row
goes to ``--out`` (CSV, written as it goes): strain, sigma_v top, converged, the global problem's
sweeps / converged / residual, bond points broken in the step, clusters, fallbacks (hinges among
them: a cluster whose intact points cannot hold it rigid, e.g. a bond down to 1-2 points),
unconverged fallbacks and the worst one's members / intact points / residual / hinge flag, and the
largest subgrain angular velocity. Residuals are Siconos' error x its scale (sqrt of the sum of
|e|^2 over the solve's points, m/s) in units of the plate speed V.

Each unconverged loaded step (sigma_v top > 1 kPa) is then classified: global problem at the limit
or not; a fallback at the limit (hinge or inadmissible min-norm distribution); bond points broken
in it or in the step before. The summary is printed (results go to
benchmarks/results/intel-xeon-processor-2cpu/oedometer_rigid_failures.txt by redirection). CPU
seconds (time.process_time), the machine being shared.
"""
from __future__ import annotations

import argparse
import csv
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from grainbreak import oedometer
from oedometer_options import add_sample_arguments, compression_steps, sample_of  # (the script's folder is on sys.path)

RESULTS = Path(__file__).parent / "results" / "intel-xeon-processor-2cpu"


def run(params, sample, max_strain, out):
    """Steps the compression to max_strain, writing one CSV row per step to out; returns the rows
    (dicts) and the CPU seconds."""
    world, info = oedometer._compression_world(params, sample["deposited"])
    subgrains = np.asarray(info["subgrains"])
    n_points = len(world.bonds()["intact"])
    v_ref = params.plate_speed
    rows, writer = [], None
    cpu = time.process_time()
    with open(out, "w", newline="") as f:
        for strain, stress in compression_steps(params, world, info):
            s = world.solver_stats
            omega = np.linalg.norm(world.angular_velocities[subgrains], axis=1)
            row = dict(step=world.step_count, strain=round(strain, 6), stress_kpa=round(stress / 1e3, 4),
                       converged=int(s["converged"]), global_sweeps=s["iterations"],
                       global_converged=int(s["global_converged"]),
                       global_residual_v=s["global_residual"] / v_ref, broken_points=s["broken_points"],
                       bonds_pct=round(100 * world.bonds()["intact"].sum() / n_points, 3),
                       clusters=s["clusters"], fallbacks=s["fallback_clusters"], hinges=s["fallback_hinges"],
                       fallback_sweeps=s["fallback_sweeps"], fallbacks_unconverged=s["fallback_unconverged"],
                       worst_fallback_members=s["worst_fallback_members"],
                       worst_fallback_intact=s["worst_fallback_intact"],
                       worst_fallback_residual_v=s["worst_fallback_residual"] / v_ref,
                       worst_fallback_hinge=int(s["worst_fallback_hinge"]), max_omega=float(omega.max()))
            if writer is None:
                writer = csv.DictWriter(f, fieldnames=list(row))
                writer.writeheader()
            writer.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in row.items()})
            f.flush()
            rows.append(row)
            if strain >= max_strain or not np.isfinite(omega).all():
                break
    return rows, time.process_time() - cpu


def summary(rows, cpu, limit):
    """Prints the classification of the unconverged loaded steps."""
    col = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    loaded = col["stress_kpa"] > 1.0
    bad = loaded & (col["converged"] == 0)
    broke = col["broken_points"] > 0
    broke_here_or_before = broke | np.concatenate([[False], broke[:-1]])
    print(f"{len(rows)} steps, {int(loaded.sum())} loaded (sigma_v top > 1 kPa), {int(bad.sum())} loaded steps "
          f"unconverged; {(col['converged'] == 0).sum()} unconverged in all; {cpu:.1f} CPU s; end: strain "
          f"{col['strain'][-1]:.3f}, sigma_v {np.median(col['stress_kpa'][-50:]):.2f} kPa (median of the last 50 steps), "
          f"bonds {col['bonds_pct'][-1]:.1f} %")
    if not bad.any():
        return
    first = int(np.argmax(loaded))
    print(f"first loaded step: {col['step'][first]} (strain {col['strain'][first]:.3f}); unconverged loaded steps "
          f"span steps {col['step'][bad].min()} .. {col['step'][bad].max()}")
    glob = col["global_converged"][bad] == 0
    fb = col["fallbacks_unconverged"][bad] > 0
    print(f"unconverged loaded steps: global problem at the limit {int(glob.sum())}; a fallback at the limit "
          f"{int(fb.sum())}; both {int((glob & fb).sum())}; global only {int((glob & ~fb).sum())}; fallback only "
          f"{int((~glob & fb).sum())}")
    print(f"  with bond points broken in the step or the one before: {int(broke_here_or_before[bad].sum())} "
          f"(in the step: {int(broke[bad].sum())}); converged loaded steps with breaks there: "
          f"{int(broke_here_or_before[loaded & ~bad].sum())} of {int((loaded & ~bad).sum())}")
    hinge = col["worst_fallback_hinge"][bad] == 1
    print(f"  unconverged fallbacks per such step: median {np.median(col['fallbacks_unconverged'][bad]):.0f}, "
          f"max {col['fallbacks_unconverged'][bad].max()}; fallbacks per step median "
          f"{np.median(col['fallbacks'][bad]):.0f} of {np.median(col['clusters'][bad]):.0f} clusters; hinges per step "
          f"median {np.median(col['hinges'][bad]):.0f}; worst fallback a hinge in {int(hinge[fb].sum())} of {int(fb.sum())}")
    if fb.any():
        m = col["worst_fallback_members"][bad][fb]
        print(f"  worst fallback's cluster: members {Counter(m.tolist()).most_common(8)}; intact points median "
              f"{np.median(col['worst_fallback_intact'][bad][fb]):.0f}; residual / V median "
              f"{np.median(col['worst_fallback_residual_v'][bad][fb]):.3g}, max {col['worst_fallback_residual_v'][bad][fb].max():.3g}")
    print(f"  global residual / V in unconverged loaded steps: median {np.median(col['global_residual_v'][bad]):.3g}, "
          f"max {col['global_residual_v'][bad].max():.3g}; global sweeps median {np.median(col['global_sweeps'][bad]):.0f} "
          f"(limit {limit}); max subgrain |omega| median {np.median(col['max_omega'][bad]):.3g} rad/s, max "
          f"{col['max_omega'][bad].max():.3g}")
    # Runs of consecutive unconverged loaded steps.
    steps = col["step"][bad]
    runs = np.split(steps, np.flatnonzero(np.diff(steps) > 1) + 1)
    print(f"  {len(runs)} runs of consecutive unconverged loaded steps, lengths "
          f"{sorted((len(r) for r in runs), reverse=True)[:12]}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_sample_arguments(ap)
    ap.add_argument("--limit", type=int, default=3000)
    ap.add_argument("--strain", type=float, default=0.2)
    ap.add_argument("--out", default=str(RESULTS / "oedometer_rigid_failures.csv"))
    args = ap.parse_args(argv)
    params = oedometer.preset("quick", seed=args.seed, cohesion=args.cohesion, rigid_fragments=True,
                              max_iterations=args.limit)
    sample = sample_of(args, params)
    print(f"quick preset, c = {args.cohesion:g} Pa, rigid fragments, limit {args.limit}, sample "
          f"{args.sample or f'seed {args.seed}'}; per-step rows: {args.out}", flush=True)
    rows, cpu = run(params, sample, args.strain, args.out)
    summary(rows, cpu, args.limit)
    return 0


if __name__ == "__main__":
    sys.exit(main())
