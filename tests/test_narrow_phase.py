"""Narrow phase: analytic contact manifolds, symmetry, rigid-motion invariance, fuzz against CGAL."""
import itertools

import numpy as np
import pytest

from grainbreak import _core

S2 = np.sqrt(2.0)
IDENTITY = np.array([1.0, 0, 0, 0])


def box(a=1.0, b=1.0, c=1.0):
    return np.array([[x, y, z] for x in (-a / 2, a / 2) for y in (-b / 2, b / 2) for z in (-c / 2, c / 2)])


def spike(height=1.0, radius=0.4):
    """Tetrahedron with its apex at the origin pointing down (-z), base triangle at z = height."""
    angles = 2 * np.pi * np.arange(3) / 3 + 0.3
    base = np.c_[radius * np.cos(angles), radius * np.sin(angles), np.full(3, height)]
    return np.vstack([[0, 0, 0], base])


def quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


def quat_mul(p, q):
    w1, v1 = p[0], p[1:]
    w2, v2 = q[0], q[1:]
    return np.r_[w1 * w2 - v1 @ v2, w1 * v2 + w2 * v1 + np.cross(v1, v2)]


def rotation(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def random_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def world(vertices, position, q):
    return vertices @ rotation(q).T + position


def collide(va, xa, qa, vb, xb, qb, alert):
    return _core.collide(va, np.asarray(xa, float), np.asarray(qa, float), vb, np.asarray(xb, float),
                         np.asarray(qb, float), alert)


def sorted_points(m):
    order = np.lexsort(np.round(m["points"], 9).T[::-1])
    return m["points"][order], m["gaps"][order]


def assert_points(m, expected_points, expected_gaps, atol=1e-12):
    """The manifold's points equal the expected ones as a set (any order)."""
    expected_points = np.asarray(expected_points, float)
    assert len(m["points"]) == len(expected_points)
    remaining = list(range(len(expected_points)))
    for p, g in zip(m["points"], m["gaps"]):
        d = [np.linalg.norm(p - expected_points[i]) for i in remaining]
        k = int(np.argmin(d))
        assert d[k] < atol, f"point {p} not expected (closest {expected_points[remaining[k]]})"
        assert g == pytest.approx(np.broadcast_to(expected_gaps, len(expected_points))[remaining[k]], abs=atol)
        remaining.pop(k)


def assert_valid(m, alert):
    assert np.linalg.norm(m["normal"]) == pytest.approx(1, abs=1e-14)
    assert 1 <= len(m["points"]) <= 4
    assert np.all(m["gaps"] <= alert)
    assert len(set(m["feature_ids"].tolist())) == len(m["feature_ids"])


# ---------------------------------------------------------------- analytic cases
# Each case: (A vertices, pose, B vertices, pose, alert) and the expected manifold.
DELTA = 0.01
Q45Y = quat([0, 1, 0], np.pi / 4)
Q45X = quat([1, 0, 0], np.pi / 4)
Q45Z = quat([0, 0, 1], np.pi / 4)


def case_face_face():
    pts = [[x, y, 0.5 - DELTA / 2] for x in (-0.5, 0.5) for y in (-0.5, 0.5)]
    return (box(), [0, 0, 0], IDENTITY, box(), [0, 0, 1 - DELTA], IDENTITY, 0.05), ([0, 0, 1], pts, -DELTA, 1.0)


def case_shifted_face_face():
    pts = [[x, y, 0.5 - DELTA / 2] for x in (-0.2, 0.5) for y in (-0.5, 0.3)]
    return (box(), [0, 0, 0], IDENTITY, box(), [0.3, -0.2, 1 - DELTA], IDENTITY, 0.05), ([0, 0, 1], pts, -DELTA, 0.7 * 0.8)


def case_small_box_on_plate():
    # A small box on a large plate: its 4 bottom corners, area of its face.
    pts = [[0.3 + x, 0.1 + y, 0.05 - DELTA / 2] for x in (-0.1, 0.1) for y in (-0.15, 0.15)]
    return ((box(4, 3, 0.1), [0, 0, 0], IDENTITY, box(0.2, 0.3, 0.4), [0.3, 0.1, 0.25 - DELTA], IDENTITY, 0.05),
            ([0, 0, 1], pts, -DELTA, 0.2 * 0.3))


def case_separated_face_face():
    g = 0.03
    pts = [[x, y, 0.5 + g / 2] for x in (-0.2, 0.5) for y in (-0.5, 0.3)]
    return (box(), [0, 0, 0], IDENTITY, box(), [0.3, -0.2, 1 + g], IDENTITY, 0.05), ([0, 0, 1], pts, g, 0.7 * 0.8)


def case_edge_face():
    # Box rotated 45 degrees about y: its bottom edge (along y) lies on A's top face.
    pts = [[0.1, y, 0.5 - DELTA / 2] for y in (-0.5, 0.5)]
    return ((box(2, 2, 1), [0, 0, 0], IDENTITY, box(), [0.1, 0, 0.5 - DELTA + S2 / 2], Q45Y, 0.05),
            ([0, 0, 1], pts, -DELTA, 0.0))


def case_vertex_face():
    return ((box(), [0, 0, 0], IDENTITY, spike(), [0.2, -0.1, 0.5 - DELTA], IDENTITY, 0.05),
            ([0, 0, 1], [[0.2, -0.1, 0.5 - DELTA / 2]], -DELTA, 0.0))


def case_parallel_edges_separated():
    # Two boxes rotated 45 degrees about y: A's top edge and B's bottom edge, both along y.
    g = 0.02
    top = S2 / 2
    pts = [[0, y, top + g / 2] for y in (-0.2, 0.5)]
    return ((box(), [0, 0, 0], Q45Y, box(), [0, 0.3, 2 * top + g], Q45Y, 0.05), ([0, 0, 1], pts, g, 0.0))


def case_crossed_edges():
    # A's top edge along y, B's bottom edge along x: they cross above the origin.
    top = S2 / 2
    return ((box(), [0, 0, 0], Q45Y, box(), [0, 0, 2 * top - DELTA], Q45X, 0.05),
            ([0, 0, 1], [[0, 0, top - DELTA / 2]], -DELTA, 0.0))


def case_crossed_edges_separated():
    top = S2 / 2
    g = 0.02
    return ((box(), [0, 0, 0], Q45Y, box(), [0.1, -0.2, 2 * top + g], Q45X, 0.05),
            ([0, 0, 1], [[0, -0.2, top + g / 2]], g, 0.0))


def case_vertex_edge():
    # The spike's apex above A's top edge (along y).
    top = S2 / 2
    g = 0.02
    return ((box(), [0, 0, 0], Q45Y, spike(), [0, 0.1, top + g], IDENTITY, 0.05),
            ([0, 0, 1], [[0, 0.1, top + g / 2]], g, 0.0))


def case_vertex_vertex():
    # Two apexes facing each other along a tilted line u.
    g = 0.02
    u = np.array([0.1, 0.05, 1.0])
    u /= np.linalg.norm(u)
    up = quat([1, 0, 0], np.pi)  # apex pointing up, at the origin
    return ((spike(), [0, 0, 0], up, spike(), g * u, IDENTITY, 0.05), (u, [g * u / 2], g, 0.0))


CASES = {
    "face_face": case_face_face,
    "shifted_face_face": case_shifted_face_face,
    "small_box_on_plate": case_small_box_on_plate,
    "separated_face_face": case_separated_face_face,
    "edge_face": case_edge_face,
    "vertex_face": case_vertex_face,
    "parallel_edges_separated": case_parallel_edges_separated,
    "crossed_edges": case_crossed_edges,
    "crossed_edges_separated": case_crossed_edges_separated,
    "vertex_edge": case_vertex_edge,
    "vertex_vertex": case_vertex_vertex,
}


@pytest.mark.parametrize("name", CASES)
def test_analytic_manifold(name):
    args, (normal, points, gaps, area) = CASES[name]()
    m = collide(*args)
    assert m is not None
    assert_valid(m, args[-1])
    assert np.allclose(m["normal"], normal, atol=1e-12)
    assert_points(m, points, gaps)
    assert m["area"] == pytest.approx(area, abs=1e-12)


@pytest.mark.parametrize("name", CASES)
def test_swapping_bodies_negates_the_normal_only(name):
    args, _ = CASES[name]()
    va, xa, qa, vb, xb, qb, alert = args
    m = collide(*args)
    s = collide(vb, xb, qb, va, xa, qa, alert)
    assert np.allclose(s["normal"], -m["normal"], atol=1e-12)
    pm, gm = sorted_points(m)
    ps, gs = sorted_points(s)
    assert np.allclose(pm, ps, atol=1e-12) and np.allclose(gm, gs, atol=1e-12)
    assert s["area"] == pytest.approx(m["area"], abs=1e-12)


@pytest.mark.parametrize("name", CASES)
def test_rigid_motion_moves_the_manifold(name):
    args, _ = CASES[name]()
    va, xa, qa, vb, xb, qb, alert = args
    m = collide(*args)
    rng = np.random.default_rng(abs(hash(name)) % 1000)
    for _ in range(5):
        q = random_quat(rng)
        R = rotation(q)
        c = rng.normal(size=3) * 3
        moved = collide(va, R @ np.asarray(xa, float) + c, quat_mul(q, qa), vb, R @ np.asarray(xb, float) + c,
                        quat_mul(q, qb), alert)
        assert np.allclose(moved["normal"], R @ m["normal"], atol=1e-12)
        # Same feature ids, each with its point moved rigidly and its gap unchanged.
        assert sorted(moved["feature_ids"].tolist()) == sorted(m["feature_ids"].tolist())
        order_m, order_moved = np.argsort(m["feature_ids"]), np.argsort(moved["feature_ids"])
        assert np.allclose(moved["points"][order_moved], m["points"][order_m] @ R.T + c, atol=1e-12)
        assert np.allclose(moved["gaps"][order_moved], m["gaps"][order_m], atol=1e-12)
        assert moved["area"] == pytest.approx(m["area"], abs=1e-12)


def test_farther_than_alert_gives_no_contact():
    assert collide(box(), [0, 0, 0], IDENTITY, box(), [0.3, -0.2, 1.06], IDENTITY, 0.05) is None
    top = S2 / 2
    # Vertex-vertex at distance 0.06 > alert although every SAT axis separates by less.
    u = np.array([0.1, 0.05, 1.0]) / np.linalg.norm([0.1, 0.05, 1.0])
    assert collide(spike(), [0, 0, 0], quat([1, 0, 0], np.pi), spike(), 0.06 * u, IDENTITY, 0.05) is None
    assert collide(box(), [0, 0, 0], Q45Y, box(), [0, 0.3, 2 * top + 0.051], Q45Y, 0.05) is None
    assert collide(box(), [0, 0, 0], Q45Y, box(), [0, 0.3, 2 * top + 0.049], Q45Y, 0.05) is not None


def test_octagon_overlap_is_reduced_to_four_points_keeping_its_extent():
    # A square face under the same square rotated 45 degrees: a regular octagon of area 2(sqrt2 - 1).
    m = collide(box(), [0, 0, 0], IDENTITY, box(), [0, 0, 1 - DELTA], Q45Z, 0.05)
    assert_valid(m, 0.05)
    assert np.allclose(m["normal"], [0, 0, 1], atol=1e-12)
    assert m["area"] == pytest.approx(2 * (S2 - 1), rel=1e-12)
    assert np.allclose(m["gaps"], -DELTA, atol=1e-12)
    r = 0.5 / np.cos(np.pi / 8)  # circumradius of the octagon
    octagon = [[r * np.cos(a), r * np.sin(a), 0.5 - DELTA / 2] for a in np.pi / 8 + np.arange(8) * np.pi / 4]
    for p in m["points"]:
        assert min(np.linalg.norm(p - o) for o in octagon) < 1e-12
    # Extent kept: the diameter is among the points, and the quadrilateral has the largest area.
    P = m["points"][:, :2]
    assert max(np.linalg.norm(p - q) for p, q in itertools.combinations(P, 2)) == pytest.approx(2 * r, rel=1e-12)

    def hull_area(Q):
        c = Q.mean(0)
        Q = Q[np.argsort(np.arctan2(*(Q - c).T[::-1]))]
        Qn = np.roll(Q, -1, axis=0)
        return 0.5 * abs((Q[:, 0] * Qn[:, 1] - Q[:, 1] * Qn[:, 0]).sum())

    best = max(hull_area(np.array(o)[:, :2]) for o in itertools.combinations(octagon, 4))
    assert hull_area(P) == pytest.approx(best, rel=1e-12)


def test_parallel_edges_touching_and_penetrating():
    top = S2 / 2
    # Exactly touching: 2 points, normal perpendicular to both edges (along y).
    m = collide(box(), [0, 0, 0], Q45Y, box(), [0, 0.3, 2 * top], Q45Y, 0.05)
    assert_valid(m, 0.05)
    assert abs(m["normal"][1]) < 1e-12 and m["normal"][2] > 0
    assert np.allclose(m["gaps"], 0, atol=1e-12)
    assert np.allclose(sorted(m["points"][:, 1]), [-0.2, 0.5], atol=1e-12)
    assert np.allclose(m["points"][:, [0, 2]], [0, top], atol=1e-12)
    # Penetrating by 0.01 vertically: the minimum penetration is along a face normal, 0.01/sqrt2,
    # over a strip of width 0.01/sqrt2 and length 0.7.
    m = collide(box(), [0, 0, 0], Q45Y, box(), [0, 0.3, 2 * top - 0.01], Q45Y, 0.05)
    assert_valid(m, 0.05)
    assert np.allclose(np.abs(m["normal"]), [1 / S2, 0, 1 / S2], atol=1e-12) and m["normal"][2] > 0
    assert np.allclose(m["gaps"], -0.01 / S2, atol=1e-12)
    assert m["area"] == pytest.approx(0.7 * 0.01 / S2, rel=1e-9)


def test_tilted_box_keeps_only_points_within_alert():
    # A box tilted by a small angle about y on a plate: the low edge penetrates, the high edge
    # is at 1 * sin(angle) above; alert decides whether it is kept.
    angle = 0.02
    low = 0.002
    q = quat([0, 1, 0], angle)
    R = rotation(q)
    # B's bottom face spans sin(angle) in height; its lowest edge is placed at z = 0.5 - low.
    vb = box() @ R.T
    zb = 0.5 - low - vb[:, 2].min()
    for alert, count in ((0.01, 2), (0.05, 4)):
        m = collide(box(4, 4, 1), [0, 0, 0], IDENTITY, box(), [0, 0, zb], q, alert)
        assert_valid(m, alert)
        assert np.allclose(m["normal"], [0, 0, 1], atol=1e-12)
        assert len(m["points"]) == count
        assert m["gaps"].min() == pytest.approx(-low, abs=1e-12)
        if count == 4:
            assert sorted(m["gaps"])[-1] == pytest.approx(np.sin(angle) - low, abs=1e-12)
            assert m["area"] == pytest.approx(np.cos(angle), rel=1e-12)
        else:
            assert m["area"] == 0


def test_feature_ids_are_stable_under_small_motion():
    base = collide(box(), [0, 0, 0], IDENTITY, box(), [0.3, -0.2, 1 - DELTA], IDENTITY, 0.05)
    moved = collide(box(), [0, 0, 0], IDENTITY, box(), [0.3001, -0.2002, 1 - DELTA + 1e-4], quat([1, 1, 0], 1e-4), 0.05)
    assert sorted(base["feature_ids"].tolist()) == sorted(moved["feature_ids"].tolist())


# ---------------------------------------------------------------- fuzz against CGAL
def triangle_normals_and_edges(points):
    """Facet normals and edge vectors of the (CGAL) hull of a world point set."""
    V, T = _core.convex_hull(points)
    N = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    E = np.vstack([V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 1]], V[T[:, 0]] - V[T[:, 2]]])
    return N / np.linalg.norm(N, axis=1)[:, None], E


