"""The rigid-fragment step (World(..., rigid_fragments=True), docs/design.md "Rigid fragments")
against the coupled step, hand calculations and the determinate bond strengths."""
import numpy as np
import pytest

import grainbreak
from grainbreak import scenes
from grainbreak.meshing import TetMesh
from grainbreak.oedometer import state_hash
from test_bonds import face_pulls, tet_on_plate  # test_bonds' one-face scene and its load ramp

SIZE = 0.1
AREA = SIZE * SIZE


def cube_mesh(size=SIZE, origin=(0.0, 0.0, 0.0)):
    """The 6 Kuhn tetrahedra of a cube as a TetMesh (positively oriented)."""
    tets = scenes.cube_tetrahedra(origin, size)
    points, index = np.unique(tets.reshape(-1, 3), axis=0, return_inverse=True)
    cells = index.reshape(-1, 4)
    for c in cells:
        p = points[c]
        if np.linalg.det(p[1:] - p[0]) < 0:
            c[[0, 1]] = c[[1, 0]]
    return TetMesh(points, cells)


def spin(world, bodies, velocity, angular_velocity):
    """Gives the bodies one rigid motion about their common centre of mass (through state/restore)."""
    st = world.state()
    m = world.masses[bodies]
    com = (m[:, None] * world.positions[bodies]).sum(axis=0) / m.sum()
    st["velocity"][bodies] = np.asarray(velocity) + np.cross(angular_velocity, world.positions[bodies] - com)
    st["angular_velocity"][bodies] = angular_velocity
    world.restore(st)


def free_grain(rigid, tolerance=1e-13, omega=(2.0, -7.0, 3.0)):
    world = grainbreak.World(1e-3, gravity=(0, 0, -9.81), tolerance=tolerance, max_iterations=100_000,
                             rigid_fragments=rigid)
    _, bodies = world.add_grain(cube_mesh(), 2600.0, 1e5)
    spin(world, bodies, (0.3, -0.1, 0.5), omega)
    return world, bodies


def test_setting_is_off_by_default_and_reported():
    assert not grainbreak.World(1e-3).rigid_fragments
    world, _ = free_grain(True)
    assert world.rigid_fragments
    world.step()
    s = world.solver_stats
    assert (s["clusters"], s["global_rows"], s["fast_path_clusters"], s["fallback_clusters"]) == (1, 0, 1, 0)
    coupled, _ = free_grain(False)
    coupled.step()
    assert coupled.solver_stats["clusters"] == 0


def test_grain_in_free_fall_follows_the_coupled_step():
    """No contact, no spin: the coupled step's bonds (NLGS to 1e-13) keep the subgrains' common free
    velocity, which the rigid-fragment step gives directly: the same trajectory to round-off."""
    rigid, bodies = free_grain(True, omega=(0.0, 0.0, 0.0))
    coupled, _ = free_grain(False, omega=(0.0, 0.0, 0.0))
    for _ in range(300):
        rigid.step()
        coupled.step()
    assert rigid.solver_stats["fast_path_clusters"] == 1
    # Round-off: a few epsilon of the speed per step (the cluster's velocity is a mass average).
    speed = np.abs(coupled.velocities[bodies]).max()
    atol = 300 * 16 * np.finfo(float).eps * speed
    np.testing.assert_allclose(rigid.velocities[bodies], coupled.velocities[bodies], rtol=0, atol=atol)
    np.testing.assert_allclose(rigid.positions[bodies], coupled.positions[bodies], rtol=0, atol=atol * rigid.time)
    # Angular: the round-off of sum m d x v over lever arms d of a few cm.
    np.testing.assert_allclose(rigid.angular_velocities[bodies], coupled.angular_velocities[bodies], rtol=0,
                               atol=atol / (0.1 * SIZE))


def test_spinning_grain_in_free_fall_stays_rigid():
    """Spinning (|w| = 7.9 rad/s, 300 steps of 1 ms, 2.4 rad): the centre of mass falls freely
    (theta = 1/2 integrates it exactly), the subgrains keep their distances to round-off (the
    coupled step, whose bodies each take a first-order position update, spreads them by 2.4e-4 m
    here: h^2 |w|^2 |x - X| / 2 per step, partly held back by the bonds' gap bias), every bond
    holds and every step takes the fast path."""
    rigid, bodies = free_grain(True)
    x0 = rigid.positions[bodies].copy()
    for _ in range(300):
        rigid.step()
        assert rigid.solver_stats["fast_path_clusters"] == 1
    x = rigid.positions[bodies]
    distance = lambda p: np.linalg.norm(p[:, None] - p[None], axis=2)  # noqa: E731
    np.testing.assert_allclose(distance(x), distance(x0), rtol=0, atol=1e-14)
    m = rigid.masses[bodies]
    com = (m[:, None] * x).sum(axis=0) / m.sum()
    t = rigid.time
    com0 = (m[:, None] * x0).sum(axis=0) / m.sum()
    np.testing.assert_allclose(com, com0 + np.array([0.3, -0.1, 0.5]) * t + 0.5 * np.array([0, 0, -9.81]) * t * t,
                               atol=1e-13)
    assert rigid.bonds()["intact"].all()


