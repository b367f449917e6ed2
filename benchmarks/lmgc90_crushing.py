"""Single-grain crushing: LMGC90 and grainbreak's crush() on the same saved meshes (issue #8).

The grains are the arrays of ``results/intel-xeon-processor-2cpu/lmgc90_crushing_grains.npz``
(``points_<i>`` #V by 3 in m, ``tets_<i>`` #T by 4; 15 grains of the paper preset, each already set
on its most stable face). Both codes crush the same arrays under grainbreak's ``crush()`` protocol
(defaults): lower plate fixed with its top face at the grain's lowest z, upper plate free along z
only with its bottom face at the highest z, both centred on the grain's x-y bounding-box centre,
half extents (1.5 d, 1.5 d, 1 cm), density 10 kg/m^3 (d: the largest vertex-to-vertex distance);
F = r k dt on the upper plate at step k, its weight compensated, r = 0.015 c (d / 4 cm)^2 N/s;
dt 2e-5 s, gravity -9.81 m/s^2, grain density 2700 kg/m^3, Coulomb friction 0.5 everywhere,
bonds c_n = c_t = c; the breakage force is F at the first step where the subgrains linked by
intact bond points (shared faces only) form >= 2 fragments; at most enough steps for F to reach
20 c d^2 plus the grain's weight.

Three commands, one JSON line per run appended to the output file as soon as the run ends::

    # LMGC90 (its own Python, see "Building LMGC90" below)
    PYTHONPATH=$LMGC90_BUILD nice /usr/bin/python3 benchmarks/lmgc90_crushing.py lmgc90 \
        --grains 0-4 --cohesions 1e4,1e6 --out /tmp/lmgc90_runs.jsonl
    # grainbreak on the same grains
    nice .venv/bin/python benchmarks/lmgc90_crushing.py grainbreak --grains 0-4 --cohesions 1e4,1e6 \
        --out /tmp/grainbreak_runs.jsonl
    # the CSV table (one row per grain and cohesion) and the medians
    .venv/bin/python benchmarks/lmgc90_crushing.py table --lmgc90 /tmp/lmgc90_runs.jsonl \
        --grainbreak /tmp/grainbreak_runs.jsonl

Building LMGC90 (nothing of it is in this repository): clone the fork
``github.com/petrasvestartas/lmgc90_installation`` (commit 60614b1503c6dcd79bbde9fd18882921fe9e4ae6,
CMake project LMGC90_dev), then ``cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
-DWITH_HDF5=OFF -DWITH_OPENMP=OFF -DMATLIB_VERSION=none -DSPARSE_LIBRARY=none -DNO_DOXYGEN=ON``
and ``cmake --build build -j2`` (gfortran 12, SWIG 4.1, the system Python 3.11 with numpy 1.24:
about 24 min on two cores); ``build/`` then holds the ``pylmgc90`` package: set ``PYTHONPATH`` to it.
**One fix is needed before building** (an out-of-bounds read, found with valgrind): in
``src/Core/shared/mod_DiscreteGeometry.f90``, subroutine ``polytopes_intersection_wc``, the
intersection area is summed over the first ``nb_pts`` entries (the number of intersection *points*)
of the Clipper area array, which has one entry per intersection *polygon* (usually one). The sum
then reads heap memory past the array, so the face-to-face contact area, the surface S that
IQS_MOHR_DS_CLB multiplies the cohesion by, is garbage: cohesive grains exploded at step 1 (NaN or
1e150 N) or not, depending on the memory layout (even on the length of the command line). Sum the
whole area array instead (one line; rebuilding takes about 1 min).

How the grain is given to LMGC90 (see benchmarks/README.md for why):

- each tetrahedron is an RBDY3 body with a POLYR contactor, faces listed outward;
- the plates are 8-vertex POLYR boxes (12 triangles listed outward), PRPRx with the grain;
- each tetrahedron is grown by BOND_OVERLAP = 1e-9 m (a homothety about its incentre: every face
  moves out by 1e-9 m), so that every shared face overlaps by 2e-9 m instead of having the
  +-5e-10 m rounding gaps that LMGC90's detection finds on exactly shared faces. IQS laws read a
  positive gap g as an approach velocity g/h to reach within the step (max(0, g)/h); on a
  rigid, hyperstatic bonded grain those demands cannot all be met. Grain 0 alone, no load, no
  gravity, step 1: before the area fix, exact faces gave reactions of 1e151 N (the overlap: 1e-13 N);
  after it, exact faces still give 0.7 N and set the subgrains moving at 7e-4 m/s, from those
  demands alone. A negative gap demands nothing: with the overlap the grain stays at rest;
- subgrain pairs use IQS_MOHR_DS_CLB (cohn = coht = c, dyfr = stfr = 0.5), the plates IQS_CLB 0.5;
  PRPRx detection is Cundall's common plane, 100 iterations (LMGC90's example setting);
- the time loop is that of LMGC90's example scripts; the NLGS settings those of its examples
  (Stored_Delassus_Loops, norm 'Quad ', tolerance 1.666e-4, relaxation 1, 50 sweeps between
  checks, at most 100 checks), the NLGS loop spelled out (ExPrep / ExIter / AfterIterCheck /
  ExPost, as ExSolver does) to count the sweeps.
"""
import argparse
import json
import math
import os
import pathlib
import shutil
import sys
import tempfile
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
GRAINS = HERE / "results" / "intel-xeon-processor-2cpu" / "lmgc90_crushing_grains.npz"
CSV = HERE / "results" / "intel-xeon-processor-2cpu" / "lmgc90_crushing.csv"