def minimum_penetration_depth(WA, WB):
    """min over directions u of max_A u.a - min_B u.b, over all facet normals and edge cross products."""
    NA, EA = triangle_normals_and_edges(WA)
    NB, EB = triangle_normals_and_edges(WB)
    C = np.cross(EA[:, None, :], EB[None, :, :]).reshape(-1, 3)
    length = np.linalg.norm(C, axis=1)
    C = C[length > 1e-9 * length.max()] / length[length > 1e-9 * length.max()][:, None]
    U = np.vstack([NA, NB, C])
    U = np.vstack([U, -U])
    return np.min((WA @ U.T).max(0) - (WB @ U.T).min(0))


def random_hulls_and_orientations(rng):
    va = rng.normal(size=(rng.integers(4, 15), 3)) * rng.uniform(0.5, 1.5, size=3)
    vb = rng.normal(size=(rng.integers(4, 15), 3)) * rng.uniform(0.5, 1.5, size=3)
    return va, vb, random_quat(rng), random_quat(rng), rng.normal(size=3)


def random_pair_along_closest_direction(rng):
    """Random hulls of 4-14 points and poses, B moved along the exact (CGAL) closest direction to
    distance delta (delta < 0: overlapping by about -delta). Mostly vertex-vertex closest pairs."""
    while True:
        va, vb, qa, qb, xa = random_hulls_and_orientations(rng)
        u = rng.normal(size=3)
        xb = xa + 4 * u / np.linalg.norm(u)
        D, pa, pb = _core.reference_distance(world(va, xa, qa), world(vb, xb, qb))
        if D > 0.1:
            break
    delta = rng.uniform(-0.05, 0.07)
    xb = xb - (D - delta) * (pb - pa) / D
    return va, xa, qa, vb, xb, qb


