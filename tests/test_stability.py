"""Stability stress scenes (issue 11 §4), each with a physical pass criterion."""
import warnings

import numpy as np
import pytest

import grainbreak
from grainbreak import scenes


def test_friction_ramp_each_box_sticks_or_slides_as_tan_theta_against_mu():
    """Five boxes side by side on one slope of angle theta (gravity tilted), each of its own
    material with mu from 0.5 tan(theta) to 1.5 tan(theta): boxes with mu > tan(theta) stay put
    to round-off, the others slide with a = g (sin theta - mu cos theta) (Coulomb, hand value)."""
    theta, g, dt, steps, size = np.radians(25.0), 9.81, 1e-3, 400, 0.1
    world = grainbreak.World(dt, gravity=(g * np.sin(theta), 0.0, -g * np.cos(theta)), friction=0.0,
                             tolerance=1e-10, max_iterations=20000)
    world.add_box((0, 0, -0.05), (5.0, 5.0, 0.05), fixed=True, material="slope")
    ratios = [0.5, 0.9, 0.99, 1.01, 1.5]
    boxes = []
    for k, ratio in enumerate(ratios):
        name = f"box{k}"
        world.set_pair_friction("slope", name, ratio * np.tan(theta))
        boxes.append(world.add_box((0.0, 3 * size * (k - 2), 0.5 * size), (0.5 * size,) * 3, density=1000.0,
                                   material=name))
    x0 = world.positions[boxes].copy()
    world.step(steps)
    t = steps * dt
    for box, ratio, start in zip(boxes, ratios, x0):
        moved = world.positions[box] - start
        mu = ratio * np.tan(theta)
        if mu > np.tan(theta):
            assert np.abs(moved).max() < 1e-12
            assert np.abs(world.velocities[box]).max() < 1e-12
        else:
            a = g * (np.sin(theta) - mu * np.cos(theta))
            assert world.velocities[box][0] == pytest.approx(a * t, rel=1e-8)
            assert moved[0] == pytest.approx(0.5 * a * t * t, rel=1e-8)
            assert abs(moved[1]) < 1e-12 and abs(moved[2]) < 1e-12


# (1e3, "nlgs") was a strict xfail under Siconos' criterion without the polish (NLGS stalled on the
# heavy plate at step 1: error 2e-4 after 20 000 sweeps); at the defaults rest holds the plate.
@pytest.mark.parametrize("mass_ratio, method", [(1e3, "hybrid"), (1e-3, "hybrid"), (1e-3, "nlgs"), (1e3, "nlgs")])
def test_mass_ratio_plate_on_tetrahedra_rests_with_the_hand_reaction(mass_ratio, method):
    """A plate mass_ratio times as heavy as the three tetrahedra it rests on (1e3: heavy plate on
    light grains; 1e-3: the reverse): after 2 000 steps at rest the floor carries the total weight
    (to 1e-6), nothing moves by more than 1e-6 of a tetrahedron's size, every step converged."""
    g, edge = 9.81, 0.05
    world = grainbreak.World(1e-3, gravity=(0, 0, -g), friction=0.5, tolerance=1e-8, max_iterations=20000)
    floor = world.add_box((0, 0, -0.05), (1.0, 1.0, 0.05), fixed=True)
    # Tetrahedra standing on a face (base on z = 0, apex up), at the corners of a triangle.
    base = np.array([[0, 0, 0], [edge, 0, 0], [edge / 2, edge * np.sqrt(3) / 2, 0]])
    apex = np.array([edge / 2, edge * np.sqrt(3) / 6, edge * np.sqrt(2 / 3)])
    tet = np.vstack([base, apex]) - [edge / 2, edge * np.sqrt(3) / 6, 0]
    tets = [world.add_polyhedron(tet + [0.1 * np.cos(a), 0.1 * np.sin(a), 0], 2600.0)
            for a in (0, 2 * np.pi / 3, 4 * np.pi / 3)]
    m_tets = world.masses[tets].sum()
    plate_half = (0.2, 0.2, 0.01)
    plate_density = mass_ratio * m_tets / (8 * np.prod(plate_half))
    plate = world.add_box((0, 0, apex[2] + plate_half[2]), plate_half, density=plate_density)
    world.set_solver(method=method)
    x0 = world.positions.copy()
    for _ in range(2000):
        world.step()
        assert world.solver_stats["converged"]
    weight = (m_tets + world.masses[plate]) * g
    assert -world.reaction(floor)[2] == pytest.approx(weight, rel=1e-6)
    assert np.abs(world.positions - x0).max() < 1e-6 * edge


