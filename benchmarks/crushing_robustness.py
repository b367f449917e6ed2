"""How much of Fig. 3 is numerics (issue #8 §4): the crushing study under changed numerical and
unstated protocol settings, on the same grains, one line per setting.

For each setting: the median breakage force per cohesion (runs that split), its ratio to the
baseline's, the number split / censored / dynamic, and the run time of the whole study (CPU seconds
of the crushes, summed over the workers, and wall seconds): run time against error.

Settings (name: what changes from the baseline, the crushing defaults):
  baseline        the crushing defaults (crushing.DEFAULT_TOLERANCE, RATE_COEFFICIENT, dt 2e-5, ...)
  rate_quarter    load rate / 4                        previous_warm_start  each step warm-started
                  from the last impulses as they are (crushing's warm_start="previous"), not scaled
  lmgc90_rate     LMGC90's rate 0.015 c (crushing.LMGC90_RATE_COEFFICIENT), lmgc90_rate_half: half it
  tol_1e-4        tolerance 1e-4 (LMGC90's usual)      tol_1e-7    tolerance 1e-7
  dt_half         dt 1e-5                              rate_half   load rate 0.0075 c
  shuffle         each step's rows solved in a random order (World.row_order_seed): the default
                  since the crushing defaults shuffle (CrushingStudy.shuffle_rows), so now the baseline
  fixed_order     each step's rows solved in assembly order (the default before; shuffle_rows=False)
  no_gravity      gravity off                          uncompensated  plate weight not compensated
  fixed_rate      load rate 1500 N/s at every cohesion (not scaled with c: LMGC90's rate at 100 kPa)
  fixed_rate_cap2 the same, censored at 2 c d^2 instead of crushing.MAX_LOAD_FACTOR c d^2 (at 10^4 kPa
                  the fixed rate needs 100 x the default's steps: a bound on the run time)
  heavy_plate     plate density 2700 kg/m^3 (issue #8's signature) instead of crushing.PLATE_DENSITY
  subgrains_8 / subgrains_20   the same grains meshed into ~8 / ~20 tetrahedra
  rigid_fragments, rigid_fragments_rate_half, rigid_fragments_tol_1e-4, rigid_fragments_dt_half
                  the World's rigid-fragment step (an intact grain one rigid body, its bonds from a
                  per-grain min-norm problem: docs/design.md, Rigid fragments), at the defaults /
                  half the load rate / tolerance 1e-4 / dt 1e-5 (compared with rigid_fragments)
  elastic, elastic_tol_1e-4, elastic_shuffle, elastic_fixed_order   elastic-brittle bonds, E = 1e9 Pa
                  (World.add_grain's young_modulus), at tolerance 1e-6 / 1e-4 / with shuffled rows (now
                  the same as elastic) / rows in assembly order (issue #8 §1b)

  nice .venv/bin/python benchmarks/crushing_robustness.py --grains 5 --settings baseline,tol_1e-4
  (--meshes out/paper15/results.h5: crush the meshes of an earlier run; --out: folder of the CSV/PNG;
  --append: keep the settings already in the CSVs and compare new ones with their reference there;
  --subset 0,1,7: crush only these grains (their indices among all), compared grain by grain)

Writes crushing_robustness.csv (--name: another stem; one row per setting and cohesion, appended as each setting
finishes), crushing_robustness_runs.csv (every run: setting, grain, cohesion, force, steps, sweeps,
cpu_seconds, ...) and crushing_robustness.png. The per-grain ratio is over the grains that split
in both settings; median_abs_change is the median over grains of |force / reference force - 1|.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import time
from pathlib import Path

import numpy as np

from grainbreak import crushing

SETTINGS = {
    "baseline": {},
    "tol_1e-4": {"tolerance": 1e-4},
    "tol_1e-7": {"tolerance": 1e-7},
    "dt_half": {"dt": 1e-5},
    "rate_half": {"rate_coefficient": crushing.RATE_COEFFICIENT / 2},
    "rate_quarter": {"rate_coefficient": crushing.RATE_COEFFICIENT / 4},
    "lmgc90_rate": {"rate_coefficient": crushing.LMGC90_RATE_COEFFICIENT},
    "lmgc90_rate_half": {"rate_coefficient": crushing.LMGC90_RATE_COEFFICIENT / 2},
    "previous_warm_start": {"warm_start": "previous"},
    "shuffle": {"shuffle_rows": True},
    "fixed_order": {"shuffle_rows": False},
    "no_gravity": {"gravity": (0.0, 0.0, 0.0)},
    "uncompensated": {"compensate_plate_weight": False},
    "fixed_rate": {"fixed_load_rate": crushing.RATE_COEFFICIENT * 1e5},
    "fixed_rate_cap2": {"fixed_load_rate": crushing.RATE_COEFFICIENT * 1e5, "max_load_factor": 2.0},
    "heavy_plate": {"plate_density": 2700.0},
    "elastic": {"young_modulus": 1e9},
    "elastic_tol_1e-4": {"young_modulus": 1e9, "tolerance": 1e-4},
    "elastic_shuffle": {"young_modulus": 1e9, "shuffle_rows": True},
    "elastic_fixed_order": {"young_modulus": 1e9, "shuffle_rows": False},
    "subgrains_8": {"n_subgrains": 8},
    "subgrains_20": {"n_subgrains": 20},
    "rigid_fragments": {"rigid_fragments": True},
    "rigid_fragments_rate_half": {"rigid_fragments": True, "rate_coefficient": crushing.RATE_COEFFICIENT / 2},
    "rigid_fragments_tol_1e-4": {"rigid_fragments": True, "tolerance": 1e-4},
    "rigid_fragments_dt_half": {"rigid_fragments": True, "dt": 1e-5},
}
COLUMNS = ("setting", "cohesion", "n", "n_split", "n_censored", "n_dynamic", "median", "median_ratio",
           "per_grain_median_ratio", "median_abs_change", "cpu_seconds", "wall_seconds", "sweeps", "steps")
RUN_COLUMNS = ("setting", "grain", "cohesion", "subgrains", "force", "censored", "dynamic", "steps", "sweeps",
               "unconverged_steps", "cpu_seconds")
DEFAULT_OUT = Path(__file__).parent / "results" / "intel-xeon-processor-2cpu"


def reference_of(name):
    """The setting a setting is compared with: elastic_* with elastic, rigid_fragments_* with
    rigid_fragments, lmgc90_rate_half with lmgc90_rate, the others with baseline."""
    if name.startswith("elastic_"):
        return "elastic"
    if name.startswith("rigid_fragments_"):
        return "rigid_fragments"
    return "lmgc90_rate" if name == "lmgc90_rate_half" else "baseline"


def grains_for(setting, parameters, base_grains):
    """The study's grains for a setting: the baseline's, or the same vertices remeshed."""
    if parameters.n_subgrains == crushing.CrushingStudy().n_subgrains or base_grains is None:
        return base_grains if base_grains is not None else parameters.grains()
    return parameters.grains()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--grains", type=int, default=15,
                        help="grains per cohesion (default 15, the paper's; with --meshes: its first ones)")
    parser.add_argument("--cohesions", default="1,10,100,1000,10000", help="kPa, comma-separated")
    parser.add_argument("--settings", default=",".join(SETTINGS), help="comma-separated names (default: all)")
    parser.add_argument("--meshes", help="results.h5 of an earlier crush run: crush its meshes")
    parser.add_argument("--subset", help="comma-separated grain indices: crush only these (default: all)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="output folder")
    parser.add_argument("--name", default="crushing_robustness",
                        help="stem of the files written in --out: NAME.csv, NAME_runs.csv, NAME.png")
    parser.add_argument("--plot-only", action="store_true", help="redraw the PNG from the CSV in --out")
    parser.add_argument("--append", action="store_true",
                        help="keep the CSVs' settings; compare new ones with their reference there")
    args = parser.parse_args(argv)
    if args.plot_only:
        return plot(Path(args.out) / f"{args.name}.csv", Path(args.out) / f"{args.name}.png")
    cohesions = tuple(1e3 * float(c) for c in args.cohesions.split(","))
    names = args.settings.split(",")
    for name in names:
        if name not in SETTINGS:
            raise SystemExit(f"unknown setting {name!r}: choose among {', '.join(SETTINGS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base_grains = crushing.read_grains(args.meshes)[:args.grains] if args.meshes else None
    n_grains = len(base_grains) if base_grains is not None else args.grains
    base = crushing.CrushingStudy(n_grains=n_grains, cohesions=cohesions)
    if base_grains is None:
        base_grains = base.grains()
    ids = np.arange(n_grains) if args.subset is None else np.array([int(i) for i in args.subset.split(",")])
    if args.subset is not None and not ((ids >= 0) & (ids < n_grains)).all():
        raise SystemExit(f"--subset: grain indices must be in 0 ... {n_grains - 1}, got {args.subset}")
    path, runs_path, png = out / f"{args.name}.csv", out / f"{args.name}_runs.csv", out / f"{args.name}.png"
    tables = read_runs(runs_path, cohesions) if args.append and runs_path.exists() else {}
    for p, columns in ((path, COLUMNS), (runs_path, RUN_COLUMNS)):
        if not (args.append and p.exists()):
            with open(p, "w", newline="") as f:
                csv.writer(f).writerow(columns)
    times = {}
    for name in names:
        parameters = dataclasses.replace(base, **SETTINGS[name])
        grains = grains_for(name, parameters, base_grains)
        t0 = time.perf_counter()
        table = crushing.study([grains[i] for i in ids], cohesions, parameters, workers=args.workers, progress=False)
        wall = time.perf_counter() - t0
        table.runs["grain"] = ids[table.runs["grain"]]  # indices among all the grains
        tables[name], times[name] = table, (float(table.runs["cpu_seconds"].sum()), wall)
        reference = tables.get(reference_of(name), table)
        with open(runs_path, "a", newline="") as f:
            writer = csv.writer(f)
            for i in range(len(table.runs["grain"])):
                writer.writerow([name] + [repr(float(v)) if isinstance(v, (float, np.floating)) else v
                                          for v in (table.runs[c][i] for c in RUN_COLUMNS[1:])])
        with open(path, "a", newline="") as f:
            writer = csv.writer(f)
            for k, c in enumerate(table.summary["cohesion"]):
                median = table.summary["median"][k]
                # Against the reference's median over the same grains (all of them, or --subset's).
                ref_sel = reference.runs["cohesion"] == c
                by_grain = dict(zip(np.asarray(reference.runs["grain"])[ref_sel].astype(int).tolist(),
                                    np.asarray(reference.runs["force"])[ref_sel].tolist()))
                theirs = np.array([by_grain.get(int(g), np.nan) for g in table.runs["grain"][table.runs["cohesion"] == c]])
                ratio = median / np.median(theirs[np.isfinite(theirs)]) if np.isfinite(theirs).any() else np.nan
                # Per grain: force / baseline force, over the grains that split in both (matched by index).
                sel = table.runs["cohesion"] == c
                mine = table.runs["force"][sel]
                both = np.isfinite(mine) & np.isfinite(theirs) & (theirs > 0)
                same = both.any()
                per_grain = float(np.median(mine[both] / theirs[both])) if same else np.nan
                abs_change = float(np.median(np.abs(mine[both] / theirs[both] - 1))) if same else np.nan
                writer.writerow([name, c, table.summary["n"][k], table.summary["n_split"][k],
                                 table.summary["n_censored"][k], table.summary["n_dynamic"][k], repr(float(median)),
                                 repr(float(ratio)), repr(per_grain), repr(abs_change), f"{times[name][0]:.2f}",
                                 f"{wall:.2f}", int(table.runs["sweeps"][sel].sum()),
                                 int(table.runs["steps"][sel].sum())])
        print(f"{name:>14}: medians {np.array2string(table.summary['median'], precision=4)} N, "
              f"split {table.summary['n_split'].tolist()}, {times[name][0]:.1f} CPU s, {wall:.1f} s wall", flush=True)
        plot(path, png)
    print(f"wrote {path}, {runs_path} and {png}")


def read_runs(path, cohesions):
    """{setting: a stand-in table (runs: grain, cohesion, force, censored; summary: cohesion,
    median) from crushing_robustness_runs.csv, for settings compared with one run before (--append)."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    out = {}
    for name in dict.fromkeys(r["setting"] for r in rows):
        mine = [r for r in rows if r["setting"] == name]
        runs = {c: np.array([float(r[c]) for r in mine]) for c in ("grain", "cohesion", "force")}
        runs["censored"] = np.array([r["censored"] == "True" for r in mine])
        order = np.lexsort((runs["grain"], runs["cohesion"]))
        runs = {k: v[order] for k, v in runs.items()}
        medians = [np.nanmedian(runs["force"][runs["cohesion"] == c]) if (runs["cohesion"] == c).any() else np.nan
                   for c in cohesions]
        out[name] = argparse.Namespace(runs=runs, summary={"cohesion": np.array(cohesions), "median": np.array(medians)})
    return out


def plot(csv_path, path):
    """The figure from the CSV: medians per cohesion for each setting; CPU seconds against the
    median (over cohesions) of |per-grain force ratio - 1| to the reference setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5))
    for name in dict.fromkeys(r["setting"] for r in rows):
        mine = [r for r in rows if r["setting"] == name]
        c = np.array([float(r["cohesion"]) for r in mine])
        left.plot(c / 1e3, [float(r["median"]) for r in mine], "o-", label=name,
                  lw=2 if name in ("baseline", "elastic") else 1)
        change = 100 * np.nanmedian([float(r["median_abs_change"]) for r in mine])
        right.scatter(float(mine[0]["cpu_seconds"]), change)
        right.annotate(name, (float(mine[0]["cpu_seconds"]), change), fontsize=7)
    lm = np.array(sorted(crushing.LMGC90_MEDIANS.items()))
    left.plot(lm[:, 0] / 1e3, lm[:, 1], "kD:", mfc="none", label="LMGC90, issue #8")
    left.set_xscale("log")
    left.set_yscale("log")
    left.set_xlabel("cohesion (kPa)")
    left.set_ylabel("median breakage force (N)")
    left.legend(fontsize=7)
    left.grid(True, which="both", alpha=0.3)
    right.set_xlabel("CPU seconds of the study")
    right.set_ylabel("median over grains of |force / reference's - 1| (%)\n(vs baseline; elastic_* vs elastic)")
    right.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
