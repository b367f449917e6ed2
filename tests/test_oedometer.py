"""The oedometer (paper §4): measures, sample, compression, results file, resume, CLI, bad input.

Runs use the "tiny" preset (10 grains): one strain-controlled run at a low cohesion, shared by the
tests that read its results file, plus the CLI and resume runs in subprocesses.
"""
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

import grainbreak
from grainbreak import granulometry, oedometer, results
from grainbreak.meshing import TetMesh, orient_tets
from grainbreak.scenes import cube_tetrahedra

TINY = dict(cohesion=50.0)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("oedometer") / "tiny.h5"
    params = oedometer.preset("tiny", **TINY)
    summary = oedometer.run(params, path)
    return params, path, summary


def cube_mesh(origin, size):
    """A cube of 6 Kuhn tetrahedra as one TetMesh."""
    tets = cube_tetrahedra(origin, size)
    points, index = np.unique(tets.reshape(-1, 3), axis=0, return_inverse=True)
    return TetMesh(points, orient_tets(points, index.reshape(-1, 4)))


def test_void_ratio_of_a_lattice_of_cubes():
    # 2 x 2 columns of 3 cubes of side a on a pitch p in a box of section 2p x 2p: H = 3a,
    # V_s = 12 a^3, so e = (4 p^2 3 a - 12 a^3) / (12 a^3) = p^2 / a^2 - 1.
    a, p = 0.02, 0.025
    params = oedometer.OedometerParameters(box=(2 * p, 2 * p), max_size=0.02, cell_factor=1.01, n_grains=12)
    meshes = [cube_mesh(((i - 0.5) * p - a / 2, (j - 0.5) * p - a / 2, k * a), a)
              for i in range(2) for j in range(2) for k in range(3)]
    world, info = oedometer._compression_world(params, meshes)
    solid = float(world.volumes[info["subgrains"]].sum())
    assert solid == pytest.approx(12 * a ** 3, rel=1e-12)
    assert info["top"] == pytest.approx(3 * a, rel=1e-12)
    e = oedometer.void_ratio(*params.box, info["top"], solid)
    assert e == pytest.approx(p ** 2 / a ** 2 - 1, rel=1e-12)
    # Every cube is one grain of 6 subgrains bonded on its inner faces.
    assert len(info["subgrains"]) == 72
    assert len(set(world.fragment_labels()[info["subgrains"]])) == 12


def test_solver_settings_reach_the_compression_world():
    # criterion "velocity" divides every point's residual by reference_speed (plate_speed by
    # default): after one sweep from the same state, the errors are in the inverse ratio of the speeds.
    a = 0.02
    base = dict(box=(0.03, 0.03), max_size=0.02, cell_factor=1.01, n_grains=2, cohesion=1e6, plate_speed=0.03,
                max_iterations=1)
    meshes = [cube_mesh((-a / 2, -a / 2, k * a), a) for k in range(2)]
    stats = {}
    for name, overrides in (("plate", dict(criterion="velocity")),
                            ("given", dict(criterion="velocity", reference_speed=0.5)),
                            ("siconos", dict(reference_speed=0.5))):
        params = oedometer.OedometerParameters(**base, **overrides)
        world, info = oedometer._compression_world(params, meshes)
        oedometer._drive_plate(world, params, info["plate"])
        with oedometer._Quiet():
            world.step()
        stats[name] = world.solver_stats
    assert stats["plate"]["velocity_scale"] == 0.03
    assert stats["given"]["velocity_scale"] == 0.5
    assert stats["plate"]["error"] > 0
    assert stats["plate"]["error"] / stats["given"]["error"] == pytest.approx(0.5 / 0.03, rel=1e-9)
    assert stats["siconos"]["error"] != pytest.approx(stats["given"]["error"], rel=1e-3)


