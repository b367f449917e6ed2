"""Single-grain crushing (paper §3, Fig. 3): the protocol, the study, the CLI, bad input."""
import csv
import dataclasses
import math
import warnings

import h5py
import numpy as np
import pytest

from grainbreak import cli, crushing
from grainbreak._core import ConvergenceWarning
from grainbreak.grains import diameter
from grainbreak.meshing import TetMesh, mesh_mass_properties
from grainbreak.results import read_parameters, read_series


@pytest.fixture(scope="module")
def quick():
    return crushing.CrushingStudy.preset("quick")


@pytest.fixture(scope="module")
def grains(quick):
    return quick.grains()


@pytest.fixture(scope="module")
def api_output(tmp_path_factory):
    return tmp_path_factory.mktemp("api")


@pytest.fixture(scope="module")
def quick_table(quick, grains, api_output):
    """The quick preset through the Python API, in this process (1 worker)."""
    return crushing.study(grains, quick.cohesions, quick, workers=1, progress=False, output=api_output)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory, quick_table, api_output):
    """The quick preset through the CLI, on 2 worker processes, on the meshes of the API's run
    (the --meshes path)."""
    out = tmp_path_factory.mktemp("crush")
    table = cli.run_crush(cli_args(["--preset", "quick", "--out", str(out), "--workers", "2", "--no-progress",
                                    "--meshes", str(api_output / "results.h5")]))
    return out, table


def cli_args(argv):
    import argparse

    parser = argparse.ArgumentParser()
    cli.add_crush_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["crush", *argv])


def test_stable_face_holds_the_centre_of_mass_inside_its_support(grains):
    """Set on its most stable face: three or more vertices on z = 0, the centre of mass above the
    inside of their polygon (x = y = 0), volume unchanged."""
    for mesh in grains:
        _, centre, _ = mesh_mass_properties(mesh)
        assert centre[:2] == pytest.approx([0.0, 0.0], abs=1e-12)
        base = mesh.points[mesh.points[:, 2] < 1e-12 * diameter(mesh.points)][:, :2]
        assert len(base) >= 3 and mesh.points[:, 2].min() == 0.0
        # Inside the convex polygon of the base: the origin is on the same side of every hull edge.
        angles = np.arctan2(base[:, 1], base[:, 0])
        ring = base[np.argsort(angles)]
        edges = np.roll(ring, -1, axis=0) - ring
        side = edges[:, 0] * (-ring[:, 1]) - edges[:, 1] * (-ring[:, 0])
        assert (side > 0).all()


def test_reactions_equal_the_load_until_the_split(grains):
    """Quasi-static: before the split, the upper plate's reaction is the applied load (its weight
    compensated) within 1 %, the lower plate's is that plus the grain's weight."""
    mesh = grains[1]
    r = crushing.crush(mesh, 1e4, trace_every=50)
    assert not r.censored and r.force == r.applied_at_split > 0 and not r.dynamic
    t = r.trace
    before = (t["step"] < r.split_step) & (t["load"] > 0.01 * r.force)
    assert before.sum() > 10
    weight = 2700.0 * mesh.volume * 9.81
    np.testing.assert_allclose(t["upper"][before], t["load"][before], rtol=0.01)
    np.testing.assert_allclose(t["lower"][before], t["load"][before] + weight, rtol=0.01)
    assert r.peak_reaction == pytest.approx(r.applied_at_split, rel=0.01)
    assert r.fragments >= 2 and 0 < r.broken_fraction < 1


