"""Tests of the random polyhedron generator (paper §2), against analytic values."""
import math

import numpy as np
import pytest

from grainbreak import _core
from grainbreak.grains import (half_plane_layouts, hull_vertices, oedometer_grains, polyhedron_points,
                               random_polyhedra, random_polyhedron)


def spheroid_residual(points, r_min, r_max):
    x, y, z = points.T
    return (x ** 2 + y ** 2) / r_min ** 2 + z ** 2 / r_max ** 2 - 1


def assert_hull_supports(points, hull_points):
    """Every point is on the inner side of every face plane of the hull of hull_points."""
    v, t = _core.convex_hull(hull_points, "test")
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    size = np.ptp(points, axis=0).max()
    signed = np.einsum("fj,pfj->pf", n, points[:, None, :] - a[None])
    assert signed.max() <= 1e-12 * size


@pytest.mark.parametrize("n_hp,n_v", [(3, 1), (4, 2), (5, 3), (12, 1), (3, 4)])
def test_vertex_count_and_layout(n_hp, n_v):
    points = polyhedron_points(0.04, 1.5, n_hp, n_v, seed=1)
    assert points.shape == (2 + n_hp * n_v, 3)
    np.testing.assert_array_equal(points[0], [0, 0, 0.02])
    np.testing.assert_array_equal(points[1], [0, 0, -0.02])
    # Each half-plane's points share one azimuth, the azimuths are regularly spaced.
    side = points[2:].reshape(n_hp, n_v, 3)
    azimuth = np.arctan2(side[..., 1], side[..., 0])
    np.testing.assert_allclose(np.ptp(np.unwrap(azimuth, axis=1), axis=1), 0, atol=1e-12)
    steps = np.diff(np.unwrap(azimuth[:, 0]))
    np.testing.assert_allclose(steps, 2 * np.pi / n_hp, atol=1e-12)
    # Polar angles increase within a half-plane and fall in their strata.
    phi = np.arctan2(np.hypot(side[..., 0], side[..., 1]) * 1.5, side[..., 2])  # undo the spheroid's scale
    assert (np.diff(phi, axis=1) > 0).all()
    stratum = np.floor(phi / (np.pi / n_v))
    np.testing.assert_array_equal(stratum, np.broadcast_to(np.arange(n_v), stratum.shape))
    # Spheroid law: every generated point is a hull vertex.
    vertices = random_polyhedron(0.04, 1.5, n_hp, n_v, seed=1)
    np.testing.assert_array_equal(vertices, points)


def test_spheroid_points_are_in_strictly_convex_position():
    r_max, e = 0.5, 2.5
    r_min = r_max / e
    for seed in range(20):
        p = polyhedron_points(1.0, e, 5, 3, seed=seed)
        np.testing.assert_allclose(spheroid_residual(p, r_min, r_max), 0, atol=1e-14)
        # The spheroid's tangent plane at each point leaves all other points strictly inside.
        normal = np.c_[p[:, 0] / r_min ** 2, p[:, 1] / r_min ** 2, p[:, 2] / r_max ** 2]
        gap = np.einsum("ij,ikj->ik", normal, p[None, :, :] - p[:, None, :])
        np.fill_diagonal(gap, -1)
        assert gap.max() < -1e-6
        v = random_polyhedron(1.0, e, 5, 3, seed=seed)
        assert len(v) == 2 + 5 * 3
        assert_hull_supports(p, v)


def test_extents_regular_layout_are_exactly_the_two_dimensions():
    # No jitter, N_v odd: the middle vertex of each half-plane is on the equator at r_min;
    # N_hp even: opposite half-planes, so the width along them is 2 r_min exactly.
    max_size, e = 0.04, 2.0
    r_min = 0.5 * max_size / e
    v = random_polyhedron(max_size, e, 4, 3, seed=7, angle_jitter=0.0)
    assert np.ptp(v[:, 2]) == pytest.approx(max_size, abs=0)
    side = v[2:].reshape(4, 3, 3)
    equator = side[:, 1]
    np.testing.assert_allclose(equator[:, 2], 0, atol=1e-17)
    np.testing.assert_allclose(np.hypot(equator[:, 0], equator[:, 1]), r_min, rtol=1e-15)
    direction = equator[0, :2] / np.linalg.norm(equator[0, :2])
    width = np.ptp(v[:, :2] @ direction)
    assert width == pytest.approx(2 * r_min, rel=1e-14)


