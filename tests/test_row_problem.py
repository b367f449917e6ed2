"""A World step's problem as an fclib problem (World.dump_fclib, cpp/grainbreak/row_problem) and the
hybrid solver in World steps (World.set_solver(..., method="hybrid"))."""
import h5py
import numpy as np
import pytest

import grainbreak
from grainbreak import FrictionProblem, frictional_error, scenes


def body_forces(p, r, bodies):
    """Sum over points of the world impulse each body receives (+basis^T r on b, - on a), #B by 3."""
    out = np.zeros((bodies, 3))
    world = np.einsum("kji,kj->ki", p["basis"], r.reshape(-1, 3))
    np.add.at(out, p["body_b"], world)
    np.add.at(out, p["body_a"], -world)
    return out


def bonded_grain_on_plate(tolerance, bond_impulses="solver"):
    world = grainbreak.World(1e-3, friction=0.5, tolerance=tolerance, max_iterations=100_000, bond_impulses=bond_impulses)
    world.add_box((0, 0, -0.05), (0.5, 0.5, 0.05), fixed=True)
    tets = [world.add_polyhedron(t, 2600.0) for t in scenes.cube_tetrahedra((-0.02, -0.02, 0.0), 0.04)]
    for i in tets:
        for j in tets:
            if i < j:
                scenes._bond_if_shared(world, i, j, 1e3, None)
    return world


@pytest.mark.parametrize("scene", ["stack", "bonded"])
def test_dump_fclib_round_trip(tmp_path, scene):
    tol = 1e-10
    if scene == "stack":
        world, _ = scenes.box_stack(3, tolerance=tol, max_iterations=100_000)
    else:
        world = bonded_grain_on_plate(tol)
    world.step(3)
    assert world.solver_stats["converged"]
    path = tmp_path / "step.hdf5"
    world.dump_fclib(path, title="round trip")
    p = FrictionProblem.from_fclib(path)
    local = world.local_problem()
    n = local["mu"].size
    assert p.contacts == n == world.solver_stats["contacts"]
    with h5py.File(path, "r") as h:
        r_world = h["solution/r"][()]
        u_world = h["solution/u"][()]
        assert h["fclib_local/info/title"][()] == b"round trip"
    # The file's solution is the World's impulses (bond points shifted by c_n S h).
    contacts = world.contacts()
    nb = n - len(contacts["gap"])
    np.testing.assert_array_equal(r_world.reshape(-1, 3)[nb:], contacts["impulse"])
    shift = local["shift"]
    assert (np.count_nonzero(shift) > 0) == (scene == "bonded")
    # W is a Delassus matrix: symmetric positive semi-definite.
    W = p.W.toarray()
    np.testing.assert_allclose(W, W.T, rtol=0, atol=1e-12 * np.abs(W).max())
    assert np.linalg.eigvalsh(0.5 * (W + W.T)).min() > -1e-10 * np.abs(W).max()
    # The World's solution solves the file's problem (the same error measure, up to the World's
    # normalisation by physical r and q on bond points) and u = W r + q.
    np.testing.assert_allclose(u_world, W @ r_world + p.q, rtol=0, atol=1e-12 * np.abs(p.q).max())
    assert frictional_error(p.W, p.q, p.mu, r_world) <= 10 * tol
    # Solved afresh from r = 0 (r need not be unique where points are redundant; each body's
    # resultant impulse is): the same resultants as the World's, to the tolerance.
    unshift = lambda x: x - np.repeat(shift, 3) * np.tile([1.0, 0, 0], n)  # noqa: E731
    expected = body_forces(local, unshift(r_world), world.num_bodies)
    for method in ("nlgs", "hybrid"):
        r, u, info = p.solve(tol, 100_000, method=method)
        assert info["converged"]
        np.testing.assert_allclose(body_forces(local, unshift(r), world.num_bodies), expected,
                                   rtol=0, atol=1e3 * tol * np.abs(expected).max())
        np.testing.assert_allclose(u, u_world, rtol=0, atol=1e3 * tol * max(1.0, np.abs(p.q).max()))


def test_dump_needs_a_step_with_points(tmp_path):
    world = grainbreak.World(1e-3)
    world.add_box((0, 0, 0), (0.1, 0.1, 0.1), density=1000.0)
    world.step()
    with pytest.raises(ValueError, match="no contact or bond point"):
        world.dump_fclib(tmp_path / "empty.hdf5")


