"""Loaded oedometer steps: LMGC90 and grainbreak on the same deposited quick sample (issue #9).

Does NLGS converge on a loaded sample of rigid bonded grains in LMGC90, the paper's code? Both codes
compress the same deposited sample (the quick preset's 24 grains, 372 tetrahedral subgrains, 1 557
bond points after deposition) under **strain control** (our ``--control strain``: the top plate's
velocity imposed, -plate_speed along z, from its first step; LMGC90's driven velocity is the same
thing), gravity off, and record per step: sweeps (iterations), whether the step converged, CPU and
wall time, sigma_v at the top (plate reaction / Lx Ly) and at the bottom (floor), the remaining bond
points and the largest relative velocity at an intact bond point (a rigid intact bond must not move:
this is the velocity error at the bonds, the same quantity in both codes).

The scene (``sample`` writes it, from grainbreak's own compression World, into
``results/intel-xeon-processor-2cpu/lmgc90_oedometer_sample.npz``, so that both codes read the same
arrays): each subgrain a rigid body of density ``density``, bonded on the faces it shares with the
subgrains of its grain; five fixed boxes (floor, four walls) and the top plate, laid on the highest
grain. Friction 0.5 between subgrains and with the floor and the plate, 0 with the side walls.

- **LMGC90** (nothing of it is in this repository; build: see lmgc90_crushing.py): every subgrain
  an RBDY3 + POLYR body (lmgc90_crushing.lmgc90_subgrain: grown by 1e-9 m so that shared faces
  overlap; POLYR topology angle 0.5 degrees, TOPOLOGY_ANGLE), the floor, walls and plate PLANx
  contactors facing the sample (8-vertex POLYR boxes this large gave garbage at step 1: gaps of
  -1.5e138 m, zero Delassus blocks, 1e155 N). One colour per grain: IQS_MOHR_DS_CLB (cohn = coht =
  c, stfr = dyfr = 0.5) between subgrains of the same grain (LMGC90 makes every contact of that law
  found at step 1 cohesive, status Mstck, so a bond law between grains would bond the grains that
  touch after deposition), IQS_CLB 0.5 between grains and with the floor and the plate, IQS_CLB 0
  with the walls. Cundall's common plane (100 iterations), theta = 0.5, alert the grainbreak World's
  (0.99 mm). NLGS: Stored_Delassus_Loops, 'Quad ' check at ``--tolerance`` (default 1e-4),
  relaxation 1, a check every 50 sweeps, at most ``--checks`` checks (default 100: 5 000 sweeps).
  What LMGC90's Quad check measures (mod_nlgs_3D, read for this): after a sweep, per contact, the
  difference DV between the local velocity the sweep's local solve left and the one rebuilt from
  the impulses now (W r + free velocity); converged when sqrt(mean |DV|^2) < tol x sqrt(mean |W r|^2)
  and two companions (QuadDVR: DV weighted by |r|, MeanDVoR: mean DV . r) pass too. That is a
  change-between-sweeps (fixed-point) test averaged over the contacts, not a residual of the contact
  laws; the ``error`` column holds the largest of the three, times the tolerance (converged: below it).
- **grainbreak**: oedometer's compression World (``oedometer._compression_world``) with the quick
  preset, ``control="strain"``, and one of the SETTINGS (the preset: Siconos' error 1e-3, 150 sweeps;
  the velocity criterion 1e-2 x plate_speed with the stick polish, 150 sweeps; the preset at
  LMGC90's cap, 5 000 sweeps). A step is converged when its error (Siconos' or the velocity
  criterion's, MODEL.md §6: residuals of the contact laws) is below the tolerance.

Commands (the first writes the sample; the LMGC90 runs take its own Python)::

    .venv/bin/python benchmarks/lmgc90_oedometer.py sample --results out/oedometer/oedometer_quick_c1e+05.h5
    PYTHONPATH=/work/lmgc90/build nice /usr/bin/python3 benchmarks/lmgc90_oedometer.py lmgc90 --steps 300 --checks 20
    PYTHONPATH=/work/lmgc90/build nice /usr/bin/python3 benchmarks/lmgc90_oedometer.py lmgc90 --steps 50 --checks 100
    nice .venv/bin/python benchmarks/lmgc90_oedometer.py grainbreak --steps 300 --setting preset
    nice .venv/bin/python benchmarks/lmgc90_oedometer.py grainbreak --steps 300 --setting velocity_polish
    nice .venv/bin/python benchmarks/lmgc90_oedometer.py grainbreak --steps 300 --setting limit5000
    nice .venv/bin/python benchmarks/lmgc90_oedometer.py grainbreak --steps 600 --dt-factor 0.5 --setting preset
    .venv/bin/python benchmarks/lmgc90_oedometer.py report

(LMGC90: about 4 CPU s per loaded step at 1 000 sweeps, 14 at 5 000, here.)

Each run writes ``lmgc90_oedometer_<run>.csv`` (one row per step, written as it goes; STEP_COLUMNS);
``report`` writes ``lmgc90_oedometer.csv`` (one row per run) and ``lmgc90_oedometer.png``.
"""
import argparse
import csv
import json
import math
import os
import pathlib
import shutil
import sys
import tempfile
import time