def test_capped_steps_stall_just_above_the_tolerance(grains):
    # Steps that reach the sweep cap (crushing.MAX_ITERATIONS) stall at NLGS's floor just above the
    # tolerance (docs/design.md, Crushing); none may be left far from it. In the default (seeded
    # shuffled) row order, measured: 5 of 5 908 steps reach the cap, the worst at 1.14e-6. In the
    # assembly order (row_order_seed=None) this was a strict xfail: 7 of 3 885 steps, the worst at
    # 1.84e-6 (2 000 sweeps: 1.34e-6; 5 000: none, but the force moved from 11.7 N to 6.3 N and 4.5 N).
    r = crushing.crush(grains[1], 1e4, trace_every=50)
    assert r.unconverged_steps > 0 and r.worst_error < 1.5 * crushing.DEFAULT_TOLERANCE


def test_a_crush_is_the_same_whatever_the_process_did_before(grains, churn_cgal_allocations):
    # The size study's 4 cm grain (seed 0, 121 subgrains) crushed to 24.8 N after a 2 cm crush in one
    # process and 28.0 N in a fresh one: rest_on_stable_face's hull came in CGAL's heap-dependent
    # order, so the grain was turned by a rotation that differed in its last bits, and 500-sweep
    # steps amplified it (docs/design.md, Determinism). Crush A, then other work, then A again.
    from grainbreak.grains import oedometer_grains
    from grainbreak.meshing import mesh_polyhedron

    mesh = mesh_polyhedron(oedometer_grains(1, 0.04, 1.0, (8, 14), seed=0)[0], 121)

    def crush_a():
        r = crushing.crush(crushing.rest_on_stable_face(mesh), 1e5, max_steps=20, trace_every=1).to_dict()
        return {k: v for k, v in r.items() if k not in ("seconds", "cpu_seconds")}

    first = crush_a()
    crushing.crush(grains[0], 1e4, max_steps=200)  # crush B
    kept = churn_cgal_allocations()
    again = crush_a()
    del kept
    assert first.keys() == again.keys()
    for key, value in first.items():
        if key == "trace":
            for column in value:
                np.testing.assert_array_equal(again["trace"][column], value[column], err_msg=column)
        else:
            assert again[key] == value or (value != value and again[key] != again[key]), key


def _state_bytes(world):
    return {k: np.asarray(v).tobytes() for k, v in world.state().items()}


def test_step_ramp_steps_as_the_python_loop_bit_for_bit(grains):
    """World.step_ramp (the crush's ramp in C++) against one apply_force / warm_start_scale /
    step() per step in Python, as crush() stepped before it: the same state bit for bit after
    every block, the same summed statistics, and it stops after the first step where points break."""
    from grainbreak.scenes import grain_crushing

    mesh, c = grains[1], 1e4
    rate, dt, carried, offset = 400.0, 2e-5, 0.05, 0.02
    worlds = [grain_crushing(mesh, c, tolerance=1e-4, max_iterations=500)[0] for _ in range(2)]
    python, ramp = worlds
    upper = python.num_bodies - len(mesh.tets) - 1  # scenes.grain_crushing: lower, upper, then the grain
    per_step = []  # (converged, sweeps, error, upper reaction) of each Python step
    broke, k = None, 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        while broke is None:
            k += 1
            load = rate * k * dt
            if k > 1:
                python.warm_start_scale = (load + carried) / (load - rate * dt + carried)
            python.apply_force(upper, (0.0, 0.0, offset - load))
            python.step()
            s = python.solver_stats
            per_step.append((s["converged"], s["iterations"], s["error"], float(python.reaction(upper)[2])))
            if k in (7, 40):  # mid-ramp, before anything broke
                block = ramp.step_ramp(upper, rate, ramp.step_count + 1, k, offset=(0, 0, offset), carried=carried)
                assert block["last_step"] == k and block["broken_points"] == 0
                assert _state_bytes(ramp) == _state_bytes(python)
            if s["broken_points"] > 0:
                broke = k
            assert k < 20000
    assert broke > 41
    block = ramp.step_ramp(upper, rate, 41, broke + 1000, offset=(0, 0, offset), carried=carried)
    assert block["last_step"] == broke and block["broken_points"] == python.solver_stats["broken_points"]
    assert _state_bytes(ramp) == _state_bytes(python)
    mine = per_step[40:]
    assert block["unconverged"] == sum(not x[0] for x in mine) and block["sweeps"] == sum(x[1] for x in mine)
    assert block["worst_error"] == max(x[2] for x in mine)
    assert block["peak_reaction"] == max(0.0, *(x[3] for x in mine))
    # The kinetic-energy bound: at or above world.kinetic_energy, and within 1e-9 of its scale.
    bodies = [upper, *range(upper + 1, ramp.num_bodies)]
    for _ in range(3):
        block = ramp.step_ramp(upper, rate, ramp.step_count + 1, ramp.step_count + 5, offset=(0, 0, offset),
                               carried=carried, stop_on_break=False, kinetic_bodies=bodies)
        energy = ramp.kinetic_energy(bodies)
        assert energy > 0 and energy <= block["kinetic_bound"] <= energy * (1 + 1e-6)
    for bad in ({"body": 99}, {"first": 0}, {"rate": float("nan")}, {"kinetic_bodies": [0, 99]}):
        kwargs = {"body": upper, "rate": rate, "first": 1, "last": 2, **bad}
        with pytest.raises(ValueError, match="step_ramp"):
            ramp.step_ramp(**kwargs)


