"""Single-grain crushing (paper §3): the breakage force under a growing plate load."""
import numpy as np
import pytest

from grainbreak import crushing, scenes


@pytest.fixture(scope="module")
def mesh():
    return scenes.impact_grain_mesh()


def crush(mesh, cohesion, **kwargs):
    world, grain, top = scenes.grain_crushing(cohesion, mesh=mesh, **kwargs)
    rate = crushing.default_load_rate(world, grain, cohesion)
    return crushing.breakage_force(world, grain, top, rate)


def test_breakage_force_scales_with_cohesion_without_gravity(mesh):
    """Under the motion breaking rule (the status rule breaks these grains path-dependently, see
    docs/design.md, Bonds): rigid subgrains and bonds, no gravity, a load rate proportional to the
    cohesion: the equations are homogeneous of degree 1 in (cohesion, forces, velocities) except through the
    geometry the motions change, so the collapse load of a grain is proportional to its cohesion.
    (Measured over 1e4..1e7 Pa: ratios 10.03-10.07 per decade. The first, precursor point breaks
    are not: they come where NLGS's hyperstatic impulses happen to saturate, which depends on its
    round-off path.)"""
    low = crush(mesh, 1e5, gravity=(0.0, 0.0, 0.0), breaking="motion")
    high = crush(mesh, 1e6, gravity=(0.0, 0.0, 0.0), breaking="motion")
    for r in (low, high):
        assert r["collapsed"] and r["fragments"] > 1 and r["unconverged"] == 0
    assert high["force"] / low["force"] == pytest.approx(10.0, rel=0.05)


def test_grain_holds_its_load_until_it_breaks(mesh):
    """Before breaking, the quasi-static plate reaction equals the applied load (plus the plate's
    weight); the grain breaks somewhere between a tenth and ten times cohesion x d^2."""
    world, grain, top = scenes.grain_crushing(1e5, mesh=mesh)
    rate = crushing.default_load_rate(world, grain, 1e5)
    result = crushing.breakage_force(world, grain, top, rate)
    plate_weight = world.masses[top] * 9.81
    assert result["force"] == pytest.approx(result["load"] + plate_weight, rel=0.05)
    d2 = np.max(np.ptp(mesh.points, axis=0)) ** 2
    assert 0.1 * 1e5 * d2 < result["force"] < 10 * 1e5 * d2
    assert result["broken"] > 0


def test_bad_load_rate_is_named():
    world, grain, top = scenes.grain_crushing(1e5)
    with pytest.raises(ValueError, match="load_rate"):
        crushing.breakage_force(world, grain, top, 0.0)


def test_a_grain_that_does_not_collapse_has_no_breakage_force(mesh):
    """Stopped before collapse (here by max_steps), the result says so: no breakage force."""
    world, grain, top = scenes.grain_crushing(1e5, mesh=mesh)
    r = crushing.breakage_force(world, grain, top, 1.0, max_steps=50)  # 1 N/s: far from breaking
    assert not r["collapsed"] and np.isnan(r["force"]) and r["peak"] > 0 and r["broken"] == 0