DT, DENSITY, FRICTION, PLATE_DENSITY, GRAVITY = 2e-5, 2700.0, 0.5, 10.0, 9.81
RATE_COEFFICIENT, REFERENCE_SIZE, MAX_LOAD_FACTOR = 0.015, 0.04, 20.0
#: Outward offset of every tetrahedron given to LMGC90 (m): shared faces overlap by twice this.
BOND_OVERLAP = 1e-9
#: LMGC90's NLGS settings (those of its example scripts).
LMGC90_NLGS = dict(storage="Stored_Delassus_Loops", norm="Quad ", tolerance=1.666e-4, relaxation=1.0,
                   sweeps_per_check=50, checks=100)
#: The 12 triangles of a box whose 8 corners are (+-1, +-1, +-1) in the order x, then y, then z
#: slowest-first (1-based, counter-clockwise seen from outside).
BOX_FACES = np.array([[1, 2, 4], [1, 4, 3], [5, 7, 8], [5, 8, 6], [1, 5, 6], [1, 6, 2], [3, 4, 8], [3, 8, 7],
                      [1, 3, 7], [1, 7, 5], [2, 6, 8], [2, 8, 4]])
#: Alert distance of the LMGC90 see tables, in units of d.
ALERT = 1e-3


def load_grain(i):
    """(points #V by 3, tets #T by 4) of saved grain i."""
    z = np.load(GRAINS)
    return np.asarray(z[f"points_{i}"], float), np.asarray(z[f"tets_{i}"], np.int64)


def protocol(points, tets, cohesion):
    """The crush() defaults for this grain: diameter d, load rate, plate half extents, max_steps, weight."""
    d = float(np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1).max()))
    rate = RATE_COEFFICIENT * cohesion * (d / REFERENCE_SIZE) ** 2
    volume = sum(abs(np.linalg.det(points[t[1:]] - points[t[0]])) / 6.0 for t in tets)
    weight = DENSITY * volume * GRAVITY
    max_steps = int(math.ceil((MAX_LOAD_FACTOR * cohesion * d * d + weight) / (rate * DT)))
    return dict(diameter=d, load_rate=rate, half=np.array([1.5 * d, 1.5 * d, 0.01]), max_steps=max_steps,
                grain_weight=weight)


def face_pairs(tets):
    """Pairs (a, b), 1-based body numbers, of subgrains that share a face: the bonds."""
    faces = {}
    for i, t in enumerate(tets):
        for f in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
            faces.setdefault(tuple(sorted(int(t[j]) for j in f)), []).append(i + 1)
    return {tuple(sorted(b)) for b in faces.values() if len(b) == 2}


def fragments(n, links):
    """Number of connected sets of bodies 1..n over links (pairs)."""
    parent = list(range(n + 1))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in links:
        parent[find(a)] = find(b)
    return len({find(i) for i in range(1, n + 1)})