def test_hybrid_world_step_gives_the_analytic_stack_forces():
    """The hybrid solver in World steps: interface under box k (from the top) carries k m g."""
    count, g = 4, 9.81
    w, boxes = scenes.box_stack(count)
    w.set_solver(1e-10, 100_000, method="hybrid")
    x0 = w.positions.copy()
    w.step(1)
    assert w.solver_stats["converged"] and w.solver_stats["error"] <= 1e-10
    c = w.contacts()
    m = w.masses[boxes[0]]
    for below in range(count):
        sel = (c["body_a"] == below) & (c["body_b"] == below + 1)
        assert c["impulse"][sel, 0].sum() / w.dt == pytest.approx((count - below) * m * g, rel=1e-8)
    w.step(200)
    assert np.abs(w.positions - x0).max() < 1e-10


def hybrid_bonded_grain_at_rest(bond_impulses="solver"):
    world = bonded_grain_on_plate(1e-10, bond_impulses)
    world.set_solver(1e-10, 100_000, method="hybrid")
    x0 = world.positions.copy()
    world.step(200)
    return world, x0


def test_hybrid_world_keeps_a_bonded_grain_at_rest():
    world, x0 = hybrid_bonded_grain_at_rest()
    assert np.abs(world.positions - x0).max() < 1e-9


@pytest.mark.parametrize("bond_impulses", [pytest.param("solver", marks=pytest.mark.xfail(strict=True, reason=(
    "measured since the convex hull's canonical vertex order (docs/design.md, Determinism): the hybrid solver's "
    "converged step 1 (error 5e-11, 408 iterations) leaves bond point 0 of the hyperstatic cube sliding (status 2) with "
    "a tangential impulse 0.96 c A dt and a normal one 0.48 c A dt, a self-equilibrated internal state (as in "
    "test_stability's determinate face), and the status rule breaks it: 17 of 18 points intact; NLGS keeps all 18; "
    "with CGAL's former (heap-dependent) order all 18 held"))), "least_norm"])
def test_hybrid_world_keeps_a_bonded_grain_intact_at_rest(bond_impulses):
    # least_norm: the rule reads the unique least-norm impulses at the points that do not move, not
    # the hybrid's self-equilibrated internal state (docs/design.md, Bonds)
    world, _ = hybrid_bonded_grain_at_rest(bond_impulses)
    assert world.bonds()["intact"].all()


def _rotation(phi):
    """Rotation matrix of the rotation vector phi (Rodrigues)."""
    angle = np.linalg.norm(phi)
    if angle == 0:
        return np.eye(3)
    k = phi / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _project_on_cone(x, mu):
    """Projection of the rows of x (#C by 3: normal, tangents) on the cone |x_t| <= mu x_n."""
    xn, xt = x[:, 0], x[:, 1:]
    nt = np.linalg.norm(xt, axis=1)
    out = x.copy()
    apex = mu * nt <= -xn
    side = ~(nt <= mu * xn) & ~apex
    a = (xn + mu * nt) / (1 + mu * mu)
    out[side, 0] = a[side]
    out[side, 1:] = (mu * a[side] / nt[side])[:, None] * xt[side]
    out[apex] = 0.0
    return out


