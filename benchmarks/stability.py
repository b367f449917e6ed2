"""Stability stress cases (issue 11 §4), each printing its physical check and its cost.

    .venv/bin/python benchmarks/stability.py                       # every case, long versions
    .venv/bin/python benchmarks/stability.py --cases pyramid,energy --scale 0.1   # some, shorter

The long versions of tests/test_stability.py, on the scene builders of grainbreak.scenes:

- tower: 20 boxes (0.1 m) on a plane at the defaults (dt 1e-3; velocity criterion, stick polish):
  drift below 1e-6 of a box size over 10^4 steps, every step converged (issue 11's target); also
  with Siconos' criterion and no polish (the defaults before them);
- pyramid: 210 cubes, base 20, at the defaults: the same drift measure (target 1e-6 of a size, the
  tower's) and the test's "stands" criterion (1e-3 of a size); also with Siconos' criterion and
  no polish;
- overlap: 27 cubes overlapping by 25 %: kinetic energy never above what gravity released plus
  1e-6 M g L (the push-out injects nothing, MODEL.md §4), overlaps kept;
- dt: the drop scene for 1 s at dt 1e-4 ... 1 s: finite states, bodies left in the box, deepest
  penetration / body size, sweeps per step (where quality degrades);
- cohesion: ten bonded pairs, c_n 1 Pa ... 1e9 Pa, in one scene and each alone, at tolerances
  1e-4 and 1e-6: same breaking decisions, and the step against the hand value;
- energy: the closed drop scene over 10^5 steps of 1e-5 s (its whole fall and settling) at
  theta = 1 and 1/2 (tolerance 1e-12, hybrid):
  the largest one-step rise of K + V in eps E_abs (round-off: <= 16 at theta = 1; reported at 1/2,
  where the scheme's contact work r.(u_i + u_i+1)/2 can be positive: docs/design.md);
- pile: bodies from 1 mm to 10 cm, nlgs and hybrid, Siconos' criterion and the velocity one (NLGS
  with the stick polish): settled, deepest penetration / smaller size.

Every row (case, variant, steps, measure, value, target, passed, sweeps per step, unconverged
steps, CPU seconds) is printed and appended to benchmarks/results/<machine>/stability.csv as
soon as it is measured. CPU seconds are time.process_time() (the machine may be shared: sweeps
are the machine-independent cost). Exit status 1 if a case misses its target (the rows of the old
defaults, OLD_DEFAULTS, are for comparison and do not count).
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
from grainbreak import scenes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_name  # noqa: E402

FIELDS = ["date", "case", "variant", "steps", "measure", "value", "target", "passed", "sweeps_per_step",
          "unconverged", "cpu_s"]


class Runner:
    """Steps a World, counting sweeps and unconverged steps, CPU time included, warnings off."""

    def __init__(self, world):
        self.world, self.steps, self.sweeps, self.unconverged, self.cpu = world, 0, 0, 0, 0.0

    def step(self, count=1):
        t0 = time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
            for _ in range(count):
                self.world.step()
                self.sweeps += self.world.solver_stats["iterations"]
                self.unconverged += not self.world.solver_stats["converged"]
        self.steps += count
        self.cpu += time.process_time() - t0

    def row(self, case, variant, measure, value, target, passed=None):
        return {"case": case, "variant": variant, "steps": self.steps, "measure": measure, "value": value,
                "target": target, "passed": (value <= target) if passed is None else passed,
                "sweeps_per_step": self.sweeps / max(self.steps, 1), "unconverged": self.unconverged,
                "cpu_s": self.cpu}


def potential(world, bodies, g=9.81):
    return g * float((world.masses[bodies] * world.positions[bodies, 2]).sum())


#: The variant of the tower and the pyramid at the defaults before the velocity criterion and the
#: stick polish (docs/design.md, Stillness): reported beside the defaults, not counted in the exit status.
OLD_DEFAULTS = "criterion siconos, no polish"


def drift_rows(case, world, bodies, size, steps, variant="defaults"):
    run = Runner(world)
    x0 = world.positions[bodies].copy()
    run.step(steps)
    drift = float(np.linalg.norm(world.positions[bodies] - x0, axis=1).max()) / size
    rows = [run.row(case, variant, "drift / size", drift, 1e-6, drift < 1e-6 and run.unconverged == 0)]
    if case.startswith("pyramid"):
        rows.append(run.row(case, variant, "drift / size (stands)", drift, 1e-3))
    return rows


def case_tower(scale):
    world, boxes = scenes.box_stack(20)
    rows = drift_rows("tower of 20 boxes", world, boxes, 0.1, int(10_000 * scale))
    # The defaults before the velocity criterion and the stick polish (docs/design.md, Stillness).
    world, boxes = scenes.box_stack(20, criterion="siconos", polish=False)
    return rows + drift_rows("tower of 20 boxes", world, boxes, 0.1, int(10_000 * scale),
                             OLD_DEFAULTS)


def case_pyramid(scale):
    world, boxes = scenes.box_pyramid(20)
    rows = drift_rows("pyramid of 210 boxes (base 20)", world, boxes, 0.1, int(10_000 * scale))
    world, boxes = scenes.box_pyramid(20, criterion="siconos", polish=False)
    return rows + drift_rows("pyramid of 210 boxes (base 20)", world, boxes, 0.1, int(10_000 * scale),
                             OLD_DEFAULTS)


def case_overlap(scale):
    size = 0.1
    world, cubes = scenes.overlapping_cubes(3, overlap=0.25, size=size)
    run, m_g_l = Runner(world), world.masses[cubes].sum() * 9.81 * size
    v0, x0, worst = potential(world, cubes), world.positions[cubes].copy(), -np.inf
    for _ in range(int(10_000 * scale)):
        run.step()
        worst = max(worst, world.kinetic_energy(cubes) - (v0 - potential(world, cubes)))
    moved = float(np.abs(world.positions[cubes] - x0).max()) / size
    return [run.row("27 cubes, 25 % overlaps", "defaults", "(K - gravity work) / (M g L)", worst / m_g_l, 1e-6),
            run.row("27 cubes, 25 % overlaps", "defaults", "largest displacement / L", moved, 1e-6)]


def case_dt(scale):
    rows, size, duration = [], 0.05, max(1.0 * scale, 0.05)
    for dt in [1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1, 3e-1, 1.0]:
        world, bodies = scenes.drop(n_tetrahedra=12, n_boxes=8, seed=1, dt=dt)
        condition = np.sqrt(2 * 9.81 * world.positions[bodies, 2].max()) * dt <= world.alert
        run, deepest, finite = Runner(world), 0.0, True
        for _ in range(max(5, int(round(duration / dt)))):
            run.step()
            finite &= bool(np.isfinite(world.positions).all() and np.isfinite(world.velocities).all())
            gaps = world.contacts()["gap"]
            deepest = max(deepest, float(-gaps.min())) if len(gaps) else deepest
        x = world.positions[bodies]
        inside = int(((x[:, 2] > 0) & (np.abs(x[:, :2]).max(axis=1) < 0.2)).sum())
        variant = f"dt {dt:g} ({'v_max dt <= alert' if condition else 'v_max dt > alert'})"
        # Quality is a target only where the detection condition holds; beyond, it is reported.
        target = (lambda t: t) if condition else (lambda t: float("nan"))
        rows += [run.row("drop scene, dt sweep", variant, "finite (1 = yes)", float(finite), 1.0, finite),
                 run.row("drop scene, dt sweep", variant, "bodies out of the box", float(len(bodies) - inside),
                         target(0.0), inside == len(bodies) or not condition),
                 run.row("drop scene, dt sweep", variant, "deepest penetration / size", deepest / size, target(0.1),
                         deepest < 0.1 * size or not condition)]
    return rows


def pull(cohesions, tolerance, steps=30, ramp=20.5):
    world, _, upper, bonds, area = scenes.bonded_tetrahedron_pairs(cohesions, tolerance=tolerance)
    for bond, c in zip(bonds, cohesions):
        world.set_bond_cohesion(bond, c, 100.0 * c)
    run, first = Runner(world), [None] * len(cohesions)
    for n in range(steps):
        for body, c in zip(upper, cohesions):
            world.apply_force(body, (0.0, 0.0, c * area * n / ramp))
        run.step()
        intact = world.bonds()["intact"].reshape(-1, 3)
        for k in range(len(cohesions)):
            if first[k] is None and not intact[k].all():
                first[k] = (n, int((~intact[k]).sum()))
    return first, run


def case_cohesion(scale):
    cohesions = [10.0 ** k for k in range(10)]
    rows = []
    for tolerance in (1e-4, 1e-6):
        together, run = pull(cohesions, tolerance)
        alone = [pull([c], tolerance)[0][0] for c in cohesions]
        differ = sum(a != b for a, b in zip(together, alone))
        off = sum(t != (21, 3) for t in together)
        variant = f"tolerance {tolerance:g}"
        rows += [run.row("cohesions 1 Pa - 1e9 Pa", variant, "pairs deciding otherwise than alone", float(differ), 0.0),
                 run.row("cohesions 1 Pa - 1e9 Pa", variant, "pairs not breaking at the hand step 21 (3 points)",
                         float(off), 0.0)]
        print(f"  tolerance {tolerance:g}: (step, points broken) together {together}, alone {alone}")
    return rows


def case_energy(scale):
    rows, eps = [], np.finfo(float).eps
    # dt 1e-5: the 10^5 steps are the whole fall and settling (1 s), contacts active throughout.
    for theta in (1.0, 0.5):
        world, bodies = scenes.drop(n_tetrahedra=6, n_boxes=4, seed=11, dt=1e-5, theta=theta, tolerance=1e-12,
                                    max_iterations=20000)
        world.set_solver(method="hybrid")
        run = Runner(world)
        previous, worst, rises, e0 = None, 0.0, 0, None
        for _ in range(int(100_000 * scale)):
            run.step()
            kinetic, v = world.kinetic_energy(bodies), potential(world, bodies)
            e, e_abs = kinetic + v, kinetic + abs(v)
            if previous is not None and e > previous:
                rises += 1
                worst = max(worst, (e - previous) / (eps * e_abs))
            previous, e0 = e, e if e0 is None else e0
        variant = f"theta {theta:g}, dt 1e-5, tolerance 1e-12, hybrid"
        # Round-off is the target at theta = 1; theta = 1/2's rises are the scheme's contact work
        # r.(u_i + u_i+1)/2 (docs/design.md; tests/test_stability.py checks them against it): reported.
        target = 16.0 if theta == 1.0 else float("nan")
        rows += [run.row("closed drop scene, energy", variant, "largest one-step rise of K + V (eps E_abs)", worst, target,
                         None if theta == 1.0 else True),
                 run.row("closed drop scene, energy", variant, "steps where K + V rose", float(rises), float("nan"), True),
                 run.row("closed drop scene, energy", variant, "E_end / E(step 1)", e / e0, float("nan"), True)]
    return rows


def case_pile(scale):
    rows = []
    for n, method, criterion in [(24, "nlgs", "siconos"), (24, "hybrid", "siconos"), (96, "nlgs", "siconos"),
                                 (24, "nlgs", "velocity"), (24, "hybrid", "velocity")]:
        # The velocity criterion with the stick polish for NLGS (the hybrid has none).
        polish = criterion == "velocity" and method == "nlgs"
        world, bodies, sizes = scenes.size_range_pile(n, criterion=criterion, polish=polish)
        world.set_solver(method=method)
        size = np.full(world.num_bodies, np.inf)
        size[bodies] = sizes
        run, worst, v0 = Runner(world), 0.0, potential(world, bodies)
        for _ in range(int(10_000 * scale)):
            run.step()
            c = world.contacts()
            if len(c["gap"]):
                worst = max(worst, float((-c["gap"] / np.minimum(size[c["body_a"]], size[c["body_b"]])).max()))
        x = world.positions[bodies]
        released = v0 - potential(world, bodies)
        variant = f"{n} bodies 1 mm - 10 cm, {method}, {criterion}" + (" + polish" if polish else "")
        rows += [run.row("size-range pile", variant, "finite (1 = yes)", float(np.isfinite(x).all()), 1.0,
                         bool(np.isfinite(x).all())),
                 run.row("size-range pile", variant, "K_end / released potential", world.kinetic_energy(bodies) / released,
                         1e-6),
                 run.row("size-range pile", variant, "deepest penetration / smaller size", worst, 0.01)]
    return rows


CASES = {"tower": case_tower, "pyramid": case_pyramid, "overlap": case_overlap, "dt": case_dt,
         "cohesion": case_cohesion, "energy": case_energy, "pile": case_pile}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", default=",".join(CASES), help="comma-separated subset of " + ", ".join(CASES))
    parser.add_argument("--scale", type=float, default=1.0, help="fraction of each case's steps (default 1: long versions)")
    args = parser.parse_args(argv)
    names = [c for c in args.cases.split(",") if c]
    unknown = [c for c in names if c not in CASES]
    if unknown:
        parser.error(f"unknown cases {unknown}; known: {', '.join(CASES)}")
    out = Path(__file__).resolve().parent / "results" / machine_name() / "stability.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    new = not out.exists()
    ok = True
    with out.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        if new:
            writer.writeheader()
        for name in names:
            print(f"{name}:", flush=True)
            for r in CASES[name](args.scale):
                ok &= bool(r["passed"]) or r["variant"] == OLD_DEFAULTS
                print(f"  {r['case']} [{r['variant']}] {r['steps']} steps: {r['measure']} = {r['value']:.3g} "
                      + (f"(target <= {r['target']:g}) -> {'ok' if r['passed'] else 'FAILED'}; "
                         if np.isfinite(r["target"]) else "(reported); ")
                      + f"{r['sweeps_per_step']:.1f} sweeps/step, {r['unconverged']} unconverged, "
                      f"{r['cpu_s']:.1f} CPU s (shared machine)", flush=True)
                writer.writerow({"date": time.strftime("%Y-%m-%d %H:%M"), **r})
                f.flush()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