def test_pyramid_of_boxes_with_a_base_of_20_stands():
    """210 cubes (0.1 m) in a pyramid of rows 20, 19, ..., 1 at the World's defaults: it stands,
    i.e. over 150 steps (0.15 s; benchmarks/stability.py runs 10^4) no cube moves by more than 1e-3 of its size (a collapse or a cube
    slipping out moves by a size) and the floor carries the pyramid's weight to 1e-3."""
    size = 0.1
    world, boxes = scenes.box_pyramid(20, size=size)
    x0 = world.positions[boxes].copy()
    with warnings.catch_warnings():  # early steps may end unconverged at the default 1000 sweeps: not asserted
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        world.step(150)
    assert np.all(np.isfinite(world.positions))
    assert np.linalg.norm(world.positions[boxes] - x0, axis=1).max() < 1e-3 * size
    weight = world.masses[boxes].sum() * 9.81
    assert -world.reaction(0)[2] == pytest.approx(weight, rel=1e-3)


def _potential(world, bodies, g=9.81):
    """Gravitational potential energy (J) of ``bodies`` under gravity (0, 0, -g), zero at z = 0."""
    return g * float((world.masses[bodies] * world.positions[bodies, 2]).sum())


def test_initial_overlaps_of_25_percent_do_not_explode():
    """27 cubes at rest, each overlapping its neighbours and the floor by 25 % of its size.
    MODEL.md §4 / world.cpp: a penetrated point's law is on u~_n = u_n + max(0, g)/h = u_n (no bias,
    no spring), so the push-out can inject no energy at all: the only source is gravity. Bound:
    K(t) <= K(0) + V(0) - V(t) + 1e-6 M g L (L the cube size; the margin covers the solver's
    residual work at the default tolerance 1e-4, measured 4e-9 M g L; an elastic push-out stiff
    enough for 1e-6 m penetration under the weight would inject about 1e3 M g L). The law keeps
    resting overlaps as they are: every overlap stays at 25 % to 1e-6 of L."""
    size, steps = 0.1, 500
    world, cubes = scenes.overlapping_cubes(3, overlap=0.25, size=size)
    m_g_l = world.masses[cubes].sum() * 9.81 * size
    v0, x0 = _potential(world, cubes), world.positions[cubes].copy()
    worst = -np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        for _ in range(steps):
            world.step()
            worst = max(worst, world.kinetic_energy(cubes) - (v0 - _potential(world, cubes)))
    assert worst < 1e-6 * m_g_l
    assert np.abs(world.positions[cubes] - x0).max() < 1e-6 * size
    assert -world.contacts()["gap"].min() == pytest.approx(0.25 * size, abs=1e-6 * size)


@pytest.mark.parametrize("speed", [-0.5, 0.0, 0.5])
def test_overlapping_pair_separates_or_stays_as_the_law_says(speed):
    """Two free cubes overlapping by 25 % of their size along x, no gravity, moving apart (speed
    > 0), at rest or moving together (< 0) at relative normal speed 2 |speed|. The law (no push-out;
    inelastic, MODEL.md §4): apart, they fly apart untouched (no impulse, overlap shrinking by
    2 speed h per step); at rest they stay; together, the first step stops the approach (equal
    masses: both at rest, momentum 0) and the overlap stays as it was at that step. (At the default
    tolerance 1e-4 the first step leaves them parting at 3.9e-5 m/s, 4e-5 of the approach speed.)"""
    size, h = 0.1, 1e-3
    world = grainbreak.World(h, gravity=(0.0, 0.0, 0.0), friction=0.5, tolerance=1e-12)  # the law, not the solver's residual
    left = world.add_box((-0.375 * size, 0, 0), (0.5 * size,) * 3, density=1000.0, velocity=(-speed, 0, 0))
    right = world.add_box((0.375 * size, 0, 0), (0.5 * size,) * 3, density=1000.0, velocity=(speed, 0, 0))
    world.step()
    overlap_1 = size - (world.positions[right, 0] - world.positions[left, 0])
    world.step(49)
    separation = world.positions[right, 0] - world.positions[left, 0]
    if speed > 0:
        assert world.velocities[right, 0] == speed and world.velocities[left, 0] == -speed
        assert separation == pytest.approx(0.75 * size + 2 * speed * 50 * h, abs=1e-15)
    else:
        assert np.abs(world.velocities[[left, right]]).max() < 1e-12
        assert size - separation == pytest.approx(overlap_1, abs=1e-12)
        assert overlap_1 == pytest.approx(0.25 * size + (-2 * speed * 0.5 * h if speed < 0 else 0.0), abs=1e-12)