def test_threads_reach_both_worlds_and_give_the_same_bits():
    # threads changes only the speed (World.threads: bit-identical for every count): the same
    # loaded column stepped on 1 and 2 threads ends in the same state.
    a = 0.02
    meshes = [cube_mesh((-a / 2, -a / 2, k * a), a) for k in range(3)]
    hashes = []
    for threads in (1, 2):
        params = oedometer.OedometerParameters(box=(0.03, 0.03), max_size=0.02, cell_factor=1.01, n_grains=3,
                                               cohesion=1e6, threads=threads)
        assert oedometer._deposition_world(params, meshes)[0].threads == threads
        world, info = oedometer._compression_world(params, meshes)
        assert world.threads == threads
        world.apply_force(info["plate"], (0.0, 0.0, -50.0))
        with oedometer._Quiet():
            world.step(20)
        hashes.append(oedometer.state_hash(world))
    assert hashes[0] == hashes[1]


def test_stress_top_equals_bottom_on_a_column_under_a_load():
    # A load on a plate free in z over a rigid column of cubes, gravity off: quasi-static at once, so the
    # reactions on the top plate and on the floor both equal the load (frictionless walls).
    a = 0.02
    params = oedometer.OedometerParameters(box=(0.03, 0.03), max_size=0.02, cell_factor=1.01, control="stress", n_grains=3,
                                           cohesion=1e6)
    meshes = [cube_mesh((-a / 2, -a / 2, k * a), a) for k in range(3)]
    world, info = oedometer._compression_world(params, meshes)
    world.impose_velocity(info["plate"], linear=(0.0, 0.0, None), angular=(0.0, 0.0, 0.0))
    load = 50.0
    world.apply_force(info["plate"], (0.0, 0.0, -load))
    with oedometer._Quiet():  # the rigid stack is hyperstatic: some steps end at 1.2 x tolerance
        world.step(20)
    assert world.reaction(info["plate"])[2] == pytest.approx(load, rel=1e-3)
    assert -world.reaction(info["floor"])[2] == pytest.approx(load, rel=1e-3)


def test_implicit_servo_plate_speed_is_v_max_times_one_minus_reaction_over_load():
    # stress_implicit: a plate of mass M = F dt / v_max under F, whatever its last velocity, ends each
    # step at v = v_max (1 - R / F). Hand case 1, gravity off: the plate pushes a free box of mass
    # m = M; both move together, so after step n (box and plate at v_{n-1}, free plate velocity v_max)
    # v_n = (M v_max + m v_{n-1}) / (M + m) = v_max (1 - 2^-n) and R_n = F 2^-n.
    dt, v_max, area = 1e-3, 0.02, 1.0
    world = grainbreak.World(dt, gravity=(0, 0, 0), tolerance=1e-12, max_iterations=100)
    box = world.add_box((0, 0, 0), (0.5, 0.5, 0.5), density=1000.0)
    plate = world.add_box((0, 0, 1.0), (0.5, 0.5, 0.5), density=10.0)
    load = world.masses[box] * v_max / dt  # so that M = m
    params = oedometer.OedometerParameters(box=(1.0, 1.0), max_size=0.04, n_grains=1, control="stress_implicit",
                                           plate_speed=v_max, dt=dt, stress_start=load / area, stress_decade_time=1e12)
    for n in range(1, 6):
        oedometer._drive_plate(world, params, plate)
        world.step()
        reaction = world.reaction(plate)[2]
        assert world.masses[plate] == pytest.approx(world.masses[box], rel=1e-9)
        assert reaction / load == pytest.approx(2.0 ** -n, rel=1e-6)
        assert -world.velocities[plate, 2] == pytest.approx(v_max * (1 - 2.0 ** -n), rel=1e-6)
        assert -world.velocities[plate, 2] == pytest.approx(v_max * (1 - reaction / load), rel=1e-6)
    # Hand case 2: the plate on a fixed box stops at once and carries the load, every step, while the
    # load ramps (v = 0, R = F). (Not a bonded column: NLGS slows with the plate / subgrain mass ratio,
    # docs/design.md, Oedometer.)
    world = grainbreak.World(dt, gravity=(0, 0, 0), tolerance=1e-12, max_iterations=100)
    world.add_box((0, 0, 0), (0.5, 0.5, 0.5), fixed=True)
    plate = world.add_box((0, 0, 1.0), (0.5, 0.5, 0.5), density=10.0)
    params = params.replace(stress_decade_time=0.005)
    for _ in range(10):
        load = oedometer.applied_stress(params, world.time) * area
        oedometer._drive_plate(world, params, plate)
        world.step()
        assert world.reaction(plate)[2] == pytest.approx(load, rel=1e-9)
        assert abs(world.velocities[plate, 2]) < 1e-9 * v_max
    assert load > 50 * params.stress_start * area  # the ramp went through more than a decade
    assert abs(world.positions[plate, 2] - 1.0) < 1e-9 * v_max * 10 * dt


