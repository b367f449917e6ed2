"""Physics of the World against analytic solutions (MODEL.md §2, §4)."""
import hashlib
import math
import warnings

import numpy as np
import pytest

import grainbreak
from grainbreak import scenes


@pytest.mark.parametrize("theta", [0.5, 0.75, 1.0])
def test_integrator_signature_constant_acceleration(theta):
    # Free flight: z = z0 + v0 t - g t^2/2 - (theta - 1/2) g h t, exactly (MODEL.md §2).
    h, g, v0 = 1e-3, 9.81, 0.3
    w = grainbreak.World(h, gravity=(0, 0, -g), theta=theta)
    i = w.add_polyhedron(scenes.regular_tetrahedron(0.1), 1000.0, velocity=(0.0, 0.0, v0))
    z0 = w.positions[i, 2]
    w.step(1000)
    t = w.time
    expected = z0 + v0 * t - 0.5 * g * t * t - (theta - 0.5) * g * h * t
    assert w.positions[i, 2] == pytest.approx(expected, rel=0, abs=1e-12)
    assert w.velocities[i, 2] == pytest.approx(v0 - g * t, abs=1e-12)


@pytest.mark.parametrize("ratio", [0.6, 0.999])
def test_incline_sticks_without_drift_below_friction_angle(ratio):
    mu = 0.5
    angle = math.atan(ratio * mu)
    w, block = scenes.incline(angle, mu, dt=1e-3, tolerance=1e-12, max_iterations=100_000)
    x0 = w.positions[block].copy()
    w.step(10_000)
    assert np.abs(w.positions[block] - x0).max() < 1e-12
    assert np.abs(w.velocities[block]).max() < 1e-14
    # The floor carries the block's weight: m g (sin, 0, -cos) balanced.
    m = w.masses[block]
    np.testing.assert_allclose(w.reaction(block), -m * np.array([9.81 * math.sin(angle), 0, -9.81 * math.cos(angle)]),
                               rtol=1e-9, atol=1e-9 * m)


def test_incline_at_the_friction_angle_drifts_only_by_the_solver_residual():
    # At tan(angle) = mu Coulomb's law admits sliding at any constant speed, and NLGS converges
    # sublinearly with every point on its cone's edge: each step may add a velocity residual of
    # the order of tolerance x |free velocity| (g h), which then persists. Check that bound.
    mu, h, g, tolerance, steps = 0.5, 1e-3, 9.81, 1e-8, 10_000
    w, block = scenes.incline(math.atan(mu), mu, dt=h, tolerance=tolerance, max_iterations=100_000)
    x0 = w.positions[block].copy()
    w.step(steps)
    bound = steps * tolerance * g * h
    assert np.abs(w.velocities[block]).max() < bound
    assert np.abs(w.positions[block] - x0).max() < bound * steps * h


def test_incline_slides_with_coulomb_acceleration_to_round_off():
    mu, angle, g = 0.3, math.radians(30), 9.81
    w, block = scenes.incline(angle, mu, dt=1e-3, tolerance=1e-12, max_iterations=100_000, g=g)
    x0 = w.positions[block].copy()
    w.step(500)
    t = w.time
    a = g * (math.sin(angle) - mu * math.cos(angle))
    assert w.positions[block, 0] - x0[0] == pytest.approx(0.5 * a * t * t, rel=1e-10)
    assert w.velocities[block, 0] == pytest.approx(a * t, rel=1e-10)
    assert abs(w.positions[block, 1] - x0[1]) < 1e-12
    assert abs(w.positions[block, 2] - x0[2]) < 1e-12
    assert np.all(w.contacts()["status"] == 2)  # slide


