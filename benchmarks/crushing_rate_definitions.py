"""How path-sensitive each definition of the breakage force is (issue #8 §2): the crushing study at
the default load rate and at half of it, on the same meshes, and per definition the median over
grains of |F(rate / 2) / F(rate) - 1| (grains whose force is a number in both runs).

Both studies run with ``failure_fraction`` (default 0.9), which lets a run go on past the first
split (crushing.crush: the same run, bit for bit, up to it). One pair of studies gives three
definitions of the breakage force:

  first_split     the load at the first split into >= 2 fragments (crush's default ``force``;
                  ``first_split_load`` of these runs)
  fraction_0.9    the load at which the largest fragment first holds < 90 % of the grain's mass
                  (crush's ``force`` with failure_fraction=0.9; NaN where that never happened)
  median_peak     the peak of the upper plate's reaction smoothed by a running median over
                  MEDIAN_WINDOW trace rows (trace_every = 20 steps each), up to the end of the run
                  (the failure at 0.9, as the paper's "reaction reaches a peak value" smoothed;
                  NaN where the run ended censored at 0.9)

  nice .venv/bin/python benchmarks/crushing_rate_definitions.py --meshes out/paper15_s4/results.h5 \\
      --out out/rate_definitions --workers 2 [--cohesions 1e5,1e7] [--csv crushing_rate_definitions.csv]
      [--grains 5] [--seed-spread] [bond_impulses="'least_norm'"]
  (--grains N: the first N meshes only; --seed-spread: a third study, <out>/seed/, at the rate with
  the row-order seeds of seed + 1, and per definition the median over grains of
  |F(seed + 1) / F(seed) - 1|, rows "<definition>_seed": the spread that re-drawing NLGS's row
  order gives; --failure-fraction 1: the runs stop at the first split)
  (--analyse: only read the two results.h5 of --out again; overrides name=value: CrushingStudy fields
  of both studies, e.g. shuffle_rows=False)

Writes <out>/rate/ and <out>/half/ (each a study's results.h5, runs.csv, summary.csv, fig3.png),
<out>/rate_definitions_runs.csv (each grain's force by each definition at both rates) and the CSV:
one row per definition and cohesion (n grains with a number in both runs, median change, median
ratio, medians of both runs), which it prints.
"""
from __future__ import annotations

import argparse
import ast
import csv
import dataclasses
import time
from pathlib import Path

import h5py
import numpy as np

from grainbreak import crushing

#: Trace rows in the running median of the reaction (20 steps each by default: 11 rows = 200 steps).
MEDIAN_WINDOW = 11
DEFINITIONS = ("first_split", "fraction_0.9", "median_peak")
COLUMNS = ("definition", "cohesion", "n_both", "median_abs_change", "median_ratio", "median_rate", "median_half",
           "n_rate", "n_half")


def running_median_peak(upper, window=MEDIAN_WINDOW):
    """The largest value of the running median (centred, ``window`` rows, shorter at the ends) of
    ``upper`` (#rows)."""
    upper = np.asarray(upper, dtype=float)
    if len(upper) == 0:
        return np.nan
    h = window // 2
    return float(max(np.median(upper[max(0, i - h):i + h + 1]) for i in range(len(upper))))


def forces(path):
    """{definition: {(grain, cohesion): force or NaN}} of one study's results.h5 (failure_fraction runs)."""
    table = crushing.read_table(path)
    runs = table.runs
    out = {d: {} for d in DEFINITIONS}
    with h5py.File(path, "r") as h5:
        cohesions = list(h5.attrs["cohesions"])
        for i in range(len(runs["grain"])):
            g, c = int(runs["grain"][i]), float(runs["cohesion"][i])
            key = (g, c)
            out["first_split"][key] = float(runs["first_split_load"][i])
            out["fraction_0.9"][key] = float(runs["force"][i])
            trace = h5[f"traces/grain{g}_cohesion{cohesions.index(c)}"]
            out["median_peak"][key] = (np.nan if runs["censored"][i]
                                       else running_median_peak(trace["upper"][()]))
    return out


