"""Bit-identity check for speed work on World.step (docs/design.md, Cost of a step): state hashes
(oedometer.state_hash: SHA-256 of World.state()) and a few counts after short runs of scenes that
cover the step's code paths, to compare a build against a reference saved from another build.

    python benchmarks/state_hashes.py --save ref.json        # on the reference build
    python benchmarks/state_hashes.py --check ref.json       # after the change: exits 1 on a mismatch
    python benchmarks/state_hashes.py --check ref.json --threads 2   # every World on 2 threads

Scenes: LMGC90's aqueduct (400 steps, its own settings), a pile of bonded grains under a plate
(scenes.grain_pile, 300 steps, cohesion 1e3 Pa so that bonds break), a crush of one gmsh grain
between plates (plate driven down at 5 cm/s until bonds break; rigid bonds), the same with
elastic bonds (young_modulus), a drop of tetrahedra and boxes under the velocity criterion and
the hybrid solver. gmsh's meshes depend on the process (meshing.mesh_polyhedron): the grains are
meshed once and stored in --meshes (default benchmarks/results/state_hash_meshes.npz, created when
missing), so two builds compare on the same meshes.

References built on this machine (benchmarks/results/intel-xeon-processor-2cpu/):
state_hashes_main_8ff993c.json (the World's former defaults, Siconos' criterion without the polish;
main 7207ab6 still matches it) and state_hashes_defaults_velocity_polish.json (the defaults since
the velocity criterion with the stick polish: the aqueduct, the grain pile and the velocity drop
differ from the former, the crushes, which name their settings, do not; the hybrid drop differs
since the hybrid stops on the World's criterion, the velocity one at the defaults).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import grainbreak
from grainbreak import scenes
from grainbreak.meshing import TetMesh
from grainbreak.oedometer import state_hash

HERE = Path(__file__).resolve().parent
AQUEDUCT = HERE.parent / "tests" / "data" / "scenes" / "aqueduc_pr.npz"


def meshes(path):
    path = Path(path)
    if not path.exists():
        made = scenes.deposited_pile(n_grains=6, seed=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **{f"p{i}": m.points for i, m in enumerate(made)}, **{f"t{i}": m.tets for i, m in enumerate(made)})
    data = np.load(path)
    return [TetMesh(data[f"p{i}"], data[f"t{i}"]) for i in range(len(data.files) // 2)]


def summary(world, steps, cpu):
    s = world.solver_stats
    return {"hash": state_hash(world), "steps": steps, "contacts": int(s["contacts"]),
            "bond_points": int(s["bond_points"]), "intact": int(world.bonds()["intact"].sum()) if s["bond_points"] else 0,
            "cpu_s": round(cpu, 3)}


THREADS = [1]  # World.threads of every scene (--threads)


def run(world, steps, drive=None):
    if THREADS[0] != 1:
        world.threads = THREADS[0]
    c0 = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        for _ in range(steps):
            if drive:
                drive()
            world.step()
    return summary(world, steps, time.process_time() - c0)


def crush(mesh, **kw):
    world, _, _, upper = scenes.grain_crushing(mesh, 1e4, tolerance=1e-5, max_iterations=500, **kw)
    world.impose_velocity(upper, linear=(0.0, 0.0, -0.05), angular=(0.0, 0.0, 0.0))
    return run(world, 600)


def all_scenes(mesh_file):
    grains = meshes(mesh_file)
    out = {}
    world, _ = scenes.load_npz(AQUEDUCT)
    out["aqueduct_400"] = run(world, 400)
    world, _ = scenes.grain_pile(grains, cohesion=1e3, dt=1e-3)
    out["grain_pile_300"] = run(world, 300)
    out["crush_rigid"] = crush(grains[0])
    out["crush_elastic"] = crush(grains[0], young_modulus=1e9)
    world, _ = scenes.drop(n_tetrahedra=8, n_boxes=4, seed=3, criterion="velocity")
    out["drop_velocity_800"] = run(world, 800)
    world, _ = scenes.drop(n_tetrahedra=8, n_boxes=4, seed=4)
    world.set_solver(method="hybrid")
    out["drop_hybrid_800"] = run(world, 800)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--meshes", default=str(HERE / "results" / "state_hash_meshes.npz"))
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--save", help="write the hashes to this JSON file")
    group.add_argument("--check", help="compare with the hashes of this JSON file")
    parser.add_argument("--threads", type=int, default=1, help="World.threads of every scene (0: the hardware's)")
    args = parser.parse_args(argv)
    THREADS[0] = args.threads
    out = all_scenes(args.meshes)
    for name, r in out.items():
        print(f"{name:20} {r['hash'][:16]}  contacts {r['contacts']:5d}  bond points {r['bond_points']:5d}  "
              f"intact {r['intact']:5d}  CPU {r['cpu_s']:.2f} s")
    if args.save:
        Path(args.save).write_text(json.dumps(out, indent=1))
    if args.check:
        ref = json.loads(Path(args.check).read_text())
        bad = [k for k in ref if ref[k]["hash"] != out.get(k, {}).get("hash")]
        print("bit-identical to " + args.check if not bad else "DIFFERENT from " + args.check + ": " + ", ".join(bad))
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