def test_enormous_cohesion_is_censored(grains):
    """A grain with c = 1e12 Pa under at most 1e-8 c d^2 never splits: censored, no force number."""
    mesh = grains[1]
    c = 1e12
    max_load = 1e-8 * c * diameter(mesh.points) ** 2
    r = crushing.crush(mesh, c, load_rate=max_load / (300 * 2e-5), max_steps=300)
    assert r.censored and math.isnan(r.force) and math.isnan(r.applied_at_split) and r.split_step == -1
    assert r.held_load == pytest.approx(max_load, rel=1e-9)
    assert r.fragments == 1 and r.broken_fraction == 0 and r.steps == 300


def test_largest_fragment_fraction_by_hand():
    # Fragments 5: masses 1 + 2, 2: 3 + 0.5, 9: 4, of 10.5 in all.
    assert crushing.largest_fragment_fraction([5, 5, 2, 9, 2], [1.0, 2.0, 3.0, 4.0, 0.5]) == 4.0 / 10.5
    assert crushing.largest_fragment_fraction([3, 3, 3], [1.0, 2.0, 3.0]) == 1.0


def test_failure_fraction_goes_on_through_a_chip_to_the_grains_failure(grains):
    """The first split of this grain is a chip (its largest fragment keeps most of the mass). With
    failure_fraction = that fraction, the run is the same run up to the chip (same first split,
    bit for bit) and goes on to the next loss of mass; failure_fraction = 1 is the first split."""
    mesh = grains[2]
    first = crushing.crush(mesh, 1e4, tolerance=1e-4)
    assert first.first_split_load == first.force and 0.5 < first.largest_fragment < 1
    whole = crushing.crush(mesh, 1e4, tolerance=1e-4, failure_fraction=1.0)
    assert (whole.force, whole.split_step, whole.largest_fragment) == (first.force, first.split_step,
                                                                      first.largest_fragment)
    f = first.largest_fragment
    r = crushing.crush(mesh, 1e4, tolerance=1e-4, failure_fraction=f)
    assert r.first_split_load == first.force and not r.censored
    assert r.split_step > first.split_step and r.force > first.force and r.largest_fragment < f
    t = r.trace
    assert t["step"][-1] == r.split_step and t["largest"][-1] == r.largest_fragment
    before = t["step"] < r.split_step
    assert (t["largest"][before] >= f).all()
    assert t["largest"][t["step"] == first.split_step][0] == f  # the chip, recorded at its step
    assert r.held_load < r.force and r.held_load >= first.force