def grown(v, offset):
    """Tetrahedron v (4 by 3) with every face moved outward by offset: a homothety about the incentre."""
    areas = np.array([np.linalg.norm(np.cross(v[b] - v[a], v[c] - v[a])) / 2
                      for a, b, c in ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))])
    incentre = (areas[:, None] * v).sum(0) / areas.sum()
    r_in = abs(np.linalg.det(v[1:] - v[0])) / 2.0 / areas.sum()
    return incentre + (v - incentre) * (r_in + offset) / r_in


def outward_faces(v):
    """The 4 faces of tetrahedron v, 1-based vertex numbers, each listed counter-clockwise seen from outside."""
    centre, faces = v.mean(0), []
    for f in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
        a, b, c = v[list(f)]
        faces.append(f if np.cross(b - a, c - a) @ (a - centre) > 0 else (f[0], f[2], f[1]))
    return np.array(faces, int) + 1


def lmgc90_subgrain(pre, model, material, vertices, color, overlap=BOND_OVERLAP):
    """A tetrahedron (4 by 3 vertices, m) as an LMGC90 rigid POLYR body, grown by ``overlap`` (m)."""
    v = grown(vertices, overlap) if overlap > 0 else np.array(vertices, float)
    return pre.rigidPolyhedron(model, material, color=color, generation_type="full", vertices=v,
                               faces=outward_faces(v))


def lmgc90_box(pre, model, material, center, half, color):
    """An 8-vertex POLYR box of half extents ``half`` (3, m) centred on ``center`` (3, m)."""
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    return pre.rigidPolyhedron(model, material, color=color, generation_type="full",
                               vertices=corners * np.asarray(half, float) + np.asarray(center, float), faces=BOX_FACES)


def lmgc90_start(chipy, dt, topology_angle=None):
    """LMGC90's start-up for the DATBOX written in the working directory (its example scripts' order):
    Cundall's common-plane detection (100 iterations), theta = 0.5, time step ``dt`` (s).
    topology_angle (degrees): faces of a POLYR whose normals differ by less are merged into one
    (LMGC90's default 5; a sliver tetrahedron then loses a face and LoadTactors crashes)."""
    chipy.Initialize()
    chipy.checkDirectories()
    chipy.utilities_DisableLogMes()
    if topology_angle is not None:
        chipy.POLYR_TopologyAngle(topology_angle)
    chipy.PRPRx_LowSizeArrayPolyr(40)
    chipy.PRPRx_UseCpCundallDetection(100)
    chipy.SetDimension(3, 0)
    chipy.TimeEvolution_SetTimeStep(dt)
    chipy.Integrator_InitTheta(0.5)
    chipy.ReadDatbox(deformable=False)
    chipy.ComputeMass()


def lmgc90_step(chipy, nlgs, external=None):
    """One step of LMGC90's example time loop, the NLGS loop spelled out (ExPrep / ExIter /
    AfterIterCheck / ExPost, as ExSolver does) to count the sweeps. ``external()``, if given, runs
    between ComputeFext and ComputeBulk (to add loads). Returns (sweeps, converged)."""
    chipy.IncrementStep()
    chipy.ComputeFext()
    if external is not None:
        external()
    chipy.ComputeBulk()
    chipy.ComputeFreeVelocity()
    chipy.SelectProxTactors()
    chipy.RecupRloc(5e-2)
    chipy.nlgs_3D_SetCheckType(nlgs["norm"], nlgs["tolerance"], nlgs["relaxation"])
    chipy.nlgs_3D_ExPrep(nlgs["storage"])
    sweeps, converged = 0, False
    for _ in range(nlgs["checks"]):
        chipy.nlgs_3D_ExIter(nlgs["sweeps_per_check"])
        sweeps += nlgs["sweeps_per_check"]
        check = chipy.nlgs_3D_AfterIterCheck()  # 0 converged, 1 not yet, -1 diverged
        if check != 1:
            converged = check == 0
            break
    chipy.nlgs_3D_ExPost()
    chipy.UpdateTactBehav()
    chipy.StockRloc()
    chipy.ComputeDof()
    chipy.UpdateStep()
    return sweeps, converged