def velocity_residuals(world, before, mu, theta=0.5):
    """MODEL.md §6's velocity-criterion residual |e~| (m/s) of each contact point of the step just
    done, recomputed with numpy from World.contacts() (points and gaps at q_m), the end-of-step
    velocities and ``before`` = (positions, orientations, velocities, angular velocities) at its
    start: W_nn from the masses and the inertia turned to q_m, u~ = H(q_m)^T v + (max(0, g)/h) e_n,
    e~ = W_nn r - P_K(W_nn r - (u~ + mu |u~_t| e_n)). Also the sum of the two bodies' point speeds
    (the round-off floor's scale). Contacts only (no bond points)."""
    from grainbreak.scenes import rotation_matrix

    x, q, v, w = before
    h, n = world.dt, world.num_bodies
    c = world.contacts()
    fixed = np.array([world.is_fixed(b) for b in range(n)])
    x_m = x + (1 - theta) * h * v
    inv_mass, inv_inertia = np.zeros(n), np.zeros((n, 3, 3))
    for b in np.flatnonzero(~fixed):
        R = _rotation((1 - theta) * h * w[b]) @ rotation_matrix(q[b])
        inv_mass[b], inv_inertia[b] = 1 / world.masses[b], R @ np.diag(1 / world.inertia(b)) @ R.T
    a, b, p, normal = c["body_a"], c["body_b"], c["point"], c["normal"]
    basis = np.stack([normal, c["tangent1"], c["tangent2"]], axis=1)
    v1, w1 = world.velocities, world.angular_velocities
    ub = np.where(fixed[b][:, None], 0.0, v1[b] + np.cross(w1[b], p - x_m[b]))
    ua = np.where(fixed[a][:, None], 0.0, v1[a] + np.cross(w1[a], p - x_m[a]))
    u = np.einsum("kij,kj->ki", basis, ub - ua)
    u[:, 0] += np.maximum(0.0, c["gap"]) / h
    w_nn = np.zeros(len(a))
    for side in (a, b):
        arm_n = np.cross(p - x_m[side], normal)
        w_nn += np.where(fixed[side], 0.0, inv_mass[side] + np.einsum("ki,kij,kj->k", arm_n, inv_inertia[side], arm_n))
    r = w_nn[:, None] * c["impulse"]
    y = r - u
    y[:, 0] -= mu * np.linalg.norm(u[:, 1:], axis=1)
    residual = np.linalg.norm(r - _project_on_cone(y, mu), axis=1)
    speeds = np.linalg.norm(ua, axis=1) + np.linalg.norm(ub, axis=1) + np.maximum(0.0, c["gap"]) / h
    return residual, speeds


def test_hybrid_world_step_meets_the_velocity_criterion_at_every_point():
    """With criterion="velocity" the hybrid solver stops on MODEL.md §6's velocity criterion, not on
    Siconos' error: recomputed with numpy, every contact point of the 1 mm - 10 cm pile (24 bodies,
    masses 1e-8 - 0.05 kg) obeys its law to tolerance x V (V = |g| h, raised to the round-off floor
    128 eps x its point speeds / tolerance) at each of 1 950 steps. (Stopping on Siconos' error, as
    it did for either criterion, step 1 947 left a point 2.7e7 tolerance x V off its law: a light
    body's violated law hidden by the scene-wide scale; docs/design.md.)"""
    import warnings

    tolerance, eps = 1e-4, np.finfo(float).eps
    world, _, _ = scenes.size_range_pile(24, criterion="velocity", tolerance=tolerance)
    world.set_solver(method="hybrid")
    worst, at = 0.0, -1
    with warnings.catch_warnings():
        warnings.simplefilter("error", grainbreak.ConvergenceWarning)
        for step in range(1950):
            before = (world.positions.copy(), world.orientations.copy(), world.velocities.copy(),
                      world.angular_velocities.copy())
            world.step()
            if world.solver_stats["contacts"] == 0:
                continue
            residual, speeds = velocity_residuals(world, before, mu=0.4)
            scale = np.maximum(world.solver_stats["velocity_scale"], 128 * eps * speeds / tolerance)
            if (residual / scale).max() > worst:
                worst, at = float((residual / scale).max()), step
    assert world.solver_stats["velocity_scale"] == pytest.approx(9.81 * world.dt)
    assert worst <= tolerance * (1 + 1e-6), f"step {at}: a point {worst / tolerance:.3g} tolerance x V off its law"


def test_set_solver_rejects_an_unknown_method():
    w = grainbreak.World(1e-3)
    with pytest.raises(ValueError, match=r"unknown solver method 'newton'.*'nlgs' or 'hybrid'"):
        w.set_solver(1e-6, 100, method="newton")


