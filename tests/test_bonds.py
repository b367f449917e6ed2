"""Mohr-Coulomb bonds (MODEL.md §5) against hand calculations."""
import warnings

import numpy as np
import pytest

import grainbreak
from grainbreak import scenes

SIZE = 0.1
AREA = SIZE * SIZE


def load_until_break(world, upper, interface, force_of_step, steps):
    """Applies force_of_step(k) (total, split equally over the upper tets) until an interface point breaks.

    Returns (k, force) at the breaking step, or (None, None)."""
    for k in range(1, steps + 1):
        total = np.asarray(force_of_step(k), dtype=float)
        for body in upper:
            world.apply_force(body, total / len(upper))
        world.step()
        b = world.bonds()
        if not b["intact"][np.isin(b["bond"], interface)].all():
            return k, total
    return None, None


def lock_rotations(world, bodies):
    for body in bodies:
        world.impose_velocity(body, angular=(0, 0, 0))


@pytest.mark.parametrize("cells", [1, 2])
def test_motion_rule_tension_breaks_within_one_increment_of_cn_times_area(cells):
    """Under breaking="motion" a point at its limit breaks only if the bodies separate there, so
    the interface (2 cells^2 triangles, hyperstatic: more bond unknowns than equations) breaks at
    its total strength c_n A whatever impulse distribution NLGS picks. The status rule (the
    default) gives no such guarantee: see test_status_rule_tension_guarantees."""
    cn = 2e4
    # Siconos' criterion: the motion rule's threshold 10 x tolerance x scale was calibrated on its scale (docs/design.md, Stillness)
    world, lower, upper, interface = scenes.bonded_blocks(SIZE, cohesion_n=cn, cells=cells, tolerance=1e-10,
                                                          max_iterations=20000, breaking="motion", criterion="siconos")
    assert world.breaking == "motion"
    # Each tetrahedron is pulled at its own centroid: locking rotations keeps the test pure tension.
    lock_rotations(world, upper)
    b = world.bonds()
    at_interface = np.isin(b["bond"], interface)
    assert b["area"][at_interface].sum() == pytest.approx(AREA, rel=1e-12)
    assert len(interface) == 2 * cells * cells
    increment = 0.005 * cn * AREA
    k, force = load_until_break(world, upper, interface, lambda k: (0, 0, (k + 0.37) * increment), 400)
    assert k is not None
    assert cn * AREA <= force[2] < cn * AREA + increment
    # It breaks as a whole, and the upper cube then flies off.
    b = world.bonds()
    assert not b["intact"][np.isin(b["bond"], interface)].any()
    assert b["intact"][~np.isin(b["bond"], interface)].all()
    world.step(5)
    assert np.all(world.velocities[upper, 2] > 0)


@pytest.mark.parametrize("normal_load", [0.0, 0.5])
def test_motion_rule_shear_breaks_at_ct_area_plus_bond_friction_times_normal_load(normal_load):
    cn, ct = 2e4, 1e4
    world, lower, upper, interface = scenes.bonded_blocks(SIZE, cohesion_n=cn, cohesion_t=ct, cells=1,
                                                          tolerance=1e-9, max_iterations=100_000, friction=0.2,
                                                          breaking="motion")
    lock_rotations(world, upper)
    N = normal_load * cn * AREA
    strength = ct * AREA + (ct / cn) * N
    increment = 0.005 * strength
    k, force = load_until_break(world, upper, interface, lambda k: ((k + 0.41) * increment, 0, -N), 400)
    assert k is not None
    assert strength <= force[0] < strength + increment


def tet_on_plate(cohesion_n, cohesion_t=None, stiffness_n=None, **world_args):
    """One tetrahedron bonded by one face (3 bond points, area A) to a fixed plate; returns
    (world, tet, plate, face centroid, A)."""
    world = grainbreak.World(1e-3, gravity=(0, 0, 0), friction=0.5, tolerance=1e-10, max_iterations=100_000,
                             **world_args)
    plate = world.add_box((0, 0, -0.05), (0.5, 0.5, 0.05), fixed=True)
    vertices = np.array([[0, 0, 0], [SIZE, 0, 0], [0, SIZE, 0], [0.2 * SIZE, 0.3 * SIZE, SIZE]])
    tet = world.add_polyhedron(vertices, 2000.0)
    world.add_bond(plate, tet, cohesion_n, cohesion_t, stiffness_n)
    return world, tet, plate, vertices[:3].mean(axis=0), 0.5 * SIZE * SIZE


