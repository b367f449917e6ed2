"""Oedometer cost (issue 9 §5): the paper preset's deposition and compression per step, and a
projection of a whole run per cohesion; optionally the quick preset's rate / dt independence.

    python benchmarks/oedometer.py [--preset paper] [--compression-steps 60] [--check-rate]
        [--threads N] [--coloured-sweep]

Prints, and appends to benchmarks/results/intel-xeon-processor-2cpu/oedometer.csv: phase, bodies,
contact points, bond points, sweeps per step, ms per step (median over blocks of steps), steps
per 1 % strain. The machine is shared (2 cores, several agents): times are contended, sweeps are
not. The projection is marked as one: measured ms per step x the steps a phase needs.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from grainbreak import ConvergenceWarning, oedometer, results

RESULTS = Path(__file__).parent / "results" / "intel-xeon-processor-2cpu" / "oedometer.csv"
#: CPU ns per row update of a sweep, measured on the quick preset's loaded runs (limit 3000, seed 1:
#: 95.8 CPU s for 1.04 M sweeps of about 2 500 rows; oedometer_convergence_limit3000.csv).
QUICK_NS_PER_ROW = 37.0


def islands(world, cut=()):
    """Independent islands of the last step's problem: bodies joined by a contact or an intact bond
    point, fixed bodies and bodies with an imposed velocity (the plate) cutting no link (they do
    not couple the problems on either side of them). Returns (islands with >= 1 point, bodies in
    the largest, points in the largest / all points)."""
    n = world.num_bodies
    c, b = world.contacts(), world.bonds()
    a = np.r_[c["body_a"], b["body_a"][b["intact"]]].astype(np.int64)
    z = np.r_[c["body_b"], b["body_b"][b["intact"]]].astype(np.int64)
    parent = np.arange(n)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    free = np.array([not world.is_fixed(i) for i in range(n)])
    free[list(cut)] = False
    for i, j in zip(a, z):
        if free[i] and free[j]:
            ri, rj = find(i), find(j)
            if ri != rj:
                parent[ri] = rj
    roots = np.array([find(i) for i in range(n)])
    # An island: the root of a point's free body (a point between two free bodies joins them).
    point_root = np.where(free[a], roots[a], roots[z])
    ids, counts = np.unique(point_root[free[a] | free[z]], return_counts=True)
    if len(ids) == 0:
        return 0, 0, 0.0
    big = ids[np.argmax(counts)]
    return int(len(ids)), int((roots[free] == big).sum()), float(counts.max() / len(point_root))


def timed_steps(world, steps, block=10, drive=None, cut=()):
    """Steps the world in blocks; returns (median ms per step over blocks, mean sweeps, stats),
    times in CPU ms (time.process_time: the machine is shared)."""
    times, sweeps, unconverged, detection, solver = [], [], 0, 0.0, 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for _ in range(max(1, steps // block)):
            t0 = time.process_time()
            for _ in range(block):
                if drive is not None:
                    drive()
                world.step()
                s = world.solver_stats
                sweeps.append(s["iterations"])
                unconverged += not s["converged"]
                detection += s["detection_seconds"] + s["assembly_seconds"]
                solver += s["solver_seconds"]
            times.append(1e3 * (time.process_time() - t0) / block)
    s = world.solver_stats
    n = len(sweeps)
    n_islands, largest_bodies, largest_share = islands(world, cut)
    return float(np.median(times)), float(np.mean(sweeps)), {
        "contacts": s["contacts"], "bond_points": s["bond_points"], "unconverged": unconverged, "steps": n,
        "detection_assembly_ms_per_step": 1e3 * detection / n, "solver_ms_per_sweep": 1e3 * solver / max(1, sum(sweeps)),
        "ns_per_row_update": 1e9 * solver / max(1, sum(sweeps)) / max(1, s["contacts"]),
        "islands": n_islands, "largest_island_bodies": largest_bodies, "largest_island_point_share": largest_share}


def record(rows, **row):
    rows.append(row)
    print("  " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()), flush=True)


def measure(preset, compression_steps, cohesion, deposition_steps=None, threads=1, coloured_sweep=False, **overrides):
    params = oedometer.preset(preset, cohesion=cohesion, **overrides)
    rows = []
    print(f"{preset} preset: {params.n_grains} grains, box {params.box} m (shared 2-core machine: times contended)")
    t0 = time.perf_counter()
    made = oedometer.make_sample(params)
    n_sub = int(made["counts"].sum())
    print(f"sample: {n_sub} subgrains, counts {made['histogram']}, generated and meshed in "
          f"{time.perf_counter() - t0:.1f} s")
    if deposition_steps is None:
        with tempfile.TemporaryDirectory() as tmp:
            rf = results.ResultsFile(Path(tmp) / "dep.h5", "oedometer", params)
            t0 = time.perf_counter()
            deposited, report = oedometer.deposit(params, rf, made["meshes"], progress=True)
            wall = time.perf_counter() - t0
            rf.close()
        record(rows, phase="deposition (whole run, to rest)", bodies=params.n_grains, steps=report["steps"],
               ms_per_step=1e3 * wall / report["steps"], wall_s=wall, height_m=report["height"],
               deepest_overlap_m=report["deepest_overlap"])
    else:
        # A measured part: deposition_steps steps (not necessarily at rest), then compression from there.
        world, bodies, _ = oedometer._deposition_world(params, made["meshes"])
        world.threads, world.coloured_sweep = threads, coloured_sweep
        p0, q0 = world.positions[bodies].copy(), world.orientations[bodies].copy()
        t0 = time.perf_counter()
        ms, sweeps, stats = timed_steps(world, deposition_steps, block=100)
        wall = time.perf_counter() - t0
        deposited = oedometer._rigid_motion(world, bodies, p0, q0, made["meshes"])
        record(rows, phase=f"deposition (first {deposition_steps} steps, {world.time:.2f} s)", bodies=params.n_grains,
               **stats, sweeps_per_step=sweeps, ms_per_step=ms, wall_s=wall,
               height_m=oedometer._sample_height(world, bodies),
               kinetic_energy_J=world.kinetic_energy(bodies),
               rest_threshold_J=params.rest_energy * 9.81 * float(world.masses[bodies].sum()) * params.max_size)
    world, info = oedometer._compression_world(params, deposited)
    world.threads, world.coloured_sweep = threads, coloured_sweep
    print(f"World.threads {world.threads}, coloured_sweep {coloured_sweep}")
    plate = info["plate"]
    area = params.box[0] * params.box[1]
    last = {"stress": 0.0}

    def drive():
        oedometer._drive_plate(world, params, plate, last["stress"])

    ms, sweeps, stats = timed_steps(world, compression_steps, drive=drive, cut=[plate])
    height = info["top"]
    steps_per_percent = 0.01 * height / (params.plate_speed * params.dt)
    record(rows, phase="compression (first steps)", bodies=len(info["subgrains"]), **stats, sweeps_per_step=sweeps,
           ms_per_step=ms, steps_per_percent_strain_at_full_speed=steps_per_percent,
           stress_top_kpa=world.reaction(plate)[2] / area / 1e3)
    # Projection: the servo moves at most at plate_speed, so max_strain needs at least this many steps.
    # CPU per step split by the (wall-clock) shares of detection + assembly and of the sweeps; a
    # sweep's CPU cost also from QUICK_NS_PER_ROW (the quick preset's loaded runs, cache-resident:
    # a lower bound), the first steps' sweeps carrying the error evaluations (an upper bound).
    steps = params.max_strain * 100 * steps_per_percent
    det = stats["detection_assembly_ms_per_step"]
    share = det / (det + sweeps * stats["solver_ms_per_sweep"])
    fixed = share * ms
    per_sweep_hi = (1 - share) * ms / max(sweeps, 1e-9)
    per_sweep_lo = QUICK_NS_PER_ROW * stats["contacts"] * 1e-6
    for limit in sorted({150, params.max_iterations}):
        lo, hi = fixed + limit * per_sweep_lo, fixed + limit * per_sweep_hi
        print(f"PROJECTION (not a measured run): compression to strain {params.max_strain} needs >= {steps:.0f} steps "
              f"(servo at full speed). CPU per step: {fixed:.0f} ms fixed (detection, assembly) + sweeps at "
              f"{per_sweep_lo:.1f}-{per_sweep_hi:.1f} ms each ({stats['contacts']} rows). Unloaded ({sweeps:.1f} sweeps): "
              f"{steps * ms / 3.6e6:.2f} h per cohesion; every step at a limit of {limit} sweeps (as loaded quick steps): "
              f"{lo / 1e3:.2f}-{hi / 1e3:.2f} s per step, {steps * lo / 3.6e6:.1f}-{steps * hi / 3.6e6:.1f} h per cohesion. "
              f"Under 1 h needs <= {3.6e6 / steps:.0f} ms per step: <= {(3.6e6 / steps - fixed) / per_sweep_hi:.0f}-"
              f"{(3.6e6 / steps - fixed) / per_sweep_lo:.0f} sweeps per step.")
    return rows


def rate_check(cohesion):
    """The quick preset at the chosen rate and dt, at half the rate (servo speed and ramp), and at
    half dt, on one sample: the curves' medians at common strains."""
    base = oedometer.preset("quick", cohesion=cohesion)
    variants = {"base": {}, "half rate": dict(plate_speed=base.plate_speed / 2,
                                              stress_decade_time=2 * base.stress_decade_time),
                "half dt": dict(dt=base.dt / 2, output_every=2 * base.output_every)}
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        sample = oedometer.prepare_sample(base)
        for name, kw in variants.items():
            t0 = time.perf_counter()
            summary = oedometer.run(base.replace(**kw), Path(tmp) / f"{name}.h5", sample=sample)
            _, c = oedometer.read_curves(Path(tmp) / f"{name}.h5")
            out[name] = c
            print(f"  {name}: {summary['steps']} steps, {time.perf_counter() - t0:.0f} s", flush=True)
    strains = np.linspace(0.02, min(c["strain_v"].max() for c in out.values()) * 0.95, 6)
    print("strain   " + "  ".join(f"{s:8.3f}" for s in strains))
    for key, scale, unit in (("stress_v_top", 1e-3, "kPa"), ("bonds_remaining", 100, "%"), ("void_ratio", 1, "")):
        for name, c in out.items():
            w = base.median_window
            from grainbreak.granulometry import running_median

            y = running_median(c[key], w) * scale
            x = running_median(c["strain_v"], w)
            print(f"{key} {unit} {name:10s} " + "  ".join(f"{np.interp(s, x, y):8.4g}" for s in strains))
        base_y = running_median(out["base"][key], base.median_window)
        noise = float(np.std(out["base"][key] - base_y))
        print(f"  noise of {key} (std of raw - median, base run): {noise * scale:.4g} {unit}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--compression-steps", type=int, default=60)
    parser.add_argument("--cohesion", type=float, default=1e7)
    parser.add_argument("--check-rate", action="store_true", help="also run the quick preset's rate/dt check")
    parser.add_argument("--max-deposition-time", type=float, default=8.0, help="s of simulated deposition at most")
    parser.add_argument("--deposition-steps", type=int, default=None,
                        help="measure only this many deposition steps, then compress the sample as it is then")
    parser.add_argument("--max-iterations", type=int, default=None, help="compression sweep limit (default: the preset's)")
    parser.add_argument("--threads", type=int, default=1, help="World.threads of the measured steps (0: the hardware's)")
    parser.add_argument("--coloured-sweep", action="store_true", help="World.coloured_sweep for the measured steps")
    args = parser.parse_args(argv)
    extra = {} if args.max_iterations is None else {"max_iterations": args.max_iterations}
    rows = measure(args.preset, args.compression_steps, args.cohesion, args.deposition_steps,
                   threads=args.threads, coloured_sweep=args.coloured_sweep,
                   max_deposition_time=args.max_deposition_time, **extra)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    new = not RESULTS.exists()
    with RESULTS.open("a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(["date", "preset", "row"])
        for row in rows:
            writer.writerow([time.strftime("%Y-%m-%dT%H:%M:%S"), args.preset, json.dumps(row)])
    if args.check_rate:
        rate_check(args.cohesion)
    return 0


if __name__ == "__main__":
    sys.exit(main())