def test_breakage_force_grows_with_cohesion(quick_table):
    """Over the quick preset (10 and 1000 kPa): every split at 1000 kPa needs more force than any at
    10 kPa; a censored run has no force but the finite load it held."""
    runs = quick_table.runs
    split = ~runs["censored"]
    assert np.isfinite(runs["force"][split]).all() and np.isnan(runs["force"][~split]).all()
    assert np.isfinite(runs["held_load"]).all() and (runs["held_load"] > 0).all()
    low, high = (runs["force"][split & (runs["cohesion"] == c)] for c in sorted(set(runs["cohesion"])))
    assert len(low) >= 2 and len(high) >= 2 and high.min() > low.max()
    s = quick_table.summary
    assert s["n"].tolist() == [3, 3] and s["median"][1] > s["median"][0]


def test_the_study_is_reproducible_whatever_the_workers(quick_table, cli_run):
    """Same seed and meshes -> same table, bit for bit: 1 worker in this process against 2 worker
    processes through the CLI."""
    _, table = cli_run
    for name, column in quick_table.runs.items():
        if name not in ("seconds", "cpu_seconds"):
            np.testing.assert_array_equal(column, table.runs[name], err_msg=name)
    for name, column in quick_table.summary.items():
        np.testing.assert_array_equal(column, table.summary[name], err_msg=name)


def test_rows_are_shuffled_by_default_from_a_seed_of_each_run(quick, grains, quick_table):
    """The study's default row order is a seeded shuffle, one seed per run from (seed, grain,
    index, cohesion): the first grain crushed alone at one cohesion is the study's run of it bit for
    bit (its seed depends on no other run), crush() with that seed is the same run, and the assembly
    order (shuffle_rows=False, crush's row_order_seed=None) is another path to another number."""
    g, c = grains[0], 1e4
    assert quick.shuffle_rows and crushing.CrushingStudy().shuffle_rows
    alone = crushing.study([g], [c], quick, workers=1, progress=False).runs
    row = np.flatnonzero((quick_table.runs["grain"] == 0) & (quick_table.runs["cohesion"] == c))
    for name, column in quick_table.runs.items():
        if name not in ("seconds", "cpu_seconds"):
            np.testing.assert_array_equal(alone[name], column[row], err_msg=name)
    seed = crushing._run_seed(quick.seed, 0, c)
    direct = crushing.crush(g, c, quick.load_rate(g, c), tolerance=quick.tolerance, row_order_seed=seed)
    assert (direct.force, direct.sweeps, direct.split_step) == (alone["force"][0], alone["sweeps"][0],
                                                                alone["split_step"][0])
    fixed = crushing.study([g], [c], dataclasses.replace(quick, shuffle_rows=False), workers=1, progress=False).runs
    assembly = crushing.crush(g, c, quick.load_rate(g, c), tolerance=quick.tolerance, row_order_seed=None)
    assert (assembly.force, assembly.sweeps) == (fixed["force"][0], fixed["sweeps"][0])
    assert assembly.sweeps != direct.sweeps and assembly.force != direct.force


def test_cli_fixed_row_order(monkeypatch, tmp_path):
    seen = []

    def fake_run_study(parameters, output, **kwargs):
        seen.append(parameters)
        raise KeyboardInterrupt

    monkeypatch.setattr(crushing, "run_study", fake_run_study)
    for argv, shuffled in (([], True), (["--fixed-row-order"], False)):
        with pytest.raises(KeyboardInterrupt):
            cli.run_crush(cli_args(["--preset", "quick", "--out", str(tmp_path), *argv]))
        assert seen[-1].shuffle_rows is shuffled