def elastic_cube_on_plate(method):
    """A cube of 6 tetrahedra (rigid bonds between them) on a fixed plate, bonded to it by two
    elastic triangles (k_n = 1e8 N/m^3, k_t = k_n / 2.5), pulled up by F = 0.3 c_n A, no gravity."""
    size, kn, cn = 0.1, 1e8, 2e4
    world = grainbreak.World(1e-3, gravity=(0, 0, 0), friction=0.5, tolerance=1e-10, max_iterations=100_000)
    world.set_solver(method=method)
    plate = world.add_box((0.05, 0.05, -0.05), (0.5, 0.5, 0.05), fixed=True)
    cube = [world.add_polyhedron(t, 2000.0) for t in scenes.cube_tetrahedra((0, 0, 0), size)]
    for i in cube:
        for j in cube:
            if i < j:
                scenes._bond_if_shared(world, i, j, 1e7, None)
    for t in cube:
        scenes._bond_if_shared(world, plate, t, cn, None, kn)
    force = 0.3 * cn * size * size
    for body in cube:
        world.apply_force(body, (0, 0, force / len(cube)))
    return world, cube, force / (kn * size * size)


def test_elastic_bond_points_enter_the_problem_with_their_compliance(tmp_path):
    """An elastic bond point's law holds on u~ = u + C r = (W + C) r + q: the dumped problem (and
    the hybrid's) carries C on its diagonal block, so the World's NLGS solution solves the file's
    problem, and the hybrid World settles at the hand-calculated extension F / (k_n A)."""
    world, cube, extension = elastic_cube_on_plate("nlgs")
    z0 = world.positions[cube, 2].copy()
    world.step(300)
    np.testing.assert_allclose(world.positions[cube, 2] - z0, extension, rtol=1e-6)
    world.dump_fclib(tmp_path / "elastic.hdf5")
    p = FrictionProblem.from_fclib(tmp_path / "elastic.hdf5")
    with h5py.File(tmp_path / "elastic.hdf5", "r") as h:
        r_world = h["solution/r"][()]
    assert frictional_error(p.W, p.q, p.mu, r_world) <= 1e-8
    # The hybrid in World steps: the same extension (the joints' impulses are unique).
    hybrid, cube, extension = elastic_cube_on_plate("hybrid")
    hybrid.step(300)
    assert hybrid.solver_stats["converged"]
    np.testing.assert_allclose(hybrid.positions[cube, 2] - z0, extension, rtol=1e-6)


@pytest.mark.parametrize("step", [1, 10, 40])
def test_dumped_pile_steps_read_back(data_dir, step):
    """tests/data/pile (benchmarks/pile_fclib.py): each file reads back as a plain Coulomb problem
    whose intact bond points are in shifted variables (mu = c_t / c_n = 1, r~_n >= 0), its stored
    u is W r + q, and the solver's error of the stored r equals the numpy recomputation."""
    import csv

    path = data_dir / "pile" / f"pile-step{step}.hdf5"
    with open(data_dir / "pile" / "pile_steps.csv") as f:
        row = next(r for r in csv.DictReader(f) if r["file"] == path.name)
    p = FrictionProblem.from_fclib(path)
    with h5py.File(path, "r") as h:
        r, u, shift = h["solution/r"][()], h["solution/u"][()], h["grainbreak/shift"][()]
    assert p.contacts == int(row["points"]) == shift.size
    assert p.W.nnz == int(row["nonzeros"])
    bonded = shift > 0
    assert np.count_nonzero(bonded) == int(row["intact_bond_points"]) > 0
    # c_n S h with c_n = 1e5 Pa, h = 1e-3 s and S a third of a face of a tetrahedron inside a grain
    # 4 cm across (area < sqrt(3)/4 (4 cm)^2).
    assert np.all(shift[bonded] < 1e5 * 1e-3 * np.sqrt(3) / 4 * 0.04**2 / 3)
    np.testing.assert_array_equal(p.mu[bonded], 1.0)
    assert set(np.unique(p.mu[~bonded])) <= {0.0, 0.5}
    np.testing.assert_allclose(u, p.W @ r + p.q, rtol=0, atol=1e-12 * np.abs(p.q).max())
    rn = r.reshape(-1, 3)[:, 0]
    assert rn.min() >= 0  # the shifted normal impulse, as NLGS projects it (tension up to c_n S h)
    assert np.any(rn[bonded] < shift[bonded])  # some bond points do carry tension
    # The error of the World's r (NLGS stopped at its sweep cap), solver and numpy alike.
    _, _, info = p.solve(1.0, 0, r0=r)
    expected = frictional_error(p.W, p.q, p.mu, r)
    assert info["error"] == pytest.approx(expected, rel=1e-9)
    assert 1e-8 < expected < 1e-2
