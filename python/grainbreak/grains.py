"""Random convex polyhedral grains (paper §2): vertices in vertical half-planes, then the hull.

All functions are free functions over numpy arrays. Shapes are written ``#V by 3`` (rows are
points). The conventions that the paper leaves open are fixed here and explained in
``docs/grains.md``:

* Input size is ``max_size`` = 2 r_max, the paper's "maximum grain dimension" (4 cm in its
  experiments). Elongation ``e = r_max / r_min >= 1``; 2 r_min is the smallest dimension.
* The long axis is vertical (z). The top and bottom vertices are at (0, 0, +-r_max), so the
  vertical extent is exactly ``max_size`` and, as every vertex lies within r_max of the centre,
  ``max_size`` is the grain's diameter.
* Half-planes are bounded by the z axis and placed at regular azimuths
  theta_k = theta_0 + 2 pi k / N_hp with one random offset theta_0 per grain.
* In each half-plane the N_v vertices get polar angles stratified over (0, pi): vertex j is in
  the j-th of N_v equal strata, uniformly random within the central ``angle_jitter`` fraction
  of it (1: anywhere in the stratum; 0: at its centre).
* ``radius_law="spheroid"`` (default): vertex (r_min sin(phi) cos(theta), r_min sin(phi)
  sin(theta), r_max cos(phi)), i.e. on the spheroid of semi-axes r_min, r_min, r_max, so its
  distance from the centre is between r_min and r_max as the paper says, the grain is inscribed
  in that spheroid (horizontal extents <= 2 r_min), and every generated point is a hull vertex.
  ``radius_law="uniform"``: the literal reading, direction (phi, theta) and a distance drawn
  uniformly in [r_min, r_max]; elongation then only roughens the grain, it does not orient it,
  and some points can fall inside the hull (they are dropped).
"""
from __future__ import annotations

import math
import numbers

import numpy as np

from . import _core

RADIUS_LAWS = ("spheroid", "uniform")


def _check_positive(name, value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _check_int(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_settings(max_size, elongation, n_half_planes, n_per_half_plane, radius_law, angle_jitter):
    max_size = _check_positive("max_size", max_size)
    if (isinstance(elongation, bool) or not isinstance(elongation, numbers.Real)
            or not math.isfinite(elongation) or elongation < 1):
        raise ValueError(f"elongation must be a finite number >= 1 (r_max / r_min), got {elongation!r}")
    n_half_planes = _check_int("n_half_planes", n_half_planes, 3)
    n_per_half_plane = _check_int("n_per_half_plane", n_per_half_plane, 1)
    if radius_law not in RADIUS_LAWS:
        raise ValueError(f"radius_law must be one of {RADIUS_LAWS}, got {radius_law!r}")
    if (isinstance(angle_jitter, bool) or not isinstance(angle_jitter, numbers.Real)
            or not 0 <= angle_jitter <= 1):
        raise ValueError(f"angle_jitter must be a number in [0, 1], got {angle_jitter!r}")
    return max_size, float(elongation), n_half_planes, n_per_half_plane, float(angle_jitter)


def polyhedron_points(max_size, elongation=1.0, n_half_planes=4, n_per_half_plane=2, *,
                      n_grains=None, seed=None, radius_law="spheroid", angle_jitter=0.8):
    """Generated points of random grains, before the hull (vectorised over grains).

    max_size: largest grain dimension 2 r_max (> 0). elongation: r_max / r_min (>= 1).
    n_half_planes: N_hp (>= 3; regular azimuths, so 2 would be one flat plane).
    n_per_half_plane: N_v (>= 1). seed: int, numpy.random.Generator or None.
    radius_law: "spheroid" (default) or "uniform", see the module docstring.
    angle_jitter: in [0, 1], default 0.8: randomness of the polar angles within their strata.

    Returns #V by 3 with #V = 2 + N_hp * N_v (n_grains=None), or n_grains by #V by 3.
    Row order: top, bottom, then half-plane 0 (polar angle increasing), half-plane 1, ...
    """
    max_size, elongation, n_hp, n_v, jitter = _check_settings(
        max_size, elongation, n_half_planes, n_per_half_plane, radius_law, angle_jitter)
    single = n_grains is None
    n = 1 if single else _check_int("n_grains", n_grains, 0)
    rng = np.random.default_rng(seed)
    r_max = 0.5 * max_size
    r_min = r_max / elongation

    theta0 = rng.uniform(0.0, 2 * np.pi, size=(n, 1))
    theta = theta0 + 2 * np.pi * np.arange(n_hp) / n_hp  # n by N_hp
    u = rng.uniform(0.0, 1.0, size=(n, n_hp, n_v))
    phi = np.pi * (np.arange(n_v) + 0.5 + jitter * (u - 0.5)) / n_v  # n by N_hp by N_v
    sin_phi, cos_phi = np.sin(phi), np.cos(phi)
    cos_t, sin_t = np.cos(theta)[:, :, None], np.sin(theta)[:, :, None]
    if radius_law == "spheroid":
        x, y, z = r_min * sin_phi * cos_t, r_min * sin_phi * sin_t, r_max * cos_phi
    else:
        r = rng.uniform(r_min, r_max, size=(n, n_hp, n_v))
        x, y, z = r * sin_phi * cos_t, r * sin_phi * sin_t, r * cos_phi
    side = np.stack([x, y, z], axis=-1).reshape(n, n_hp * n_v, 3)
    poles = np.zeros((n, 2, 3))
    poles[:, 0, 2], poles[:, 1, 2] = r_max, -r_max
    points = np.concatenate([poles, side], axis=1)
    return points[0] if single else points


def diameter(points):
    """Largest distance between two of the points (#P by 3): a grain's size, whatever its orientation."""
    p = np.asarray(points, dtype=float)
    return float(np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=2).max()))


