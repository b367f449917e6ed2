"""Command line: ``grainbreak demo|impact|crush|oedometer|plot|study`` (and ``python -m grainbreak ...``)."""
from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

from . import scenes
from ._core import ConvergenceWarning
from .vtk import VtkSeries


def run_demo(out_dir="out/demo", duration=0.6, frames=60, n_tetrahedra=24, n_boxes=12, seed=0):
    """Drops tetrahedra and boxes into a box; prints a summary and writes a VTK time series."""
    world, bodies = scenes.drop(n_tetrahedra=n_tetrahedra, n_boxes=n_boxes, seed=seed)
    steps = int(round(duration / world.dt))
    every = max(1, steps // frames)
    series = VtkSeries(out_dir, "drop")
    series.write(world)
    print(f"grainbreak demo: {n_tetrahedra} tetrahedra + {n_boxes} boxes dropped into a box, "
          f"dt = {world.dt:g} s, {steps} steps, alert = {world.alert:.3g} m")
    print(f"{'time (s)':>9} {'contacts':>9} {'sweeps':>7} {'error':>9} {'kinetic (J)':>12} {'ms/step':>8}")
    t0 = time.perf_counter()
    sweeps, unconverged = [], 0
    for k in range(1, steps + 1):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)  # counted and printed instead
            world.step()
        stats = world.solver_stats
        sweeps.append(stats["iterations"])
        unconverged += not stats["converged"]
        if k % every == 0:
            series.write(world)
        if k % (steps // 10) == 0:
            ms = 1e3 * (time.perf_counter() - t0) / k
            print(f"{world.time:9.4f} {stats['contacts']:9d} {stats['iterations']:7d} {stats['error']:9.2e} "
                  f"{world.kinetic_energy():12.4e} {ms:8.3f}")
    elapsed = time.perf_counter() - t0
    z = world.positions[bodies, 2]
    print(f"done: {elapsed:.2f} s wall, {1e3 * elapsed / steps:.3f} ms per step, "
          f"mean {np.mean(sweeps):.1f} sweeps per step, {unconverged} unconverged steps")
    print(f"bodies' heights: min {z.min():.4f} m, max {z.max():.4f} m; "
          f"kinetic energy now {world.kinetic_energy():.3e} J")
    print(f"VTK series: {Path(out_dir) / 'drop_bodies.pvd'} and drop_contacts.pvd (open in ParaView)")
    return world


def run_impact(out_dir="out/impact", cohesions=(1e4, 1e5, 1e6), speed=2.0, duration=0.04, seed=3):
    """Breakable grains dropped on a plate: fragments and intact bonds against cohesion."""
    print(f"grainbreak impact: a 4 cm grain of ~12 tetrahedra hits a plate at {speed:g} m/s")
    print(f"{'cohesion (Pa)':>14} {'subgrains':>10} {'fragments':>10} {'intact bonds':>13} {'largest (mm)':>13} "
          f"{'ms/step':>8} {'unconverged':>12}")
    mesh = scenes.impact_grain_mesh(seed=seed)  # one mesh: every cohesion breaks the same grain
    for cohesion in cohesions:
        world, bodies = scenes.grain_impact(cohesion, speed=speed, seed=seed, mesh=mesh)
        series = VtkSeries(out_dir, f"impact_c{cohesion:.0e}")
        steps = int(round(duration / world.dt))
        series.write(world)
        t0 = time.perf_counter()
        unconverged = 0
        for k in range(1, steps + 1):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)  # counted and printed instead
                world.step()
            unconverged += not world.solver_stats["converged"]
            if k % max(1, steps // 40) == 0:
                series.write(world)
        ms = 1e3 * (time.perf_counter() - t0) / steps
        f = world.fragments(bodies)
        print(f"{cohesion:14.0e} {len(bodies):10d} {len(f['size']):10d} {world.bonds()['intact'].mean():13.2f} "
              f"{1e3 * f['size'].max():13.2f} {ms:8.3f} {unconverged:12d}")
    print(f"VTK series in {out_dir}/ (impact_c*_bodies.pvd: colour by 'fragment'; *_bonds.pvd: 'intact', 'force')")


STUDY_HELP = """Run a parameter study: a grid of parameters x seeds, each run an independent run of an
experiment, on a local process pool (default: all cores) or an existing Dask cluster
(--scheduler). Running it again skips the runs done and retries the failed ones; --report
rebuilds the table and figures from the run files without running anything.

Study file keys (TOML; see examples/size_effect.toml):
  experiment  (required) an experiment name: {experiments}; or "module:function"
  name        the study's name (default: the file's name without .toml)
  output      the study folder (default out/<name>), relative to the current folder
  seeds       a list of ints, or {{ start = 0, count = N }} (default [0]); the parameter "seed"
  reports     reports to build from the table: {reports} (default: the experiment's)
  [fixed]     parameter = value, the same for every run
  [grid]      parameter = [values]: runs are the Cartesian product (first key slowest), x seeds

The study folder gets runs/<id>.h5 (one per run, id = hash of the experiment, parameters and
package version), table.csv (and table.parquet with pyarrow), timings.csv, failures.txt, the
reports' tables and figures, and a copy of the study file.

Parameters of each experiment, with their defaults (units and meaning: grainbreak/experiments.py,
CRUSHING_DEFAULTS and WEIBULL_STRENGTH_DEFAULTS):
{parameters}"""


def add_study_parser(sub):
    from . import study

    exps = ", ".join(f"{name} ({e.description})" for name, e in sorted(study.EXPERIMENTS.items()))
    parameters = "\n".join(f"  {name}: " + ", ".join(f"{k}={v!r}" for k, v in e.parameters.items())
                           for name, e in sorted(study.EXPERIMENTS.items()) if e.parameters is not None)
    parser = sub.add_parser("study", help="run a parameter study (study file, local pool or Dask cluster)",
                            description=STUDY_HELP.format(experiments=exps, reports=", ".join(sorted(study.REPORTS)),
                                                          parameters=parameters),
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("study_file", metavar="STUDY.toml", help="the study file")
    parser.add_argument("--scheduler", metavar="ADDRESS", default=None,
                        help="a running Dask scheduler (e.g. tcp://host:8786); default: a local process pool")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="local pool processes (default: all cores); ignored with --scheduler")
    parser.add_argument("--report", action="store_true",
                        help="only rebuild the table, failures and figures from the run files")
    parser.add_argument("--output", default=None, metavar="FOLDER", help="the study folder (overrides the file's)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def run_study_command(args, parser):
    from . import study

    try:
        if args.report:
            outcome = study.report(args.study_file, output=args.output)
        else:
            outcome = study.run(args.study_file, scheduler=args.scheduler, workers=args.workers,
                                output=args.output, progress=not args.no_progress)
    except ValueError as exc:
        parser.exit(2, f"grainbreak study: error: {exc}\n")
    return 1 if outcome["failures"] else 0


def _numbers(text):
    """Comma-separated numbers: a list of floats (argparse type)."""
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def add_crush_parser(sub):
    """The ``crush`` subcommand: Fig. 3 of the paper (crushing.CrushingStudy)."""
    from . import crushing

    d = crushing.CrushingStudy()
    crush = sub.add_parser(
        "crush", help="single-grain crushing study: breakage force against cohesion (paper Fig. 3)",
        description="Crushes grains of the paper's generator between two plates at several cohesions and writes "
                    "results.h5 (every parameter, the grains' meshes, each run and its force-displacement trace), "
                    "runs.csv, summary.csv and fig3.png into the output folder. Presets: paper (15 grains, "
                    "1 ... 1e4 kPa, the paper's Fig. 3) and quick (3 grains of elongation 1.5 at 10 and 1000 kPa, "
                    "tolerance 1e-4, 4 x the load rate: a smoke test, under a minute).")
    crush.add_argument("--preset", default="paper", help="paper or quick (default paper); the options below override it")
    crush.add_argument("--out", default="out/crush", help="output folder (default out/crush)")
    crush.add_argument("--grains", type=int, help=f"number of grains per cohesion (paper: {d.n_grains})")
    crush.add_argument("--cohesions", type=_numbers, help="cohesions in kPa, comma-separated (paper: 1,10,100,1000,10000)")
    crush.add_argument("--seed", type=int, help=f"seed of the grain generator (default {d.seed})")
    crush.add_argument("--subgrains", type=int, help=f"target number of tetrahedral subgrains per grain (default {d.n_subgrains})")
    crush.add_argument("--rate", type=float, help="load rate coefficient in N/s per Pa of cohesion (m^2/s) for a "
                       f"4 cm grain, scaled by (d / 4 cm)^2 (default {crushing.RATE_COEFFICIENT}; LMGC90: "
                       f"{crushing.LMGC90_RATE_COEFFICIENT})")
    crush.add_argument("--fixed-rate", type=float, help="load rate in N/s at every cohesion instead (not scaled with c)")
    crush.add_argument("--dt", type=float, help=f"time step in s (default {d.dt:g})")
    crush.add_argument("--tolerance", type=float, help=f"NLGS tolerance (default {crushing.DEFAULT_TOLERANCE:g})")
    crush.add_argument("--rule", choices=("status", "motion"), help="bond breaking rule (default status: LMGC90's)")
    crush.add_argument("--young-modulus", type=float, help="Pa: elastic-brittle bonds instead of rigid ones")
    crush.add_argument("--bond-impulses", choices=crushing.BOND_IMPULSES_RULES,
                       help="which impulses of the rigid bonds the breaking rule reads: solver (NLGS's, which depend "
                            "on its path) or least_norm (the unique least-norm ones with the step's velocities; "
                            f"default {crushing.BOND_IMPULSES})")
    crush.add_argument("--fixed-row-order", action="store_true",
                       help="solve each step's rows in assembly order (earlier versions) instead of the default "
                            "seeded random order drawn per run from (seed, grain, cohesion)")
    crush.add_argument("--no-gravity", action="store_true", help="gravity off (default -9.81 m/s^2 along z)")
    crush.add_argument("--uncompensated", action="store_true", help="do not compensate the upper plate's weight")
    crush.add_argument("--meshes", help="crush the grains stored in this results.h5 of an earlier crush run instead of "
                       "generating them (the same meshes bit for bit, whatever version made them)")
    crush.add_argument("--workers", type=int, help="worker processes (default: every core)")
    crush.add_argument("--no-progress", action="store_true", help="no progress bar")
    return crush


def run_crush(args):
    """Runs the crushing study of parsed ``crush`` arguments; prints the summary table."""
    from . import crushing

    overrides = {}
    for key, name in (("grains", "n_grains"), ("seed", "seed"), ("subgrains", "n_subgrains"), ("rate", "rate_coefficient"),
                      ("fixed_rate", "fixed_load_rate"), ("dt", "dt"), ("tolerance", "tolerance"), ("rule", "breaking"),
                      ("young_modulus", "young_modulus"), ("bond_impulses", "bond_impulses")):
        value = getattr(args, key)
        if value is not None:
            overrides[name] = value
    if args.cohesions is not None:
        overrides["cohesions"] = tuple(1e3 * c for c in args.cohesions)
    if args.fixed_row_order:
        overrides["shuffle_rows"] = False
    if args.no_gravity:
        overrides["gravity"] = (0.0, 0.0, 0.0)
    if args.uncompensated:
        overrides["compensate_plate_weight"] = False
    grains = None
    if args.meshes is not None:
        grains = crushing.read_grains(args.meshes)
        overrides["n_grains"] = len(grains)
    parameters = crushing.CrushingStudy.preset(args.preset, **overrides)
    t0 = time.perf_counter()
    table = crushing.run_study(parameters, args.out, workers=args.workers, progress=not args.no_progress, grains=grains)
    s = table.summary
    print(f"grainbreak crush ({args.preset}): {len(table.runs['force'])} runs in {time.perf_counter() - t0:.1f} s "
          f"({table.runs['cpu_seconds'].sum():.1f} CPU s of crushing)")
    print(f"{'cohesion (kPa)':>14} {'n':>3} {'split':>5} {'dynamic':>7} {'mean (N)':>10} {'std (N)':>10} {'median (N)':>11}")
    for k in range(len(s["cohesion"])):
        print(f"{s['cohesion'][k] / 1e3:14g} {s['n'][k]:3d} {s['n_split'][k]:5d} {s['n_dynamic'][k]:7d} "
              f"{s['mean'][k]:10.4g} {s['std'][k]:10.4g} {s['median'][k]:11.4g}")
    print(f"files: {Path(args.out) / 'results.h5'}, runs.csv, summary.csv, fig3.png")
    return table


def add_oedometer_parsers(sub):
    """The ``oedometer`` and ``plot`` subcommands (paper §4)."""
    import dataclasses

    from .oedometer import CONTROLS, CRITERIA, HELP, PRESETS, SUBGRAIN_MASSES, OedometerParameters

    oed = sub.add_parser("oedometer", help="oedometric compression of breakable grains (paper §4, Figs. 4-9)",
                         description="Deposits a sample of breakable grains, compresses it for each cohesion (one "
                                     "HDF5 results file, CSV and, with --vtk-every, VTK frames each), then draws "
                                     "Figs. 4-9. Units: SI (m, s, Pa, kg).")
    oed.add_argument("--preset", default="quick", choices=sorted(PRESETS),
                     help="quick: 40 grains in 11 x 11 cm, a few minutes; paper: 855 grains in 30 x 30 cm; "
                          "tiny: 10 grains, for tests (default quick)")
    oed.add_argument("--cohesion", type=float, nargs="+", default=[1e3, 1e5, 1e7],
                     help="cohesions to run, Pa (default the paper's 1, 1e2, 1e4 kPa = 1e3 1e5 1e7)")
    oed.add_argument("--out", default="out/oedometer", help="output folder (default out/oedometer)")
    oed.add_argument("--resume", metavar="RESULTS", help="continue this results file from its last checkpoint")
    oed.add_argument("--sample", metavar="RESULTS", help="compress the deposited sample of this results file "
                                                         "(no new deposition; its sample parameters are used)")
    oed.add_argument("--no-progress", action="store_true", help="no progress bar")
    defaults = OedometerParameters()
    for f in dataclasses.fields(OedometerParameters):
        if f.name in ("preset", "cohesion"):
            continue
        value = getattr(defaults, f.name)
        flag = "--" + f.name.replace("_", "-")
        meaning = HELP[f.name] + " (preset value by default)"
        if isinstance(value, tuple):
            oed.add_argument(flag, type=type(value[0]), nargs=2, default=None, help=meaning)
        elif isinstance(value, bool):
            oed.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=meaning)
        elif f.name in ("control", "criterion", "deposition_criterion", "solver_method", "subgrain_mass"):
            choices = {"control": CONTROLS, "criterion": CRITERIA, "deposition_criterion": CRITERIA,
                       "solver_method": ("nlgs", "hybrid"), "subgrain_mass": SUBGRAIN_MASSES}[f.name]
            oed.add_argument(flag, choices=choices, default=None, help=meaning)
        elif f.name in ("breaking", "fractal_dimension", "young_modulus", "reference_speed"):
            oed.add_argument(flag, type=str if f.name == "breaking" else float, default=None, help=meaning)
        else:
            oed.add_argument(flag, type=type(value), default=None, help=meaning)
    plot = sub.add_parser("plot", help="draw Figs. 4-9 again from oedometer results files")
    plot.add_argument("results", nargs="+", help="oedometer results files (.h5), one per cohesion")
    plot.add_argument("--out", default=None, help="output folder (default the first file's)")
    plot.add_argument("--stress", type=float, nargs=2, default=None, help="the two stresses of Fig. 9, Pa")


def run_oedometer_cli(args):
    """Runs (or resumes) the oedometer for every cohesion, prints a summary, draws the figures."""
    import dataclasses

    from . import oedometer, oedometer_plots

    progress = not args.no_progress
    if args.resume:
        out = Path(args.resume).parent
        oedometer.resume(args.resume, progress=progress, vtk_dir=Path(args.resume).with_suffix(""))
        # Figures of every finished run beside it (the other cohesions of the same command).
        paths = []
        for candidate in sorted(out.glob("oedometer_*.h5")):
            try:
                with oedometer.results.open_results(candidate, oedometer.EXPERIMENT) as h5:
                    if h5.attrs.get("completed", False):
                        paths.append(candidate)
            except ValueError:
                continue
    else:
        overrides = {}
        for f in dataclasses.fields(oedometer.OedometerParameters):
            value = getattr(args, f.name, None)
            if f.name not in ("preset", "cohesion") and value is not None:
                overrides[f.name] = tuple(value) if isinstance(value, list) else value
        params = oedometer.preset(args.preset, cohesion=args.cohesion[0], **overrides)
        for c in args.cohesion:
            params.replace(cohesion=c)  # every cohesion checked before the first run
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        if args.sample:
            stored = oedometer.parameters_from_file(args.sample)
            sample_fields = ("n_grains", "max_size", "elongation", "vertex_range", "subgrain_range", "box", "seed",
                             "density", "cell_factor")
            params = params.replace(**{k: getattr(stored, k) for k in sample_fields})
            sample = oedometer.load_sample(args.sample)
        else:
            sample = oedometer.prepare_sample(params, progress=progress)
        report = sample["report"]
        print(f"sample: {params.n_grains} grains, subgrains per grain {sample['histogram']}, deposited in "
              f"{report['steps']} steps ({report['time']:.3f} s simulated), height {100 * report['height']:.2f} cm, "
              f"deepest overlap {1e6 * report['deepest_overlap']:.1f} um, {time.perf_counter() - t0:.1f} s wall")
        paths = []
        for c in args.cohesion:
            path = out / f"oedometer_{params.preset}_c{c:.0e}.h5"
            summary = oedometer.run(params.replace(cohesion=c), path, progress=progress, sample=sample,
                                    vtk_dir=path.with_suffix("") if params.vtk_every else None)
            paths.append(path)
            f = summary["final"]
            print(f"c = {c:.0e} Pa: {summary['steps']} steps, {summary['wall_seconds']:.1f} s wall; own weight broke "
                  f"{summary['weight_check_broken']} of {summary['bond_points']} bond points; at the end "
                  f"strain {f['strain_v']:.3f}, sigma_v {f['stress_v_top'] / 1e3:.4g} kPa (bottom "
                  f"{f['stress_v_bottom'] / 1e3:.4g}), e {f['void_ratio']:.3f}, bonds {100 * f['bonds_remaining']:.1f} %, "
                  f"{int(f['fragments'])} fragments, B_r {f['breakage_ratio']:.3f} -> {path}")
    for png in oedometer_plots.plot(paths, out_dir=out):
        print(f"figure: {png}")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="grainbreak", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="drop tetrahedra and boxes into a box, write VTK")
    demo.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    demo.add_argument("--duration", type=float, default=0.6, help="simulated time in s (default 0.6)")
    demo.add_argument("--seed", type=int, default=0)
    impact = sub.add_parser("impact", help="breakable grains dropped on a plate, for three cohesions")
    impact.add_argument("--out", default="out/impact", help="output folder (default out/impact)")
    impact.add_argument("--speed", type=float, default=2.0, help="impact speed in m/s (default 2)")
    add_study_parser(sub)
    add_crush_parser(sub)
    add_oedometer_parsers(sub)
    args = parser.parse_args(argv)
    if args.command == "study":
        return run_study_command(args, parser)
    if args.command == "demo":
        run_demo(out_dir=args.out, duration=args.duration, seed=args.seed)
    elif args.command == "impact":
        run_impact(out_dir=args.out, speed=args.speed)
    elif args.command == "crush":
        _user_errors(run_crush, args, parser)
    elif args.command == "oedometer":
        _user_errors(run_oedometer_cli, args, parser)
    elif args.command == "plot":
        from .oedometer_plots import plot

        _user_errors(lambda a: [print(f"figure: {p}") for p in plot(a.results, a.out, a.stress)], args, parser)


def _user_errors(function, args, parser):
    """Bad input (ValueError) ends the command with its message, not a traceback."""
    try:
        function(args)
    except ValueError as exc:
        parser.exit(2, f"grainbreak {args.command}: error: {exc}\n")


if __name__ == "__main__":
    main()