def test_grain_resting_on_a_plate_carries_its_weight():
    """A bonded grain (World.add_grain) on a fixed plate under gravity: the plate's reaction is the
    weight to 1e-8 (the global problem is one rigid body on a plate), no bond breaks over many
    steps, and the subgrains keep their relative positions."""
    g = 9.81
    world = grainbreak.World(1e-3, gravity=(0, 0, -g), friction=0.5, tolerance=1e-10, max_iterations=2000,
                             rigid_fragments=True)
    floor = world.add_box((0, 0, -0.05), (0.5, 0.5, 0.05), fixed=True)
    _, bodies = world.add_grain(cube_mesh(0.04, (-0.02, -0.02, 0.0)), 2600.0, 1e3)
    x0 = world.positions[bodies].copy()
    for _ in range(3000):
        world.step()
    s = world.solver_stats
    assert s["clusters"] == 1 and s["fast_path_clusters"] == 1 and s["global_rows"] >= 3
    assert world.bonds()["intact"].all()
    weight = world.masses[bodies].sum() * g
    assert world.reaction(floor)[2] == pytest.approx(-weight, rel=1e-8)
    relative = (world.positions[bodies] - world.positions[bodies[0]]) - (x0 - x0[0])
    assert np.abs(relative).max() < 1e-9 * 0.04


@pytest.mark.parametrize("load", ["tension", "shear", "shear under compression"])
def test_one_face_breaks_at_its_strength(load):
    """One face pulled through its centroid, rotations free, rigid bonds, status rule: the min-norm
    distribution has equal normal impulses and no self-equilibrated tangential part, so the face
    breaks at c_n A in tension and at c_t A + mu_b N in shear (the coupled step: 43 %, 45 %, 12 %),
    all three points in the same step."""
    cn, ct = 2e4, 1e4
    world, tet, _, centroid, area = tet_on_plate(cn, ct, rigid_fragments=True)
    N = 0.5 * cn * area if load == "shear under compression" else 0.0
    strength = cn * area if load == "tension" else ct * area + (ct / cn) * N
    for force in face_pulls(world, tet, centroid, load, strength, N):
        world.step()
        if not world.bonds()["intact"].all():
            break
        assert world.solver_stats["fast_path_clusters"] == 1
    assert not world.bonds()["intact"].any()
    assert strength <= force < strength + 0.005 * strength


def test_two_by_two_cell_interface_breaks_near_its_strength():
    """main's 2 x 2-cell tension test (bonded_blocks(cells=2): a cube on four squares of two
    triangles each, 24 interface points, c_n A = 200 N; the lower cube fixed), the upper cube's
    tetrahedra pulled equally, rotations free (the pull's resultant passes through the
    interface's centre). The coupled step breaks it at 38-51 N (19-26 %); the min-norm
    distribution loads the 24 points almost evenly (the cubes' own bonds, 100 x stronger, take a
    little of the pull's spread), and the first point breaks within 1 % of c_n A (measured: at
    99.7 %). Above c_n A the interface is gone within a few steps and the cube leaves."""
    cn = 2e4
    world, lower, upper, interface = scenes.bonded_blocks(SIZE, cohesion_n=cn, cells=2, tolerance=1e-9,
                                                          max_iterations=100_000, rigid_fragments=True)
    at_interface = np.isin(world.bonds()["bond"], interface)
    assert at_interface.sum() == 24
    strength = cn * AREA
    increment = 0.005 * strength
    first = None
    for k in range(1, 400):
        force = (k + 0.37) * increment
        for body in upper:
            world.apply_force(body, (0, 0, force / len(upper)))
        world.step()
        if not world.bonds()["intact"][at_interface].all():
            first = force
            break
        assert world.solver_stats["fast_path_clusters"] == 1
    assert first is not None and abs(first / strength - 1) <= 0.01
    for _ in range(10):
        world.step()
    b = world.bonds()
    assert not b["intact"][at_interface].any() and b["intact"][~at_interface].all()
    assert np.all(world.velocities[upper, 2] > 0)
    # The upper cube is its own cluster now (the lower one, fixed, is no cluster).
    assert world.solver_stats["clusters"] == 1 and world.solver_stats["fast_path_clusters"] == 1


