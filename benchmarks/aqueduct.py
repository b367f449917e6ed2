"""LMGC90's Aqueduc_PR (321 polyhedra on a plane) with LMGC90's settings, beside LMGC90's figures.

    .venv/bin/python benchmarks/aqueduct.py [--steps 2400] [--repeats 1] [--tolerance T] [--exact]
        [--criterion velocity|siconos] [--polish|--no-polish] [--no-still-pairs]

With no flag the World's defaults (criterion "velocity", stick polish on: docs/design.md,
Stillness); ``--criterion siconos --no-polish`` gives the defaults before them. It prints how many
steps kept a stick polish and its factorisations per step; ``--no-still-pairs`` turns off the reuse of still pairs' narrow phase and
rows (World.reuse_still_pairs; exact, so only the time changes).
Prints ms per step (wall and CPU: process time), contacts and sweeps per step, ns per contact-point update, the detection and
solver shares, and how still the structure stays (issue 11): the largest block displacement and
the deepest penetration (most negative contact gap of the step) at steps/6, steps/2, 2 steps/3
and steps (400 / 1 200 / 1 600 / 2 400 for 2 400 steps), with their growth over the last third.
``--exact`` also measures the deepest penetration at the end by an independent separating-axis
computation in numpy on the bodies' vertices (face normals and edge-edge axes of the contacting
pairs). Results are appended to benchmarks/results/<machine>/aqueduct.csv.

Targets (issue 11, 2 400 steps at the scene's defaults): displacement <= 1e-8 m, grown by <= 1e-9 m
over the last 800 steps; penetration <= 3.1e-6 m, grown by <= 1e-8 m; every step converged.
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
# LMGC90, from tests/data/scenes/README.md and issue 11: the 2 400-step run on an Intel Xeon 2-vCPU machine.
LMGC90 = {"ms_per_step": 423.0, "contacts": 4179, "sweeps": 203.0, "ns_per_update": 827.0}
LMGC90_STILL = "LMGC90 (2 400 steps): displacement 2.5e-9 m, penetration 3.0e-6 m unchanged from t = 0"


def _edges(vertices, faces):
    """Unit edge directions (#E by 3) of a convex body from its faces' vertex loops."""
    pairs = {tuple(sorted((f[k], f[(k + 1) % len(f)]))) for f in faces for k in range(len(f))}
    d = np.array([vertices[j] - vertices[i] for i, j in pairs])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _face_normals(vertices, faces):
    n = []
    for f in faces:
        p = vertices[f]
        v = np.cross(p[1] - p[0], p[2] - p[0])
        n.append(v / np.linalg.norm(v))
    return np.array(n)


def exact_penetration(world, pairs):
    """Deepest interpenetration (m, >= 0) over the given body pairs by the separating-axis theorem:
    depth = min over the candidate axes (both bodies' face normals, cross products of their edges)
    of the overlap of the two vertex projections; an axis with no overlap means depth 0."""
    cache = {}

    def geometry(i):
        if i not in cache:
            v = world.body_vertices(int(i))
            f = world.body_faces(int(i))
            cache[i] = (v, _face_normals(v, f), _edges(v, f))
        return cache[i]

    deepest = 0.0
    for a, b in pairs:
        va, na, ea = geometry(a)
        vb, nb, eb = geometry(b)
        cross = np.cross(ea[:, None, :], eb[None, :, :]).reshape(-1, 3)
        norms = np.linalg.norm(cross, axis=1)
        axes = np.vstack([na, nb, cross[norms > 1e-9] / norms[norms > 1e-9, None]])
        pa, pb = va @ axes.T, vb @ axes.T
        overlap = np.minimum(pa.max(0) - pb.min(0), pb.max(0) - pa.min(0))
        deepest = max(deepest, max(0.0, float(overlap.min())))
    return deepest


def run(path, steps, tolerance=None, exact=False, criterion=None, max_iterations=None, polish=None,
        still_pairs=True):
    overrides = {} if tolerance is None else {"tolerance": tolerance, "max_iterations": 100_000}
    if polish is not None:
        overrides["polish"] = polish
    if criterion is not None:
        overrides["criterion"] = criterion
    if max_iterations is not None:
        overrides["max_iterations"] = max_iterations
    world, info = scenes.load_npz(path, **overrides)
    world.reuse_still_pairs = still_pairs
    blocks = np.nonzero(~info["fixed"])[0]
    x0 = world.positions[blocks].copy()
    checkpoints = sorted({max(1, steps // 6), max(1, steps // 2), max(1, 2 * steps // 3), steps})
    per_step, cpu, detect, solve, contacts, sweeps, errors, factorized = [], [], [], [], [], [], [], []
    unconverged, polished, at = 0, 0, {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        for k in range(1, steps + 1):
            t0, c0 = time.perf_counter(), time.process_time()
            world.step()
            per_step.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            s = world.solver_stats
            detect.append(s["detection_seconds"] + s["assembly_seconds"])
            solve.append(s["solver_seconds"])
            contacts.append(s["contacts"])
            sweeps.append(s["iterations"])
            errors.append(s["error"])
            factorized.append(s["factorizations"])
            unconverged += not s["converged"]
            polished += s["polishes"] > 0
            if k in checkpoints:
                gaps = world.contacts()["gap"]
                moved = float(np.linalg.norm(world.positions[blocks] - x0, axis=1).max())
                at[k] = (moved, max(0.0, -float(gaps.min())) if len(gaps) else 0.0)
    updates = float(np.dot(contacts, np.maximum(sweeps, 1)))
    third = checkpoints[-2] if len(checkpoints) > 1 else steps
    result = {
        "ms_per_step": 1e3 * np.mean(per_step), "cpu_ms_per_step": 1e3 * np.mean(cpu), "detect_ms": 1e3 * np.mean(detect),
        "solve_ms": 1e3 * np.mean(solve), "contacts": float(np.mean(contacts)), "sweeps": float(np.mean(sweeps)),
        "ns_per_update": 1e9 * np.sum(solve) / updates, "max_error": float(np.max(errors)),
        "unconverged": unconverged, "polished_steps": polished,
        "factorizations": float(np.mean(factorized)),
        "moved_m": at[steps][0], "moved_growth_m": at[steps][0] - at[third][0],
        "penetration_m": at[steps][1], "penetration_growth_m": at[steps][1] - at[third][1],
    }
    for k in checkpoints:
        result[f"moved_{k}"] = at[k][0]
        result[f"penetration_{k}"] = at[k][1]
    result["exact_penetration_m"] = float("nan")
    if exact:
        c = world.contacts()
        pairs = sorted({(int(a), int(b)) for a, b, g in zip(c["body_a"], c["body_b"], c["gap"]) if g < 0})
        result["exact_penetration_m"] = exact_penetration(world, pairs)
    return result, checkpoints


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2400)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--scene", default=str(SCENE))
    parser.add_argument("--tolerance", type=float, default=None,
                        help="the World's tolerance (default: the scene's, as scenes.load_npz reads it)")
    parser.add_argument("--criterion", choices=["velocity", "siconos"], default=None,
                        help="the World's stopping criterion (default: the World's, 'velocity')")
    parser.add_argument("--max-iterations", type=int, default=None,
                        help="sweep limit (default: the scene's, or 100 000 with --tolerance)")
    parser.add_argument("--polish", action=argparse.BooleanOptionalAction, default=None,
                        help="the stick polish on or off (default: the World's, on; docs/design.md)")
    parser.add_argument("--no-still-pairs", action="store_true",
                        help="no reuse of still pairs' narrow phase and rows (World.reuse_still_pairs = False)")
    parser.add_argument("--exact", action="store_true", help="also the exact (separating-axis) penetration at the end")
    args = parser.parse_args(argv)
    outcomes = [run(args.scene, args.steps, args.tolerance, args.exact, args.criterion,
                    args.max_iterations, args.polish, not args.no_still_pairs) for _ in range(args.repeats)]
    checkpoints = outcomes[0][1]
    runs = [r for r, _ in outcomes]
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    tolerance = "scene default" if args.tolerance is None else f"{args.tolerance:g}"
    tolerance += f", criterion {args.criterion or 'default'}"
    tolerance += {None: ", polish default", True: ", polish", False: ", no polish"}[args.polish]
    tolerance += ", no still pairs" if args.no_still_pairs else ""
    print(f"aqueduct: {args.steps} steps, tolerance {tolerance}, median of {args.repeats} runs "
          "(shared machine: times are contended, sweeps are not)")
    print(f"{'':28} {'grainbreak':>12} {'LMGC90':>10} {'ratio':>8}")
    for key, label in [("ms_per_step", "ms per step"), ("contacts", "contacts per step"),
                       ("sweeps", "NLGS sweeps per step"), ("ns_per_update", "ns per contact update")]:
        ratio = LMGC90[key] / med[key] if med[key] else float("nan")
        print(f"{label:28} {med[key]:12.2f} {LMGC90[key]:10.1f} {ratio:8.2f}")
    print(f"{'CPU ms per step':28} {med['cpu_ms_per_step']:12.2f}  (process time: what contention does not inflate)")
    print(f"{'detection ms per step':28} {med['detect_ms']:12.2f}  ({100 * med['detect_ms'] / med['ms_per_step']:.0f}%)")
    print(f"{'solver ms per step':28} {med['solve_ms']:12.2f}  ({100 * med['solve_ms'] / med['ms_per_step']:.0f}%)")
    print("step  " + " ".join(f"{k:>9}" for k in checkpoints))
    print("moved " + " ".join(f"{med[f'moved_{k}']:9.2e}" for k in checkpoints) + "  m, largest block displacement")
    print("pen.  " + " ".join(f"{med[f'penetration_{k}']:9.2e}" for k in checkpoints) + "  m, deepest contact gap")
    print(f"growth over the last third: displacement {med['moved_growth_m']:.2e} m, "
          f"penetration {med['penetration_growth_m']:.2e} m")
    if args.exact:
        print(f"exact penetration at the end (separating axes, numpy): {med['exact_penetration_m']:.3e} m")
    print(f"unconverged steps {med['unconverged']:.0f}, max step error {med['max_error']:.2e}, "
          f"steps that kept a stick polish {med['polished_steps']:.0f}, "
          f"polish factorisations per step {med['factorizations']:.2f}")
    print(LMGC90_STILL)
    still = (med["moved_m"] <= 1e-8 and med["moved_growth_m"] <= 1e-9 and med["penetration_m"] <= 3.1e-6
             and med["penetration_growth_m"] <= 1e-8 and med["unconverged"] == 0)
    print("the aqueduct stands still (issue 11 targets met)" if still else "ISSUE 11 STILLNESS TARGETS NOT MET")
    out = Path(__file__).resolve().parent / "results" / machine_name() / "aqueduct_stillness.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    keys = [k for k in med if not k.startswith(("moved_", "penetration_")) or k.endswith("_m")]
    header = ["date", "steps", "repeats", "tolerance", *keys]
    if out.exists():
        # Rows of an older layout keep their values under their own column names (new ones empty).
        with out.open(newline="") as f:
            rows = list(csv.DictReader(f))
        if rows and list(rows[0].keys()) != header:
            with out.open("w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=header, restval="")
                writer.writeheader()
                writer.writerows({k: v for k, v in r.items() if k in header} for r in rows)
    new = not out.exists()
    with out.open("a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(header)
        writer.writerow([time.strftime("%Y-%m-%d %H:%M"), args.steps, args.repeats, tolerance,
                         *(f"{med[k]:.6g}" for k in keys)])
    return 0 if still else 1


if __name__ == "__main__":
    sys.exit(main())
