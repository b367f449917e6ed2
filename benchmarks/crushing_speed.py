"""Cost of the Fig. 3 study (issue #8 §5: the 75 crushes of the paper preset in < 60 s on 2 cores)
and how far a setting moves each grain's breakage force (issue #8 §2, §5: at equal accuracy).

Runs crushing.study on the given meshes (default: make the paper preset's) with the crushing
defaults and the overrides given as CrushingStudy fields, prints wall and CPU seconds (summed over
the workers), steps, sweeps and unconverged steps, the medians per cohesion, and, against a
reference runs CSV (this script's --csv of another setting, or a study's runs.csv), per cohesion
the median over grains of |force / reference force - 1| and of the ratio (grains that split in both).

  nice .venv/bin/python benchmarks/crushing_speed.py --meshes out/paper15/results.h5 --csv new.csv
  nice .venv/bin/python benchmarks/crushing_speed.py --meshes out/paper15/results.h5 --csv half.csv \\
      --reference new.csv rate_coefficient=0.0075
  (overrides: warm_start='previous' max_iterations=5000 young_modulus=1e9 'cohesions=(1e5,)'
  shuffle_rows=False (rows in assembly order, the default before the seeded shuffled order) ...)
"""
from __future__ import annotations

import argparse
import ast
import csv
import dataclasses
import time

import numpy as np

from grainbreak import crushing


def read_runs(path):
    """{(grain, cohesion): force} of a runs CSV (NaN where censored)."""
    with open(path) as f:
        return {(int(r["grain"]), float(r["cohesion"])): float(r["force"]) for r in csv.DictReader(f)}


def compare(mine, reference):
    """Rows (cohesion, n both split, median |ratio - 1|, median ratio) over the common runs."""
    rows = []
    for c in sorted({k[1] for k in mine}):
        keys = [k for k in mine if k[1] == c and k in reference]
        a, b = np.array([mine[k] for k in keys]), np.array([reference[k] for k in keys])
        ok = np.isfinite(a) & np.isfinite(b) & (b > 0)
        ratio = a[ok] / b[ok]
        rows.append((c, int(ok.sum()), float(np.median(np.abs(ratio - 1))) if ok.any() else np.nan,
                     float(np.median(ratio)) if ok.any() else np.nan))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("overrides", nargs="*", help="CrushingStudy fields, name=value (Python literals)")
    parser.add_argument("--meshes", help="results.h5 of an earlier crush run: crush its meshes")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    parser.add_argument("--csv", help="write every run (the study's run columns) to this CSV")
    parser.add_argument("--reference", help="runs CSV to compare each grain's force with")
    args = parser.parse_args(argv)
    overrides = {}
    for item in args.overrides:
        name, _, value = item.partition("=")
        try:
            overrides[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            overrides[name] = value
    parameters = dataclasses.replace(crushing.CrushingStudy(), **overrides)
    grains = crushing.read_grains(args.meshes) if args.meshes else parameters.grains()
    t0 = time.perf_counter()
    table = crushing.study(grains, parameters.cohesions, parameters, workers=args.workers, progress=False)
    wall = time.perf_counter() - t0
    runs = table.runs
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(crushing._RUN_COLUMNS)
            for i in range(len(runs["grain"])):
                writer.writerow([repr(float(runs[c][i])) if isinstance(runs[c][i], np.floating) else runs[c][i]
                                 for c in crushing._RUN_COLUMNS])
    n, cpu = len(runs["grain"]), float(runs["cpu_seconds"].sum())
    print(f"{overrides or 'defaults'}: {n} crushes, {wall:.1f} s wall, {cpu:.1f} CPU s ({cpu / n:.2f} per crush), "
          f"{int(runs['steps'].sum())} steps, {int(runs['sweeps'].sum())} sweeps, "
          f"{int(runs['unconverged_steps'].sum())} unconverged steps")
    print("medians (N):", dict(zip(table.summary["cohesion"].tolist(), np.round(table.summary["median"], 4).tolist())),
          "censored:", table.summary["n_censored"].tolist(), "dynamic:", table.summary["n_dynamic"].tolist())
    if args.reference:
        mine = {(int(g), float(c)): float(f) for g, c, f in zip(runs["grain"], runs["cohesion"], runs["force"])}
        print("cohesion (Pa), grains split in both, median |F / F_ref - 1|, median F / F_ref:")
        for c, k, change, ratio in compare(mine, read_runs(args.reference)):
            print(f"  {c:8.0e} {k:3d} {100 * change:6.1f} % {ratio:7.3f}")


if __name__ == "__main__":
    main()