def compare(rate, half):
    rows = []
    for d in DEFINITIONS:
        a, b = rate[d], half[d]
        for c in sorted({k[1] for k in a}):
            keys = sorted(k for k in a if k[1] == c and k in b)
            fa, fb = np.array([a[k] for k in keys]), np.array([b[k] for k in keys])
            ok = np.isfinite(fa) & np.isfinite(fb) & (fa > 0)
            ratio = fb[ok] / fa[ok]
            rows.append(dict(definition=d, cohesion=c, n_both=int(ok.sum()),
                             median_abs_change=float(np.median(np.abs(ratio - 1))) if ok.any() else np.nan,
                             median_ratio=float(np.median(ratio)) if ok.any() else np.nan,
                             median_rate=float(np.nanmedian(fa)) if np.isfinite(fa).any() else np.nan,
                             median_half=float(np.nanmedian(fb)) if np.isfinite(fb).any() else np.nan,
                             n_rate=int(np.isfinite(fa).sum()), n_half=int(np.isfinite(fb).sum())))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("overrides", nargs="*", help="CrushingStudy fields of both studies, name=value")
    parser.add_argument("--meshes", help="results.h5 of an earlier crush run: crush its meshes")
    parser.add_argument("--out", required=True, help="folder of the two studies (rate/, half/)")
    parser.add_argument("--cohesions", help="Pa, comma-separated (default: the paper's five)")
    parser.add_argument("--failure-fraction", type=float, default=0.9)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--csv", help="write the comparison here (default <out>/rate_definitions.csv)")
    parser.add_argument("--analyse", action="store_true", help="only analyse the results already in --out")
    parser.add_argument("--grains", type=int, default=None, help="crush the first N grains only")
    parser.add_argument("--seed-spread", action="store_true",
                        help="also run the rate study with seed + 1 (<out>/seed/) and compare it with the rate's")
    args = parser.parse_args(argv)
    overrides = {}
    for item in args.overrides:
        name, _, value = item.partition("=")
        overrides[name] = ast.literal_eval(value)
    if args.cohesions:
        overrides["cohesions"] = tuple(float(x) for x in args.cohesions.split(","))
    base = dataclasses.replace(crushing.CrushingStudy(), failure_fraction=args.failure_fraction, **overrides)
    coefficient = crushing.RATE_COEFFICIENT if base.rate_coefficient is None else base.rate_coefficient
    out = Path(args.out)
    if not args.analyse:
        grains = crushing.read_grains(args.meshes) if args.meshes else base.grains()
        grains = grains[:args.grains] if args.grains else grains
        studies = [("rate", base), ("half", dataclasses.replace(base, rate_coefficient=coefficient / 2))]
        if args.seed_spread:
            studies.append(("seed", dataclasses.replace(base, seed=base.seed + 1)))
        for name, p in studies:
            (out / name).mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            table = crushing.study(grains, p.cohesions, p, workers=args.workers, output=out / name, progress=False)
            r = table.runs
            print(f"{name}: {len(r['grain'])} crushes, {time.perf_counter() - t0:.1f} s wall, "
                  f"{r['cpu_seconds'].sum():.1f} CPU s, {int(r['steps'].sum())} steps, {int(r['sweeps'].sum())} "
                  f"sweeps, {int(r['unconverged_steps'].sum())} capped steps", flush=True)
    rate, half = forces(out / "rate" / "results.h5"), forces(out / "half" / "results.h5")
    with open(out / "rate_definitions_runs.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["grain", "cohesion", *(f"{d}_{r}" for d in DEFINITIONS for r in ("rate", "half"))])
        for key in sorted(rate["first_split"], key=lambda k: (k[1], k[0])):
            w.writerow([key[0], key[1], *(repr(x[d].get(key, np.nan)) for d in DEFINITIONS for x in (rate, half))])
    rows = compare(rate, half)
    if args.seed_spread:
        seed = forces(out / "seed" / "results.h5")
        rows += [dict(r, definition=r["definition"] + "_seed") for r in compare(rate, seed)]
    path = Path(args.csv) if args.csv else out / "rate_definitions.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()} for r in rows)
    print("definition, cohesion (Pa), grains with a number in both, median |F(r/2) / F(r) - 1|, median ratio, "
          "medians at r and r/2 (N)")
    for r in rows:
        print(f"  {r['definition']:12s} {r['cohesion']:8.0e} {r['n_both']:3d} {100 * r['median_abs_change']:6.1f} % "
              f"{r['median_ratio']:7.3f} {r['median_rate']:10.4g} {r['median_half']:10.4g}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