def crushed_grain(rigid=True):
    """A cube grain (6 tetrahedra, 10 kPa) between a fixed floor and an upper plate free in z,
    pushed down by a ramp (crushing's protocol in small). Steps whose fallback (NLGS on a grain's
    rigid bonds) stalls just above the tolerance are accepted, as crushing.crush counts them."""
    world, grain, lower, upper = scenes.grain_crushing(cube_mesh(0.04), 1e4, dt=2e-5, tolerance=1e-6,
                                                       max_iterations=2000, rigid_fragments=rigid)
    return world, grain, lower, upper


def push(world, upper, step, rate=2e5):
    weight = world.masses[upper] * 9.81
    world.apply_force(upper, (0.0, 0.0, weight - rate * step * world.dt))
    world.step()


@pytest.mark.filterwarnings("ignore::grainbreak.ConvergenceWarning")
def test_a_crushed_grain_splits_into_fragments_that_are_separate_clusters():
    world, grain, lower, upper = crushed_grain()
    for k in range(1, 20_000):
        push(world, upper, k)
        labels = world.fragment_labels()[grain]
        if len(np.unique(labels)) >= 2:
            break
    assert len(np.unique(labels)) >= 2
    # The next step's clusters: the fragments of >= 2 subgrains as that step starts.
    sizes = np.bincount(labels)
    push(world, upper, k + 1)
    assert world.solver_stats["clusters"] == (sizes >= 2).sum() >= 1
    # Every contact row (plates, fragment against fragment) is in the global problem, no bond row.
    assert world.solver_stats["global_rows"] == len(world.contacts()["body_a"]) > 0


@pytest.mark.parametrize("broken, hinge", [((0,), False), ((0, 3), False), ((0, 1, 3), True)])
def test_a_hinge_is_reported_and_solved_by_the_fallback(broken, hinge):
    """The cube grain's 6 tetrahedra form a ring of 6 bonds of 3 points (body 0 is in bonds 0 and 1,
    points 0-2 and 3-5; points 0 and 4, 2 and 5 coincide). One point broken, or points 0 and 3 (body
    0 still held at 3 distinct non-collinear points): the min-norm distribution holds the spinning
    grain, fast path. Points 0, 1 and 3: body 0 hangs on points 2 and 4 only, free to turn about the
    line through them: the min-norm system leaves a residual, a hinge, and the fallback (NLGS on the
    grain's rows) solves it. solver_stats reports which."""
    world, bodies = free_grain(True, tolerance=1e-8)
    st = world.state()
    st["bond_intact"][list(broken)] = 0
    world.restore(st)
    world.step()
    s = world.solver_stats
    assert s["converged"] and s["global_converged"] and s["fallback_unconverged"] == 0
    assert (s["clusters"], s["fast_path_clusters"], s["fallback_clusters"], s["fallback_hinges"]) == (
        (1, 0, 1, 1) if hinge else (1, 1, 0, 0))
    assert (s["fallback_sweeps"] > 0) == hinge
    assert s["worst_fallback_members"] == 0 and s["worst_fallback_residual"] == 0.0


@pytest.mark.filterwarnings("ignore::grainbreak.ConvergenceWarning")
def test_checkpoint_round_trip_and_determinism():
    """Same scene twice: the same state hash; a World restored from a checkpoint part-way through
    steps on bit-identically (nothing cached across steps)."""
    def run(steps, restore_at=None):
        world, grain, lower, upper = crushed_grain()
        for k in range(1, steps + 1):
            if restore_at is not None and k == restore_at:
                state = world.state()
                world, grain, lower, upper = crushed_grain()
                world.restore(state)
            push(world, upper, k, rate=6e5)
        return world

    a, b, c = run(1500), run(1500), run(1500, restore_at=700)
    assert (~a.bonds()["intact"]).any()  # the run broke bonds, so the check covers the fallback
    assert state_hash(a) == state_hash(b) == state_hash(c)


def test_experiment_options_reach_the_world_and_bad_values_are_named():
    from grainbreak import crushing, oedometer

    world, *_ = scenes.grain_crushing(cube_mesh(0.04), 1e4, rigid_fragments=True)
    assert world.rigid_fragments
    assert crushing.CrushingStudy(rigid_fragments=True).rigid_fragments
    assert oedometer.preset("quick", rigid_fragments=True).rigid_fragments
    with pytest.raises(ValueError, match="rigid_fragments"):
        oedometer.preset("quick", rigid_fragments="yes")
