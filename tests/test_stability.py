"""Stability stress scenes (issue 11 §4), each with a physical pass criterion."""
import numpy as np
import pytest

import grainbreak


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


@pytest.mark.parametrize("mass_ratio, method", [
    (1e3, "hybrid"), (1e-3, "hybrid"), (1e-3, "nlgs"),
    pytest.param(1e3, "nlgs", marks=pytest.mark.xfail(strict=True, reason=(
        "measured: plain NLGS stalls on the heavy plate at step 1 (error 2e-4 after 20 000 sweeps, "
        "tolerance 1e-8); the hybrid solver converges")))])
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