# Unbuffered Fortran output, so that _quad_norms reads what LMGC90 prints: set before numpy, whose
# OpenBLAS loads libgfortran (which reads it once, when loaded).
os.environ.setdefault("GFORTRAN_UNBUFFERED_PRECONNECTED", "y")
import numpy as np  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
OUT = HERE / "results" / "intel-xeon-processor-2cpu"
SAMPLE = OUT / "lmgc90_oedometer_sample.npz"
#: Per-step columns of every run's CSV.
STEP_COLUMNS = ("step", "time", "strain_v", "stress_v_top", "stress_v_bottom", "sweeps", "converged", "error",
                "bonds_remaining", "bond_points", "contacts", "bond_speed_max", "cpu_s", "wall_s")
#: grainbreak settings compared: overrides of the quick preset, and whether the stick polish is on.
SETTINGS = {
    "preset": ({}, False),
    "velocity_polish": (dict(criterion="velocity", tolerance=1e-2), True),
    "limit5000": (dict(max_iterations=5000), False),
}
#: LMGC90's NLGS settings (its examples'), tolerance and cap set on the command line.
LMGC90_NLGS = dict(storage="Stored_Delassus_Loops", norm="Quad ", relaxation=1.0, sweeps_per_check=50)
#: LMGC90's POLYR topology angle (degrees, default 5): two slivers of the sample have faces 2.6 and 4.5
#: degrees apart, which LMGC90 would merge (and then crash reading them).
TOPOLOGY_ANGLE = 0.5
#: Loaded steps: sigma_v at the top above this (Pa).
LOADED = 1e3


def quick_params(cohesion, dt=None, **overrides):
    from grainbreak import oedometer

    p = oedometer.preset("quick", cohesion=cohesion, control="strain", vtk_every=0, **overrides)
    return p if dt is None else p.replace(dt=dt)


# --- the sample -------------------------------------------------------------------------------


def write_sample(results_path, out=SAMPLE):
    """The deposited sample of an oedometer results file and its compression scene, as arrays."""
    from grainbreak import oedometer

    sample = oedometer.load_sample(results_path)
    stored = oedometer.parameters_from_file(results_path)
    meshes = sample["deposited"]
    params = quick_params(stored.cohesion)
    world, info = oedometer._compression_world(params, meshes)
    boxes = []
    for b in list(info["walls"]) + [info["plate"]]:
        v = world.body_vertices(int(b))
        boxes.append([(v.max(0) + v.min(0)) / 2, (v.max(0) - v.min(0)) / 2])
    scene = dict(cohesion=params.cohesion, density=params.density, friction=params.friction,
                 plate_friction=params.plate_friction, wall_friction=params.wall_friction,
                 plate_speed=params.plate_speed, dt=params.dt, box=list(params.box), top=info["top"],
                 plate_thickness=params.plate_thickness, plate_density=params.plate_density, alert=world.alert,
                 bond_points=len(world.bonds()["intact"]), source=str(results_path), seed=stored.seed)
    np.savez_compressed(out, points=np.concatenate([m.points for m in meshes]),
                        point_offsets=np.cumsum([0] + [len(m.points) for m in meshes]),
                        tets=np.concatenate([m.tets for m in meshes]),
                        tet_offsets=np.cumsum([0] + [len(m.tets) for m in meshes]),
                        boxes=np.array(boxes), scene=json.dumps(scene))
    print(f"wrote {out}: {len(meshes)} grains, {sum(m.n_tets for m in meshes)} subgrains, "
          f"{scene['bond_points']} bond points, top {scene['top']:.4f} m, alert {scene['alert']:.3g} m")