def test_equal_subgrain_masses_keep_each_grain_mass():
    # subgrain_mass="equal": every subgrain of a grain weighs the grain's mean subgrain mass (the
    # grain's mass is kept), its inertia scaled by the same factor.
    # Two cubes of 5 tetrahedra each: one central of volume a^3 / 3, four corners of a^3 / 6.
    a = 0.02
    corners = np.array([(i, j, k) for k in (0, 1) for j in (0, 1) for i in (0, 1)], dtype=float)
    tets = np.array([[1, 2, 4, 7], [0, 1, 2, 4], [3, 1, 2, 7], [5, 1, 4, 7], [6, 2, 4, 7]])
    meshes = [TetMesh(a * corners + (-a / 2, -a / 2, k * a), orient_tets(a * corners, tets)) for k in range(2)]
    base = dict(box=(0.03, 0.03), max_size=0.02, cell_factor=1.01, n_grains=2, cohesion=1e6)
    exact, info = oedometer._compression_world(oedometer.OedometerParameters(**base), meshes)
    equal, _ = oedometer._compression_world(oedometer.OedometerParameters(**base, subgrain_mass="equal"), meshes)
    sub, grain = info["subgrains"], info["grain_of"]
    m0, m1 = exact.masses[sub], equal.masses[sub]
    np.testing.assert_allclose(np.sort(m0[grain == 0]) / (2600 * a ** 3), [1 / 6] * 4 + [1 / 3], rtol=1e-12)
    for g in (0, 1):
        np.testing.assert_allclose(m1[grain == g], m0[grain == g].mean(), rtol=1e-14)
        assert m1[grain == g].sum() == pytest.approx(m0[grain == g].sum(), rel=1e-14)
    for k, i in enumerate(sub):
        np.testing.assert_allclose(equal.inertia(int(i)), exact.inertia(int(i)) * m1[k] / m0[k], rtol=1e-14)