def lmgc90_intact(chipy, bonds):
    """The PRPRx interactions of the last step with status Mstck (cohesive, intact) between the body
    pairs of ``bonds`` (a set of sorted 1-based pairs): a list of pairs, one per intact bond point."""
    mstck = chipy.parameters_getContactStatusId("Mstck")
    idata = chipy.inter_handler_3D_getAllIdata(chipy.PRPRx_ID)
    idata = np.zeros((0, 13), int) if idata.size == 0 else idata
    intact = [(int(min(r[2], r[3])), int(max(r[2], r[3]))) for r in idata if r[11] == mstck]
    return [ab for ab in intact if ab in bonds]


def run_lmgc90(grain, cohesion, *, tolerance=None, overlap=BOND_OVERLAP, max_steps=None, workdir=None, trace=0,
               plates="polyr"):
    """One LMGC90 crush of saved grain `grain` at `cohesion` (Pa). Returns a dict (one JSON line)."""
    from pylmgc90 import chipy, pre

    P, T = load_grain(grain)
    n = len(T)
    p = protocol(P, T, cohesion)
    steps_cap = p["max_steps"] if max_steps is None else min(max_steps, p["max_steps"])
    nlgs = dict(LMGC90_NLGS, tolerance=LMGC90_NLGS["tolerance"] if tolerance is None else tolerance)
    lo, hi = P.min(0), P.max(0)
    cx, cy = 0.5 * (lo[:2] + hi[:2])
    half = p["half"]

    own = workdir is None
    workdir = pathlib.Path(tempfile.mkdtemp(prefix="lmgc90_crush_") if own else workdir)
    cwd = os.getcwd()
    os.makedirs(workdir, exist_ok=True)
    os.chdir(workdir)
    try:
        bodies, mats, mods = pre.avatars(), pre.materials(), pre.models()
        svs, tacts = pre.see_tables(), pre.tact_behavs()
        grain_mat = pre.material(name="GRAIN", materialType="RIGID", density=DENSITY)
        plate_mat = pre.material(name="PLATE", materialType="RIGID", density=PLATE_DENSITY)
        mats.addMaterial(grain_mat, plate_mat)
        mod = pre.model(name="rigid", physics="MECAx", element="Rxx3D", dimension=3)
        mods.addModel(mod)
        for t in T:
            bodies.addAvatar(lmgc90_subgrain(pre, mod, grain_mat, P[t], "GRAIx", overlap))

        def plate(zc):
            if plates == "planx":
                return pre.rigidPlan(axe1=half[0], axe2=half[1], axe3=half[2], center=[cx, cy, zc], model=mod,
                                     material=plate_mat, color="PLATx")
            return lmgc90_box(pre, mod, plate_mat, [cx, cy, zc], half, "PLATx")

        lower, upper = plate(lo[2] - half[2]), plate(hi[2] + half[2])
        lower.imposeDrivenDof(component=[1, 2, 3, 4, 5, 6], dofty="vlocy")
        upper.imposeDrivenDof(component=[1, 2, 4, 5, 6], dofty="vlocy")
        bodies.addAvatar(lower)
        bodies.addAvatar(upper)
        i_upper = n + 2
        bond = pre.tact_behav(name="bond_", law="IQS_MOHR_DS_CLB", cohn=cohesion, coht=cohesion, dyfr=FRICTION,
                              stfr=FRICTION)
        fric = pre.tact_behav(name="fric_", law="IQS_CLB", fric=FRICTION)
        tacts += bond
        tacts += fric
        alert = ALERT * p["diameter"]
        svs += pre.see_table(CorpsCandidat="RBDY3", candidat="POLYR", colorCandidat="GRAIx", CorpsAntagoniste="RBDY3",
                             antagoniste="POLYR", colorAntagoniste="GRAIx", behav=bond, alert=alert)
        svs += pre.see_table(CorpsCandidat="RBDY3", candidat="POLYR", colorCandidat="GRAIx", CorpsAntagoniste="RBDY3",
                             antagoniste="PLANx" if plates == "planx" else "POLYR", colorAntagoniste="PLATx", behav=fric, alert=alert)
        pre.writeDatbox(3, mats, mods, bodies, tacts, svs, gravy=[0.0, 0.0, -GRAVITY])

        lmgc90_start(chipy, DT)
        plate_weight = chipy.RBDY3_GetMass(i_upper) * GRAVITY
        bonds = face_pairs(T)

        cpu0, wall0 = time.process_time(), time.perf_counter()
        peak, split_step, applied = 0.0, -1, math.nan
        sweeps = unconverged = 0
        bond_points0 = None
        k = 0
        for k in range(1, steps_cap + 1):
            load = p["load_rate"] * k * DT
            step_sweeps, converged = lmgc90_step(chipy, nlgs, lambda: chipy.RBDY3_PutBodyVector(
                "Fext_", i_upper, np.array([0.0, 0.0, plate_weight - load, 0.0, 0.0, 0.0])))
            sweeps += step_sweeps
            unconverged += not converged
            reaction = float(chipy.RBDY3_GetBodyVector("Reac_", i_upper)[2])
            if not math.isfinite(reaction):
                raise FloatingPointError(f"LMGC90: non-finite reaction on the upper plate at step {k}")
            peak = max(peak, reaction)
            intact = lmgc90_intact(chipy, bonds)
            if bond_points0 is None:
                bond_points0 = len(intact)
            if trace and k % trace == 0:
                vmax = max(np.abs(chipy.RBDY3_GetBodyVector("V____", b)).max() for b in range(1, n + 3))
                print(f"step {k} load {load:.4g} reaction {reaction:.4g} intact {len(intact)}/{bond_points0} "
                      f"contacts {chipy.inter_handler_3D_getNb(chipy.PRPRx_ID)} vmax {vmax:.3g} converged {converged}", file=sys.stderr, flush=True)
            if len(intact) < bond_points0 and fragments(n, set(intact)) >= 2:
                split_step, applied = k, load
                break
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        chipy.Finalize()
    finally:
        os.chdir(cwd)
        if own:
            shutil.rmtree(workdir, ignore_errors=True)
    return dict(code="lmgc90", grain=grain, cohesion=cohesion, subgrains=n, diameter=p["diameter"],
                load_rate=p["load_rate"], force=applied, peak_reaction=peak, split_step=split_step, steps=k,
                max_steps=steps_cap, censored=split_step < 0, bond_points=bond_points0, face_bonds=len(bonds),
                unconverged_steps=unconverged, sweeps=sweeps, cpu_seconds=cpu, seconds=wall,
                settings=dict(nlgs, overlap=overlap, alert=ALERT * p["diameter"], detection="Cundall 100", plates=plates))


