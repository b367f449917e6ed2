"""The stick polish (cpp/grainbreak/stick_polish.cpp): one sparse solve that brings bodies locked by
their closed contacts to rest, kept only where it lowers the step's error (docs/design.md)."""
import numpy as np
import pytest

import grainbreak
from grainbreak import scenes


def test_tower_of_20_boxes_stays_within_1e_6_of_a_size_over_1e4_steps_at_one_sweep_per_step():
    """Issue 11 §4's tower at the World's defaults: 20 cubes of 0.1 m at dt 1e-3, velocity criterion
    at 1e-4 with the polish: no box moves by more than 1e-6 of its size in 10^4 steps, every step
    converged, and a step of the standing tower verifies in one sweep. (With Siconos' criterion and
    no polish, the defaults before, it drifts by 1.5e-4 of a size at 456 sweeps per step:
    benchmarks/stability.py.)"""
    size, steps = 0.1, 10_000
    world, boxes = scenes.box_stack(20, size=size)
    x0 = world.positions[boxes].copy()
    sweeps = polished = 0
    for _ in range(steps):
        world.step()
        s = world.solver_stats
        assert s["converged"]
        sweeps += s["iterations"]
        polished += s["polishes"]
    drift = np.linalg.norm(world.positions[boxes] - x0, axis=1).max() / size
    assert drift < 1e-6
    assert sweeps <= 1.01 * steps
    assert polished >= 1


def test_box_at_rest_is_brought_to_rest_in_its_first_step_with_its_weight_on_the_floor():
    """A cube resting on a fixed floor from a cold start, at the World's defaults (velocity
    criterion, polish on): one sweep and one polish bring it to rest (|v|, |w| at round-off), and
    the floor carries m g exactly (its impulse m g h, hand value)."""
    dt, g = 1e-3, 9.81
    world = grainbreak.World(dt, gravity=(0, 0, -g), friction=0.5)
    world.add_box((0, 0, -0.05), (1.0, 1.0, 0.05), fixed=True)
    box = world.add_box((0, 0, 0.05), (0.05, 0.05, 0.05), density=1000.0)
    world.step()
    s = world.solver_stats
    assert s["iterations"] == 1 and s["polishes"] == 1 and s["converged"]
    assert np.abs(world.velocities[box]).max() < 1e-15
    assert np.abs(world.angular_velocities[box]).max() < 1e-13
    impulses = world.contacts()["impulse"]
    assert impulses[:, 0].sum() == pytest.approx(world.masses[box] * g * dt, rel=1e-12)
    assert np.abs(impulses[:, 1:].sum(axis=0)).max() < 1e-15


@pytest.mark.parametrize("ratio", [0.5, 1.5])
def test_polish_never_holds_a_box_that_the_slope_makes_slide(ratio):
    """A box on a slope of 25 degrees with mu = ratio x tan(theta), polish on: with mu < tan(theta)
    it still slides with a = g (sin theta - mu cos theta) (Coulomb, hand value: the polish's rest
    would violate the cone and is not kept); with mu > tan(theta) it stays put to round-off."""
    theta, g, dt, steps = np.radians(25.0), 9.81, 1e-3, 200
    mu = ratio * np.tan(theta)
    world = grainbreak.World(dt, gravity=(g * np.sin(theta), 0.0, -g * np.cos(theta)), friction=mu,
                             tolerance=1e-10, max_iterations=20000, criterion="velocity", polish=True)
    world.add_box((0, 0, -0.05), (5.0, 5.0, 0.05), fixed=True)
    box = world.add_box((0, 0, 0.05), (0.05, 0.05, 0.05), density=1000.0)
    x0 = world.positions[box].copy()
    world.step(steps)
    moved, t = world.positions[box] - x0, steps * dt
    if ratio < 1:
        a = g * (np.sin(theta) - mu * np.cos(theta))
        assert world.velocities[box][0] == pytest.approx(a * t, rel=1e-8)
        assert moved[0] == pytest.approx(0.5 * a * t * t, rel=1e-8)
    else:
        assert np.abs(moved).max() < 1e-12
        assert np.abs(world.velocities[box]).max() < 1e-12