def face_pulls(world, tet, centroid, load, strength, normal):
    """The one-face load ramp: before each step k = 1 ... 399, pulls the tet through the face's
    centroid by (k + 0.41) x 0.5 % of ``strength`` (up for "tension"; along x, pressed down by
    ``normal``, for the shear loads), and yields that force (N) for the caller to step."""
    increment = 0.005 * strength
    for k in range(1, 400):
        force = (k + 0.41) * increment
        f = np.array([0.0, 0.0, force]) if load == "tension" else np.array([force, 0.0, -normal])
        world.apply_force(tet, f, np.cross(centroid - world.positions[tet], f))
        yield force


def step_checking_status_rule(world, bonds_of_interest):
    """One step; asserts the status rule on every bond point: a point intact before the step is
    broken after it exactly when its converged status is not stick, and a broken point stays
    broken. Returns the mask of interface points broken in this step."""
    before = world.bonds()["intact"].copy()
    world.step()
    b = world.bonds()
    assert not (b["intact"] & ~before).any(), "a broken bond point healed"
    newly = before & ~b["intact"]
    np.testing.assert_array_equal(newly, before & (b["status"] != 1))
    return newly & np.isin(b["bond"], bonds_of_interest)


@pytest.mark.parametrize("scene", ["one face", "cells=1", "cells=2"])
def test_status_rule_tension_guarantees(scene):
    """The status rule (default, LMGC90's IQS_MOHR_DS_CLB) on a rigid interface pulled in tension.

    Rigid bonds are hyperstatic even on one face pulled through its centroid (3 points: the normal
    impulses are determinate, the 6 tangential ones are not), so NLGS picks one admissible
    distribution: points saturate one after another and the first break comes at or below c_n A,
    not at it (measured at tolerance 1e-10: 43 % of c_n A on one face, 26 % and 19 % with cells=1 and 2
    and locked rotations; LMGC90's bonded tetrahedron pair broke at 43 %). What the rule does
    guarantee, tested here: every point breaks the very step its converged status leaves stick,
    and only then; no point heals; no intact interface holds more than c_n A (at rest, the
    sticking points carry the whole pull); once the load exceeds c_n A the interface is gone
    within a step per point, and the body flies off. (Blocks at tolerance 1e-9: after the first
    breaks the cells=2 steps need more than 1e5 sweeps for 1e-10.)"""
    cn = 2e4
    if scene == "one face":
        world, tet, _, centroid, area = tet_on_plate(cn)
        upper, interface = [tet], [0]

        def pull(force):  # through the face's centroid, rotations free
            f = np.array([0.0, 0.0, force])
            world.apply_force(tet, f, np.cross(centroid - world.positions[tet], f))
    else:
        cells = int(scene[-1])
        world, _, upper, interface = scenes.bonded_blocks(SIZE, cohesion_n=cn, cells=cells, tolerance=1e-9,
                                                          max_iterations=100_000)
        lock_rotations(world, upper)
        area = AREA

        def pull(force):
            for body in upper:
                world.apply_force(body, (0, 0, force / len(upper)))
    assert world.breaking == "status"
    strength = cn * area
    increment = 0.005 * strength
    first = None
    for k in range(1, 400):
        force = (k + 0.37) * increment
        pull(force)
        if step_checking_status_rule(world, interface).any() and first is None:
            first = force
        if force > strength:
            break
    assert first is not None and first <= strength + increment
    # Held above c_n A: every remaining point opens in turn, then the body leaves.
    at_interface = np.isin(world.bonds()["bond"], interface)
    for _ in range(at_interface.sum()):
        step_checking_status_rule(world, interface)
    assert not world.bonds()["intact"][at_interface].any()
    assert world.bonds()["intact"][~at_interface].all()
    world.step(5)
    assert np.all(world.velocities[upper, 2] > 0)


def test_elastic_bonds_break_the_hyperstatic_interface_at_cn_times_area():
    """Elastic-brittle interface (stiffness per unit area k_n = 1e8 N/m^3, k_t = k_n / 2.5; the
    cubes' own bonds rigid): the 2x2-cell tension test, which the status rule breaks at 19 % of
    c_n A with rigid bonds, breaks at c_n A under the same status rule, every interface point in
    the same step. The joints make the impulses unique: the locked-rotation upper cube translates,
    each point carries k_n S delta, proportional to its area S."""
    cn = 2e4
    world, lower, upper, interface = scenes.bonded_blocks(SIZE, cohesion_n=cn, cells=2, tolerance=1e-8,
                                                          max_iterations=100_000, stiffness_n=1e8)
    assert world.breaking == "status"
    lock_rotations(world, upper)
    b = world.bonds()
    at_interface = np.isin(b["bond"], interface)
    np.testing.assert_array_equal(b["stiffness_n"][at_interface], 1e8)
    np.testing.assert_array_equal(b["stiffness_t"][at_interface], 1e8 / 2.5)
    assert np.isinf(b["stiffness_n"][~at_interface]).all()
    increment = 0.005 * cn * AREA
    k, force = load_until_break(world, upper, interface, lambda k: (0, 0, (k + 0.37) * increment), 400)
    assert k is not None
    assert cn * AREA <= force[2] < cn * AREA + increment
    assert not world.bonds()["intact"][at_interface].any()