def random_pair_approaching(rng):
    """Random hulls and poses, B brought along a random direction until it touches A (bisection
    on the CGAL distance), then backed off by delta (delta < 0: pushed in). Mostly vertex-face and
    edge-edge first contacts."""
    while True:
        va, vb, qa, qb, xa = random_hulls_and_orientations(rng)
        WA = world(va, xa, qa)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        centre = xa + 0.2 * rng.normal(size=3)
        if _core.reference_distance(WA, world(vb, centre, qb))[0] == 0:
            break
    inside, outside = 0.0, 5.0
    for _ in range(30):
        mid = 0.5 * (inside + outside)
        if _core.reference_distance(WA, world(vb, centre - mid * u, qb))[0] > 0:
            outside = mid
        else:
            inside = mid
    xb = centre - (outside + rng.uniform(-0.05, 0.07)) * u
    return va, xa, qa, vb, xb, qb


def distance_to_hull(point, vertices):
    return _core.reference_distance(point[None, :], vertices)[0]


def distance_to_surface(point, vertices):
    """Distance from a point to the boundary of the hull of vertices (CGAL hull and distance)."""
    outside = distance_to_hull(point, vertices)
    if outside > 0:
        return outside
    V, T = _core.convex_hull(vertices)
    N = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    N /= np.linalg.norm(N, axis=1)[:, None]
    return np.min(np.einsum("ij,ij->i", N, V[T[:, 0]]) - N @ point)