def test_stack_interface_forces_are_k_m_g_and_stack_does_not_drift():
    count, g = 5, 9.81
    w, boxes = scenes.box_stack(count, tolerance=1e-10, max_iterations=100_000)
    x0 = w.positions.copy()
    w.step(1)
    c = w.contacts()
    m = w.masses[boxes[0]]
    # Interface under box k (from the top) carries k m g: sum of normal forces of that pair.
    for below in range(count):
        above = below + 1  # body index: 0 is the floor, boxes are 1..count
        sel = (c["body_a"] == below) & (c["body_b"] == above)
        assert sel.sum() == 4
        force = c["impulse"][sel, 0].sum() / w.dt
        k = count - below
        assert force == pytest.approx(k * m * g, rel=1e-8)
        np.testing.assert_allclose(c["normal"][sel], np.tile([0, 0, 1.0], (4, 1)), atol=1e-12)
    w.step(2000)
    assert np.abs(w.positions - x0).max() < 1e-10


def test_tetrahedron_dropped_on_plane_ends_at_rest_on_a_face():
    w = grainbreak.World(5e-4, friction=0.5, tolerance=1e-8, max_iterations=100_000)
    floor = w.add_box((0, 0, -0.05), (1, 1, 0.05), fixed=True)
    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    tet = w.add_polyhedron(scenes.regular_tetrahedron(0.1) @ scenes.rotation_matrix(q).T + [0, 0, 0.12], 2500.0,
                           angular_velocity=(2.0, -1.0, 0.5))
    w.step(6000)  # 3 s
    assert np.linalg.norm(w.velocities[tet]) < 1e-6
    assert np.linalg.norm(w.angular_velocities[tet]) < 1e-5
    z = np.sort(w.body_vertices(tet)[:, 2])
    # Three vertices on the plane (a face), the fourth at the tetrahedron's height above it.
    assert np.abs(z[:3]).max() < 1e-6
    assert z[3] == pytest.approx(0.1 * math.sqrt(2.0 / 3.0), rel=1e-6)
    c = w.contacts()
    assert len(c["gap"]) == 3
    assert set(c["body_a"]) == {floor} and set(c["body_b"]) == {tet}
    np.testing.assert_allclose(c["normal"], np.tile([0, 0, 1.0], (3, 1)), atol=1e-9)
    assert w.reaction(tet)[2] == pytest.approx(w.masses[tet] * 9.81, rel=1e-6)


def test_imposed_velocity_and_force():
    w = grainbreak.World(1e-3, gravity=(0, 0, 0))
    plate = w.add_box((0, 0, 0), (0.5, 0.5, 0.05), density=1000.0)
    w.impose_velocity(plate, linear=(None, None, -0.01), angular=(0, 0, 0))
    w.apply_force(plate, (2.0, 0.0, 100.0))
    w.step(100)
    m = w.masses[plate]
    t = w.time
    assert w.positions[plate, 2] == pytest.approx(-0.01 * t, abs=1e-14)
    assert w.positions[plate, 0] == pytest.approx(0.5 * (2.0 / m) * t * t, rel=1e-10)
    np.testing.assert_allclose(w.angular_velocities[plate], 0, atol=0)