def test_least_norm_impulses_break_the_hyperstatic_interface_at_cn_times_area():
    """bond_impulses="least_norm", rigid bonds: the 2x2-cell tension test, which the status rule
    breaks at 19 % of c_n A on NLGS's impulses, breaks within 1 % of c_n A. The hand value: the
    locked-rotation upper cube pulled straight up, its least-norm interface impulses are equal
    stresses, all at the tension limit together when the pull reaches c_n A (the measured 99.7 %:
    the pull is applied tetrahedron by tetrahedron, and the cube's own, 100 x stronger, bonds take
    a small share of its spread)."""
    cn = 2e4
    world, lower, upper, interface = scenes.bonded_blocks(SIZE, cohesion_n=cn, cells=2, tolerance=1e-9,
                                                          max_iterations=2000, bond_impulses="least_norm")
    assert world.bond_impulses == "least_norm"
    lock_rotations(world, upper)
    increment = 0.005 * cn * AREA
    # NLGS on the rigid interface stalls at ~1.01e-9 on a step near the limit (1 measured): counted.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", grainbreak.ConvergenceWarning)
        k, force = load_until_break(world, upper, interface, lambda k: (0, 0, (k + 0.37) * increment), 400)
    assert len(caught) <= 2
    assert k is not None
    assert force[2] == pytest.approx(cn * AREA, rel=0.01)
    assert world.solver_stats["least_norm_solved"]


@pytest.mark.parametrize("rule", ["solver", "least_norm"])
def test_least_norm_breaking_step_does_not_depend_on_the_row_order(rule):
    """The 1x1-cell tension test (2 triangles, 6 interface points, hyperstatic) under three row
    orders: on NLGS's impulses the first break comes at a different step for each (182, 188, 190
    measured), on the least-norm ones at the same step for all, the first 0.5 % increment above
    c_n A."""
    cn = 2e4
    steps = []
    for seed in (0, 1, 2):
        # Siconos' criterion: the tolerance 1e-9 and the measured steps are on its scale (at the
        # velocity default a step of this pull stops at 1.2e-9 > 1e-9 x V within the sweep cap)
        world, lower, upper, interface = scenes.bonded_blocks(SIZE, cohesion_n=cn, cells=1, tolerance=1e-9,
                                                              max_iterations=100_000, bond_impulses=rule,
                                                              criterion="siconos")
        world.row_order_seed = seed
        lock_rotations(world, upper)
        increment = 0.005 * cn * AREA
        k, force = load_until_break(world, upper, interface, lambda k: (0, 0, (k + 0.37) * increment), 400)
        steps.append(k)
    if rule == "least_norm":
        assert steps == [steps[0]] * 3
        assert cn * AREA <= (steps[0] + 0.37) * increment < cn * AREA + increment
    else:
        assert len(set(steps)) > 1 and max(steps) * increment < cn * AREA


def _project_on_shifted_cone(P, n, mu, shift):
    """Rows of P (#K by 3, world impulses) projected on {|P_t| <= mu (P.n + shift_k)}."""
    out = np.empty_like(P)
    for k in range(len(P)):
        x = P[k] + shift[k] * n
        xn = x @ n
        xt = x - xn * n
        nt = np.linalg.norm(xt)
        if nt <= mu * xn:
            y = x
        elif mu * nt <= -xn:
            y = np.zeros(3)
        else:
            a = (xn + mu * nt) / (1 + mu * mu)
            y = a * n + mu * a * xt / nt
        out[k] = y - shift[k] * n
    return out


def _least_norm_by_dykstra(A, c, n, mu, shift, iterations=2000):
    """The P (#K by 3) of least sum |P_k|^2 / shift_k with A vec(P) = c, each P_k in its shifted
    cone: Dykstra's alternating projections of 0 on the affine set and the cones (in rho = P /
    sqrt(shift), where the cost is |rho|^2), an algorithm independent of the World's Newton."""
    w = np.repeat(np.sqrt(shift), 3)
    B = A * w
    to_affine = B.T @ np.linalg.inv(B @ B.T)
    x, p, q = np.zeros(B.shape[1]), np.zeros(B.shape[1]), np.zeros(B.shape[1])
    for _ in range(iterations):
        y = x + p - to_affine @ (B @ (x + p) - c)
        p = x + p - y
        z = _project_on_shifted_cone(((y + q) * w).reshape(-1, 3), n, mu, shift).ravel() / w
        q = y + q - z
        x = z
    return (x * w).reshape(-1, 3)


