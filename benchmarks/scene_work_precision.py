"""Work-precision of whole scenes (issue 11 §3): CPU time per simulated second against a physical
error measured against a reference run, on LMGC90's aqueduct and on a settled pile of breakable
grains under a plate; also the error against dt. LMGC90's aqueduct figures beside ours.

    .venv/bin/python benchmarks/scene_work_precision.py [--quick] [--resume] [--scenes aqueduct pile]

Scenes (built as a user would):
- ``aqueduct``: LMGC90's Aqueduc_PR through ``scenes.load_npz`` (tests/data/scenes/aqueduc_pr.npz),
  321 blocks on a plane, from rest; the force is the plane's reaction (the structure's weight).
- ``pile``: ``scenes.deposited_pile`` + ``scenes.grain_pile`` (the paper's generator, the pile of
  benchmarks/pile_fclib.py: 6 grains rebuilt as bonded subgrains, cohesion 1e5 Pa) with a constant
  load on the plate, first settled (``pile_settle_steps`` at ``pile_settle``); the settled state is
  stored and every run restarts from it (its warm-start impulses too, scaled by the run's dt over
  the settling dt on its first step). The force is the plate's contact reaction.

Settings swept (Parameters): the Siconos criterion at ``siconos_tolerances``, the velocity criterion
at ``velocity_tolerances``, the hybrid method at ``hybrid_tolerances``, the World's defaults (as the
scene comes, whatever they are: nothing is copied here) at dt x ``dt_factors``, and the reference's
solver setting at dt and 2 dt. A setting leaves everything it does not name at the World's value;
named settings get the scene's sweep cap (``aqueduct_max_iterations``, ``pile_max_iterations``),
the defaults keep the World's. The reference is ``reference`` (the tightest affordable: velocity
criterion, dt/2); ``checks`` are other tight runs (another solver and criterion at dt/2; the
reference's setting at dt/4): their distance to the reference says how far it is converged, the
smaller one is drawn as the resolution. A run past
``run_cpu_budget_s`` stops early (``steps`` < ``planned_steps`` in the table; errors over the
samples it reached).

Errors, all at the same simulated times t_k = T k / samples (k = 1..samples), against the reference:
- displacement: max over k and over the free bodies of |x(t_k) - x_ref(t_k)| (m, centres of mass);
- penetration: max over k of |p(t_k) - p_ref(t_k)|, p the deepest contact overlap (max(0, -gap), m);
- force: max over k of |F(t_k) - F_ref(t_k)| / max_k |F_ref(t_k)| (z components).
Cost: CPU seconds (time.process_time of World.step) per simulated second, sweeps per step.

Writes, under benchmarks/results/<machine>/ (``_quick`` in the names with --quick):
``scene_work_precision.h5`` (each run's sampled trajectory, written when the run ends; the pile's
meshes and settled state), ``scene_work_precision.csv`` (one row per run, rewritten after each
run), ``scene_work_precision.png`` (errors against cost) and ``scene_work_precision_dt.png``
(errors against dt). ``--resume`` keeps the runs already in the HDF5 file (same scene parameters;
a run whose setting changed is run again). It trusts the stored runs otherwise: after a change of
the code or of the World's defaults, run without it.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import h5py
import numpy as np

import grainbreak
from grainbreak import scenes
from grainbreak.meshing import TetMesh

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from machine import machine_name  # noqa: E402

AQUEDUCT = HERE.parent / "tests" / "data" / "scenes" / "aqueduc_pr.npz"
# LMGC90 on the aqueduct at its own settings, 2 400 steps of dt 1e-4 (tests/data/scenes/README.md, issue 11 §1):
# wall time of a one-thread run (CPU time alike), NLGS sweeps, stillness against t = 0.
LMGC90 = {"ms_per_step": 423.0, "dt": 1e-4, "steps": 2400, "sweeps": 203.0, "moved_m": 2.5e-9,
          "penetration_block_block_m": 1.03e-6, "penetration_block_plane_m": 3.0e-6, "penetration_growth_m": 0.0}


@dataclass(frozen=True)
class Setting:
    """One run's solver settings; None: the World's own (as the scene is built)."""
    label: str
    criterion: str | None = None
    tolerance: float | None = None
    method: str | None = None
    dt_factor: float = 1.0

    def solver(self, max_iterations=None):
        """The keyword arguments of World.set_solver (empty: the World's settings stay). The sweep cap
        ``max_iterations`` goes with a named setting only: the World's defaults stay whole."""
        given = {"criterion": self.criterion, "tolerance": self.tolerance, "method": self.method}
        given = {k: v for k, v in given.items() if v is not None}
        if given and max_iterations is not None:
            given["max_iterations"] = max_iterations
        return given


@dataclass
class Parameters:
    """The sweep (SI units). Defaults: the committed figures; ``quick()``: a smoke run."""
    aqueduct_time: float = 0.08              # simulated s (800 steps of the scene's dt 1e-4)
    aqueduct_samples: int = 8
    pile_time: float = 0.06                  # simulated s (60 steps of the pile's dt 1e-3)
    pile_samples: int = 6
    siconos_tolerances: tuple = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
    velocity_tolerances: tuple = (1e-2, 1e-3, 1e-4)
    hybrid_tolerances: tuple = (1e-6,)
    dt_factors: tuple = (0.5, 1.0, 2.0)      # the World's defaults at these multiples of the scene's dt
    reference: Setting = Setting("reference", criterion="velocity", tolerance=1e-4, dt_factor=0.5)
    checks: tuple = (Setting("check hybrid 1e-6 dt x0.5", criterion="siconos", tolerance=1e-6, method="hybrid",
                             dt_factor=0.5),
                     Setting("check velocity 1e-4 dt x0.25", criterion="velocity", tolerance=1e-4, dt_factor=0.25))
    aqueduct_max_iterations: int | None = None  # sweep cap of the named settings (None: the scene's, LMGC90's 2 000)
    pile_max_iterations: int | None = 20_000    # (benchmarks/pile_fclib.py's; the World's 1 000 caps every setting)
    run_cpu_budget_s: float = 400.0          # a run past it stops at its next sample (shortfall in the table)
    pile_load: float = 20.0                  # N on the plate (its weight comes on top)
    pile_settle_steps: int = 100             # steps before the runs start, at pile_settle (below)
    pile_settle: Setting = Setting("settle", criterion="siconos", tolerance=1e-6)

    @classmethod
    def quick(cls):
        return cls(aqueduct_time=0.002, aqueduct_samples=2, pile_time=0.008, pile_samples=2,
                   siconos_tolerances=(1e-2, 1e-4), velocity_tolerances=(), hybrid_tolerances=(),
                   reference=Setting("reference", criterion="velocity", tolerance=1e-2, dt_factor=0.5),
                   checks=(Setting("check hybrid 1e-4 dt x0.5", criterion="siconos", tolerance=1e-4, method="hybrid",
                                   dt_factor=0.5),),
                   pile_max_iterations=2000, pile_settle_steps=4)

    def settings(self):
        """Every run of one scene: the reference and its checks first (the others are measured against them)."""
        ref = self.reference
        runs = [ref, *self.checks]
        runs += [Setting(f"siconos {t:g}", criterion="siconos", tolerance=t) for t in self.siconos_tolerances]
        runs += [Setting(f"velocity {t:g}", criterion="velocity", tolerance=t) for t in self.velocity_tolerances]
        runs += [Setting(f"hybrid {t:g}", criterion="siconos", tolerance=t, method="hybrid")
                 for t in self.hybrid_tolerances]
        runs += [Setting(f"defaults dt x{f:g}", dt_factor=f) for f in self.dt_factors]
        runs += [replace(ref, label=f"reference setting dt x{f:g}", dt_factor=f) for f in (1.0, 2.0)]
        # A setting met twice (the reference's at dt x1 is also one of the tolerance series) runs once.
        same = lambda s: (s.criterion, s.tolerance, s.method, s.dt_factor)  # noqa: E731
        return [s for i, s in enumerate(runs) if all(same(s) != same(t) for t in runs[:i])]


# --- the scenes: each gives (world, free bodies, body whose reaction is the force, what to do after the
# first step or None) at dt factor f ---

def aqueduct_scene(dt_factor):
    world, info = scenes.load_npz(AQUEDUCT)
    if dt_factor != 1.0:
        world, info = scenes.load_npz(AQUEDUCT, dt=world.dt * dt_factor)
    return world, np.nonzero(~info["fixed"])[0], int(np.nonzero(info["is_plane"])[0][0]), None


class PileScene:
    """The settled pile: made once (meshes and state stored in ``h5`` under ``pile/``), then rebuilt per run."""

    def __init__(self, h5, P: Parameters):
        self.P = P
        if "pile/initial" not in h5:
            meshes = scenes.deposited_pile()
            world, plate = scenes.grain_pile(meshes)
            world.set_solver(**P.pile_settle.solver(P.pile_max_iterations))
            world.apply_force(plate, (0.0, 0.0, -P.pile_load))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
                world.step(P.pile_settle_steps)
            g = h5.require_group("pile/initial")
            for i, m in enumerate(meshes):
                g[f"mesh{i}/points"], g[f"mesh{i}/tets"] = m.points, m.tets
            for key, value in world.state().items():
                g[f"state/{key}"] = value
            g.attrs.update(load=P.pile_load, settle_steps=P.pile_settle_steps, count=len(meshes))
            h5.flush()
        g = h5["pile/initial"]
        self.meshes = [TetMesh(g[f"mesh{i}/points"][()], g[f"mesh{i}/tets"][()]) for i in range(g.attrs["count"])]
        self.state = {key: value[()] for key, value in g["state"].items()}

    def __call__(self, dt_factor):
        probe, _ = scenes.grain_pile(self.meshes)
        world, plate = scenes.grain_pile(self.meshes, dt=probe.dt * dt_factor)
        # The settled state, but the new World's own solver settings (restore would bring the settling World's).
        own = world.state()
        world.restore({**self.state, "tolerance": own["tolerance"], "max_iterations": own["max_iterations"]})
        world.apply_force(plate, (0.0, 0.0, -self.P.pile_load))
        # The stored warm-start impulses are the settling step's: scaled to this dt on the first step.
        own_scale = world.warm_start_scale
        world.warm_start_scale = own_scale * dt_factor
        free = np.array([b for b in range(world.num_bodies) if not world.is_fixed(b)])
        return world, free, plate, lambda w: setattr(w, "warm_start_scale", own_scale)


def simulate(make, setting: Setting, T, samples, max_iterations=None, cpu_budget=np.inf):
    """One run: T simulated seconds at ``setting``; the state at T k / samples. A run past ``cpu_budget``
    CPU seconds stops at its next sample. Returns (series, summary)."""
    world, free, support, after_first_step = make(setting.dt_factor)
    solver = setting.solver(max_iterations)
    if solver:
        world.set_solver(**solver)
    steps = int(round(T / world.dt))
    if steps % samples or abs(steps * world.dt - T) > 1e-9 * T:
        raise ValueError(f"{setting.label}: {T} s is not a whole number of steps of {world.dt} s divisible by "
                         f"{samples} samples")
    every = steps // samples
    x0 = world.positions[free].copy()
    series = {"time": [], "positions": [], "penetration": [], "force": [], "intact_bond_points": []}
    cpu, sweeps, unconverged = 0.0, 0, 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)  # counted
        for k in range(1, steps + 1):
            c = time.process_time()
            world.step()
            cpu += time.process_time() - c
            if k == 1 and after_first_step is not None:
                after_first_step(world)
            s = world.solver_stats
            sweeps += s["iterations"]
            unconverged += not s["converged"]
            if k % every == 0:
                gaps = world.contacts()["gap"]
                series["time"].append(world.time)
                series["positions"].append(world.positions[free])
                series["penetration"].append(max(0.0, -float(gaps.min())) if len(gaps) else 0.0)
                series["force"].append(float(world.reaction(support)[2]))
                series["intact_bond_points"].append(int(np.count_nonzero(world.bonds()["intact"]))
                                                    if world.num_bonds else 0)
                if cpu > cpu_budget:
                    break
    series = {k: np.asarray(v) for k, v in series.items()}
    state = world.state()
    n = len(series["time"])
    third = max(0, 2 * n // 3 - 1)
    done = n * every
    summary = {"dt": world.dt, "steps": done, "planned_steps": steps, "simulated_s": done * world.dt,
               "cpu_s_per_simulated_s": cpu / (done * world.dt), "cpu_ms_per_step": 1e3 * cpu / done,
               "sweeps_per_step": sweeps / done, "unconverged_steps": unconverged,
               "tolerance": float(state["tolerance"]), "max_iterations": int(state["max_iterations"]),
               "moved_m": float(np.linalg.norm(series["positions"][-1] - x0, axis=1).max()),
               "penetration_m": float(series["penetration"][-1]),
               "penetration_growth_m": float(series["penetration"][-1] - series["penetration"][third]),
               "force_N": float(series["force"][-1])}
    return series, summary


def errors(series, ref):
    """Displacement (m), penetration (m) and relative force errors of a run against the reference run,
    over the samples both reached."""
    n = min(len(series["time"]), len(ref["time"]))
    series, ref = ({k: v[:n] for k, v in d.items()} for d in (series, ref))
    if not np.allclose(series["time"], ref["time"], rtol=1e-9, atol=0):
        raise ValueError("runs sampled at different times")
    return {"displacement_error_m": float(np.linalg.norm(series["positions"] - ref["positions"], axis=2).max()),
            "penetration_error_m": float(np.abs(series["penetration"] - ref["penetration"]).max()),
            "force_error": float(np.abs(series["force"] - ref["force"]).max() / np.abs(ref["force"]).max())}


# --- the HDF5 file, the table, the figures ---

COLUMNS = ["scene", "run", "criterion", "tolerance", "method", "dt", "steps", "planned_steps", "simulated_s", "cpu_s_per_simulated_s",
           "cpu_ms_per_step", "sweeps_per_step", "unconverged_steps", "max_iterations", "displacement_error_m",
           "penetration_error_m", "force_error", "moved_m", "penetration_m", "penetration_growth_m", "force_N"]


def read_run(h5, key):
    g = h5[key]
    return {k: g[k][()] for k in g}, json.loads(g.attrs["summary"])


def table(h5, scene_names, P: Parameters):
    """Rows of the CSV: every finished run, errors against the scene's reference; LMGC90's aqueduct row."""
    rows = []
    for scene in scene_names:
        if f"{scene}/runs/reference" not in h5:
            continue
        ref, _ = read_run(h5, f"{scene}/runs/reference")
        for s in P.settings():
            key = f"{scene}/runs/{s.label}"
            if key not in h5:
                continue
            series, summary = read_run(h5, key)
            summary.setdefault("planned_steps", summary["steps"])  # (runs written before the CPU budget existed)
            row = {"scene": scene, "run": s.label, "criterion": s.criterion or "World's", "method": s.method or "World's",
                   **summary, **errors(series, ref)}
            row["tolerance"] = summary["tolerance"]
            rows.append(row)
        if scene == "aqueduct":
            rows.append({"scene": scene, "run": "LMGC90 (its settings; issue 11 §1)", "criterion": "Maxm",
                         "tolerance": 1e-4, "method": "NLGS", "dt": LMGC90["dt"], "steps": LMGC90["steps"],
                         "simulated_s": LMGC90["steps"] * LMGC90["dt"],
                         "cpu_s_per_simulated_s": 1e-3 * LMGC90["ms_per_step"] / LMGC90["dt"],
                         "cpu_ms_per_step": LMGC90["ms_per_step"], "sweeps_per_step": LMGC90["sweeps"],
                         "moved_m": LMGC90["moved_m"], "penetration_m": LMGC90["penetration_block_plane_m"],
                         "penetration_growth_m": LMGC90["penetration_growth_m"]})
    return rows


def write_csv(rows, path):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, restval="", extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


ERRORS = [("displacement_error_m", "displacement error (m)"), ("penetration_error_m", "penetration error (m)"),
          ("force_error", "force error (relative)")]


def _family(run):
    for name in ("siconos", "velocity", "hybrid", "defaults"):
        if run.startswith(name):
            return name
    return run.split(" ")[0]


def figures(rows, scene_names, png, png_dt, machine):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    style = {"siconos": ("o-", "C0"), "velocity": ("s-", "C1"), "hybrid": ("D", "C2"), "defaults": ("*", "C3"),
             "reference": ("^", "C4"), "check": ("v", "C5")}
    shown = [s for s in scene_names if any(r["scene"] == s for r in rows)]
    if not shown:
        return
    floor = lambda v: max(v, 1e-13)  # noqa: E731  (an error of 0, the reference itself, drawn at the bottom)
    fig, axes = plt.subplots(len(shown), 3, figsize=(15, 4.2 * len(shown)), squeeze=False)
    for i, scene in enumerate(shown):
        ours = [r for r in rows if r["scene"] == scene and not r["run"].startswith("LMGC90")]
        checks = [r for r in ours if r["run"].startswith("check")]
        for j, (key, label) in enumerate(ERRORS):
            ax = axes[i, j]
            for fam in ("siconos", "velocity", "hybrid", "defaults"):
                rs = [r for r in ours if _family(r["run"]) == fam]  # (the tolerance series all at the scene's dt)
                if not rs:
                    continue
                marker, color = style[fam]
                ax.plot([r["cpu_s_per_simulated_s"] for r in rs], [floor(r[key]) for r in rs], marker, color=color,
                        label=fam if fam != "defaults" else "World defaults (dt x1/2, x1, x2)")
                for r in rs:
                    tag = r["run"].split(" ", 1)[1] if " " in r["run"] else r["run"]
                    ax.annotate(tag, (r["cpu_s_per_simulated_s"], floor(r[key])), fontsize=6,
                                xytext=(3, 3), textcoords="offset points")
            if checks:
                ax.axhline(floor(min(c[key] for c in checks)), color="C5", ls="--", lw=1, label="resolution")
                for c in checks:
                    ax.plot([c["cpu_s_per_simulated_s"]], [floor(c[key])], "v", color="C5")
                    ax.annotate(c["run"], (c["cpu_s_per_simulated_s"], floor(c[key])), fontsize=6,
                                xytext=(3, -8), textcoords="offset points")
            lm = next((r for r in rows if r["scene"] == scene and r["run"].startswith("LMGC90")), None)
            if lm is not None:
                ax.axvline(lm["cpu_s_per_simulated_s"], color="k", ls=":", lw=1)
                if key == "displacement_error_m":
                    ax.plot([lm["cpu_s_per_simulated_s"]], [lm["moved_m"]], "kP", ms=9,
                            label="LMGC90: displacement from t=0 after 0.24 s")
                text = {"displacement_error_m": "LMGC90 cost",
                        "penetration_error_m": "LMGC90: penetration\nunchanged from t=0",
                        "force_error": "LMGC90 cost"}[key]
                ax.text(lm["cpu_s_per_simulated_s"], 0.5, text, transform=ax.get_xaxis_transform(), fontsize=7,
                        ha="right", rotation=90)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("CPU s per simulated s")
            ax.set_ylabel(label)
            ax.set_title(f"{scene}: {label.split(' (')[0]}, {ours[0]['simulated_s']:g} s simulated" if ours else scene,
                         fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=6)
    fig.suptitle(f"scene work-precision against the reference run ({machine}, shared machine)", fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    # Errors against dt: the World's defaults and the reference's solver setting.
    fig, axes = plt.subplots(len(shown), 3, figsize=(15, 4.2 * len(shown)), squeeze=False)
    for i, scene in enumerate(shown):
        ours = [r for r in rows if r["scene"] == scene and not r["run"].startswith("LMGC90")]
        checks = [r for r in ours if r["run"].startswith("check")]
        defaults = [r for r in ours if r["run"].startswith("defaults dt")]
        ref = next(r for r in ours if r["run"] == "reference")
        like_ref = [r for r in ours if r["run"] != "reference" and
                    (r["criterion"], r["tolerance"], r["method"]) == (ref["criterion"], ref["tolerance"], ref["method"])]
        for j, (key, label) in enumerate(ERRORS):
            ax = axes[i, j]
            for name, family, color in (("World defaults", defaults, "C3"), ("reference's solver setting", like_ref, "C4")):
                rs = sorted(family, key=lambda r: r["dt"])
                if rs:
                    ax.plot([r["dt"] for r in rs], [floor(r[key]) for r in rs], "o-", color=color, label=name)
            if checks:
                ax.axhline(floor(min(c[key] for c in checks)), color="C5", ls="--", lw=1, label="resolution (checks)")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("dt (s)")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_ylabel(label)
            ax.set_title(f"{scene}: {label.split(' (')[0]} against dt", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png_dt, dpi=120)
    plt.close(fig)


def equal_accuracy(rows):
    """Lines naming, per scene and per decade of displacement error down to the resolution (the check
    run's), the cheapest full-length run within it; and whether any run of ours is as still as LMGC90."""
    lines = []
    for scene in dict.fromkeys(r["scene"] for r in rows):
        ours = [r for r in rows if r["scene"] == scene and r["run"] != "reference" and not r["run"].startswith(
                ("LMGC90", "check")) and r["steps"] == r["planned_steps"]]
        checks = [r for r in rows if r["scene"] == scene and r["run"].startswith("check")]
        if not ours or not checks:
            continue
        for c in checks:
            lines.append(f"{scene}: '{c['run']}' against the reference: displacement {c['displacement_error_m']:.2e} m, "
                         f"penetration {c['penetration_error_m']:.2e} m, force {c['force_error']:.2e}")
        resolution = min(c["displacement_error_m"] for c in checks)
        if resolution == 0:  # a check equal to the reference (a structure still from t = 0): down to our smallest error
            lines.append(f"{scene}: a check run equals the reference (resolution 0)")
            resolution = min([r["displacement_error_m"] for r in ours if r["displacement_error_m"] > 0], default=np.inf)
        level = 10.0 ** np.ceil(np.log10(max(max(r["displacement_error_m"] for r in ours), 1e-300)))
        while level >= resolution:
            ok = [r for r in ours if r["displacement_error_m"] <= level]
            if ok:
                r = min(ok, key=lambda r: r["cpu_s_per_simulated_s"])
                lines.append(f"  displacement error <= {level:.0e} m: cheapest '{r['run']}' "
                             f"{r['cpu_s_per_simulated_s']:.3g} CPU s per simulated s ({r['sweeps_per_step']:.1f} sweeps/step), "
                             f"error {r['displacement_error_m']:.2e} m, penetration error {r['penetration_error_m']:.2e} m, "
                             f"force error {r['force_error']:.2e}")
            level /= 10
        lm = next((r for r in rows if r["scene"] == scene and r["run"].startswith("LMGC90")), None)
        if lm is not None:
            still = [r for r in ours if r["moved_m"] <= lm["moved_m"]]
            best = min(ours, key=lambda r: r["moved_m"])
            lines.append(f"  LMGC90: {lm['cpu_s_per_simulated_s']:.3g} CPU s per simulated s, moved {lm['moved_m']:.1e} m "
                         f"in {lm['simulated_s']:g} s; ours stillest: '{best['run']}' moved {best['moved_m']:.2e} m in "
                         f"{best['simulated_s']:g} s at {best['cpu_s_per_simulated_s']:.3g} CPU s per simulated s")
            if still:
                r = min(still, key=lambda r: r["cpu_s_per_simulated_s"])
                lines.append(f"  as still as LMGC90 (moved <= {lm['moved_m']:.1e} m): '{r['run']}', "
                             f"LMGC90 / ours = {lm['cpu_s_per_simulated_s'] / r['cpu_s_per_simulated_s']:.3g}")
            else:
                lines.append("  no run of ours is as still as LMGC90: no speed ratio at equal accuracy")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a smoke run (a few steps, few settings)")
    ap.add_argument("--resume", action="store_true", help="keep the finished runs of the HDF5 file")
    ap.add_argument("--scenes", nargs="+", choices=["aqueduct", "pile"], default=["aqueduct", "pile"])
    ap.add_argument("--out", type=Path, default=HERE / "results" / machine_name())
    args = ap.parse_args(argv)
    P = Parameters.quick() if args.quick else Parameters()
    suffix = "_quick" if args.quick else ""
    args.out.mkdir(parents=True, exist_ok=True)
    h5_path = args.out / f"scene_work_precision{suffix}.h5"
    csv_path = args.out / f"scene_work_precision{suffix}.csv"
    # What every run depends on (the settings swept may change between resumed runs: each run keeps its own).
    scene_keys = ["aqueduct_time", "aqueduct_samples", "pile_time", "pile_samples", "aqueduct_max_iterations",
                  "pile_max_iterations", "run_cpu_budget_s", "pile_load", "pile_settle_steps", "pile_settle"]
    signature = json.dumps({k: v for k, v in asdict(P).items() if k in scene_keys}, sort_keys=True, default=str)
    if h5_path.exists() and args.resume:
        with h5py.File(h5_path, "r") as h5:
            if h5.attrs.get("parameters") != signature:
                raise ValueError(f"{h5_path}: made with other parameters; run without --resume to start again")
    elif h5_path.exists():
        h5_path.unlink()
    with h5py.File(h5_path, "a") as h5:
        h5.attrs["parameters"] = signature
        for scene in args.scenes:
            make = aqueduct_scene if scene == "aqueduct" else PileScene(h5, P)
            T = P.aqueduct_time if scene == "aqueduct" else P.pile_time
            samples = P.aqueduct_samples if scene == "aqueduct" else P.pile_samples
            for s in P.settings():
                key = f"{scene}/runs/{s.label}"
                setting = json.dumps(asdict(s), sort_keys=True)
                if key in h5 and h5[key].attrs.get("setting", setting) == setting:
                    continue
                if key in h5:
                    del h5[key]
                wall = time.perf_counter()
                cap = P.aqueduct_max_iterations if scene == "aqueduct" else P.pile_max_iterations
                series, summary = simulate(make, s, T, samples, cap, P.run_cpu_budget_s)
                g = h5.create_group(key)
                for k, v in series.items():
                    g[k] = v
                g.attrs["summary"] = json.dumps(summary)
                g.attrs["setting"] = setting
                h5.flush()
                rows = table(h5, args.scenes, P)
                write_csv(rows, csv_path)
                mine = next(r for r in rows if r["scene"] == scene and r["run"] == s.label)
                print(f"{scene:8} {s.label:28} {summary['steps']:5d} steps  {summary['cpu_ms_per_step']:8.2f} CPU ms/step "
                      f"{summary['sweeps_per_step']:8.1f} sweeps/step  unconverged {summary['unconverged_steps']:4d}  "
                      f"disp err {mine['displacement_error_m']:.2e} m  pen err {mine['penetration_error_m']:.2e} m  "
                      f"force err {mine['force_error']:.2e}  moved {summary['moved_m']:.2e} m  "
                      f"({time.perf_counter() - wall:.0f} s wall)", flush=True)
        rows = table(h5, ["aqueduct", "pile"], P)
    write_csv(rows, csv_path)
    figures(rows, ["aqueduct", "pile"], args.out / f"scene_work_precision{suffix}.png",
            args.out / f"scene_work_precision{suffix}_dt.png", machine_name())
    print("\n".join(equal_accuracy(rows)))
    print(f"wrote {csv_path}, {h5_path.name} and the figures (shared machine: CPU times contended, sweeps are not)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