def test_time_step_sweep_to_large_dt_never_gives_a_nan():
    """The drop scene (12 tetrahedra, 8 boxes of 5 cm falling into a fixed box) for 0.5 s at dt from
    1e-4 to 1 s: every step returns finite states (no NaN, no NumericalError). Where the detection
    condition holds (the largest fall speed v_max = sqrt(2 g z_0) times dt below the alert distance,
    docs/design.md), quality holds too: no body leaves the box, none is more than a tenth of its
    size inside another. Beyond it quality degrades (benchmarks/stability.py reports how)."""
    size = 0.05
    for dt in [1e-4, 1e-3, 1e-2, 1e-1, 1.0]:
        world, bodies = scenes.drop(n_tetrahedra=12, n_boxes=8, seed=1, dt=dt)
        v_max = np.sqrt(2 * 9.81 * world.positions[bodies, 2].max())
        deepest = 0.0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
            for _ in range(max(5, int(round(0.5 / dt)))):
                world.step()
                assert np.all(np.isfinite(world.positions)) and np.all(np.isfinite(world.velocities))
                gaps = world.contacts()["gap"]
                deepest = max(deepest, -gaps.min()) if len(gaps) else deepest
        if v_max * dt <= world.alert:
            x = world.positions[bodies]
            assert np.all(x[:, 2] > 0) and np.abs(x[:, :2]).max() < 0.2, f"dt {dt}: a body left the box"
            assert deepest < 0.1 * size, f"dt {dt}: penetration {deepest:.2e} m"


def _pull_until_broken(cohesions, steps=30, ramp=20.5, shear_ratio=100.0, **world_args):
    """bonded_tetrahedron_pairs pulled apart, each upper body by F = c_n A n / ramp at step n
    (c_t = shear_ratio c_n). Returns, per pair, (first step with a broken point, broken points
    then) or None, and each pair's bond impulses / c_n at its last intact step."""
    world, _, upper, bonds, area = scenes.bonded_tetrahedron_pairs(cohesions, **world_args)
    for bond, c in zip(bonds, cohesions):
        world.set_bond_cohesion(bond, c, shear_ratio * c)
    first, impulses = [None] * len(cohesions), [None] * len(cohesions)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        for n in range(steps):
            for body, c in zip(upper, cohesions):
                world.apply_force(body, (0.0, 0.0, c * area * n / ramp))
            world.step()
            state = world.bonds()
            for k, c in enumerate(cohesions):
                intact = state["intact"][3 * k:3 * k + 3]
                if first[k] is None and not intact.all():
                    first[k] = (n, int((~intact).sum()))
                elif first[k] is None:
                    impulses[k] = state["impulse"][3 * k:3 * k + 3] / c
    return first, impulses


COHESIONS = [10.0 ** k for k in range(10)]


def test_cohesions_from_1_pa_to_1e9_pa_in_one_scene_break_as_each_alone():
    """Ten bonded pairs, c_n = 1, 10, ..., 1e9 Pa, each pulled by a ramp scaled to its own c_n A, all
    in one scene and each alone (c_t = 100 c_n: tension decides, not the tangential cone): every
    pair's breaking decision (step, points broken) is the same in both runs. (The impulses scaled
    by 1/c_n are not compared: their tangential part is not determinate, and with the scene's
    common error scale the solver stops at other sweeps; they differ by up to 1.3e-3, measured.)"""
    together, _ = _pull_until_broken(COHESIONS)
    for k, c in enumerate(COHESIONS):
        alone, _ = _pull_until_broken([c])
        assert together[k] == alone[0], f"c_n = {c:g} Pa"