@pytest.mark.parametrize("force, at", [((60.0, 0.0, -50.0), (0.08, 0.01)), ((78.9, -15.5, -145.1), (0.047, 0.064)),
                                       ((49.6, -11.4, 31.0), (0.001, 0.021))])
def test_least_norm_impulses_against_an_independent_projection(force, at):
    """One tetrahedron bonded to a fixed plate by one face (3 points: 9 unknowns, 6 equations),
    loaded below its strength by a force at a point of the face plane; it stays at rest. Its
    bond impulses under bond_impulses="least_norm" are those of least sum |P|^2 / (c_n S h) that
    hold it at rest (sum P = -F h, sum (x_k - x) x P_k = -(x_F - x) x F h) inside the shifted
    Mohr-Coulomb cones, computed here by Dykstra's projections: 1e-8 of the tension capacity. The
    last two loads put one point on its cone (margin 0, the others inside): that point, and only
    it, breaks (status slide)."""
    cn, h = 2e4, 1e-3
    world, tet, _, _, _ = tet_on_plate(cn, bond_impulses="least_norm")
    x = world.positions[tet].copy()
    f = np.asarray(force)
    point = np.array([at[0], at[1], 0.0])
    torque = np.cross(point - x, f)
    world.apply_force(tet, f, torque)
    world.step()
    assert np.abs(world.velocities[tet]).max() < 1e-9
    b = world.bonds()
    n, shift = b["normal"][0], cn * b["area"] * h
    A = np.zeros((6, 9))
    for k in range(3):
        d = b["point"][k] - x
        A[:3, 3 * k:3 * k + 3] = np.eye(3)
        A[3:, 3 * k:3 * k + 3] = [[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]]
    reference = _least_norm_by_dykstra(A, np.r_[-f * h, -torque * h], n, 1.0, shift)
    np.testing.assert_allclose(b["impulse"], reference, rtol=0, atol=1e-8 * shift.max())
    rn = reference @ n
    margin = (rn + shift - np.linalg.norm(reference - np.outer(rn, n), axis=1)) / shift
    on_cone = margin < 1e-6
    np.testing.assert_array_equal(b["status"] != 1, on_cone)
    np.testing.assert_array_equal(b["intact"], ~on_cone)
    assert on_cone.sum() == (0 if force[2] == -50.0 else 1)


def test_least_norm_option_checks_its_value():
    with pytest.raises(ValueError, match="bond_impulses"):
        grainbreak.World(1e-3, bond_impulses="minimal")
    with pytest.raises(ValueError, match="rigid_fragments"):
        grainbreak.World(1e-3, bond_impulses="least_norm", rigid_fragments=True)
    assert grainbreak.World(1e-3).bond_impulses == "solver"


@pytest.mark.parametrize("load", ["tension", "shear", "shear under compression"])
def test_elastic_bonds_break_one_face_at_its_strength_under_the_status_rule(load):
    """One face (3 points) pulled through its centroid, rotations free, under the status rule:
    with rigid bonds it breaks at 43 % of c_n A (test_status_rule_tension_guarantees); with
    elastic joints (k_n = 1e8 N/m^3) its impulses are unique (no tangential impulse under a normal
    pull), and it breaks at c_n A in tension and at c_t A + mu_b N in shear, all three points in
    the same step."""
    cn, ct = 2e4, 1e4
    world, tet, _, centroid, area = tet_on_plate(cn, ct, stiffness_n=1e8)
    N = 0.5 * cn * area if load == "shear under compression" else 0.0
    strength = cn * area if load == "tension" else ct * area + (ct / cn) * N
    for force in face_pulls(world, tet, centroid, load, strength, N):
        newly = step_checking_status_rule(world, [0])
        if newly.any():
            break
    assert newly.all()
    assert strength <= force < strength + 0.005 * strength