def run_grainbreak(grain, cohesion, *, tolerance=None):
    """grainbreak's crush() with its defaults on saved grain `grain`."""
    from grainbreak import crushing
    from grainbreak.meshing import TetMesh

    P, T = load_grain(grain)
    r = crushing.crush(TetMesh(P, T), cohesion, tolerance=tolerance)
    p = protocol(P, T, cohesion)
    return dict(code="grainbreak", grain=grain, cohesion=cohesion, subgrains=len(T), diameter=p["diameter"],
                load_rate=r.load_rate, force=r.force, peak_reaction=r.peak_reaction, split_step=r.split_step,
                steps=r.steps, censored=bool(r.censored), dynamic=bool(r.dynamic),
                unconverged_steps=r.unconverged_steps, sweeps=r.sweeps, cpu_seconds=r.cpu_seconds, seconds=r.seconds,
                settings=dict(tolerance=crushing.DEFAULT_TOLERANCE if tolerance is None else tolerance))


def _ints(text):
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b) + 1) if b else [int(a)])
    return out


def _read(path):
    rows = {}
    if path and os.path.exists(path):
        for line in open(path):
            if line.strip():
                r = json.loads(line)
                rows[(r["grain"], float(r["cohesion"]))] = r
    return rows


TABLE_COLUMNS = ("grain", "cohesion", "subgrains", "diameter", "load_rate", "lmgc90_force", "lmgc90_peak_reaction",
                 "lmgc90_split_step", "lmgc90_censored", "lmgc90_unconverged_steps", "lmgc90_sweeps",
                 "lmgc90_cpu_seconds", "grainbreak_force", "grainbreak_peak_reaction", "grainbreak_split_step",
                 "grainbreak_censored", "grainbreak_dynamic", "grainbreak_unconverged_steps", "grainbreak_sweeps",
                 "grainbreak_cpu_seconds", "ratio_grainbreak_over_lmgc90")