@pytest.mark.parametrize("tolerance", [1e-6, pytest.param(1e-4, marks=pytest.mark.xfail(strict=True, reason=(
    "measured at the default tolerance 1e-4: the 1e9 Pa pair breaks at step 20 (one point), one step early: the "
    "Siconos measure is relative to the free velocity (3.4e4 m/s here), so the 'stuck' pair creeps at 0.2-0.7 m/s "
    "and its points reach the cone; every pair up to 1e8 Pa breaks at step 21 with its 3 points. The same at the "
    "velocity criterion (the default): without gravity its V is the largest free speed, the same scene-wide scale")))])
def test_each_cohesion_breaks_when_the_pull_first_exceeds_cn_a(tolerance):
    """Hand value: pulled by F = c_n A n / 20.5 (c_t = 100 c_n), a face whose normal impulses are
    determinate breaks in tension at the first step with F > c_n A, n = 21, all 3 points at once."""
    first, _ = _pull_until_broken(COHESIONS, tolerance=tolerance)
    assert first == [(21, 3)] * len(COHESIONS)


@pytest.mark.xfail(strict=True, reason=(
    "measured: with c_t = c_n the pulled face breaks at step 9, F = 0.44 c_n A: NLGS builds a self-equilibrated "
    "radial tangential impulse (1.285 times each point's normal impulse, growing with the load; the 6 tangential "
    "unknowns are not determinate), which reaches the Mohr-Coulomb cone first (MODEL.md §5 promises c_n A here)"))
def test_determinate_face_with_equal_cohesions_breaks_at_cn_a():
    """MODEL.md §5: three points of one face loaded through its centroid break at c_n A in tension
    (c_t = c_n, the default): first break at n = 21 of the ramp F = c_n A n / 20.5."""
    first, _ = _pull_until_broken([1e4], shear_ratio=1.0)
    assert first == [(21, 3)]


def _energy_rises(theta, steps, tolerance=1e-12):
    """The drop scene (6 tetrahedra, 4 boxes in a fixed box: closed, gravity conservative, every
    contact inelastic and frictional) at theta, hybrid solver: the largest one-step rise of
    E = K + V in units of eps E_abs (E_abs = K + sum m g |z|: the round-off of evaluating E), and at
    which step."""
    world, bodies = scenes.drop(n_tetrahedra=6, n_boxes=4, seed=11, theta=theta, tolerance=tolerance,
                                max_iterations=20000)
    world.set_solver(method="hybrid")
    eps = np.finfo(float).eps

    def energy():
        kinetic = world.kinetic_energy(bodies)
        return kinetic + _potential(world, bodies), kinetic + abs(_potential(world, bodies))

    previous, _ = energy()
    worst, at = 0.0, -1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        for step in range(steps):
            world.step()
            e, e_abs = energy()
            if (e - previous) / (eps * e_abs) > worst:
                worst, at = (e - previous) / (eps * e_abs), step
            previous = e
    return worst, at


def test_closed_dissipative_system_energy_never_grows_beyond_round_off():
    """Round-off, quantitatively: no step raises E = K + V by more than 16 eps E_abs. At theta = 1
    the scheme's balance is E_i+1 - E_i = r.u_i+1 - |v_i+1 - v_i|^2_M / 2 <= 0 exactly (Signorini-
    Coulomb makes r.u_i+1 <= 0), so only round-off and the solver's residual work (tolerance 1e-12:
    below round-off) remain. 3 000 steps here; benchmarks/stability.py runs 10^5. (theta = 1/2:
    the next test.)"""
    worst, at = _energy_rises(1.0, 3000)
    assert worst <= 16.0, f"step {at}: energy rose by {worst:.3g} eps E_abs"


def _contact_velocities(world, contacts, x_m, velocities, angular_velocities):
    """Local velocities u = H(q_m)^T v (#C by 3: normal, tangent1, tangent2) of the step's contact
    points (World.contacts(): points at q_m) for the body velocities given (#B by 3 each), the
    lever arms taken from the bodies' centres at q_m (x_m, #B by 3); fixed bodies do not move."""
    fixed = np.array([world.is_fixed(b) for b in range(world.num_bodies)])
    a, b, p = contacts["body_a"], contacts["body_b"], contacts["point"]

    def point_velocity(body):
        moving = velocities[body] + np.cross(angular_velocities[body], p - x_m[body])
        return np.where(fixed[body][:, None], 0.0, moving)

    basis = np.stack([contacts["normal"], contacts["tangent1"], contacts["tangent2"]], axis=1)
    return np.einsum("kij,kj->ki", basis, point_velocity(b) - point_velocity(a))