def cube_on_plate(stiffness_n, reverse=False):
    """A cube of 6 tetrahedra (bonded together, rigid, 500 x stronger) bonded by 2 triangles
    (6 points) to a fixed plate; ``reverse`` adds the tetrahedra in the opposite order (so the
    bond rows too). Returns (world, cube bodies, interface bonds)."""
    world = grainbreak.World(1e-3, gravity=(0, 0, 0), friction=0.5, tolerance=1e-10, max_iterations=100_000)
    plate = world.add_box((0.05, 0.05, -0.05), (0.5, 0.5, 0.05), fixed=True)
    tets = scenes.cube_tetrahedra((0, 0, 0), SIZE)
    cube = [world.add_polyhedron(t, 2000.0) for t in (tets[::-1] if reverse else tets)]
    for i in cube:
        for j in cube:
            if i < j:
                scenes._bond_if_shared(world, i, j, 1e7, None)
    interface = [k for k in (scenes._bond_if_shared(world, plate, t, 2e4, None, stiffness_n) for t in cube)
                 if k is not None]
    assert len(interface) == 2
    return world, cube, interface


def test_elastic_bond_extension_and_load_share_against_hand_calculation():
    """Constant pull F = 0.3 c_n A through the cube's centre, well below its strength: the cube
    settles at the elastic extension delta = F / (k_n A) (the 6 joints in parallel, each
    k_n S with S = A/6), every point carries the same share F S / A whatever order the rows come
    in; with rigid bonds the same two worlds give NLGS's path-dependent shares instead. Sheared
    by T with rotations locked, it slides elastically by T / (k_t A)."""
    F, kn = 0.3 * 2e4 * AREA, 1e8
    shares = {}
    for stiffness in (kn, None):
        for reverse in (False, True):
            world, cube, interface = cube_on_plate(stiffness, reverse)
            z0 = world.positions[cube, 2].copy()
            for body in cube:
                world.apply_force(body, (0, 0, F / len(cube)))
            with warnings.catch_warnings():
                # The rigid interface is hyperstatic: NLGS may stall at its floor, 1.05 x the
                # tolerance whatever the tolerance (crushing.MAX_ITERATIONS), in one row order
                # (measured: 7 of 300 steps with the reversed rows, 1e-10 and 1e-9 alike); what is
                # checked of it, shares that differ by > 0.1 with the order, does not need more.
                if stiffness is None:
                    warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
                world.step(300)
            b = world.bonds()
            at = np.isin(b["bond"], interface)
            order = np.lexsort(b["point"][at].T)  # the same physical points in both worlds
            shares[stiffness, reverse] = (b["impulse"][at][order, 2] / (-F * world.dt * b["area"][at][order] / AREA))
            if stiffness is not None:
                np.testing.assert_allclose(world.positions[cube, 2] - z0, F / (kn * AREA), rtol=1e-6)
                np.testing.assert_allclose(b["impulse"][at][:, :2], 0, atol=1e-9 * F * world.dt)
    for reverse in (False, True):
        np.testing.assert_allclose(shares[kn, reverse], 1.0, rtol=1e-6)
    # Sheared by T = 0.2 c_t A with rotations locked: it slides elastically by T / (k_t A).
    world, cube, interface = cube_on_plate(kn)
    lock_rotations(world, cube)
    x0 = world.positions[cube].copy()
    T = 0.2 * 2e4 * AREA
    for body in cube:
        world.apply_force(body, (T / len(cube), 0, 0))
    world.step(300)
    np.testing.assert_allclose((world.positions[cube] - x0)[:, 0], T / (kn / 2.5 * AREA), rtol=1e-6)
    np.testing.assert_allclose((world.positions[cube] - x0)[:, 1:], 0, atol=1e-6 * T / (kn / 2.5 * AREA))
    # The rigid interface is hyperstatic: unequal shares, depending on the row order.
    assert np.ptp(shares[None, False]) > 0.1
    assert np.abs(shares[None, False] - shares[None, True]).max() > 0.1


def test_elastic_joint_is_elastic_in_compression_and_recovers():
    """Pushed with F well inside the Mohr-Coulomb limits, then released: the joint shortens by
    F / (k_n A) and returns to its bonded length (no break, no drift)."""
    F, kn = 0.3 * 2e4 * AREA, 1e8
    world, cube, interface = cube_on_plate(kn)
    z0 = world.positions[cube, 2].copy()
    for body in cube:
        world.apply_force(body, (0, 0, -F / len(cube)))
    world.step(300)
    np.testing.assert_allclose(world.positions[cube, 2] - z0, -F / (kn * AREA), rtol=1e-6)
    for body in cube:
        world.apply_force(body, (0, 0, 0))
    world.step(300)
    np.testing.assert_allclose(world.positions[cube, 2] - z0, 0, atol=1e-6 * F / (kn * AREA))
    assert world.bonds()["intact"].all()


