"""What threads buy a World step (World.threads: detection and assembly; docs/design.md, Threads).

    .venv/bin/python benchmarks/threads.py [--scenes lattice,aqueduct] [--threads 1,2] [--grains 855]
        [--rounds 6] [--steps-per-round 4] [--sweep serial|coloured]

Scenes: ``lattice`` (benchmarks/lattice_step.py's: the paper's 855 grains, bonded at 100 kPa, on a
lattice where neighbours touch, gravity off) and ``aqueduct`` (LMGC90's Aqueduc_PR at its own
settings, scenes.load_npz). One World per scene; after 3 warm-up steps the thread counts take turns,
``--steps-per-round`` steps each, for ``--rounds`` rounds, so that every count sees the same load on
a shared machine (results do not depend on the count, so one World serves them all). Prints, per
scene and thread count, the median per step of: wall ms, CPU ms (process time, all threads), the
calling thread's CPU ms (time.thread_time: on a machine with a free core per thread, about the
wall time, since the caller works its share and then waits for the others, off the CPU),
detection (broad and narrow phase), assembly and solver wall ms, the rest (free velocities,
outputs, position update), sweeps and rows. Appends to benchmarks/results/<machine>/threads.csv.
"""
from __future__ import annotations

import argparse
import csv
import statistics
import sys
import time
import warnings
from pathlib import Path


import grainbreak
from grainbreak import scenes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lattice_step import lattice_world  # noqa: E402
from machine import machine_name  # noqa: E402

AQUEDUCT = Path(__file__).resolve().parents[1] / "tests" / "data" / "scenes" / "aqueduc_pr.npz"
COLUMNS = ["scene", "threads", "sweep", "steps", "wall_ms", "cpu_ms", "caller_cpu_ms", "detection_ms", "assembly_ms", "solver_ms",
           "other_ms", "sweeps", "rows", "bond_points"]


def measure(world, counts, rounds, steps_per_round, sweep="serial"):
    """Per thread count: lists of per-step figures, the counts taking turns."""
    world.coloured_sweep = sweep == "coloured"
    world.step(3)
    per = {t: {k: [] for k in ("wall", "cpu", "caller_cpu", "detection", "assembly", "solver", "sweeps", "rows", "bond_points")}
           for t in counts}
    for _ in range(rounds):
        for t in counts:
            world.threads = t
            for _ in range(steps_per_round):
                t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
                world.step()
                wall, cpu, caller = time.perf_counter() - t0, time.process_time() - c0, time.thread_time() - m0
                s = world.solver_stats
                for key, value in (("wall", wall), ("cpu", cpu), ("caller_cpu", caller), ("detection", s["detection_seconds"]),
                                   ("assembly", s["assembly_seconds"]), ("solver", s["solver_seconds"]),
                                   ("sweeps", s["iterations"]), ("rows", s["contacts"]),
                                   ("bond_points", s["bond_points"])):
                    per[t][key].append(value)
    return per


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default="lattice,aqueduct")
    ap.add_argument("--threads", default="1,2", help="thread counts, comma-separated (0: the hardware's)")
    ap.add_argument("--grains", type=int, default=855, help="lattice scene: grains")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--steps-per-round", type=int, default=4)
    ap.add_argument("--sweep", default="serial", choices=("serial", "coloured"),
                    help="serial: assembly order (the default); coloured: World.coloured_sweep")
    args = ap.parse_args(argv)
    counts = [int(t) for t in args.threads.split(",")]
    out = Path(__file__).resolve().parent / "results" / machine_name() / "threads.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    new_file = not out.exists()
    with warnings.catch_warnings(), open(out, "a", newline="") as f:
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        if new_file:
            writer.writeheader()
        for scene in args.scenes.split(","):
            world = lattice_world(args.grains) if scene == "lattice" else scenes.load_npz(AQUEDUCT)[0]
            per = measure(world, counts, args.rounds, args.steps_per_round, args.sweep)
            print(f"{scene}: {world.num_bodies} bodies, medians of {args.rounds * args.steps_per_round} steps per count "
                  f"(sweep {args.sweep})")
            print("threads  wall ms   CPU ms  caller CPU ms  detection  assembly  solver  other  sweeps   rows")
            for t in counts:
                m = {k: statistics.median(v) for k, v in per[t].items()}
                other = statistics.median(w - d - a - s for w, d, a, s in
                                          zip(per[t]["wall"], per[t]["detection"], per[t]["assembly"], per[t]["solver"]))
                row = {"scene": scene, "threads": world.threads if t == 0 else t, "sweep": args.sweep,
                       "steps": len(per[t]["wall"]), "wall_ms": 1e3 * m["wall"], "cpu_ms": 1e3 * m["cpu"],
                       "caller_cpu_ms": 1e3 * m["caller_cpu"],
                       "detection_ms": 1e3 * m["detection"], "assembly_ms": 1e3 * m["assembly"],
                       "solver_ms": 1e3 * m["solver"], "other_ms": 1e3 * other, "sweeps": m["sweeps"],
                       "rows": m["rows"], "bond_points": m["bond_points"]}
                writer.writerow({k: f"{v:.4g}" if isinstance(v, float) else v for k, v in row.items()})
                f.flush()
                print(f"{row['threads']:7d} {row['wall_ms']:8.2f} {row['cpu_ms']:8.2f} {row['caller_cpu_ms']:14.2f} "
                      f"{row['detection_ms']:10.2f} "
                      f"{row['assembly_ms']:9.2f} {row['solver_ms']:7.2f} {row['other_ms']:6.2f} {row['sweeps']:7.1f} "
                      f"{row['rows']:6.0f}")


if __name__ == "__main__":
    main()