def hull_vertices(points, what="polyhedron"):
    """The rows of points (#P by 3) that are vertices of their convex hull, in input order.

    Points strictly inside the hull or inside a hull face are dropped. ValueError naming
    `what` for degenerate input (fewer than 4 points, coplanar, non-finite).
    """
    points = np.ascontiguousarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{what}: points must be #P by 3, got shape {points.shape}")
    vertices, _ = _core.convex_hull(points, what)
    # CGAL returns hull vertices with the input's exact coordinates.
    on_hull = (points[:, None, :] == vertices[None, :, :]).all(axis=2).any(axis=1)
    return points[on_hull]


def random_polyhedron(max_size, elongation=1.0, n_half_planes=4, n_per_half_plane=2, *,
                      seed=None, radius_law="spheroid", angle_jitter=0.8):
    """One random grain (paper §2): its hull vertices, #V by 3, #V <= 2 + N_hp * N_v.

    Settings as in polyhedron_points. With the default spheroid law #V = 2 + N_hp * N_v.
    The same seed gives the same grain.
    """
    points = polyhedron_points(max_size, elongation, n_half_planes, n_per_half_plane, seed=seed,
                               radius_law=radius_law, angle_jitter=angle_jitter)
    return hull_vertices(points, "random polyhedron")


def random_polyhedra(n_grains, max_size, elongation=1.0, n_half_planes=4, n_per_half_plane=2, *,
                     seed=None, radius_law="spheroid", angle_jitter=0.8):
    """n_grains random grains with the same settings: a list of #V_i by 3 hull vertices.

    Points are drawn for all grains at once (grain i differs from random_polyhedron(seed=s)).
    """
    points = polyhedron_points(max_size, elongation, n_half_planes, n_per_half_plane, n_grains=n_grains,
                               seed=seed, radius_law=radius_law, angle_jitter=angle_jitter)
    return [hull_vertices(p, f"random polyhedron {i}") for i, p in enumerate(points)]


def half_plane_layouts(n_vertices):
    """All (N_hp, N_v) with N_hp >= 3, N_v >= 1 and 2 + N_hp * N_v == n_vertices."""
    n_vertices = _check_int("n_vertices", n_vertices, 5)
    m = n_vertices - 2
    return [(n_hp, m // n_hp) for n_hp in range(3, m + 1) if m % n_hp == 0]


def oedometer_grains(n_grains, max_size=0.04, elongation=1.0, vertex_range=(8, 14), *, seed=None,
                     angle_jitter=0.8):
    """The paper's oedometer population (§4): a list of n_grains hull vertex arrays (#V_i by 3).

    Each grain's vertex count is uniform in vertex_range (inclusive, default 8..14); its layout
    (N_hp, N_v) is uniform among half_plane_layouts(count) (counts 9 and 13 only allow N_v = 1).
    Default max size 4 cm, elongation 1 (vertices on the sphere), spheroid law.
    Grains are in the generation frame (long axis z); orient them when placing.
    """
    n_grains = _check_int("n_grains", n_grains, 0)
    try:
        lo, hi = (int(vertex_range[0]), int(vertex_range[1]))
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"vertex_range must be a pair of integers, got {vertex_range!r}") from None
    if len(vertex_range) != 2 or lo < 5 or hi < lo:
        raise ValueError(f"vertex_range must be (low, high) with 5 <= low <= high, got {vertex_range!r}")
    rng = np.random.default_rng(seed)
    counts = rng.integers(lo, hi + 1, size=n_grains)
    layouts = {}
    for c in np.unique(counts):
        layouts[int(c)] = half_plane_layouts(int(c))  # never empty: (count - 2, 1) always fits
    choice = [layouts[int(c)][rng.integers(len(layouts[int(c)]))] for c in counts]
    grains = [None] * n_grains
    for layout in sorted(set(choice)):
        idx = [i for i, ch in enumerate(choice) if ch == layout]
        points = polyhedron_points(max_size, elongation, layout[0], layout[1], n_grains=len(idx), seed=rng,
                                   angle_jitter=angle_jitter)
        for i, p in zip(idx, points):
            grains[i] = hull_vertices(p, f"oedometer grain {i}")
    return grains
