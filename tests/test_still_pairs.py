"""Reuse of a still pair's narrow phase and rows (cpp/grainbreak/still_pairs.cpp), and the stick
polish's rest warm-started from the last step (stick_polish.cpp): both exact shortcuts, checked
against the same runs without them (docs/design.md, Stillness)."""
import numpy as np
import pytest

import grainbreak
from grainbreak import scenes


def _state_arrays(world):
    c = world.contacts()
    return [world.positions, world.orientations, world.velocities, world.angular_velocities,
            c["impulse"], c["gap"], c["point"], c["status"]]


def _mixed_scene(reuse):
    """A pyramid of 6 boxes (base 3) brought to rest by the polish, and a box dropped on it from
    0.1 m above (it lands after ~140 steps and shakes the pyramid), velocity criterion."""
    world, boxes = scenes.box_pyramid(3, size=0.1, criterion="velocity", polish=True)
    dropped = world.add_box((0.02, 0.01, 0.45), (0.05, 0.05, 0.05), density=1000.0)
    world.reuse_still_pairs = reuse
    return world, boxes, dropped


def test_a_run_reusing_still_pairs_equals_one_without_bit_for_bit():
    """300 steps of the mixed scene with and without reuse: every position, orientation, velocity,
    contact impulse, gap, point and status equal bit for bit at every 10th step, while the run with
    reuse reused the still pyramid's pairs before the landing and none of the falling box's."""
    runs = [_mixed_scene(reuse) for reuse in (False, True)]
    reused, with_dropped = [], []
    for step in range(1, 301):
        for world, _, _ in runs:
            world.step()
        assert runs[0][0].solver_stats["pairs_reused"] == 0
        reused.append(runs[1][0].solver_stats["pairs_reused"])
        with_dropped.append(runs[1][0].solver_stats["pairs_tested"])
        if step % 10 == 0:
            for x, y in zip(_state_arrays(runs[0][0]), _state_arrays(runs[1][0])):
                assert np.array_equal(x, y)
    world, boxes, dropped = runs[1]
    assert np.abs(runs[1][0].velocities[dropped]).max() < 1.0  # it landed
    assert sum(r > 0 for r in reused[:100]) >= 90  # the pyramid at rest, its pairs reused
    assert max(r - t for r, t in zip(reused, with_dropped)) <= 0


def test_rest_warm_started_from_the_last_step_equals_a_fresh_solve():
    """A box stack at rest: its next step's rest from the last step's y needs no factorisation;
    the same step in a World restored from the same state (no warm y, a fresh Newton solve from
    y = 0 with its own factorisations) gives the same impulses to 1e-9 of the weight's and the
    same (zero) velocities and poses."""
    world, boxes = scenes.box_stack(5, criterion="velocity", polish=True)
    world.step(20)
    state = world.state()
    fresh, _ = scenes.box_stack(5, criterion="velocity", polish=True)
    fresh.restore(state)
    world.step()
    fresh.step()
    assert world.solver_stats["factorizations"] == 0 and world.solver_stats["polishes"] == 1
    assert fresh.solver_stats["factorizations"] > 0 and fresh.solver_stats["polishes"] == 1
    weight = world.masses[boxes].sum() * 9.81 * world.dt
    assert np.abs(world.contacts()["impulse"] - fresh.contacts()["impulse"]).max() < 1e-9 * weight
    for x, y in zip(_state_arrays(world)[:4], _state_arrays(fresh)[:4]):
        assert np.array_equal(x, y)