def test_fuzz_against_cgal():
    rng = np.random.default_rng(20240611)
    alert = 0.05
    counts = {"beyond_alert": 0, "separated": 0, "overlapping": 0, "midway_outside_intersection": 0}
    for trial in range(400):
        generate = random_pair_approaching if trial % 2 else random_pair_along_closest_direction
        va, xa, qa, vb, xb, qb = generate(rng)
        WA, WB = world(va, xa, qa), world(vb, xb, qb)
        size = max(np.ptp(WA, axis=0).max(), np.ptp(WB, axis=0).max())
        tol = 1e-9 * size
        m = collide(va, xa, qa, vb, xb, qb, alert)
        D, pa, pb = _core.reference_distance(WA, WB)
        where = f"trial {trial}: CGAL distance {D}"
        if D > tol:
            # Separated: no contact beyond alert, else the exact distance along the exact direction.
            if D > alert + tol:
                assert m is None, where
                counts["beyond_alert"] += 1
                continue
            if D < alert - tol:
                assert m is not None, where
            if m is None:
                continue
            counts["separated"] += 1
            assert m["gaps"].min() == pytest.approx(D, abs=tol), where
            assert np.allclose(m["normal"], (pb - pa) / D, atol=1e-12 * size / D + 1e-12), where
        else:
            # Overlapping: the depth is the exact penetration along our normal, and that normal is
            # a minimum-penetration direction (within the documented bias favouring faces).
            assert m is not None, where
            counts["overlapping"] += 1
            n = m["normal"]
            depth = (WA @ n).max() - (WB @ n).min()
            assert -m["gaps"].min() == pytest.approx(depth, abs=tol), where
            # The bias is 1e-6 of the smaller body-frame bounding-box diagonal.
            bias = 1e-6 * min(np.linalg.norm(np.ptp(va, axis=0)), np.linalg.norm(np.ptp(vb, axis=0)))
            assert depth <= minimum_penetration_depth(WA, WB) + bias + tol, where
            inter = _core.reference_intersection(WA, WB)
            if inter["solid"]:
                I = inter["vertices"]
                assert (I @ n).max() - (I @ n).min() <= depth + tol, where
                # A penetrating point lies in the intersection polytope, or (below a sharp vertex
                # leaning sideways) midway between the two surfaces.
                for p, g in zip(m["points"], m["gaps"]):
                    if g <= 0 and distance_to_hull(p, I) > tol:
                        counts["midway_outside_intersection"] += 1
                        assert distance_to_surface(p, WA) <= -g / 2 + tol, where
                        assert distance_to_surface(p, WB) <= -g / 2 + tol, where
        assert_valid(m, alert)
        # Every point lies within half its gap of both shapes (midway between their surfaces).
        for p, g in zip(m["points"], m["gaps"]):
            assert distance_to_hull(p, WA) <= abs(g) / 2 + tol, where
            assert distance_to_hull(p, WB) <= abs(g) / 2 + tol, where
        # Swapping A and B negates the normal and keeps points and gaps.
        s = collide(vb, xb, qb, va, xa, qa, alert)
        assert np.allclose(s["normal"], -m["normal"], atol=1e-9), where
        pm, gm = sorted_points(m)
        ps, gs = sorted_points(s)
        assert pm.shape == ps.shape and np.allclose(pm, ps, atol=tol) and np.allclose(gm, gs, atol=tol), where
    print(counts)
    assert min(counts["beyond_alert"], counts["separated"], counts["overlapping"]) >= 30, counts


