"""Time generating and meshing grains: `python benchmarks/generate_grains.py [--grains 1000] [--repeats 5]`.

Prints the median (and min/max) wall time over repeats of: drawing the points of n grains
(polyhedron_points, vectorised), generating n grains with their hulls (random_polyhedra), the
paper's oedometer population (oedometer_grains), and meshing n oedometer grains into ~12
subgrains with gmsh (mesh_polyhedra, one session), with the distribution of tet counts.
"""
import argparse
import statistics
import time

import numpy as np

from grainbreak.grains import oedometer_grains, polyhedron_points, random_polyhedra
from grainbreak.meshing import mesh_polyhedra


def timed(fn, repeats):
    times, result = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return result, times


def report(name, times, n):
    med = statistics.median(times)
    print(f"{name:<42s} median {med:8.4f} s  ({1e3 * med / n:7.3f} ms/grain; min {min(times):.4f}, "
          f"max {max(times):.4f}, {len(times)} runs)")


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--grains", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--mesh-repeats", type=int, default=1)
    parser.add_argument("--subgrains", type=int, default=12)
    args = parser.parse_args()
    n = args.grains
    _, t = timed(lambda: polyhedron_points(0.04, 1.0, 4, 2, n_grains=n, seed=1), args.repeats)
    report(f"points of {n} grains (4 x 2 per half-plane)", t, n)
    _, t = timed(lambda: random_polyhedra(n, 0.04, 1.0, 4, 2, seed=1), args.repeats)
    report(f"{n} grains with hulls", t, n)
    grains, t = timed(lambda: oedometer_grains(n, seed=1), args.repeats)
    report(f"{n} oedometer grains (8-14 vertices)", t, n)
    meshes, t = timed(lambda: mesh_polyhedra(grains, args.subgrains), args.mesh_repeats)
    report(f"meshing {n} oedometer grains (target {args.subgrains})", t, n)
    counts = np.array([m.n_tets for m in meshes])
    print(f"tets per grain: median {np.median(counts):.0f}, 5-95 % {np.percentile(counts, 5):.0f}-"
          f"{np.percentile(counts, 95):.0f}, min {counts.min()}, max {counts.max()}; "
          f"exactly {args.subgrains}: {np.mean(counts == args.subgrains):.0%}, "
          f"within +-2: {np.mean(abs(counts - args.subgrains) <= 2):.0%}")


if __name__ == "__main__":
    main()
