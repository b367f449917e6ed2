"""Cost of one World step at the oedometer's scale, without its deposition: the paper's grains
(grains.oedometer_grains, 4 cm, meshed into ~10 tetrahedra, bonded at 100 kPa) on a cubic lattice
whose pitch makes neighbouring grains touch, gravity off.

    .venv/bin/python benchmarks/lattice_step.py [--grains 855] [--pitch 0.036] [--steps 20]

Prints bodies, bond points, contact points, pairs tested, ms per step and its detection (broad and
narrow phase), assembly and solver parts (median of the timed steps' stats), and detection time per body: what a step of the paper's
oedometer costs before sweeps per step are counted (the solver's share grows with them).
"""
from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np

import grainbreak
from grainbreak import grains, meshing


def lattice_world(n_grains, pitch=0.036):
    """The scene: n_grains paper grains (4 cm, ~10 subgrains, 100 kPa) on a cubic lattice of the
    given pitch (m), with the oedometer compression's solver settings (Siconos' criterion, no
    polish: OedometerParameters' defaults, not the World's, which cap bonded steps)."""
    meshes = [meshing.mesh_polyhedron(v, 10) for v in grains.oedometer_grains(n_grains, 0.04, seed=0)]
    world = grainbreak.World(1e-4, gravity=(0, 0, 0), friction=0.5, tolerance=1e-3, max_iterations=50,
                             criterion="siconos", polish=False)
    side = int(np.ceil(n_grains ** (1 / 3)))
    for i, m in enumerate(meshes):
        offset = np.array([i % side, (i // side) % side, i // (side * side)]) * pitch
        world.add_grain(meshing.TetMesh(m.points + offset, m.tets), 2600.0, 1e5)
    return world


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=855)
    ap.add_argument("--pitch", type=float, default=0.036, help="lattice pitch, m (grains are 4 cm at most)")
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args(argv)
    world = lattice_world(args.grains, args.pitch)
    detect, assemble, solve, wall = [], [], [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        world.step(3)
        for _ in range(args.steps):
            t0 = time.perf_counter()
            world.step()
            wall.append(time.perf_counter() - t0)
            stats = world.solver_stats
            detect.append(stats["detection_seconds"])
            assemble.append(stats["assembly_seconds"])
            solve.append(stats["solver_seconds"])
    s = world.solver_stats
    print(f"{args.grains} grains: {world.num_bodies} bodies, {s['bond_points']} bond points, "
          f"{s['contacts'] - s['bond_points']} contact points, {s['pairs_tested']} pairs tested, "
          f"{s['iterations']} sweeps in the last step")
    print(f"ms per step {1e3 * statistics.median(wall):.1f}: detection {1e3 * statistics.median(detect):.1f}, "
          f"assembly {1e3 * statistics.median(assemble):.1f}, solver {1e3 * statistics.median(solve):.1f}; "
          f"detection {1e6 * statistics.median(detect) / world.num_bodies:.2f} us per body")


if __name__ == "__main__":
    main()