def cube_mesh():
    """The 6 Kuhn tetrahedra of a cube as a TetMesh."""
    from grainbreak.meshing import TetMesh

    tets = scenes.cube_tetrahedra((0, 0, 0), SIZE)
    points, index = np.unique(tets.reshape(-1, 3), axis=0, return_inverse=True)
    cells = index.reshape(-1, 4)
    for c in cells:  # positive orientation
        p = points[c]
        if np.linalg.det(p[1:] - p[0]) < 0:
            c[[0, 1]] = c[[1, 0]]
    return TetMesh(points, cells)


def test_add_grain_elastic_stiffness_from_young_modulus():
    """k_n = E / L with L the distance between the two subgrains' centroids, k_t = k_n / (2 (1 + nu))."""
    E, nu = 3e9, 0.2
    world = grainbreak.World(1e-4)
    mesh = cube_mesh()
    _, bodies = world.add_grain(mesh, 2600.0, 1e5, young_modulus=E, poisson_ratio=nu)
    b = world.bonds()
    centroids = mesh.points[mesh.tets].mean(axis=1)
    position = {int(body): t for t, body in enumerate(bodies)}
    L = np.linalg.norm(centroids[[position[i] for i in b["body_a"]]] - centroids[[position[i] for i in b["body_b"]]],
                       axis=1)
    assert world.num_bonds > 0
    np.testing.assert_allclose(b["stiffness_n"], E / L, rtol=1e-12)
    np.testing.assert_allclose(b["stiffness_t"], E / L / (2 * (1 + nu)), rtol=1e-12)
    rigid = grainbreak.World(1e-4)
    rigid.add_grain(mesh, 2600.0, 1e5)
    assert np.isinf(rigid.bonds()["stiffness_n"]).all()


def test_broken_bonds_never_heal_and_pair_becomes_frictional_contact():
    # A cube of 6 tetrahedra bonded to a fixed plate (one triangle each for the two bottom tets).
    cn, mu, N = 2e4, 0.4, 50.0
    world = grainbreak.World(1e-3, gravity=(0, 0, 0), friction=mu, tolerance=1e-10, max_iterations=100_000)
    plate = world.add_box((0, 0, -0.05), (0.5, 0.5, 0.05), fixed=True)
    cube = [world.add_polyhedron(t, 2000.0) for t in scenes.cube_tetrahedra((0, 0, 0), SIZE)]
    for i in cube:
        for j in cube:
            if i < j:
                scenes._bond_if_shared(world, i, j, 100 * cn, None)
    interface = [k for k in (scenes._bond_if_shared(world, plate, t, cn, None) for t in cube) if k is not None]
    assert len(interface) == 2
    lock_rotations(world, cube)
    # Pulled off: the interface breaks, the cube leaves, then it is pushed back against the plate.
    for body in cube:
        world.apply_force(body, (0, 0, 2 * cn * AREA / len(cube)))
    world.step(3)
    assert not world.bonds()["intact"][np.isin(world.bonds()["bond"], interface)].any()
    m = world.masses[cube].sum()
    for body in cube:
        world.apply_force(body, np.array([0.5 * mu * N, 0, -N]) / len(cube))
    world.step(400)
    # Back in contact, pressed with N and sheared with T = mu N / 2: it sticks (no cohesion left:
    # the bond would have held any shear below c_t A = 200 N, friction holds only mu N = 20 N).
    c = world.contacts()
    assert np.any((c["body_a"] == plate) & np.isin(c["body_b"], cube))
    assert np.abs(world.velocities[cube, 0]).max() < 1e-9
    assert not world.bonds()["intact"][np.isin(world.bonds()["bond"], interface)].any()
    # Sheared with T = 2 mu N: it slides at (T - mu N) / m.
    for body in cube:
        world.apply_force(body, np.array([2 * mu * N, 0, -N]) / len(cube))
    v0 = world.velocities[cube[0], 0]
    world.step(100)
    assert world.velocities[cube[0], 0] - v0 == pytest.approx((2 * mu * N - mu * N) / m * 100 * world.dt, rel=1e-6)
    assert not world.bonds()["intact"][np.isin(world.bonds()["bond"], interface)].any()


def test_intact_grain_rests_on_plate_without_breaking_or_drifting():
    g = 9.81
    world = grainbreak.World(1e-3, gravity=(0, 0, -g), friction=0.5, tolerance=1e-10, max_iterations=2000)
    floor = world.add_box((0, 0, -0.05), (0.5, 0.5, 0.05), fixed=True)
    tets = [world.add_polyhedron(t, 2600.0) for t in scenes.cube_tetrahedra((-0.02, -0.02, 0.0), 0.04)]
    for i in tets:
        for j in tets:
            if i < j:
                scenes._bond_if_shared(world, i, j, 1e3, None)
    assert world.num_bonds > 0
    x0 = world.positions[tets].copy()
    world.step(10_000)
    b = world.bonds()
    assert b["intact"].all()
    relative = (world.positions[tets] - world.positions[tets[0]]) - (x0 - x0[0])
    assert np.abs(relative).max() < 1e-9 * 0.04
    weight = world.masses[tets].sum() * g
    assert world.reaction(floor)[2] == pytest.approx(-weight, rel=1e-8)
    assert len(np.unique(world.fragment_labels()[tets])) == 1