def load_sample(path=SAMPLE):
    """(grains: list of (points #V by 3, tets #T by 4), boxes #6 by 2 by 3 (centre, half extents; floor,
    -x, +x, -y, +y walls, plate), scene dict)."""
    z = np.load(path)
    po, to = z["point_offsets"], z["tet_offsets"]
    grains = [(z["points"][po[k]:po[k + 1]], z["tets"][to[k]:to[k + 1]]) for k in range(len(po) - 1)]
    return grains, z["boxes"], json.loads(str(z["scene"]))


class StepLog:
    """One run's per-step CSV, written (and flushed) as the steps come."""

    def __init__(self, run, meta):
        self.path = OUT / f"lmgc90_oedometer_{run}.csv"
        self.file = open(self.path, "w", newline="")
        self.file.write("# " + json.dumps(meta) + "\n")
        self.writer = csv.DictWriter(self.file, fieldnames=STEP_COLUMNS)
        self.writer.writeheader()

    def write(self, **row):
        self.writer.writerow({k: row[k] for k in STEP_COLUMNS})
        self.file.flush()

    def close(self):
        self.file.close()


def _run_name(code, setting, dt):
    return f"{code}{'_' + setting if setting else ''}_dt{dt:.0e}"


# --- LMGC90 -----------------------------------------------------------------------------------

#: Box k of the sample (floor, -x, +x, -y, +y walls, plate) as an LMGC90 PLANx: the rotation
#: (axis, angle) that turns the plan's normal (its local z, the only side it detects) towards the
#: sample, and which of the box's half extents are the plan's (axe1, axe2, axe3).
PLANS = (((1, 0, 0), 0.0, (0, 1, 2)), ((0, 1, 0), math.pi / 2, (2, 1, 0)), ((0, 1, 0), -math.pi / 2, (2, 1, 0)),
         ((1, 0, 0), -math.pi / 2, (0, 2, 1)), ((1, 0, 0), math.pi / 2, (0, 2, 1)), ((1, 0, 0), math.pi, (0, 1, 2)))


def _quad_norms(chipy):
    """LMGC90's last convergence norms, divided by its tolerance as it prints them (converged: all < 1):
    {"QuadDV": ..., "QuadDVR": ..., "MeanDVoR": ...}, read from nlgs_3D_DisplayAfterIterCheck's output."""
    import re

    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile(mode="w+") as tmp:
        os.dup2(tmp.fileno(), 1)
        try:
            chipy.utilities_EnableLogMes()
            chipy.nlgs_3D_DisplayAfterIterCheck()
            chipy.utilities_DisableLogMes()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read()
    norms = {}
    for name, key in (("QuadDV", r"QuadDV  /QuadWR  ="), ("QuadDVR", r"QuadDVR /MeanWRR ="), ("MeanDVoR", r"MeanDVoR/SumWRR  =")):
        m = re.search(re.escape(key) + r"\s*([-+0-9.DE]+)", text)
        norms[name] = float(m.group(1).replace("D", "E")) if m else math.nan
    return norms


def _lmgc90_bond_speed(chipy, bonds, mstck, n):
    """The largest relative velocity (m/s) of the two bodies at an intact bond point (Mstck between
    face-sharing subgrains) after the step, from the bodies' velocities (RBDY3 V____: translation in
    the global frame, rotation in the body's inertia frame)."""
    idata = chipy.inter_handler_3D_getAllIdata(chipy.PRPRx_ID)
    if idata.size == 0:
        return 0.0
    rdata = chipy.inter_handler_3D_getAll(chipy.PRPRx_ID)
    pairs = np.sort(idata[:, 2:4], axis=1)
    keep = (idata[:, 11] == mstck) & np.array([(int(a), int(b)) in bonds for a, b in pairs])
    if not keep.any():
        return 0.0
    x = np.array([chipy.RBDY3_GetBodyVector("Coor_", i)[:3] for i in range(1, n + 1)])
    v = np.array([chipy.RBDY3_GetBodyVector("V____", i) for i in range(1, n + 1)])
    frames = [chipy.RBDY3_GetBodyMatrix("IF___", i) for i in range(1, n + 1)]
    # the array IF___ returns maps global to body coordinates (checked: Coor_ + IF___^T x vertex_ref
    # is POLYR_GetVertex to round-off), so the body-to-global rotation is its transpose
    w = np.array([f.T @ vi[3:] for f, vi in zip(frames, v)])
    p, a, b = rdata[keep, :3], idata[keep, 2] - 1, idata[keep, 3] - 1
    ua = v[a, :3] + np.cross(w[a], p - x[a])
    ub = v[b, :3] + np.cross(w[b], p - x[b])
    return float(np.linalg.norm(ub - ua, axis=1).max())