def test_set_mass_scales_the_inertia_changes_the_dynamics_and_names_bad_values():
    w = grainbreak.World(1e-3, gravity=(0, 0, 0))
    fixed = w.add_box((0, 0, -2), (0.5, 0.5, 0.5), fixed=True)
    body = w.add_box((0, 0, 0), (0.5, 0.5, 0.05), density=1000.0)
    m0, inertia0 = w.masses[body], w.inertia(body)
    w.set_mass(body, 3 * m0)  # inertia scaled with the mass
    assert w.masses[body] == 3 * m0
    np.testing.assert_allclose(w.inertia(body), 3 * inertia0, rtol=1e-15)
    w.set_mass(body, 2.0, inertia=(1.0, 2.0, 3.0))
    np.testing.assert_array_equal(w.inertia(body), [1.0, 2.0, 3.0])
    assert w.volumes[body] == pytest.approx(0.1)
    # A force of 4 N on 2 kg for 100 steps of 1 ms: v = 2 m/s^2 x 0.1 s.
    w.apply_force(body, (0.0, 4.0, 0.0))
    w.step(100)
    assert w.velocities[body, 1] == pytest.approx(0.2, rel=1e-12)
    for mass in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match=rf"set_mass: body {body}: mass must be finite and > 0"):
            w.set_mass(body, mass)
    with pytest.raises(ValueError, match=rf"set_mass: body {body}: inertia must be 3 finite principal moments > 0"):
        w.set_mass(body, 1.0, inertia=(1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match=rf"set_mass: body {fixed} is fixed"):
        w.set_mass(fixed, 1.0)
    with pytest.raises(ValueError, match="unknown body index 7"):
        w.set_mass(7, 1.0)
    assert w.masses[body] == 2.0  # a refused call changes nothing


def test_scaled_warm_start_keeps_the_hand_reactions_and_round_trips():
    """A cube of 6 bonded tetrahedra pressed on a fixed plate by a force ramp on a z-free plate
    above it (the crushing scene): with the warm start scaled by the load ratio each step
    (World.warm_start_scale) the reactions are the hand ones (upper = load, lower = load +
    weight), as with the plain warm start; state() carries the scale and restore() brings it back
    (stepping on is bit-identical); a bad scale is refused."""
    from grainbreak.meshing import TetMesh

    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float) * 0.02
    tets = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]])
    edges = corners[tets[:, 1:]] - corners[tets[:, :1]]
    tets[np.linalg.det(edges) < 0] = tets[np.linalg.det(edges) < 0][:, [1, 0, 2, 3]]
    mesh = TetMesh(corners, tets)
    weight = 2700.0 * mesh.volume * 9.81
    step_load = 0.1  # N per step

    def ramp(world, upper, steps, start=1):
        comp = float(world.masses[upper]) * 9.81
        for k in range(start, start + steps):
            if k > 1:
                world.warm_start_scale = (step_load * k + weight) / (step_load * (k - 1) + weight)
            world.apply_force(upper, (0.0, 0.0, comp - step_load * k))
            world.step()

    make = lambda: scenes.grain_crushing(mesh, 1e6, tolerance=1e-6, max_iterations=5000)
    world, grain, lower, upper = make()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)  # a few steps stall near 1e-6
        ramp(world, upper, 150)
        assert world.bonds()["intact"].all()
        assert world.reaction(upper)[2] == pytest.approx(step_load * 150, rel=1e-4)
        assert -world.reaction(lower)[2] == pytest.approx(step_load * 150 + weight, rel=1e-4)
        state = world.state()
        assert state["warm_start_scale"] == world.warm_start_scale != 1.0
        ramp(world, upper, 5, start=151)
        other = make()[0]
        other.restore(state)
        assert other.warm_start_scale == state["warm_start_scale"]
        ramp(other, upper, 5, start=151)
    np.testing.assert_array_equal(other.positions, world.positions)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="warm_start_scale must be finite and > 0"):
            world.warm_start_scale = bad


def test_fixed_pairs_are_never_tested_and_free_bodies_pay_nothing_without_gravity():
    w = grainbreak.World(1e-3, gravity=(0, 0, 0))
    w.add_box((0, 0, 0), (1, 1, 1), fixed=True)
    w.add_box((0.5, 0, 0), (1, 1, 1), fixed=True)  # overlapping fixed boxes
    free = w.add_box((10, 0, 0), (0.1, 0.1, 0.1), density=1.0, velocity=(1.0, 0, 0))
    w.step(10)
    assert w.solver_stats["pairs_tested"] == 0
    assert w.solver_stats["contacts"] == 0
    assert w.positions[free, 0] == pytest.approx(10.0 + w.time, abs=1e-14)


def test_determinism_state_hash():
    """Two runs of a drop at the defaults end bit-identical, unconverged steps included (at the
    velocity criterion's 1e-4 x |g| h, 4 of the 1 500 steps of this moving scene reach the
    1 000-sweep limit, docs/design.md, Stillness: they are part of what must repeat)."""
    def run():
        w, _ = scenes.drop(n_tetrahedra=6, n_boxes=4, seed=11)
        unconverged = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
            for _ in range(1500):
                w.step()
                if not w.solver_stats["converged"]:
                    unconverged.append((w.step_count, w.solver_stats["error"]))
        state = np.concatenate([w.positions.ravel(), w.orientations.ravel(), w.velocities.ravel(),
                                w.angular_velocities.ravel()])
        return hashlib.sha256(state.tobytes()).hexdigest(), w.solver_stats["contacts"], unconverged

    first, second = run(), run()
    assert first == second
    assert first[1] > 0  # the bodies have landed: the hash covers contact resolution