def test_curves_columns_and_csv(tiny_run):
    params, path, summary = tiny_run
    curves = results.read_series(path, "curves")
    for column in oedometer.CSV_COLUMNS:
        assert column in curves and len(curves[column]) == summary["rows"]
    table = np.genfromtxt(path.with_suffix(".csv"), delimiter=",", names=True)
    for column in ("step", "time", "strain_v", "stress_v_top", "stress_v_bottom", "void_ratio", "bonds_remaining",
                   "fragments", "breakage_ratio"):
        np.testing.assert_allclose(table[column], curves[column], rtol=1e-9)
    assert curves["strain_v"][-1] >= params.max_strain or curves["stress_v_top"][-1] >= params.max_stress
    # Strain and void ratio from the plate's position: e = (1 + e0)(1 - strain) - 1.
    with h5py.File(path) as h5:
        e0 = h5["sample/deposited"].attrs["void_ratio"]
    np.testing.assert_allclose(curves["void_ratio"], (1 + e0) * (1 - curves["strain_v"]) - 1, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(curves["strain_v"],
                               curves["displacement"] / summary["height0"], rtol=1e-9)


@pytest.mark.xfail(strict=True, reason=(
    "measured on the tiny sample as meshed since the convex hull's canonical vertex order (docs/design.md, "
    "Determinism): mean top - bottom 6.09 Pa over 13 loaded records against 3 sigma = 5.83 Pa (the top exceeds the "
    "bottom on 12 of 13, the bottom at 0 - 0.06 Pa on the last 3: the sample is not quasi-static there)"))
def test_stress_top_equals_bottom_within_the_noise(tiny_run):
    # Gravity off, frictionless side walls: top and bottom carry the same mean load.
    _, path, _ = tiny_run
    c = results.read_series(path, "curves")
    loaded = c["stress_v_top"] > 0.05 * c["stress_v_top"].max()
    assert loaded.sum() >= 5
    difference = c["stress_v_top"][loaded] - c["stress_v_bottom"][loaded]
    noise = np.std(difference) / np.sqrt(loaded.sum())
    assert abs(difference.mean()) <= 3 * noise + 1e-3 * c["stress_v_top"][loaded].mean()


def test_mass_and_volume_conserved_and_bonds_never_grow(tiny_run):
    params, path, summary = tiny_run
    with h5py.File(path) as h5:
        meshes = oedometer._load_meshes(h5, "sample/deposited")
        volume = sum(m.volume for m in meshes)
        snapshots = [(h5["gsd"][k]["size"][()], h5["gsd"][k]["mass"][()]) for k in sorted(h5["gsd"])]
    assert summary["solid_volume"] == pytest.approx(volume, rel=1e-12)
    for size, mass in snapshots:
        assert mass.sum() == pytest.approx(params.density * volume, rel=1e-12)
        assert (np.pi / 6 * size ** 3).sum() == pytest.approx(volume, rel=1e-12)
    c = results.read_series(path, "curves")
    assert np.all(np.diff(c["bonds_remaining"]) <= 0)
    assert c["bonds_remaining"][-1] < 1  # this run breaks bonds: the checks above saw breakage
    assert c["fragments"][-1] > params.n_grains


def test_gsd_and_breakage_ratio(tiny_run):
    params, path, _ = tiny_run
    c = results.read_series(path, "curves")
    with h5py.File(path) as h5:
        initial = (h5["gsd_initial"]["size"][()], h5["gsd_initial"]["mass"][()])
        final = (h5["gsd_final_state"]["size"][()], h5["gsd_final_state"]["mass"][()])
        meshes = oedometer._load_meshes(h5, "sample/deposited")
        snapshots = {int(h5["gsd"][k].attrs["step"]): (h5["gsd"][k]["size"][()], h5["gsd"][k]["mass"][()])
                     for k in sorted(h5["gsd"])}
    # Hand values: the initial fragments are the grains, d = (6 V / pi)^(1/3).
    np.testing.assert_allclose(np.sort(initial[0]), np.sort((6 / np.pi * np.array([m.volume for m in meshes])) ** (1 / 3)),
                               rtol=1e-12)
    assert len(final[0]) == sum(m.n_tets for m in meshes)
    assert granulometry.breakage_ratio(initial, initial, final).ratio == 0
    assert granulometry.breakage_ratio(initial, final, final).ratio == pytest.approx(1, rel=1e-12)
    # Each snapshot's B_r as recorded equals the binning-free <ln d> identity.
    steps = list(c["step"])
    for step, snap in snapshots.items():
        row = steps.index(step)
        assert c["fragments"][row] == len(snap[0])
        assert c["breakage_ratio"][row] == pytest.approx(granulometry.log_size_breakage(initial, snap, final),
                                                         rel=1e-9, abs=1e-12)
    assert c["breakage_ratio"][-1] > 0


def test_running_median_hand_case_and_smoothed_copies(tiny_run):
    np.testing.assert_allclose(granulometry.running_median([1.0, 5.0, 2.0, 8.0, 3.0], 3), [3.0, 2.0, 5.0, 3.0, 5.5])
    params, path, _ = tiny_run
    c = results.read_series(path, "curves")
    with h5py.File(path) as h5:
        smoothed = {k: h5["curves_median"][k][()] for k in oedometer.SMOOTHED}
    x = c["stress_v_top"]
    w = params.median_window
    half = w // 2
    k = len(x) // 2
    assert smoothed["stress_v_top"][k] == np.median(x[k - half:k + half + 1])


def test_deposition_ends_at_rest_without_deep_overlap(tiny_run):
    params, path, _ = tiny_run
    with h5py.File(path) as h5:
        attrs = dict(h5["sample/deposited"].attrs)
        dep = {k: h5["deposition"][k][()] for k in h5["deposition"]}
        placed = oedometer._load_meshes(h5, "sample/placed")
        deposited = oedometer._load_meshes(h5, "sample/deposited")
    weight = params.density * 9.81 * sum(m.volume for m in placed)
    assert dep["kinetic_energy"][-1] < params.rest_energy * weight * params.max_size
    assert attrs["height"] < max(m.points[:, 2].max() for m in placed)
    # Rigid motion: every grain keeps its shape (volumes, edge lengths).
    for a, b in zip(placed, deposited):
        np.testing.assert_allclose(np.linalg.norm(b.points - b.points[0], axis=1),
                                   np.linalg.norm(a.points - a.points[0], axis=1), atol=1e-12)
        assert b.points[:, 2].min() > -0.01 * params.max_size
        assert np.all(np.abs(b.points[:, :2]) < 0.5 * np.array(params.box) + 0.01 * params.max_size)
    assert attrs["weight_check_broken"] >= 0 and attrs["bond_points"] > 0


def test_deposition_overlap_below_the_stated_bound(tiny_run):
    # Stated bound (docs/design.md, Oedometer): the deepest overlap after deposition is below
    # 2.5 % of the grain size (1 mm for 4 cm grains).
    params, path, _ = tiny_run
    with h5py.File(path) as h5:
        assert h5["sample/deposited"].attrs["deepest_overlap"] < 0.025 * params.max_size


def _cli(args, **kwargs):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "grainbreak", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kwargs)