def test_theta_one_half_energy_rises_only_by_the_schemes_contact_work():
    """theta = 1/2 (the default): the same scene's energy does rise above round-off (a box pivoting
    on one vertex: up to 1.9e7 eps E_abs in one step), and the scheme says by how much. With
    M (v_i+1 - v_i) = h F + H r, F gravity, q_i+1 - q_i = h (v_i + v_i+1) / 2, hand algebra gives
    E_i+1 - E_i = r.(u_i + u_i+1) / 2, u = H(q_m)^T v, up to the explicit gyroscopic term and
    the inertia's turn over the step. Computed here independently (numpy, from World.contacts()
    and the velocities before and after each step): (1) the law makes the end-of-step work
    r.u_i+1 <= 0 to round-off; (2) hence every step's rise is at most r.(u_i - u_i+1) / 2 + 16 eps
    E_abs; (3) every rise above round-off is that contact work r.(u_i + u_i+1) / 2 to 10 % (measured:
    6.4 %, the rotational terms); the r.u_i / 2 part is not signed for a persistent contact on a
    rotating body (docs/design.md, Stability stress suite)."""
    theta, eps = 0.5, np.finfo(float).eps
    world, bodies = scenes.drop(n_tetrahedra=6, n_boxes=4, seed=11, theta=theta, tolerance=1e-12,
                                max_iterations=20000)
    world.set_solver(method="hybrid")
    h = world.dt

    def energy():
        kinetic, potential = world.kinetic_energy(bodies), _potential(world, bodies)
        return kinetic + potential, kinetic + abs(potential)

    previous, _ = energy()
    rises = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        for step in range(3000):
            x, v, w = world.positions.copy(), world.velocities.copy(), world.angular_velocities.copy()
            world.step()
            e, e_abs = energy()
            rise, round_off = e - previous, 16 * eps * e_abs
            previous = e
            c = world.contacts()
            if not len(c["gap"]):
                assert rise <= round_off, f"step {step}: free flight rose by {rise:.3g} J"
                continue
            x_m = x + (1 - theta) * h * v
            r = c["impulse"]
            work_i = float(np.sum(r * _contact_velocities(world, c, x_m, v, w)))
            work_end = float(np.sum(r * _contact_velocities(world, c, x_m, world.velocities, world.angular_velocities)))
            assert work_end <= round_off, f"step {step}: r.u_i+1 = {work_end:.3g} J > 0"
            assert rise <= 0.5 * (work_i - work_end) + round_off, f"step {step}"
            if rise > round_off:
                rises += 1
                contact_work = 0.5 * (work_i + work_end)
                assert abs(rise - contact_work) <= 0.1 * rise, f"step {step}: rise {rise:.3g} J, r.(u_i + u_i+1)/2 = {contact_work:.3g} J"
    assert rises > 0  # the scheme's property, measured; were it gone, the round-off test would hold at 1/2 too


@pytest.mark.parametrize("method", ["nlgs", "hybrid"])
def test_pile_of_bodies_from_1_mm_to_10_cm_settles_without_nan(method):
    """24 tetrahedra and boxes with sizes geometric from 1 mm to 10 cm (mass ratios up to 1e6)
    dropped into a fixed box at the defaults (dt 1e-4): every state finite, every body still in the
    box (above the floor, inside the walls), and after 0.5 s the pile has settled: kinetic energy
    below 1e-6 of the potential energy it released. (The hybrid solver failed this, K = 5.5e-4 J,
    until it did at least one sweep per World step: it accepted warm starts with 0 sweeps whose
    error, normalised over the scene, hid light bodies' contacts pushing them: docs/design.md.)"""
    world, bodies, sizes = scenes.size_range_pile(24)
    world.set_solver(method=method)
    v0 = _potential(world, bodies)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        world.step(5000)
    x = world.positions[bodies]
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(world.velocities))
    floor, *walls = range(5)
    half_width = abs(world.positions[walls[0], 0]) - 0.5 * sizes.max()
    assert np.all(x[:, 2] > 0) and np.abs(x[:, :2]).max() < half_width
    assert world.kinetic_energy(bodies) < 1e-6 * (v0 - _potential(world, bodies))