def test_determinism_state_hash_bonded_pile():
    """Two runs of a pile of bonded grains under a plate end in the same state (World.state()
    hash), bond breaks included: the bonded assembly (fragment pairs), the warm-start table and the
    detection pre-tests (docs/design.md, Cost of a step) depend on nothing but the scene."""
    from grainbreak.meshing import TetMesh
    from grainbreak.oedometer import state_hash

    def cube(origin, size):
        tets = scenes.cube_tetrahedra(origin, size)
        points, index = np.unique(tets.reshape(-1, 3), axis=0, return_inverse=True)
        cells = index.reshape(-1, 4)
        for c in cells:
            if np.linalg.det(points[c[1:]] - points[c[0]]) < 0:
                c[[0, 1]] = c[[1, 0]]
        return TetMesh(points, cells)

    meshes = [cube((x, y, 0.021 * k + 0.004 * (x + y > 0)), 0.02) for k in range(2) for x in (-0.021, 0.001)
              for y in (-0.021, 0.001)]

    def run():
        w, _ = scenes.grain_pile(meshes, box=(0.05, 0.05), cohesion=1e3, dt=1e-3)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
            w.step(300)
        return state_hash(w), w.solver_stats["contacts"], int(w.bonds()["intact"].sum()), len(w.bonds()["intact"])

    first, second = run(), run()
    assert first == second
    _, contacts, intact, points = first
    assert contacts > 0 and 0 < intact < points, first  # landed, and some bonds broke


class TestBadInput:
    def test_world_settings(self):
        for kwargs, word in [({"dt": 0}, "dt"), ({"dt": -1}, "dt"), ({"dt": float("nan")}, "dt"),
                             ({"dt": 1e-3, "theta": 0.4}, "theta"), ({"dt": 1e-3, "theta": 1.1}, "theta"),
                             ({"dt": 1e-3, "friction": -0.1}, "friction"),
                             ({"dt": 1e-3, "gravity": (0, 0, float("inf"))}, "gravity")]:
            with pytest.raises(ValueError, match=word):
                grainbreak.World(**kwargs)

    def test_bodies(self):
        w = grainbreak.World(1e-3)
        w.add_box((0, 0, 0), (1, 1, 1), fixed=True)
        with pytest.raises(ValueError, match="body 1.*coplanar"):
            w.add_polyhedron(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float), 1000.0)
        with pytest.raises(ValueError, match="body 1.*at least 4"):
            w.add_polyhedron(np.eye(3), 1000.0)
        bad = scenes.regular_tetrahedron()
        bad[2, 1] = np.nan
        with pytest.raises(ValueError, match="body 1: vertex 2"):
            w.add_polyhedron(bad, 1000.0)
        for density in (0.0, -5.0, float("nan")):
            with pytest.raises(ValueError, match="body 1: density"):
                w.add_polyhedron(scenes.regular_tetrahedron(), density)
        with pytest.raises(ValueError, match="density is required"):
            w.add_box((0, 0, 0), (1, 1, 1))
        assert w.num_bodies == 1

    def test_unknown_body_index(self):
        w = grainbreak.World(1e-3)
        w.add_box((0, 0, 0), (1, 1, 1), density=1.0)
        for call in (lambda: w.reaction(1), lambda: w.apply_force(-1, (0, 0, 0)),
                     lambda: w.impose_velocity(5, linear=(0, 0, 0)), lambda: w.body_vertices(3)):
            with pytest.raises((ValueError, IndexError), match="body"):
                call()

    def test_nan_in_solver_names_the_step(self):
        # Siconos' criterion: the velocity error of a 1e-303 kg box overflows from step 1 (checked below); this
        # part needs the NaN of the force at step 3
        w = grainbreak.World(1e-3, criterion="siconos")
        w.add_box((0, 0, -0.5), (1, 1, 0.5), fixed=True)
        box = w.add_box((0, 0, 0.05), (0.05, 0.05, 0.05), density=1e-300)
        w.step(2)
        w.apply_force(box, (0, 0, -1e300))
        with pytest.raises(FloatingPointError, match="step 3"):
            w.step(5)
        # At the defaults the overflow is named at step 1 (the velocity error once skipped a non-finite point,
        # and a polish whose velocities overflowed then looked like an improvement and was kept)
        w = grainbreak.World(1e-3)
        w.add_box((0, 0, -0.5), (1, 1, 0.5), fixed=True)
        w.add_box((0, 0, 0.05), (0.05, 0.05, 0.05), density=1e-300)
        with pytest.raises(FloatingPointError, match="step 1"):
            w.step()

    def test_unconverged_step_is_reported(self):
        w, _ = scenes.box_stack(4, tolerance=1e-14, max_iterations=1)
        with pytest.warns(grainbreak.ConvergenceWarning, match="did not converge"):
            w.step(1)
        assert not w.solver_stats["converged"]


