#!/usr/bin/python3
"""Siconos' NSGS (fc3d_nsgs) on given frictional contact problems; prints JSON on stdout.

Runs under Debian's /usr/bin/python3 with python3-siconos (not grainbreak's virtual environment,
which cannot import Siconos). benchmarks/fclib_nlgs.py calls it as a subprocess:

    /usr/bin/python3 benchmarks/siconos_nsgs.py [--solver NSGS|NSN_AC] TOLERANCE MAX_SWEEPS REPEATS FILE.dat [FILE.dat ...]

--solver NSN_AC runs Siconos' nonsmooth Newton on the Alart-Curnier function
(SICONOS_FRICTION_3D_NSN_AC, every option at its default except the tolerance and the iteration cap,
which MAX_SWEEPS then counts) instead of NSGS (the default); benchmarks/fclib_work_precision.py uses both.

Each FILE.dat is a problem in Siconos' own text format (what frictionContact_printInFile writes)
with W in sparse-block (SBM, 3x3 blocks) storage, which benchmarks/fclib_nlgs.py writes from the
fclib HDF5 file: the same storage Siconos' own fclib reader (from_fclib_local -> SBM_from_csparse)
gives NSGS, and the one its mechanics front end uses. (Debian's Python has neither h5py nor scipy,
and Siconos' Python wrapper needs scipy to take a sparse matrix, hence the text file.)

What is run: ``solver_options_create(SICONOS_FRICTION_3D_NSGS)`` with every option at its default
except the tolerance (dparam[SICONOS_DPARAM_TOL]) and the sweep cap (iparam[SICONOS_IPARAM_MAX_ITER]),
from r = 0, natural contact order. The default local solver (fc3d_nsgs_set_default in Siconos'
source; not re-checked in the Debian 4.4 binary) is SICONOS_FRICTION_3D_ONECONTACT_NSN_GP_HYBRID:
Alart-Curnier nonsmooth Newton on the 3x3 problem with a line search and a projection fallback.

How Siconos decides to stop (its default error evaluation, found by reading fc3d_nsgs.c and
checked on the installed Debian 4.4 options: iparam[SICONOS_FRICTION_3D_IPARAM_ERROR_EVALUATION] =
SICONOS_FRICTION_3D_NSGS_ERROR_EVALUATION_LIGHT_WITH_FULL_FINAL = 2, evaluation frequency 0):

* during a sweep it sums the squared change of each contact's impulse; after the sweep the
  "light" error is ||r_k - r_{k-1}|| / ||r_k|| (O(n), no product with W);
* only when the light error is below a working tolerance (initially the user tolerance) does it
  compute the full error fc3d_compute_error (MODEL.md §6: natural-map residual, u = W r + q,
  divided by max(||q||, ||r||, ||u||)); it stops if that is below the tolerance, otherwise it
  lowers the working tolerance and goes on;
* after the loop it computes the full error once more (reported as dparam[SICONOS_DPARAM_RESIDU]).

Checks done here: Siconos' reported residual equals our numpy measure of its r (2.91235e-07 both on
a random 4-contact problem), and its sweep counts on tests/data/fclib equal the reference table in
tests/data/fclib/README.md exactly, at 1e-4 and 1e-8, so the text-file conversion loses nothing.

So (1) Siconos' sweep count is the first sweep at which BOTH the light error is below the working
tolerance and the full error is below the tolerance; a solver that evaluates the full error after
every sweep stops at the first sweep where the full error alone is below the tolerance, which can
only be earlier for the same iterates. (2) Siconos' time per sweep contains almost no error
evaluation (one full error now and then). For a fair comparison, benchmarks/fclib_nlgs.py
(a) recomputes the error of Siconos' returned r with grainbreak's independent numpy measure (both
solvers are judged by the same yardstick), (b) times our solver with our own cheap error
evaluation (the full error from an incrementally maintained u, O(n) per sweep, confirmed by an
exact recomputation before stopping), so that both times per sweep include their solver's own way
of deciding when to stop, and (c) reports sweeps and times as they come.

Output: one JSON object {"siconos_version": ..., "results": [{file, contacts, iterations, info,
residual, seconds (median over REPEATS runs, more for short solves: as many as fill 0.05 s, at most 2000), seconds_all, r}]}.
"""
import json
import statistics
import sys
import time

import numpy as np
import siconos.numerics as sn

from timing import repeated_times


SOLVERS = {"NSGS": "SICONOS_FRICTION_3D_NSGS", "NSN_AC": "SICONOS_FRICTION_3D_NSN_AC"}


def solve(path, tolerance, max_sweeps, repeats, solver="NSGS"):
    problem = sn.frictionContact_new_from_filename(path)
    if problem is None:
        raise RuntimeError(f"Siconos could not read {path}")
    n = 3 * problem.numberOfContacts
    last = {}

    def run():
        options = sn.SolverOptions(getattr(sn, SOLVERS[solver]))
        options.dparam[sn.SICONOS_DPARAM_TOL] = tolerance
        options.iparam[sn.SICONOS_IPARAM_MAX_ITER] = max_sweeps
        r = np.zeros(n)
        u = np.zeros(n)
        t0 = time.perf_counter()
        info = sn.fc3d_driver(problem, r, u, options)
        seconds = time.perf_counter() - t0
        last.update(options=options, info=info, r=r)
        return seconds

    times = repeated_times(run, repeats)
    options, info, r = last["options"], last["info"], last["r"]
    return {
        "file": path,
        "contacts": int(problem.numberOfContacts),
        "iterations": int(options.iparam[sn.SICONOS_IPARAM_ITER_DONE]),
        "info": int(info),
        "residual": float(options.dparam[sn.SICONOS_DPARAM_RESIDU]),
        "error_evaluation": int(options.iparam[sn.SICONOS_FRICTION_3D_IPARAM_ERROR_EVALUATION]),
        "seconds": statistics.median(times),
        "seconds_all": times,
        "r": r.tolist(),
    }


def main(argv):
    solver = "NSGS"
    if len(argv) > 2 and argv[1] == "--solver":
        solver = argv[2]
        argv = argv[:1] + argv[3:]
    if len(argv) < 5 or solver not in SOLVERS:
        sys.exit(__doc__)
    tolerance, max_sweeps, repeats = float(argv[1]), int(argv[2]), int(argv[3])
    results = [solve(path, tolerance, max_sweeps, repeats, solver) for path in argv[4:]]
    version = getattr(sn, "__version__", None)
    json.dump({"siconos_version": version, "results": results}, sys.stdout)


if __name__ == "__main__":
    main(sys.argv)
