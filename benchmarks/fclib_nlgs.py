"""grainbreak's NLGS against Siconos' NSGS on the fclib problems in tests/data/fclib.

    .venv/bin/python benchmarks/fclib_nlgs.py [--tolerances 1e-4 1e-8] [--max-sweeps 100000]
                                              [--repeats 3] [--no-siconos] [--fclib DIR]

For each problem and tolerance: contacts, sweeps, seconds (median of at least --repeats runs), us per
sweep, ns per contact update and final error (recomputed with grainbreak's independent numpy
measure; short solves are repeated until they fill 0.05 s, so that microsecond solves get stable
medians too), ours and, when Debian's /usr/bin/python3 can import siconos, Siconos' fc3d_nsgs with its
default options (same tolerance and sweep cap, from r = 0) run in the same invocation through
benchmarks/siconos_nsgs.py (see its docstring for how Siconos decides to stop and why the
comparison is fair). Ratios: sweeps ours/theirs (target <= 1) and time per sweep theirs/ours
(target >= 5). Times of both are wall times of one solve call as seen from Python, on a problem
read once (Siconos: frictionContact_new_from_filename; ours: a FrictionProblem, which validates
and prepares its C++ problem at its first solve and keeps it, so the first of the timed runs pays
for that and the median does not); time per sweep is (that time - the time of the same call with
0 sweeps) / sweeps, so fixed costs (set-up of the solve, Python call) do not count as sweeps.
Ours in C++ alone (sweeps + error checks) is reported too, and the ratio of whole-call times
(t s/o). A time per sweep below the noise of the two medians prints as nan.
Writes benchmarks/results/<machine>/fclib_nlgs.csv.
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # no BLAS threads spinning beside the solvers
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from grainbreak import FrictionProblem, frictional_error  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_name  # noqa: E402
from timing import MIN_SECONDS, repeated_times  # noqa: E402

HERE = Path(__file__).resolve().parent
SICONOS_PYTHON = "/usr/bin/python3"


def write_siconos_dat(p: FrictionProblem, path: Path) -> None:
    """Siconos' text format (frictionContact_printInFile) with W in 3x3 sparse-block storage."""
    n = p.contacts
    rows = p.W.row_indices()
    cols = p.W.col_index
    key = (rows // 3) * n + cols // 3
    blocks, inverse = np.unique(key, return_inverse=True)
    values = np.zeros((blocks.size, 3, 3))
    np.add.at(values, (inverse, rows % 3, cols % 3), p.W.values)
    bi, bj = blocks // n, blocks % n
    row_ptr = np.searchsorted(bi, np.arange(n + 1))
    cum = " ".join(str(3 * (k + 1)) for k in range(n))
    with open(path, "w") as f:
        f.write(f"3\n{n}\n1\n{3 * n}\n{3 * n}\n{blocks.size}\n{n}\n{n}\n{cum}\n{cum}\n")
        f.write(f"{n + 1}\n{blocks.size}\n" + " ".join(map(str, row_ptr)) + "\n")
        f.write(" ".join(map(str, bj)) + "\n")
        for b in range(blocks.size):
            f.write(f"{b}\n" + "\n".join(repr(float(v)) for v in values[b].ravel(order="F")) + "\n")
        f.write(" ".join(repr(float(v)) for v in p.q) + "\n")
        f.write(" ".join(repr(float(v)) for v in p.mu) + "\n")


def siconos_available() -> bool:
    try:
        return subprocess.run([SICONOS_PYTHON, "-c", "import siconos.numerics"],
                              capture_output=True, timeout=60).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def wall_time(call):
    """A run for repeated_times: the wall time of call()."""
    def run():
        t0 = time.perf_counter()
        call()
        return time.perf_counter() - t0
    return run


def run_ours(p: FrictionProblem, tol: float, cap: int, repeats: int) -> dict:
    cores, last = [], {}

    def solve():
        last["r"], _, info = p.solve(tolerance=tol, max_iterations=cap)
        last["info"] = info
        cores.append(info["seconds"])

    walls = repeated_times(wall_time(solve), repeats)
    # the same call with no sweep: input checks, set-up, one error evaluation
    setup = repeated_times(wall_time(lambda: p.solve(tolerance=tol, max_iterations=0)), repeats)
    info, r = last["info"], last["r"]
    return {"sweeps": info["iterations"], "converged": info["converged"], "seconds": statistics.median(walls),
            "setup_seconds": statistics.median(setup),
            "core_seconds": statistics.median(cores), "error": frictional_error(p.W, p.q, p.mu, r),
            "reported_error": info["error"]}


def siconos_files(problems, tmp: Path) -> list[str]:
    """The problems in Siconos' text format in tmp (written once), as paths."""
    files = []
    for name, p in problems:
        path = tmp / f"{name}.dat"
        if not path.exists():
            write_siconos_dat(p, path)
        files.append(str(path))
    return files


def run_siconos(problems, tol: float, cap: int, repeats: int, tmp: Path) -> dict:
    files = siconos_files(problems, tmp)

    def call(max_sweeps):  # (siconos_nsgs.py repeats its solves with the same repeated_times)
        out = subprocess.run([SICONOS_PYTHON, str(HERE / "siconos_nsgs.py"), repr(tol), str(max_sweeps),
                              str(repeats), *files], capture_output=True, text=True, check=True,
                             env=dict(os.environ))
        return json.loads(out.stdout)["results"]

    results = call(cap)
    setups = call(0)
    by_name = {}
    for (name, p), res, setup in zip(problems, results, setups):
        r = np.asarray(res["r"])
        by_name[name] = {"sweeps": res["iterations"], "converged": res["info"] == 0,
                         "seconds": res["seconds"], "setup_seconds": setup["seconds"],
                         "error": frictional_error(p.W, p.q, p.mu, r),
                         "reported_error": res["residual"]}
    return by_name


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fclib", type=Path, default=HERE.parent / "tests" / "data" / "fclib")
    ap.add_argument("--tolerances", type=float, nargs="+", default=[1e-4, 1e-8])
    ap.add_argument("--max-sweeps", type=int, default=100000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-siconos", action="store_true")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)

    files = sorted(args.fclib.glob("*.hdf5"))
    if not files:
        print(f"no fclib problems in {args.fclib}", file=sys.stderr)
        return 1
    problems = [(f.stem, FrictionProblem.from_fclib(f)) for f in files]
    with_siconos = not args.no_siconos and siconos_available()
    if not args.no_siconos and not with_siconos:
        print(f"Siconos not available ({SICONOS_PYTHON} -c 'import siconos.numerics' failed): ours only")
    machine = machine_name()
    out_path = args.out or HERE / "results" / machine / "fclib_nlgs.csv"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for tol in args.tolerances:
            theirs = run_siconos(problems, tol, args.max_sweeps, args.repeats, Path(tmp)) if with_siconos else {}
            for name, p in problems:
                ours = run_ours(p, tol, args.max_sweeps, args.repeats)
                row = {"problem": name, "contacts": p.contacts, "tolerance": tol}
                for who, res in (("ours", ours), ("siconos", theirs.get(name))):
                    if res is None:
                        continue
                    # time per sweep: the run less the same call with no sweep (fixed costs)
                    # (NaN when the sweeps take less than the two medians' noise: not resolved)
                    swept = res["seconds"] - res["setup_seconds"]
                    per_sweep = swept / max(res["sweeps"], 1) if swept > 0 else float("nan")
                    row.update({f"{who}_sweeps": res["sweeps"], f"{who}_converged": res["converged"],
                                f"{who}_seconds": res["seconds"], f"{who}_setup_seconds": res["setup_seconds"],
                                f"{who}_us_per_sweep": 1e6 * per_sweep,
                                f"{who}_ns_per_contact": 1e9 * per_sweep / p.contacts,
                                f"{who}_error": res["error"]})
                row["ours_core_seconds"] = ours["core_seconds"]
                if name in theirs:
                    row["sweeps_ours_over_siconos"] = ours["sweeps"] / max(theirs[name]["sweeps"], 1)
                    row["time_per_sweep_siconos_over_ours"] = row["siconos_us_per_sweep"] / row["ours_us_per_sweep"]
                    row["time_siconos_over_ours"] = theirs[name]["seconds"] / ours["seconds"]
                rows.append(row)

    header = (f"{'problem':24s} {'nc':>4s} {'tol':>6s} | {'sweeps':>6s} {'us/sw':>8s} {'ns/c':>6s} {'error':>8s} |"
              f" {'NSGS':>6s} {'us/sw':>8s} {'ns/c':>6s} {'error':>8s} | {'sw o/s':>6s} {'t/sw s/o':>8s} {'t s/o':>6s}")
    print(f"machine: {machine}; median of >= {args.repeats} runs (short solves: as many as fill {MIN_SECONDS} s); max {args.max_sweeps} sweeps; '*' = not converged")
    print(header)
    print("-" * len(header))
    for row in rows:
        line = (f"{row['problem'][:24]:24s} {row['contacts']:4d} {row['tolerance']:6.0e} | "
                f"{row['ours_sweeps']:5d}{' ' if row['ours_converged'] else '*'} {row['ours_us_per_sweep']:8.2f} "
                f"{row['ours_ns_per_contact']:6.0f} {row['ours_error']:8.1e} |")
        if "siconos_sweeps" in row:
            line += (f" {row['siconos_sweeps']:5d}{' ' if row['siconos_converged'] else '*'} "
                     f"{row['siconos_us_per_sweep']:8.2f} {row['siconos_ns_per_contact']:6.0f} {row['siconos_error']:8.1e} |"
                     f" {row['sweeps_ours_over_siconos']:6.2f} {row['time_per_sweep_siconos_over_ours']:8.2f}"
                     f" {row['time_siconos_over_ours']:6.2f}")
        print(line)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    keys = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    with open(out_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