class TestVelocityCriterion:
    """The opt-in velocity criterion (MODEL.md §6): every point's velocity residual <= tolerance x V."""

    def test_box_at_rest_keeps_its_velocity_below_tolerance_times_g_dt(self):
        # A box on a plane at rest: the exact end-of-step velocity is 0, so the box's speed is the
        # solver's velocity error, bounded by tolerance x |g| dt (V's default with gravity).
        dt, tol = 1e-3, 1e-6
        w = grainbreak.World(dt, tolerance=tol, criterion="velocity", max_iterations=10_000)
        w.add_box((0, 0, -0.5), (2, 2, 0.5), fixed=True)
        w.add_box((0, 0, 0.1), (0.1, 0.1, 0.1), density=1000.0)
        for _ in range(20):
            w.step()
            s = w.solver_stats
            assert s["converged"] and s["error"] <= tol
            assert s["velocity_scale"] == pytest.approx(9.81 * dt)
            speed = np.linalg.norm(w.velocities[1]) + 0.1 * np.linalg.norm(w.angular_velocities[1])
            assert speed <= 4 * tol * 9.81 * dt  # 4 points, each within tol V

    def test_reference_speed_and_names(self):
        w = grainbreak.World(1e-3, criterion="velocity", reference_speed=2.0)
        w.add_box((0, 0, -0.5), (2, 2, 0.5), fixed=True)
        w.add_box((0, 0, 0.1), (0.1, 0.1, 0.1), density=1000.0)
        w.step()
        assert w.solver_stats["velocity_scale"] == 2.0
        with pytest.raises(ValueError, match="criterion"):
            grainbreak.World(1e-3, criterion="quad")
        with pytest.raises(ValueError, match="reference_speed"):
            grainbreak.World(1e-3, reference_speed=-1.0)


def test_set_solver_takes_either_setting_alone():
    # Siconos' criterion, no polish: the test needs unconverged steps (rest solves this box in one sweep, and the
    # velocity criterion's round-off floor accepts tolerance 1e-300)
    w = grainbreak.World(1e-3, tolerance=1e-4, max_iterations=50, criterion="siconos", polish=False)
    w.add_box((0, 0, -0.5), (2, 2, 0.5), fixed=True)
    w.add_box((0, 0, 0.1), (0.1, 0.1, 0.1), density=1000.0)
    w.set_solver(max_iterations=1)
    with pytest.warns(grainbreak.ConvergenceWarning, match="tolerance 0.0001"):
        w.step()
    assert w.solver_stats["iterations"] == 1  # the limit changed ...
    w.set_solver(tolerance=1e-300)
    with pytest.warns(grainbreak.ConvergenceWarning, match="tolerance 1e-300"):
        w.step()  # ... and stayed when only the tolerance was given
    assert w.solver_stats["iterations"] == 1
    with pytest.raises(ValueError, match="max_iterations"):
        w.set_solver(max_iterations=0)
    with pytest.raises(ValueError, match="tolerance"):
        w.set_solver(tolerance=-1.0)


