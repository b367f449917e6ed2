"""Does a loaded oedometer step converge when the plate does not push? (issue 9 §1)

    python benchmarks/oedometer_plate_speed.py [--seed 1] [--cohesion 1e5] [--limit 3000] [--steps 20]
        [--sample RESULTS] [--only NAME ...] [--rigid-fragments]
    python benchmarks/oedometer_plate_speed.py --mass-ratio

``--mass-ratio``: a column of three bonded cubes (6 tetrahedra each, rigid bonds) under a free plate
pressed by 10 N, gravity off, the plate's mass set to 1 to 1000 x the subgrains' (World.set_mass):
NLGS sweeps in each of 5 steps to tolerance 1e-3 (limit 20 000). The implicit servo's plate weighs
sigma(t) A dt / plate_speed: 81 kg at 1e5 Pa on the quick preset. Then the implicit servo itself on
that column (a 0.45 kg plate at 9 N, ramping a decade per 0.01 s), 12 steps at 300 sweeps.

The quick preset is compressed under its servo (oedometer_options' stepping loop) up to the first
loaded step (sigma_v top > 5 kPa past strain 0.05). From that state, ``--steps`` steps are run
again at ``--limit`` sweeps with the plate driven in each of these ways: the servo as in the run;
held still (imposed speed 0); imposed at 0.1 and 0.01 x plate_speed; and the implicit servo
(control="stress_implicit", a plate of mass sigma(t) A dt / plate_speed); and the servo / the held
plate with every subgrain given the median subgrain mass (World.set_mass, inertia scaled with it:
whether the spread of subgrain masses, 148 x on the quick sample, is what slows NLGS; a diagnostic,
not a model). ``--sample`` compresses the deposited sample of a results file instead of depositing
one (no new gmsh meshes); ``--rigid-fragments`` runs it all with the rigid-fragment step. Per variant: steps that
reached the limit, mean sweeps per step, sigma_v top at the end, CPU s. If holding the plate
still converges where the servo's speed does not, the imposed plate motion is what the solver
cannot meet; if neither converges, the bonded packing under its load is.

Prints everything (results go to benchmarks/results/intel-xeon-processor-2cpu/oedometer_plate_speed.txt
by redirection). CPU seconds (time.process_time), the machine being shared.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings

import numpy as np

from grainbreak import ConvergenceWarning, oedometer
from oedometer_options import add_sample_arguments, compression_steps, sample_of  # (the script's folder is on sys.path)


def mass_ratio():
    from grainbreak.meshing import TetMesh, orient_tets
    from grainbreak.scenes import cube_tetrahedra

    a = 0.02
    meshes = []
    for k in range(3):
        tets = cube_tetrahedra((-a / 2, -a / 2, k * a), a)
        points, index = np.unique(tets.reshape(-1, 3), axis=0, return_inverse=True)
        meshes.append(TetMesh(points, orient_tets(points, index.reshape(-1, 4))))
    params = oedometer.OedometerParameters(box=(0.03, 0.03), max_size=0.02, cell_factor=1.01, n_grains=3,
                                           cohesion=1e6, max_iterations=20000)
    for ratio in (1, 10, 100, 1000):
        world, info = oedometer._compression_world(params, meshes)
        plate = info["plate"]
        world.set_mass(plate, ratio * float(world.masses[info["subgrains"]].mean()))
        world.impose_velocity(plate, linear=(0.0, 0.0, None), angular=(0.0, 0.0, 0.0))
        world.apply_force(plate, (0.0, 0.0, -10.0))
        sweeps = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            for _ in range(5):
                world.step()
                sweeps.append(world.solver_stats["iterations"])
        print(f"plate / subgrain mass {ratio:5d}: sweeps per step {sweeps}, plate reaction "
              f"{world.reaction(plate)[2]:.3f} N (load 10 N)", flush=True)
    # The implicit servo on the same column (1e4 Pa x 9e-4 m^2 = 9 N: a 0.45 kg plate at dt 1e-3 s),
    # at the oedometer's limit of 300 sweeps.
    params = params.replace(control="stress_implicit", stress_start=1e4, stress_decade_time=0.01, max_iterations=300)
    world, info = oedometer._compression_world(params, meshes)
    plate = info["plate"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for step in range(12):
            load = oedometer.applied_stress(params, world.time) * params.box[0] * params.box[1]
            oedometer._drive_plate(world, params, plate)
            world.step()
            s = world.solver_stats
            print(f"implicit servo on the column, step {step}: load {load:.2f} N, plate mass {world.masses[plate]:.3f} kg "
                  f"({world.masses[plate] / world.masses[info['subgrains']].mean():.0f} x a subgrain), reaction "
                  f"{world.reaction(plate)[2]:.2f} N, plate speed {-world.velocities[plate][2] / params.plate_speed:.2f} "
                  f"v_max, {s['iterations']} sweeps, converged {s['converged']}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_sample_arguments(ap)
    ap.add_argument("--limit", type=int, default=3000)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--only", nargs="+", default=None)
    ap.add_argument("--rigid-fragments", action="store_true")
    ap.add_argument("--mass-ratio", action="store_true")
    args = ap.parse_args(argv)
    if args.mass_ratio:
        mass_ratio()
        return 0
    params = oedometer.preset("quick", seed=args.seed, cohesion=args.cohesion, rigid_fragments=args.rigid_fragments)
    sample = sample_of(args, params)
    world, info = oedometer._compression_world(params, sample["deposited"])
    plate, area = info["plate"], params.box[0] * params.box[1]
    last = 0.0
    for strain, last in compression_steps(params, world, info):
        if strain > 0.05 and last > 5e3:
            break
    print(f"seed {args.seed}, c = {args.cohesion:g} Pa, rigid_fragments={args.rigid_fragments}: loaded state at step {world.step_count}, strain {strain:.4f}, "
          f"sigma_v top {last / 1e3:.2f} kPa, sigma(t) {oedometer.applied_stress(params, world.time) / 1e3:.2f} kPa, "
          f"{world.solver_stats['contacts']} points ({world.solver_stats['bond_points']} bond points)")
    start = world.state()
    v_servo = params.plate_speed * min(1.0, max(0.0, 1.0 - last / oedometer.applied_stress(params, world.time)))
    variants = {"servo (as run)": None, "held still": 0.0, "0.1 x plate_speed": 0.1 * params.plate_speed,
                "0.01 x plate_speed": 0.01 * params.plate_speed, "implicit servo": "implicit",
                "servo, equal subgrain masses": None, "held still, equal subgrain masses": 0.0}
    bodies = np.append(info["subgrains"], plate)
    masses = world.masses[bodies]
    inertias = [world.inertia(int(i)) for i in bodies]
    median = float(np.median(world.masses[info["subgrains"]]))
    for name, speed in variants.items():
        if args.only is not None and name not in args.only:
            continue
        world.restore(start)
        world.set_solver(max_iterations=args.limit)
        p = params.replace(control="stress_implicit") if speed == "implicit" else params
        if "equal subgrain masses" in name:
            for i in info["subgrains"]:
                world.set_mass(int(i), median)
        sweeps, capped, stress = [], 0, last
        cpu = time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            for _ in range(args.steps):
                if speed is None or speed == "implicit":
                    oedometer._drive_plate(world, p, plate, stress)
                else:
                    world.impose_velocity(plate, linear=(0.0, 0.0, -speed), angular=(0.0, 0.0, 0.0))
                world.step()
                stress = world.reaction(plate)[2] / area
                s = world.solver_stats
                sweeps.append(s["iterations"] + s["fallback_sweeps"])
                capped += not s["converged"]
        cpu = time.process_time() - cpu
        for i, m, inertia in zip(bodies, masses, inertias):
            world.set_mass(int(i), float(m), inertia)
        print(f"{name:20s}: {capped}/{args.steps} steps at the limit {args.limit}, {np.mean(sweeps):.0f} sweeps/step "
              f"(min {min(sweeps)}), sigma_v top at the end {stress / 1e3:.2f} kPa, plate speed "
              f"{-world.velocities[plate][2]:.2e} m/s, {cpu:.1f} CPU s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