def test_cli_end_to_end_and_resume_after_sigkill_is_bit_identical(tmp_path):
    args = ["oedometer", "--preset", "tiny", "--cohesion", "50", "--no-progress"]
    # Uninterrupted, through the command line (figures included).
    done = _cli(args + ["--out", str(tmp_path / "a")])
    out, _ = done.communicate(timeout=300)
    assert done.returncode == 0, out
    first = tmp_path / "a" / "oedometer_tiny_c5e+01.h5"
    for name in ("fig4_sample", "fig5_void_ratio", "fig6_stress_strain", "fig7_bonds", "fig8_gsd",
                 "fig9_breakage_ratio"):
        assert (tmp_path / "a" / f"{name}.png").stat().st_size > 1000
    assert first.with_suffix(".csv").exists()
    assert (tmp_path / "a" / "oedometer_tiny_c5e+01" / "oedometer_bodies.pvd").exists()  # VTK frames
    # Killed (SIGKILL) once a compression checkpoint after step 0 is on disk, then resumed.
    second = tmp_path / "b" / "oedometer_tiny_c5e+01.h5"
    # The same sample, taken from the first file (the --sample path).
    run = _cli(args + ["--out", str(tmp_path / "b"), "--checkpoint-every", "20", "--sample", str(first)])
    os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")
    deadline = time.time() + 300
    killed = False
    while time.time() < deadline and run.poll() is None:
        time.sleep(0.2)
        try:
            with h5py.File(second, "r", locking=False) as h5:
                serial = max(h5[g].attrs.get("serial", -1) for g in ("checkpoint_0", "checkpoint_1") if g in h5)
                phase = [h5[g].attrs["phase"] for g in ("checkpoint_0", "checkpoint_1") if g in h5]
        except (OSError, KeyError, ValueError, RuntimeError):
            # Read while the run writes (no locking): HDF5 may see a half-written structure (e.g.
            # "addr overflow", a RuntimeError); poll again.
            continue
        if serial >= 2 and "compression" in phase:
            run.send_signal(signal.SIGKILL)
            killed = True
            break
    run.communicate(timeout=60)
    assert killed, "the run ended before it could be killed"
    with results.open_results(second, "oedometer") as h5:  # readable after the kill
        assert not h5.attrs.get("completed", False)
        assert len(h5["curves"]["step"]) > 0
    resumed = _cli(["oedometer", "--resume", str(second), "--no-progress"])
    out, _ = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, out
    with h5py.File(first) as a, h5py.File(second) as b:
        assert a["final"].attrs["state_sha256"] == b["final"].attrs["state_sha256"]
        for column in ("step", "strain_v", "stress_v_top", "bonds_remaining", "breakage_ratio"):
            np.testing.assert_array_equal(a["curves"][column][()], b["curves"][column][()])
    # Re-plot without re-running.
    replot = _cli(["plot", str(first), "--out", str(tmp_path / "c")])
    out, _ = replot.communicate(timeout=120)
    assert replot.returncode == 0, out
    assert (tmp_path / "c" / "fig6_stress_strain.png").exists()