def test_fragments_after_breaking_bonds_by_hand():
    world, lower, upper, interface = scenes.bonded_blocks(SIZE, cohesion_n=1e4, cells=1, lower_fixed=False)
    f = world.fragments()
    assert len(f["volume"]) == 1
    assert f["volume"][0] == pytest.approx(2 * SIZE ** 3, rel=1e-12)
    for k in interface:
        world.break_bond(k)
    f = world.fragments()
    assert sorted(f["volume"]) == pytest.approx([SIZE ** 3, SIZE ** 3], rel=1e-12)
    assert f["size"] == pytest.approx(np.cbrt(6 * SIZE ** 3 / np.pi), rel=1e-12)
    assert f["mass"].sum() == pytest.approx(2000.0 * 2 * SIZE ** 3, rel=1e-12)
    # Isolate one tetrahedron of the upper cube: its volume is 1/6 of the cube.
    b = world.bonds()
    tet = upper[0]
    for k in np.unique(b["bond"][(b["body_a"] == tet) | (b["body_b"] == tet)]):
        world.break_bond(int(k))
    f = world.fragments()
    assert sorted(f["volume"]) == pytest.approx([SIZE ** 3 / 6, 5 * SIZE ** 3 / 6, SIZE ** 3], rel=1e-12)


def test_fragment_sieve_size_is_the_intermediate_extent():
    world = grainbreak.World(1e-3)
    tets = scenes.cube_tetrahedra((0, 0, 0), 1.0) * [0.3, 0.2, 0.1]  # a 0.3 x 0.2 x 0.1 box in 6 pieces
    bodies = [world.add_polyhedron(t, 1000.0) for t in tets]
    for i in bodies:
        for j in bodies:
            if i < j:
                scenes._bond_if_shared(world, i, j, 1e3, None)
    f = world.fragments(sieve=True)
    assert len(f["volume"]) == 1
    assert f["volume"][0] == pytest.approx(0.3 * 0.2 * 0.1, rel=1e-12)
    assert f["sieve_size"][0] == pytest.approx(0.2, rel=1e-9)


class TestBadInput:
    def world_with_two_tets(self):
        world = grainbreak.World(1e-3)
        tets = scenes.cube_tetrahedra((0, 0, 0), 0.1)
        return world, world.add_polyhedron(tets[0], 1000.0), world.add_polyhedron(tets[1], 1000.0)

    def test_cohesion_values(self):
        world, a, b = self.world_with_two_tets()
        for cn, ct, word in [(0.0, None, "cohesion_n"), (-1.0, None, "cohesion_n"), (np.nan, None, "cohesion_n"),
                             (1e3, 0.0, "cohesion_t"), (1e3, np.inf, "cohesion_t"), (None, 1e3, "without cohesion_n")]:
            with pytest.raises(ValueError, match=word):
                world.add_bond(a, b, cn, ct)
        assert world.num_bonds == 0

    def test_breaking_rule(self):
        assert grainbreak.World(1e-3).breaking == "status"
        with pytest.raises(ValueError, match="breaking must be 'status' or 'motion', got 'stress'"):
            grainbreak.World(1e-3, breaking="stress")

    def test_stiffness_values(self):
        world, a, b = self.world_with_two_tets()
        for kn, kt, word in [(0.0, None, "stiffness_n"), (-1e9, None, "stiffness_n"), (np.nan, None, "stiffness_n"),
                             (np.inf, None, "stiffness_n"), (1e9, 0.0, "stiffness_t"), (1e9, np.nan, "stiffness_t"),
                             (None, 1e9, "stiffness_t given without stiffness_n")]:
            with pytest.raises(ValueError, match=rf"add_bond\({a}, {b}\): {word}"):
                world.add_bond(a, b, 1e3, stiffness_n=kn, stiffness_t=kt)
        assert world.num_bonds == 0
        for E, nu, word in [(0.0, 0.25, "young_modulus"), (np.nan, 0.25, "young_modulus"), (1e9, 0.5001, "poisson_ratio"),
                            (1e9, -1.0, "poisson_ratio"), (1e9, np.nan, "poisson_ratio")]:
            with pytest.raises(ValueError, match=rf"add_grain: {word}"):
                world.add_grain(cube_mesh(), 2600.0, 1e5, young_modulus=E, poisson_ratio=nu)
        assert world.num_bodies == 2

    def test_bodies_sharing_no_face(self):
        world, a, b = self.world_with_two_tets()
        far = world.add_polyhedron(scenes.regular_tetrahedron(0.1, center=(5, 5, 5)), 1000.0)
        with pytest.raises(ValueError, match=rf"add_bond\({a}, {far}\): the bodies share no face"):
            world.add_bond(a, far, 1e3)
        with pytest.raises(ValueError, match="two different bodies"):
            world.add_bond(a, a, 1e3)
        with pytest.raises(ValueError, match="unknown body index 9"):
            world.add_bond(a, 9, 1e3)
        with pytest.raises(ValueError, match="unknown bond index"):
            world.break_bond(0)