def test_face_plane_pretest_rejects_only_pairs_that_collide_rejects():
    """The World skips a pair before collide when separated_by_face_plane says so (docs/design.md,
    Cost of a step): it must never say so for a pair that collide gives a contact, and it must say
    so for pairs clearly beyond alert across a face plane."""
    rng = np.random.default_rng(20261215)
    alert = 0.05
    rejected = kept_contacts = 0
    for trial in range(200):
        generate = random_pair_approaching if trial % 2 else random_pair_along_closest_direction
        va, xa, qa, vb, xb, qb = generate(rng)
        xa, xb = np.asarray(xa, float), np.asarray(xb, float)
        # As generated (about touching), and B moved away by 1.5 alert along the line of centres.
        away = xb + 1.5 * alert * (xb - xa) / np.linalg.norm(xb - xa)
        for position in (xb, away):
            m = collide(va, xa, qa, vb, position, qb, alert)
            skipped = _core.separated_by_face_plane(va, xa, np.asarray(qa, float), vb, position,
                                                    np.asarray(qb, float), alert)
            assert not (skipped and m is not None), f"trial {trial}: the pre-test would drop a contact"
            rejected += skipped
            kept_contacts += m is not None
    assert rejected >= 20 and kept_contacts >= 20, (rejected, kept_contacts)
    # Unit boxes stacked with a gap across their faces: beyond alert by more than the round-off
    # margin (1e-12 of about 2.8 m here) rejected, at alert or within the margin kept.
    b = box()
    for gap, expected in [(alert * (1 + 1e-6), True), (alert, False), (alert * (1 + 1e-14), False), (0.0, False)]:
        got = _core.separated_by_face_plane(b, np.zeros(3), IDENTITY, b, np.array([0, 0, 1 + gap]), IDENTITY, alert)
        assert got == expected, gap


def test_flush_faces_tilted_by_round_off_keep_their_face_manifold():
    """Two stacked blocks whose faces are flush to round-off (tilts of 1e-10 rad, overlaps of
    1e-11 m, as in LMGC90's aqueduct): the manifold is the 4-corner face contact every time, not a
    one-point edge contact that an edge axis tilted by round-off would give (issue 11: such flips
    from step to step dropped loaded points and made the aqueduct creep; the old rule gave 50 of
    these 300 one point)."""
    rng = np.random.default_rng(1)
    box = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.3, 0.3) for z in (-0.25, 0.25)])

    def tiny_rotation():
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0, 1e-10)
        return np.array([np.cos(angle / 2), *(np.sin(angle / 2) * axis)])

    for _ in range(300):
        position_b = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1), 0.5 + rng.uniform(-2e-11, 0)])
        m = _core.collide(box, np.zeros(3), tiny_rotation(), box, position_b, tiny_rotation(), 0.01)
        assert m is not None and len(m["gaps"]) == 4
        assert abs(m["normal"][2]) > 1 - 1e-9
        assert np.all(np.abs(m["gaps"]) < 1e-9)