@pytest.mark.parametrize("overrides, culprit", [
    (dict(box=(0.03, 0.03)), "larger than the box"),
    (dict(n_grains=10 ** 6), "more grains than fit"),
    (dict(plate_speed=-0.01), "plate_speed"),
    (dict(max_stress=float("inf")), "max_stress"),
    (dict(stress_start=float("nan")), "stress_start"),
    (dict(control="load"), "control"),
    (dict(criterion="quad"), "criterion"),
    (dict(deposition_criterion="quad"), "deposition_criterion"),
    (dict(polish=1), "polish"),
    (dict(deposition_polish="no"), "deposition_polish"),
    (dict(solver_method="newton"), "solver_method"),
    (dict(subgrain_mass="light"), "subgrain_mass"),
    (dict(reference_speed=0.0), "reference_speed"),
    (dict(reference_speed=float("nan")), "reference_speed"),
    (dict(threads=-1), "threads"),
    (dict(threads=1.5), "threads"),
])
def test_bad_parameters_name_the_culprit(overrides, culprit):
    with pytest.raises(ValueError, match=culprit):
        oedometer.preset("tiny", **overrides)


def test_bad_preset_and_bad_results_file(tmp_path):
    with pytest.raises(ValueError, match="unknown oedometer preset 'huge'"):
        oedometer.preset("huge")
    bogus = tmp_path / "bogus.h5"
    bogus.write_text("not hdf5")
    with pytest.raises(ValueError, match="bogus.h5"):
        oedometer.resume(bogus)
    from grainbreak import oedometer_plots

    with pytest.raises(ValueError, match="bogus.h5"):
        oedometer_plots.plot([bogus])
    other = tmp_path / "other.h5"
    results.ResultsFile(other, "crushing", {}).close()
    with pytest.raises(ValueError, match="crushing"):
        oedometer.resume(other)
    cli = _cli(["oedometer", "--preset", "tiny", "--plate-speed", "-1"])
    out, _ = cli.communicate(timeout=60)
    assert cli.returncode == 2 and "plate_speed" in out
    cli = _cli(["plot", str(bogus)])
    out, _ = cli.communicate(timeout=60)
    assert cli.returncode == 2 and "bogus.h5" in out


def test_state_restore_round_trip():
    # World.state() / restore(): a World built the same way steps on bit-identically.
    params = oedometer.preset("tiny", cohesion=1e3)
    a = 0.02
    meshes = [cube_mesh((-a / 2 + 0.003 * k, -a / 2, k * a * 1.01), a) for k in range(3)]
    w1, info = oedometer._compression_world(params, meshes)
    oedometer._drive_plate(w1, params, info["plate"])
    with oedometer._Quiet():  # the column of rigid cubes jams under the plate: steps end unconverged
        w1.step(15)
    state = w1.state()
    assert state["bond_intact"].sum() < len(state["bond_intact"])  # some bond points broke
    w2, _ = oedometer._compression_world(params, meshes)
    w2.restore(state)
    assert oedometer.state_hash(w2) == oedometer.state_hash(w1)
    with oedometer._Quiet():
        w1.step(10)
        w2.step(10)
    assert oedometer.state_hash(w2) == oedometer.state_hash(w1)
    bad = dict(state, position=state["position"][:-1])
    with pytest.raises(ValueError, match="position"):
        w2.restore(bad)