@pytest.mark.parametrize("law", ["spheroid", "uniform"])
def test_extents_within_bounds(law):
    max_size, e = 0.04, 1.7
    r_max = 0.5 * max_size
    r_min = r_max / e
    pts = polyhedron_points(max_size, e, 6, 2, n_grains=200, seed=11, radius_law=law)
    dist = np.linalg.norm(pts, axis=2)
    assert dist.min() >= r_min * (1 - 1e-14) and dist.max() <= r_max * (1 + 1e-14)
    assert np.allclose(np.ptp(pts[:, :, 2], axis=1), max_size, rtol=1e-15)
    # Extent along any direction is at most the diameter 2 r_max.
    u = np.random.default_rng(0).normal(size=(50, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    extents = np.ptp(pts @ u.T, axis=1)
    assert extents.max() <= max_size * (1 + 1e-14)
    if law == "spheroid":  # inscribed in the spheroid: horizontal extents at most 2 r_min
        h = u.copy()
        h[:, 2] = 0
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        assert np.ptp(pts @ h.T, axis=1).max() <= 2 * r_min * (1 + 1e-14)


def test_elongation_orients_the_long_axis_vertically():
    for e in (1.0, 2.0, 4.0):
        for seed in range(5):
            v = random_polyhedron(1.0, e, 5, 3, seed=seed)
            vh, th = _core.convex_hull(v, "grain")
            _, _, inertia = _core.mass_properties(vh, th)
            moments, axes = np.linalg.eigh(inertia)
            horizontal_width = 2 * np.hypot(v[:, 0], v[:, 1]).max()
            assert np.ptp(v[:, 2]) / horizontal_width >= e * (1 - 1e-14)
            if e > 1:  # smallest moment of inertia about the vertical axis
                assert abs(axes[2, 0]) > 0.99
    # The literal (uniform) law: elongation pulls the vertices in, mean distance (r_min + r_max)/2.
    p = polyhedron_points(2.0, 3.0, 6, 4, n_grains=500, seed=3, radius_law="uniform")[:, 2:]
    assert np.linalg.norm(p, axis=2).mean() == pytest.approx((1 + 1 / 3) / 2, rel=0.01)


def test_uniform_law_drops_interior_points_only():
    points = polyhedron_points(1.0, 4.0, 6, 4, n_grains=40, seed=5, radius_law="uniform")
    dropped = 0
    for p in points:
        v = hull_vertices(p)
        assert len(v) <= len(p)
        # v is a subset of p in order, and the hull of v contains all of p.
        kept = (p[:, None] == v[None]).all(axis=2).any(axis=1)
        np.testing.assert_array_equal(p[kept], v)
        assert_hull_supports(p, v)
        dropped += len(p) - len(v)
    assert dropped > 0


def test_octahedron_volume():
    # N_hp = 4, N_v = 1, no jitter, e = 1: the regular octahedron of radius r, volume 4/3 r^3.
    v = random_polyhedron(2.0, 1.0, 4, 1, seed=0, angle_jitter=0.0)
    vh, th = _core.convex_hull(v, "octahedron")
    volume, centroid, inertia = _core.mass_properties(vh, th)
    assert volume == pytest.approx(4 / 3, rel=1e-14)
    np.testing.assert_allclose(centroid, 0, atol=1e-15)
    # Octahedron |x|+|y|+|z| <= 1: integral of x^2 is 2/15, so I = 2 * 2/15 on the diagonal.
    np.testing.assert_allclose(inertia, 4 / 15 * np.eye(3), atol=1e-14)


def test_reproducible_from_seed():
    a = random_polyhedron(0.04, 1.3, 4, 3, seed=42)
    b = random_polyhedron(0.04, 1.3, 4, 3, seed=42)
    c = random_polyhedron(0.04, 1.3, 4, 3, seed=43)
    np.testing.assert_array_equal(a, b)
    assert a.shape == c.shape and not np.allclose(a, c)
    g1, g2 = np.random.default_rng(9), np.random.default_rng(9)
    np.testing.assert_array_equal(random_polyhedron(0.04, seed=g1), random_polyhedron(0.04, seed=g2))
    # A generator advances: two draws from it differ.
    assert not np.allclose(random_polyhedron(0.04, seed=g1), random_polyhedron(0.04, seed=g1))
    batch = random_polyhedra(30, 0.04, 1.3, 4, 3, seed=42)
    again = random_polyhedra(30, 0.04, 1.3, 4, 3, seed=42)
    for x, y in zip(batch, again):
        np.testing.assert_array_equal(x, y)
    assert len({x.tobytes() for x in batch}) == 30


def test_batch_matches_points():
    pts = polyhedron_points(0.04, 1.0, 3, 2, n_grains=7, seed=2)
    assert pts.shape == (7, 8, 3)
    for p, v in zip(pts, random_polyhedra(7, 0.04, 1.0, 3, 2, seed=2)):
        np.testing.assert_array_equal(p, v)
    assert polyhedron_points(0.04, n_grains=0, seed=1).shape == (0, 10, 3)


@pytest.mark.parametrize("kwargs,name", [
    (dict(max_size=0.0), "max_size"), (dict(max_size=-1.0), "max_size"), (dict(max_size=math.inf), "max_size"),
    (dict(max_size=math.nan), "max_size"), (dict(max_size="4cm"), "max_size"),
    (dict(elongation=0.99), "elongation"), (dict(elongation=math.nan), "elongation"),
    (dict(elongation=math.inf), "elongation"),
    (dict(n_half_planes=2), "n_half_planes"), (dict(n_half_planes=3.0), "n_half_planes"),
    (dict(n_half_planes=True), "n_half_planes"),
    (dict(n_per_half_plane=0), "n_per_half_plane"), (dict(n_per_half_plane=1.5), "n_per_half_plane"),
    (dict(radius_law="normal"), "radius_law"), (dict(angle_jitter=1.5), "angle_jitter"),
    (dict(angle_jitter=math.nan), "angle_jitter"),
])
def test_bad_parameters_name_the_parameter(kwargs, name):
    settings = dict(max_size=0.04, elongation=1.0, n_half_planes=4, n_per_half_plane=2) | kwargs
    with pytest.raises(ValueError, match=name):
        random_polyhedron(**settings)
    with pytest.raises(ValueError, match=name):
        polyhedron_points(**settings, n_grains=3)


def test_bad_counts():
    with pytest.raises(ValueError, match="n_grains"):
        polyhedron_points(0.04, n_grains=-1)
    with pytest.raises(ValueError, match="n_grains"):
        random_polyhedra(2.5, 0.04)
    with pytest.raises(ValueError, match="vertex_range"):
        oedometer_grains(3, vertex_range=(9, 8))
    with pytest.raises(ValueError, match="vertex_range"):
        oedometer_grains(3, vertex_range=(4, 8))
    with pytest.raises(ValueError, match="n_vertices"):
        half_plane_layouts(4)


def test_half_plane_layouts():
    assert half_plane_layouts(14) == [(3, 4), (4, 3), (6, 2), (12, 1)]
    assert half_plane_layouts(13) == [(11, 1)]
    assert half_plane_layouts(8) == [(3, 2), (6, 1)]
    for n in range(5, 40):
        assert all(2 + a * b == n and a >= 3 and b >= 1 for a, b in half_plane_layouts(n))


def test_oedometer_population():
    grains = oedometer_grains(300, seed=4)
    counts = np.array([len(v) for v in grains])
    assert counts.min() == 8 and counts.max() == 14 and len(set(counts)) == 7
    for v in grains:
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 0.02, rtol=1e-15)  # e = 1: on the sphere
        assert np.ptp(v[:, 2]) == pytest.approx(0.04, rel=1e-15)
    again = oedometer_grains(300, seed=4)
    assert all(np.array_equal(a, b) for a, b in zip(grains, again))