def _plan(pre, model, material, k, centre, half, color):
    """Box k (centre, half extents, m) as a PLANx facing the sample. (LMGC90's detection between POLYR
    boxes this large and the subgrains gave Delassus blocks of zero and reactions of 1e155 N at step 1.)"""
    axis, angle, order = PLANS[k]
    a1, a2, a3 = (float(half[i]) for i in order)
    body = pre.rigidPlan(axe1=a1, axe2=a2, axe3=a3, center=[0.0, 0.0, 0.0], model=model, material=material,
                         color=color)
    if angle:
        body.rotate(description="axis", alpha=angle, axis=list(axis), center=[0.0, 0.0, 0.0])
    body.translate(dx=float(centre[0]), dy=float(centre[1]), dz=float(centre[2]))
    return body


def run_lmgc90(steps, dt_factor=1.0, tolerance=1e-4, checks=100, sample=SAMPLE, only=None, boxes_too=True,
               run=None):
    """Compresses the sample for ``steps`` steps of dt x dt_factor with LMGC90 (its own Python).
    Diagnosis: ``only`` (grain numbers) keeps those grains, ``boxes_too=False`` drops the boxes
    and the plate (no reaction recorded then)."""
    from pylmgc90 import chipy, pre
    from lmgc90_crushing import face_pairs, lmgc90_intact, lmgc90_start, lmgc90_step, lmgc90_subgrain

    grains, boxes, sc = load_sample(sample)
    if only is not None:
        grains = [grains[g] for g in only]
    if not boxes_too:
        boxes = boxes[:0]
    dt = sc["dt"] * dt_factor
    nlgs = dict(LMGC90_NLGS, tolerance=tolerance, checks=checks)
    area = sc["box"][0] * sc["box"][1]
    workdir = pathlib.Path(tempfile.mkdtemp(prefix="lmgc90_oedo_"))
    cwd = os.getcwd()
    os.chdir(workdir)
    run = run or _run_name("lmgc90", f"cap{checks * LMGC90_NLGS['sweeps_per_check']}", dt)
    log = StepLog(run, dict(code="lmgc90", dt=dt, nlgs=nlgs, overlap=1e-9, detection="Cundall 100",
                            alert=sc["alert"], control="strain", plate_speed=sc["plate_speed"]))
    try:
        bodies, mats, mods = pre.avatars(), pre.materials(), pre.models()
        svs, tacts = pre.see_tables(), pre.tact_behavs()
        grain_mat = pre.material(name="GRAIN", materialType="RIGID", density=sc["density"])
        plate_mat = pre.material(name="PLATE", materialType="RIGID", density=sc["plate_density"])
        mats.addMaterial(grain_mat, plate_mat)
        mod = pre.model(name="rigid", physics="MECAx", element="Rxx3D", dimension=3)
        mods.addModel(mod)
        colours = [f"G{g:04d}" for g in range(len(grains))]
        bonds, n = set(), 0
        for (points, tets), colour in zip(grains, colours):
            for t in tets:
                bodies.addAvatar(lmgc90_subgrain(pre, mod, grain_mat, points[t], colour))
            bonds |= {(a + n, b + n) for a, b in face_pairs(tets)}
            n += len(tets)
        # floor, four walls (fixed), plate (driven down): PLANx walls, each facing the sample
        for k, (centre, half) in enumerate(boxes):
            box = _plan(pre, mod, plate_mat, k, centre, half, "WALLx" if 1 <= k <= 4 else "PLATx")
            if k < 5:
                box.imposeDrivenDof(component=[1, 2, 3, 4, 5, 6], dofty="vlocy")
            else:
                box.imposeDrivenDof(component=[1, 2, 4, 5, 6], dofty="vlocy")
                box.imposeDrivenDof(component=3, dofty="vlocy", ct=-sc["plate_speed"])
            bodies.addAvatar(box)
        i_floor, i_plate = (n + 1, n + 6) if boxes_too else (1, 1)
        bond = pre.tact_behav(name="bond_", law="IQS_MOHR_DS_CLB", cohn=sc["cohesion"], coht=sc["cohesion"],
                              dyfr=sc["friction"], stfr=sc["friction"])
        fric = pre.tact_behav(name="fric_", law="IQS_CLB", fric=sc["friction"])
        plate_fric = pre.tact_behav(name="pfric", law="IQS_CLB", fric=sc["plate_friction"])
        wall_fric = pre.tact_behav(name="wfric", law="IQS_CLB", fric=sc["wall_friction"])
        for law in (bond, fric, plate_fric, wall_fric):
            tacts += law

        def see(c1, c2, behav, antagonist="POLYR"):
            return pre.see_table(CorpsCandidat="RBDY3", candidat="POLYR", colorCandidat=c1, CorpsAntagoniste="RBDY3",
                                 antagoniste=antagonist, colorAntagoniste=c2, behav=behav, alert=sc["alert"])

        for i, ci in enumerate(colours):
            svs += see(ci, ci, bond)
            for cj in colours[i + 1:]:
                svs += see(ci, cj, fric)
            svs += see(ci, "PLATx", plate_fric, "PLANx")
            svs += see(ci, "WALLx", wall_fric, "PLANx")
        pre.writeDatbox(3, mats, mods, bodies, tacts, svs, gravy=[0.0, 0.0, 0.0])
        lmgc90_start(chipy, dt, topology_angle=TOPOLOGY_ANGLE)
        mstck = chipy.parameters_getContactStatusId("Mstck")
        z0 = float(chipy.RBDY3_GetBodyVector("Coor_", i_plate)[2])
        height0 = sc["top"]
        points0 = None
        for k in range(1, steps + 1):
            cpu0, wall0 = time.process_time(), time.perf_counter()
            sweeps, converged = lmgc90_step(chipy, nlgs)
            cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
            norms = _quad_norms(chipy)
            top = float(chipy.RBDY3_GetBodyVector("Reac_", i_plate)[2]) / area
            bottom = -float(chipy.RBDY3_GetBodyVector("Reac_", i_floor)[2]) / area
            if not math.isfinite(top):
                raise FloatingPointError(f"LMGC90: non-finite plate reaction at step {k}")
            intact = lmgc90_intact(chipy, bonds)
            if points0 is None:
                points0 = len(intact)
            idata = chipy.inter_handler_3D_getAllIdata(chipy.PRPRx_ID)
            speed = _lmgc90_bond_speed(chipy, bonds, mstck, n)
            z = float(chipy.RBDY3_GetBodyVector("Coor_", i_plate)[2])
            log.write(step=k, time=k * dt, strain_v=(z0 - z) / height0, stress_v_top=top, stress_v_bottom=bottom,
                      sweeps=sweeps, converged=int(converged), error=max(norms.values()) * tolerance,
                      bonds_remaining=len(intact) / points0,
                      bond_points=len(intact), contacts=len(idata) + chipy.inter_handler_3D_getNb(chipy.PRPLx_ID), bond_speed_max=speed, cpu_s=cpu, wall_s=wall)
            if k % 10 == 0:
                print(f"lmgc90 step {k}: strain {(z0 - z) / height0:.4f}, sigma_v {top / 1e3:.3g} kPa, {sweeps} sweeps, "
                      f"converged {converged}, bonds {len(intact)}/{points0}, {cpu * 1e3:.0f} CPU ms", flush=True)
        chipy.Finalize()
    finally:
        log.close()
        os.chdir(cwd)
        shutil.rmtree(workdir, ignore_errors=True)
    return log.path