def test_pair_friction_for_a_material_no_body_has_is_an_error_at_step():
    w = grainbreak.World(1e-3)
    w.add_box((0, 0, -0.5), (2, 2, 0.5), fixed=True, material="plane")
    w.add_box((0, 0, 0.1), (0.1, 0.1, 0.1), density=1000.0, material="block")
    w.set_pair_friction("block", "plane", 0.5)
    w.step()  # both materials have bodies
    w.set_pair_friction("blok", "plane", 0.5)
    with pytest.raises(ValueError, match=r"no body has material 'blok'.*'plane', 'block'"):
        w.step()
    w.add_box((1, 1, 0.1), (0.1, 0.1, 0.1), density=1000.0, material="blok")
    w.step()  # a body of that material now exists


def test_bodies_below_the_minimum_size_are_rejected_with_their_name():
    w = grainbreak.World(1e-3)
    w.add_box((0, 0, 0), (1e-9, 1e-9, 1e-9), density=1000.0)  # diagonal 3.5e-9 m: accepted
    with pytest.raises(ValueError, match=r"body 1: size .*1\.73e-12 m is below .*1e-09 m"):
        w.add_box((0, 0, 0), (5e-13, 5e-13, 5e-13), density=1000.0)


def test_loaded_corner_lifted_by_a_tiny_gap_hands_its_load_over_in_a_few_sweeps():
    # A box resting on a plane with its weight shared by its 4 corners (warm start), then tilted
    # about a diagonal by 1.4e-10 rad: one corner 1e-10 m above the plane, the opposite one 1e-10 m
    # into it. The law (MODEL.md §4) lets the lifted corner's gap close within the step only by a
    # rotation the sunk corner forbids, so that corner must carry nothing and the box rests on the
    # other diagonal. Nothing moves: the load only moves between points (W's null space), which
    # NLGS did at u~_n / W_nn per sweep (2040 sweeps to the velocity tolerance here, issue 11).
    dt, tol, delta = 1e-4, 1e-4, 1e-10
    w = grainbreak.World(dt, tolerance=tol, criterion="velocity", max_iterations=100_000, friction=0.5)
    w.add_box((0, 0, -0.5), (2, 2, 0.5), fixed=True)
    w.add_box((0, 0, 0.5), (0.5, 0.5, 0.5), density=1000.0)
    w.step()
    st = w.state()
    weight_impulse = 1000.0 * 9.81 * dt
    assert len(st["warm_impulse"]) == 4
    st["warm_impulse"][:] = (0, 0, weight_impulse / 4)
    angle = delta / np.sqrt(0.5)
    axis = np.array([1.0, -1.0, 0.0]) / np.sqrt(2)
    st["orientation"][1] = np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]
    st["velocity"][1] = 0
    st["angular_velocity"][1] = 0
    w.restore(st)
    w.step()
    s, c = w.solver_stats, w.contacts()
    assert s["converged"] and s["iterations"] <= 10  # 7: the hand-over starts once the error is within 10 x tolerance
    lifted = np.argmax(c["gap"])
    assert c["gap"][lifted] == pytest.approx(delta, rel=0.05)
    assert c["impulse"][lifted, 0] == 0
    # The weight, to the box's vertical velocity error (4 points, each within tol x |g| dt):
    # |sum r_n - m g dt| <= m x 4 tol |g| dt.
    assert c["impulse"][:, 0].sum() == pytest.approx(weight_impulse, rel=4 * tol)
    # At rest to the velocity tolerance (4 points, each within tol x |g| dt).
    assert np.linalg.norm(w.velocities[1]) + 0.5 * np.linalg.norm(w.angular_velocities[1]) <= 4 * tol * 9.81 * dt