def test_cli_writes_readable_results(cli_run, quick):
    out, table = cli_run
    for name in ("results.h5", "runs.csv", "summary.csv", "fig3.png"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "fig3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    parameters = read_parameters(out / "results.h5")
    assert parameters["n_grains"] == quick.n_grains and parameters["seed"] == quick.seed
    runs = read_series(out / "results.h5", "runs")
    assert len(runs["force"]) == 6
    order = np.lexsort((runs["grain"], runs["cohesion"]))
    np.testing.assert_array_equal(runs["force"][order], table.runs["force"])
    with h5py.File(out / "results.h5") as h5:
        assert h5.attrs["grainbreak_version"] and len(h5["grains"]) == 3 and len(h5["traces"]) == 6
        trace = h5["traces/grain0_cohesion1"]
        assert trace["load"].shape == trace["upper"].shape and trace["load"].shape[0] > 10
    with open(out / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["cohesion"]) for r in rows] == list(quick.cohesions)
    assert float(rows[1]["median"]) == table.summary["median"][1]


def test_bad_input_is_named(grains, tmp_path):
    mesh = grains[0]
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        crushing.CrushingStudy.preset("huge")
    with pytest.raises(SystemExit):
        cli.main(["crush", "--preset", "huge", "--out", str(tmp_path)])
    for bad in (-1e5, 0.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="cohesion"):
            crushing.crush(mesh, bad)
    for bad in (-1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="load_rate"):
            crushing.crush(mesh, 1e5, bad)
    with pytest.raises(ValueError, match="young_modulus"):
        crushing.crush(mesh, 1e5, young_modulus=-1.0)
    for bad in (0.0, 1.5, math.nan, "half"):
        with pytest.raises(ValueError, match="failure_fraction"):
            crushing.crush(mesh, 1e5, failure_fraction=bad)
    with pytest.raises(ValueError, match="warm_start must be one of"):
        crushing.crush(mesh, 1e5, warm_start="extrapolated")
    with pytest.raises(ValueError, match="bond_impulses must be one of"):
        crushing.crush(mesh, 1e5, bond_impulses="minimal")
    with pytest.raises(ValueError, match="bond_impulses must be one of"):
        crushing.CrushingStudy(bond_impulses="minimal")
    with pytest.raises(ValueError, match="failure_fraction"):
        crushing.CrushingStudy(failure_fraction=1.5)
    with pytest.raises(ValueError, match="warm_start must be one of"):
        crushing.CrushingStudy(warm_start="none")
    with pytest.raises(ValueError, match="criterion must be one of"):
        crushing.crush(mesh, 1e5, criterion="quad")
    with pytest.raises(ValueError, match="polish must be True or False"):
        crushing.CrushingStudy(polish="yes")
    # Fig. 3's settings, named (the World's defaults are the velocity criterion with the polish)
    assert (crushing.CrushingStudy().criterion, crushing.CrushingStudy().polish) == ("siconos", False)
    with pytest.raises(ValueError, match="rate_coefficient"):
        crushing.CrushingStudy(rate_coefficient=-1.0)
    with pytest.raises(ValueError, match="cohesion -1"):
        crushing.study([mesh], [1e4, -1.0], workers=1, progress=False)
    with pytest.raises(ValueError, match="cohesions: the list is empty"):
        crushing.CrushingStudy(cohesions=())
    with pytest.raises(ValueError, match="grains: the list is empty"):
        crushing.study([], [1e4], workers=1, progress=False)
    with pytest.raises(ValueError, match="mesh: expected a grainbreak.meshing.TetMesh, got ndarray"):
        crushing.crush(np.asarray(mesh.points), 1e5)
    with pytest.raises(ValueError, match="grain 1: expected a grainbreak.meshing.TetMesh"):
        crushing.study([mesh, "grain.msh"], [1e4], workers=1, progress=False)
    with pytest.raises(ValueError, match="TetMesh: tet 0, 1, 2.* is inverted"):
        TetMesh(mesh.points, mesh.tets[:, [1, 0, 2, 3]])
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    with pytest.raises(ValueError, match="a_file/out: cannot create the output folder"):
        crushing.study([mesh], [1e4], workers=1, progress=False, output=blocker / "out")