@pytest.mark.parametrize("method", [
    pytest.param("nlgs", marks=pytest.mark.xfail(strict=True, reason=(
        "measured (velocity criterion, polish): a 5 cm box (0.05 kg) landing at 1.3 m/s on a 2.2 mm tetrahedron "
        "(1e-5 kg) sinks 23 % of the small body's size into it at step 1 947: 16 steps reach the 1 000-sweep "
        "limit (error up to 1.4e3, tolerance 1e-4); with 50 000 sweeps nothing sinks (9e-6) but the steps "
        "still do not converge: Gauss-Seidel's rate on a heavy-light-fixed chain is ~1 - m/M (M/m = 5 000); "
        "the hybrid solver is the one for such mass ratios"))),
    pytest.param("hybrid", marks=pytest.mark.xfail(strict=True, reason=(
        "measured (velocity criterion, every step converged, every point on its law to tolerance x V): 4.3 % at "
        "step 2 512, a detection matter: a 2.7 mm tetrahedron spinning at 790 rad/s over an edge of a 3.7 cm one "
        "has a one-point edge-edge contact (MODEL.md §3); its edge's ends, 0.155 and 0.207 mm away at q_m (within "
        "the alert distance, 0.338 mm), are not in it, and one is 0.118 mm deep one step later; dt 5e-5: 1.9 %")))])
def test_pile_of_bodies_from_1_mm_to_10_cm_has_no_deep_penetration(method):
    """The same pile, velocity criterion (tolerance x |g| h bounds each point's velocity error;
    the stick polish with NLGS): no contact ever deeper than 1 % of the smaller body's size
    (tetrahedron edge or box length), at every step of the 0.5 s."""
    world, bodies, sizes = scenes.size_range_pile(24, criterion="velocity", polish=method == "nlgs")
    world.set_solver(method=method)
    size = np.full(world.num_bodies, np.inf)
    size[bodies] = sizes
    worst = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        for _ in range(5000):
            world.step()
            c = world.contacts()
            if len(c["gap"]):
                worst = max(worst, float((-c["gap"] / np.minimum(size[c["body_a"]], size[c["body_b"]])).max()))
    assert worst < 0.01


@pytest.mark.parametrize("method", ["nlgs", "hybrid"])
def test_same_scene_twice_gives_bit_identical_state_hashes(method):
    """§5: the whole mutable state (World.state(): poses, velocities, bond points, warm start,
    clock) hashed after contacts, bond breaking and the solver's work, equal in two runs of one
    scene built twice, with either solver (the core is single-threaded: no thread count enters)."""
    from grainbreak.oedometer import state_hash

    def run():
        world, _ = scenes.drop(n_tetrahedra=4, n_boxes=2, seed=5, dt=1e-3)
        pair_world, _, upper, _, area = scenes.bonded_tetrahedron_pairs([1e3], gravity=(0, 0, -9.81))
        for w in (world, pair_world):
            w.set_solver(method=method, tolerance=1e-8, max_iterations=5000)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
            for n in range(400):
                world.step()
                pair_world.apply_force(upper[0], (0.0, 0.0, 1e3 * area * n / 20.5))
                pair_world.step()
        hashes = (state_hash(world), state_hash(pair_world))
        return hashes, world.solver_stats["contacts"], pair_world.bonds()["intact"].any()

    first, second = run(), run()
    assert first == second
    assert first[1] > 0 and not first[2]  # the bodies have landed, the bond has broken: both are in the hash


def test_hybrid_pile_reruns_bit_identically_under_another_cpu_load():
    """§5 with the hybrid's switch to Newton exercised (the 1 mm - 10 cm pile, 3 000 steps): a rerun
    while another process keeps a core busy gives the same state hash. (The switch weighed Newton
    iterations by their measured time: two runs of this pile differed, deepest penetration 5 % in
    one and 22 % in the other; World steps now decide on counts only.)"""
    import subprocess
    import sys

    from grainbreak.oedometer import state_hash

    def run():
        world, _, _ = scenes.size_range_pile(24)
        world.set_solver(method="hybrid")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
            world.step(3000)
        return state_hash(world)

    quiet = run()
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        loaded = run()
    finally:
        busy.kill()
        busy.wait()
    assert loaded == quiet
