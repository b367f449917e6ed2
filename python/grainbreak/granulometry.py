"""Fragment sizes, grain size distributions and Einav's breakage ratio (MODEL.md §7).

A size distribution is a pair ``(sizes, masses)`` of #F arrays: one size d > 0 and one mass
(or volume, for a uniform density: only mass fractions matter) per fragment. Logarithms are
natural; areas are in units of ln d (the ratio B_r does not depend on the base).
Conventions are documented in ``docs/grains.md``.
"""
from __future__ import annotations

import math
import numbers
from typing import NamedTuple

import numpy as np

from . import _core

# --- sizes ------------------------------------------------------------------------------------


def volume_equivalent_diameter(volumes):
    """Diameter of the sphere of the same volume, (6 V / pi)^(1/3), for volumes (any shape) > 0."""
    v = np.asarray(volumes, dtype=float)
    if not np.isfinite(v).all() or (v <= 0).any():
        raise ValueError("volumes must be finite and > 0")
    return np.cbrt(6.0 * v / np.pi)


def sieve_size(points, what="fragment"):
    """Sieve-like size of a fragment given its points (#P by 3, e.g. its subgrains' vertices).

    The points' convex hull is taken as a solid; along its principal axes of inertia the
    extents of the points are a >= b >= c, and the size is the intermediate extent b (the
    square mesh a particle can pass is governed by its two smaller dimensions). For shapes
    with two equal principal moments the axes in that plane are not unique (nor is b).
    ValueError naming `what` for coplanar or non-finite points.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{what}: points must be #P by 3, got shape {points.shape}")
    vertices, triangles = _core.convex_hull(points, what)
    _, centroid, inertia = _core.mass_properties(vertices, triangles)
    _, axes = np.linalg.eigh(inertia)
    extents = np.ptp((vertices - centroid) @ axes, axis=0)
    return float(np.sort(extents)[1])


def fragment_labels(n_subgrains, bonded_pairs):
    """Fragments: connected sets of subgrains joined by intact bonds.

    n_subgrains: #S. bonded_pairs: #B by 2 subgrain indices (one row per bond that still has
    an intact point; repeats are fine). Returns #S labels in 0..#F-1, numbered in the order of
    each fragment's smallest subgrain index.
    """
    if isinstance(n_subgrains, bool) or not isinstance(n_subgrains, numbers.Integral) or n_subgrains < 0:
        raise ValueError(f"n_subgrains must be an integer >= 0, got {n_subgrains!r}")
    pairs = np.asarray(bonded_pairs).reshape(-1, 2) if np.size(bonded_pairs) else np.zeros((0, 2), dtype=np.int64)
    if not np.issubdtype(pairs.dtype, np.integer):
        raise ValueError(f"bonded_pairs must be integer subgrain indices, got dtype {pairs.dtype}")
    bad = np.flatnonzero(((pairs < 0) | (pairs >= n_subgrains)).any(axis=1))
    if len(bad):
        raise ValueError(f"bonded_pairs: row {int(bad[0])} has a subgrain index outside [0, {n_subgrains})")
    parent = np.arange(n_subgrains)
    a, b = pairs[:, 0], pairs[:, 1]
    while True:  # hook both ends to the smaller root, then jump pointers to the roots
        ra, rb = parent[a], parent[b]
        if np.array_equal(ra, rb):
            break
        low = np.minimum(ra, rb)
        np.minimum.at(parent, ra, low)
        np.minimum.at(parent, rb, low)
        while True:
            jumped = parent[parent]
            if np.array_equal(jumped, parent):
                break
            parent = jumped
    return np.unique(parent, return_inverse=True)[1].reshape(-1)


def fragment_sizes(labels, volumes, *, masses=None, subgrain_points=None, measure="volume"):
    """Size and amount of each fragment from per-subgrain data.

    labels: #S fragment labels (fragment_labels). volumes: #S subgrain volumes.
    masses: optional #S subgrain masses (default: the volumes, i.e. uniform density).
    measure: "volume" (default): volume-equivalent diameter of the fragment's volume;
    "sieve": sieve_size of the fragment's points, which needs subgrain_points (#S arrays of
    points, e.g. #S by 4 by 3 tet vertices in current positions).
    Returns (sizes #F, amounts #F): amounts are the summed masses (or volumes).
    """
    labels = np.asarray(labels)
    volumes = np.asarray(volumes, dtype=float)
    if labels.ndim != 1 or volumes.shape != labels.shape or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError("labels and volumes must be #S arrays (integer labels)")
    if len(labels) == 0 or labels.min() < 0:
        raise ValueError("labels must be non-empty and >= 0")
    n = int(labels.max()) + 1
    if len(np.unique(labels)) != n:
        raise ValueError("labels must number the fragments 0..#F-1 without gaps")
    if not np.isfinite(volumes).all() or (volumes <= 0).any():
        raise ValueError("volumes must be finite and > 0")
    amounts = np.bincount(labels, volumes, minlength=n)
    if masses is not None:
        masses = np.asarray(masses, dtype=float)
        if masses.shape != labels.shape or not np.isfinite(masses).all() or (masses < 0).any():
            raise ValueError("masses must be a #S array of finite numbers >= 0")
        mass_amounts = np.bincount(labels, masses, minlength=n)
    else:
        mass_amounts = amounts
    if measure == "volume":
        return volume_equivalent_diameter(amounts), mass_amounts
    if measure != "sieve":
        raise ValueError(f"measure must be 'volume' or 'sieve', got {measure!r}")
    if subgrain_points is None or len(subgrain_points) != len(labels):
        raise ValueError("subgrain_points: measure='sieve' needs the points of each of the #S subgrains")
    order = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[order], np.arange(n))
    groups = np.split(order, starts[1:])
    sizes = np.array([sieve_size(np.concatenate([np.asarray(subgrain_points[i], float).reshape(-1, 3) for i in g]),
                                 f"fragment {f}") for f, g in enumerate(groups)])
    return sizes, mass_amounts


# --- distributions ----------------------------------------------------------------------------


def _distribution(dist, name):
    try:
        sizes, masses = dist
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (sizes, masses)") from None
    sizes = np.asarray(sizes, dtype=float).reshape(-1)
    masses = np.asarray(masses, dtype=float).reshape(-1)
    if sizes.shape != masses.shape or len(sizes) == 0:
        raise ValueError(f"{name}: sizes and masses must be non-empty arrays of one length, "
                         f"got {sizes.shape} and {masses.shape}")
    if not np.isfinite(sizes).all() or (sizes <= 0).any():
        raise ValueError(f"{name}: sizes must be finite and > 0")
    if not np.isfinite(masses).all() or (masses < 0).any() or masses.sum() <= 0:
        raise ValueError(f"{name}: masses must be finite, >= 0 and not all zero")
    return sizes, masses / masses.sum()


def passing_fraction(sizes, masses, d):
    """Grain size distribution F(d): mass fraction of fragments of size <= d, at d (any shape)."""
    sizes, fractions = _distribution((sizes, masses), "distribution")
    order = np.argsort(sizes)
    cumulative = np.r_[0.0, np.cumsum(fractions[order])]
    return cumulative[np.searchsorted(sizes[order], np.asarray(d, dtype=float), side="right")]


def grain_size_distribution(sizes, masses):
    """(d #U, F #U): the distinct sizes, increasing, and the mass fraction of fragments <= each."""
    sizes, fractions = _distribution((sizes, masses), "distribution")
    d, inverse = np.unique(sizes, return_inverse=True)
    return d, np.cumsum(np.bincount(inverse.reshape(-1), fractions, minlength=len(d)))


def mean_log_size(sizes, masses):
    """Mass-weighted mean log-size <ln d>."""
    sizes, fractions = _distribution((sizes, masses), "distribution")
    return float(fractions @ np.log(sizes))


def distribution_area(sizes, masses, d_min, d_max):
    """Area under F over ln d on [d_min, d_max], exactly (F is a step function):
    sum_i w_i (ln d_max - clip(ln d_i, ln d_min, ln d_max))."""
    d_min, d_max = _check_range(d_min, d_max)
    sizes, fractions = _distribution((sizes, masses), "distribution")
    lo, hi = math.log(d_min), math.log(d_max)
    return float(fractions @ (hi - np.clip(np.log(sizes), lo, hi)))


def fractal_area(fractal_dimension, d_min, d_max, d_largest=None):
    """Area over ln d on [d_min, d_max] under Einav's F(d) = (d / d_M)^(3 - D) (1 above d_M).

    d_largest: d_M, default d_max. fractal_dimension D < 3.
    """
    d_min, d_max = _check_range(d_min, d_max)
    D = fractal_dimension
    if isinstance(D, bool) or not isinstance(D, numbers.Real) or not math.isfinite(D) or D >= 3:
        raise ValueError(f"fractal_dimension must be a finite number < 3, got {D!r}")
    d_m = d_max if d_largest is None else _check_range(d_min, d_largest)[1]
    k = 3.0 - D
    top = min(d_max, d_m)
    # ((top/d_M)^k - (d_min/d_M)^k) / k, written without cancellation for k -> 0 (D -> 3).
    area = (math.expm1(k * math.log(top / d_m)) - math.expm1(k * math.log(d_min / d_m))) / k
    return float(area + max(0.0, math.log(d_max / d_m)))


def _check_range(d_min, d_max):
    for name, v in (("d_min", d_min), ("d_max", d_max)):
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    if not d_min < d_max:
        raise ValueError(f"d_min must be < d_max, got d_min={d_min!r}, d_max={d_max!r}")
    return float(d_min), float(d_max)


class BreakageRatio(NamedTuple):
    """Einav's B_r = B_t / B_p and its parts; d_min, d_max: the integration range used."""

    ratio: float
    total_breakage: float  # B_t: area between the current and the initial distribution
    breakage_potential: float  # B_p: area between the final (or fractal) and the initial one
    d_min: float
    d_max: float


def breakage_ratio(initial, current, final=None, *, fractal_dimension=None, d_largest=None, d_min=None,
                   d_max=None):
    """Einav's (2007) breakage ratio B_r = B_t / B_p from (sizes, masses) distributions.

    B_t = integral of F_current - F_initial, B_p = integral of F_final - F_initial, both over
    ln d on [d_min, d_max] (signed areas; they are the areas between the curves since breakage
    only moves mass to finer sizes). final: the distribution with every subgrain its own
    fragment (the paper's choice, default). fractal_dimension D: use Einav's fractal
    F(d) = (d / d_M)^(3 - D) instead (d_M = d_largest, default d_max).
    d_min default: the smallest size in final (the smallest subgrain); required if final is
    not given. d_max default: the largest initial size. The result states the range used.
    With these defaults and volume-equivalent sizes every size lies in [d_min, d_max], and then
    B_r equals log_size_breakage exactly.
    """
    s0, w0 = _distribution(initial, "initial")
    s1, w1 = _distribution(current, "current")
    if final is not None:
        sf, wf = _distribution(final, "final")
    elif fractal_dimension is None:
        raise ValueError("final: give the final distribution (every subgrain a fragment) or fractal_dimension")
    if d_min is None:
        if final is None:
            raise ValueError("d_min: required with fractal_dimension when no final distribution is given")
        d_min = float(sf.min())
    if d_max is None:
        d_max = float(s0.max())
    d_min, d_max = _check_range(d_min, d_max)
    a0 = distribution_area(s0, w0, d_min, d_max)
    b_t = distribution_area(s1, w1, d_min, d_max) - a0
    if fractal_dimension is not None:
        b_p = fractal_area(fractal_dimension, d_min, d_max, d_largest) - a0
    else:
        b_p = distribution_area(sf, wf, d_min, d_max) - a0
    if not b_p > 0:
        raise ValueError(f"the breakage potential B_p = {b_p:.6g} is not > 0 on [{d_min:.6g}, {d_max:.6g}]: "
                         "the final distribution is not finer than the initial one there")
    return BreakageRatio(b_t / b_p, b_t, b_p, d_min, d_max)


def log_size_breakage(initial, current, final):
    """Binning-free breakage (<ln d>_0 - <ln d>) / (<ln d>_0 - <ln d>_f), mass-weighted means.

    Equals breakage_ratio(initial, current, final).ratio exactly when all sizes lie in
    [d_min, d_max] (then each area is ln d_max - <ln d>).
    """
    m0 = mean_log_size(*_distribution(initial, "initial"))
    m1 = mean_log_size(*_distribution(current, "current"))
    mf = mean_log_size(*_distribution(final, "final"))
    if not m0 > mf:
        raise ValueError("final: its mean log-size is not below the initial one")
    return (m0 - m1) / (m0 - mf)


# --- smoothing --------------------------------------------------------------------------------


def running_median(values, window):
    """Centred running median over `window` steps (odd, >= 1) of values (#N, or #N by k along axis 0).

    Near the ends the window is truncated to the available steps (so ends are medians of fewer
    values; with an even count, the mean of the two middle ones).
    """
    if isinstance(window, bool) or not isinstance(window, numbers.Integral) or window < 1 or window % 2 == 0:
        raise ValueError(f"window must be an odd integer >= 1, got {window!r}")
    values = np.asarray(values, dtype=float)
    if values.ndim not in (1, 2) or len(values) == 0:
        raise ValueError(f"values must be #N or #N by k with #N > 0, got shape {values.shape}")
    if not np.isfinite(values).all():
        raise ValueError("values must be finite")
    half = window // 2
    pad = [(half, half)] + [(0, 0)] * (values.ndim - 1)
    padded = np.pad(values, pad, constant_values=np.nan)
    windows = np.lib.stride_tricks.sliding_window_view(padded, window, axis=0)
    return np.nanmedian(windows, axis=-1)