# --- grainbreak -------------------------------------------------------------------------------


def bond_speeds(world):
    """The largest relative velocity (m/s) of the two bodies at an intact bond point after the step."""
    b = world.bonds()
    if not b["intact"].any():
        return 0.0
    k = b["intact"]
    x, v, w = world.positions, world.velocities, world.angular_velocities
    p, a, c = b["point"][k], b["body_a"][k], b["body_b"][k]
    ua = v[a] + np.cross(w[a], p - x[a])
    ub = v[c] + np.cross(w[c], p - x[c])
    return float(np.linalg.norm(ub - ua, axis=1).max())


def run_grainbreak(steps, setting="preset", dt_factor=1.0, sample=SAMPLE):
    """Compresses the same sample with grainbreak's compression World under strain control."""
    import warnings

    from grainbreak import ConvergenceWarning, oedometer
    from grainbreak.meshing import TetMesh

    grains, _, sc = load_sample(sample)
    overrides, polish = SETTINGS[setting]
    params = quick_params(sc["cohesion"], dt=sc["dt"] * dt_factor, **overrides)
    world, info = oedometer._compression_world(params, [TetMesh(p, t) for p, t in grains])
    if polish:
        world.set_solver(polish=True)
    plate, floor = info["plate"], info["floor"]
    area = params.box[0] * params.box[1]
    points0 = len(world.bonds()["intact"])
    z0 = float(world.positions[plate][2])
    run = _run_name("grainbreak", setting, params.dt)
    log = StepLog(run, dict(code="grainbreak", setting=setting, dt=params.dt, criterion=params.criterion,
                            tolerance=params.tolerance, max_iterations=params.max_iterations, polish=polish,
                            control="strain", plate_speed=params.plate_speed, alert=world.alert))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            for k in range(1, steps + 1):
                cpu0, wall0 = time.process_time(), time.perf_counter()
                oedometer._drive_plate(world, params, plate)
                world.step()
                cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
                s = world.solver_stats
                intact = int(world.bonds()["intact"].sum())
                z = float(world.positions[plate][2])
                top = world.reaction(plate)[2] / area
                log.write(step=k, time=world.time, strain_v=(z0 - z) / info["top"], stress_v_top=top,
                          stress_v_bottom=-world.reaction(floor)[2] / area, sweeps=s["iterations"],
                          converged=int(s["converged"]), error=s["error"], bonds_remaining=intact / points0,
                          bond_points=intact, contacts=s["contacts"], bond_speed_max=bond_speeds(world), cpu_s=cpu,
                          wall_s=wall)
                if k % 50 == 0:
                    print(f"grainbreak {setting} step {k}: strain {(z0 - z) / info['top']:.4f}, sigma_v {top / 1e3:.3g} kPa, "
                          f"{s['iterations']} sweeps, converged {s['converged']}, bonds {intact}/{points0}", flush=True)
    finally:
        log.close()
    return log.path