def table(lmgc90_path, grainbreak_path, out=CSV):
    """Join the two run files by (grain, cohesion); write the CSV; print per-cohesion medians."""
    import csv

    lm, gb = _read(lmgc90_path), _read(grainbreak_path)
    keys = sorted(set(lm) | set(gb), key=lambda k: (k[1], k[0]))
    rows = []
    for key in keys:
        a, b = lm.get(key, {}), gb.get(key, {})
        base = a or b
        row = dict(grain=key[0], cohesion=key[1], subgrains=base["subgrains"], diameter=base["diameter"],
                   load_rate=base["load_rate"])
        for prefix, r in (("lmgc90", a), ("grainbreak", b)):
            for col in ("force", "peak_reaction", "split_step", "censored", "dynamic", "unconverged_steps", "sweeps",
                        "cpu_seconds"):
                if f"{prefix}_{col}" in TABLE_COLUMNS:
                    row[f"{prefix}_{col}"] = r.get(col, "")
        fa, fb = a.get("force", math.nan), b.get("force", math.nan)
        ok = a and b and not a["censored"] and not b["censored"]
        row["ratio_grainbreak_over_lmgc90"] = fb / fa if ok and fa > 0 else ""
        rows.append(row)
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=TABLE_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {out} ({len(rows)} rows)")
    for c in sorted({k[1] for k in keys}):
        sel = [r for r in rows if r["cohesion"] == c]
        both = [r for r in sel if r["ratio_grainbreak_over_lmgc90"] != ""]

        def med(col):
            v = [float(r[col]) for r in sel if r[col] != "" and not r[col.replace("force", "censored")]]
            return np.median(v) if v else math.nan

        ratios = [r["ratio_grainbreak_over_lmgc90"] for r in both]
        print(f"c = {c:.0e} Pa: {len(sel)} grains; median force LMGC90 {med('lmgc90_force'):.4g} N, grainbreak "
              f"{med('grainbreak_force'):.4g} N; per-grain ratio median {np.median(ratios) if ratios else math.nan:.3g} "
              f"over {len(ratios)} grains")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    for name in ("lmgc90", "grainbreak"):
        s = sub.add_parser(name, help=f"crush saved grains with {name}")
        s.add_argument("--grains", default="0-4", help="grain numbers, e.g. 0-4,7 (0 ... 14)")
        s.add_argument("--cohesions", default="1e4,1e6", help="cohesions c_n = c_t in Pa, comma-separated")
        s.add_argument("--tolerance", type=float, default=None,
                       help="NLGS tolerance (LMGC90: its 'Quad ' norm, default 1.666e-4; grainbreak: default 1e-6)")
        s.add_argument("--max-steps", type=int, default=None, help="cap on the steps (default: the protocol's)")
        s.add_argument("--out", required=True, help="JSON-lines file the runs are appended to")
        if name == "lmgc90":
            s.add_argument("--trace", type=int, default=0, help="print a line every TRACE steps (stderr)")
            s.add_argument("--overlap", type=float, default=BOND_OVERLAP,
                           help="outward offset of each tetrahedron (m), 0: exact shared faces")
    t = sub.add_parser("table", help="join run files into the CSV")
    t.add_argument("--lmgc90", required=True)
    t.add_argument("--grainbreak", required=True)
    t.add_argument("--csv", default=str(CSV))
    args = ap.parse_args(argv)
    if args.what == "table":
        table(args.lmgc90, args.grainbreak, args.csv)
        return
    for c in (float(x) for x in args.cohesions.split(",")):
        for g in _ints(args.grains):
            if args.what == "lmgc90":
                r = run_lmgc90(g, c, tolerance=args.tolerance, max_steps=args.max_steps, trace=args.trace,
                               overlap=args.overlap)
            else:
                r = run_grainbreak(g, c, tolerance=args.tolerance)
            with open(args.out, "a") as f:
                f.write(json.dumps(r) + "\n")
            print(f"{args.what} grain {g} c {c:.0e}: force {r['force']:.4g} N, split step {r['split_step']}, "
                  f"{r['sweeps']} sweeps, {r['cpu_seconds']:.1f} CPU s", flush=True)


if __name__ == "__main__":
    sys.exit(main())