def test_world_fragment_labels_agree_with_an_independent_union_find():
    """World.fragment_labels (C++ union-find over bonds with an intact point) against
    granulometry.fragment_labels (numpy pointer jumping) as bonds break one by one in random
    order: the same partition of the bodies at every stage."""
    from grainbreak.granulometry import fragment_labels

    world, _, _, _ = scenes.bonded_blocks(cells=2)
    rng = np.random.default_rng(5)
    order = rng.permutation(world.num_bonds)
    for count, k in enumerate(order):
        if count % 7 == 0:
            b = world.bonds()
            alive = np.unique(b["bond"][b["intact"]])
            first = np.searchsorted(b["bond"], alive)  # each bond's first point names its bodies
            pairs = np.c_[b["body_a"][first], b["body_b"][first]]
            ours = world.fragment_labels()
            reference = fragment_labels(world.num_bodies, pairs)
            assert len(np.unique(ours)) == len(np.unique(reference))
            # the same partition: each C++ label maps to exactly one reference label
            assert len({(o, r) for o, r in zip(ours, reference)}) == len(np.unique(ours))
        world.break_bond(int(k))
    assert len(np.unique(world.fragment_labels())) == world.num_bodies


@pytest.mark.parametrize("direction", [(1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)])
def test_broken_cube_slides_free_under_direct_shear(direction):
    """Two bonded cubes of 6 tetrahedra each; the interface bonds are broken and the upper cube
    is pushed sideways with T = 2 mu m g under gravity (rotations free). Subgrains of the two
    cubes that touch only at a corner or along an edge of the crack plane (gap 0, a cone of
    separating normals) must not be given an inclined normal: the upper cube slides as one rigid
    block with a = (T - mu m g) / m in every direction (before the fix it stuck in +x and +y).
    At tolerance 1e-10 every step converges in ~150 sweeps; at 1e-8 a few steps of some
    directions stall at the sweep limit (hyperstatic rigid bonds and near-coincident points)."""
    mu, g, steps = 0.3, 9.81, 50
    world, lower, upper, interface = scenes.bonded_blocks(SIZE, cohesion_n=1e4, cells=1, gravity=(0, 0, -g),
                                                          friction=mu, tolerance=1e-10, max_iterations=20000)
    for k in interface:
        world.break_bond(k)
    d = np.array([*direction, 0.0]) / np.linalg.norm(direction)
    m = world.masses[upper].sum()
    T = 2 * mu * m * g
    for body in upper:
        world.apply_force(body, d * T / len(upper))
    world.step(steps)
    expected = (T - mu * m * g) / m * steps * world.dt
    v = world.velocities[upper]
    assert v @ d == pytest.approx(np.full(len(upper), expected), rel=1e-6)
    assert np.abs(world.angular_velocities[upper]).max() < 1e-6 * expected / SIZE
    assert np.abs(v[:, 2]).max() < 1e-6 * expected
    assert len(np.unique(world.fragment_labels()[upper])) == 1


def test_elastic_bond_under_the_velocity_criterion_settles_at_the_hand_extension():
    """The velocity criterion (MODEL.md §6) checks each point's law on the velocity the law holds
    on: for an elastic bond point the compliant u~ = u + C r, as the Siconos measure does. The
    pulled cube of the test above then converges every step and settles at F / (k_n A)."""
    F, kn = 0.3 * 2e4 * AREA, 1e8
    world, cube, interface = cube_on_plate(kn)
    world.set_solver(tolerance=1e-8, criterion="velocity")
    z0 = world.positions[cube, 2].copy()
    for body in cube:
        world.apply_force(body, (0, 0, F / len(cube)))
    for _ in range(300):
        world.step()
        assert world.solver_stats["converged"]
    np.testing.assert_allclose(world.positions[cube, 2] - z0, F / (kn * AREA), rtol=1e-6)