# --- table and figure -------------------------------------------------------------------------


def read_run(path):
    with open(path) as f:
        meta = json.loads(f.readline()[2:])
        rows = list(csv.DictReader(f))
    data = {k: np.array([float(r[k]) if r[k] != "" else math.nan for r in rows]) for k in STEP_COLUMNS}
    return meta, data


SUMMARY_COLUMNS = ("run", "code", "dt", "settings", "steps", "strain_end", "converged_steps", "sweeps_mean",
                   "loaded_steps", "loaded_converged", "loaded_sweeps_median", "loaded_sweeps_mean", "loaded_sweeps_max",
                   "loaded_error_median", "stress_kpa_max", "stress_kpa_end", "bonds_pct_end",
                   "bond_speed_loaded_median_over_v", "cpu_ms_per_step_median", "cpu_ms_per_loaded_step_median",
                   "cpu_s_total")


def summarise(path):
    """One row of SUMMARY_COLUMNS for a run's CSV (loaded: sigma_v top > LOADED; end: median of the
    last 25 steps)."""
    meta, d = read_run(path)
    loaded = d["stress_v_top"] > LOADED
    tail = slice(-25, None)
    v = meta["plate_speed"]
    settings = {k: meta[k] for k in meta if k not in ("code", "dt", "plate_speed", "control")}

    def over_loaded(values, how, digits=4):
        x = values[loaded]
        x = x[np.isfinite(x)]
        return round(float(how(x)), digits) if len(x) else math.nan

    return dict(run=path.stem.replace("lmgc90_oedometer_", ""), code=meta["code"], dt=meta["dt"],
                settings=json.dumps(settings), steps=len(d["step"]), strain_end=round(float(d["strain_v"][-1]), 4),
                converged_steps=int(d["converged"].sum()), sweeps_mean=round(float(d["sweeps"].mean()), 1),
                loaded_steps=int(loaded.sum()), loaded_converged=int(d["converged"][loaded].sum()),
                loaded_sweeps_median=over_loaded(d["sweeps"], np.median, 1),
                loaded_sweeps_mean=over_loaded(d["sweeps"], np.mean, 1),
                loaded_sweeps_max=over_loaded(d["sweeps"], np.max, 0),
                loaded_error_median=over_loaded(d["error"], np.median, 8),
                stress_kpa_max=round(float(d["stress_v_top"].max()) / 1e3, 3),
                stress_kpa_end=round(float(np.median(d["stress_v_top"][tail])) / 1e3, 3),
                bonds_pct_end=round(100 * float(d["bonds_remaining"][-1]), 2),
                bond_speed_loaded_median_over_v=over_loaded(d["bond_speed_max"] / v, np.median, 4),
                cpu_ms_per_step_median=round(1e3 * float(np.median(d["cpu_s"])), 2),
                cpu_ms_per_loaded_step_median=over_loaded(d["cpu_s"] * 1e3, np.median, 2),
                cpu_s_total=round(float(d["cpu_s"].sum()), 1))


def report(out=OUT):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from grainbreak.granulometry import running_median

    paths = sorted(p for p in out.glob("lmgc90_oedometer_*_dt*.csv"))
    rows = [summarise(p) for p in paths]
    with open(out / "lmgc90_oedometer.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=SUMMARY_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    for r in rows:
        print(", ".join(f"{k} {r[k]}" for k in SUMMARY_COLUMNS if k != "settings"))
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    ax = axes.ravel()
    for p in paths:
        meta, d = read_run(p)
        label = p.stem.replace("lmgc90_oedometer_", "")
        ls = "-" if meta["code"] == "lmgc90" else "--"
        line, = ax[0].plot(d["strain_v"], d["stress_v_top"] / 1e3, ls, lw=0.8, label=label)
        colour = line.get_color()
        ax[1].plot(d["strain_v"], 100 * d["bonds_remaining"], ls, lw=1, color=colour)
        ok = d["converged"] == 1
        ax[2].plot(d["strain_v"][ok], d["sweeps"][ok], "o", ms=2.5, color=colour)
        ax[2].plot(d["strain_v"][~ok], d["sweeps"][~ok], "x", ms=3, color=colour)
        ax[3].plot(d["strain_v"], d["bond_speed_max"] / meta["plate_speed"], ls, lw=0.8, color=colour)
    ax[0].set_yscale("symlog", linthresh=0.1)
    ax[0].set_ylabel("sigma_v top (kPa, raw per step)")
    ax[1].set_ylabel("remaining bond points (% of step 1's)")
    ax[2].set_ylabel("sweeps per step (o converged, x at the cap)")
    ax[2].set_yscale("log")
    ax[3].set_ylabel("largest speed at an intact bond point / plate speed")
    ax[3].set_yscale("log")
    for a in ax:
        a.set_xlabel("strain_v")
    ax[0].legend(fontsize=7)
    fig.suptitle("quick sample (24 grains, 372 subgrains), strain control at 0.02 m/s, c = 1e5 Pa: "
                 "LMGC90 (solid) and grainbreak (dashed)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "lmgc90_oedometer.png", dpi=110)
    print(f"wrote {out / 'lmgc90_oedometer.csv'} and {out / 'lmgc90_oedometer.png'}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    s = sub.add_parser("sample", help="write the sample's arrays from an oedometer results file")
    s.add_argument("--results", required=True)
    for name in ("lmgc90", "grainbreak"):
        s = sub.add_parser(name, help=f"compress the sample with {name}")
        s.add_argument("--steps", type=int, default=50)
        s.add_argument("--dt-factor", type=float, default=1.0, help="dt = the quick preset's dt x this")
        if name == "lmgc90":
            s.add_argument("--tolerance", type=float, default=1e-4, help="NLGS 'Quad ' tolerance")
            s.add_argument("--checks", type=int, default=100, help="checks of 50 sweeps at most per step")
        else:
            s.add_argument("--setting", choices=list(SETTINGS), default="preset")
    sub.add_parser("report", help="summary CSV and figure of the runs")
    args = ap.parse_args(argv)
    if args.what == "sample":
        write_sample(args.results)
    elif args.what == "lmgc90":
        print(run_lmgc90(args.steps, args.dt_factor, args.tolerance, args.checks))
    elif args.what == "grainbreak":
        print(run_grainbreak(args.steps, args.setting, args.dt_factor))
    else:
        report()
    return 0


if __name__ == "__main__":
    sys.exit(main())
