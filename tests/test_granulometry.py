"""Tests of fragment sizes, grain size distributions, Einav's breakage ratio and the running median."""
import math

import numpy as np
import pytest

from grainbreak.granulometry import (breakage_ratio, distribution_area, fractal_area, fragment_labels,
                                     fragment_sizes, grain_size_distribution, log_size_breakage, mean_log_size,
                                     passing_fraction, running_median, sieve_size, volume_equivalent_diameter)
from grainbreak.meshing import TetMesh

LN2 = math.log(2)


def rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def box_points(a, b, c):
    return np.array([[x, y, z] for x in (0, a) for y in (0, b) for z in (0, c)], float)


def test_volume_equivalent_diameter():
    assert volume_equivalent_diameter(np.pi / 6) == pytest.approx(1.0, rel=1e-15)
    r = np.array([0.5, 2.0, 3e-3])
    np.testing.assert_allclose(volume_equivalent_diameter(4 / 3 * np.pi * r ** 3), 2 * r, rtol=1e-15)
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="volumes"):
            volume_equivalent_diameter([1.0, bad])


def test_sieve_size_of_a_box_is_its_middle_dimension():
    for seed in range(5):
        p = box_points(3.0, 1.0, 2.0) @ rotation(seed).T + [5, -2, 7]
        assert sieve_size(p) == pytest.approx(2.0, rel=1e-12)
        inside = p.mean(axis=0) + 0.1 * np.random.default_rng(seed).normal(size=(20, 3))
        assert sieve_size(np.r_[p, inside]) == pytest.approx(2.0, rel=1e-12)
    with pytest.raises(ValueError, match="fragment 4.*coplanar"):
        sieve_size(box_points(1, 2, 3) * [1, 1, 0], "fragment 4")


def test_fragment_labels():
    labels = fragment_labels(7, [[5, 6], [1, 3], [3, 4], [4, 1], [6, 5]])
    np.testing.assert_array_equal(labels, [0, 1, 2, 1, 1, 3, 3])
    np.testing.assert_array_equal(fragment_labels(3, []), [0, 1, 2])
    # A long chain given in reverse order still ends in one fragment.
    n = 500
    chain = np.c_[np.arange(n - 1), np.arange(1, n)][::-1]
    np.testing.assert_array_equal(fragment_labels(n, chain), np.zeros(n))
    with pytest.raises(ValueError, match="row 1"):
        fragment_labels(3, [[0, 1], [1, 3]])
    with pytest.raises(ValueError, match="n_subgrains"):
        fragment_labels(-1, [])


def test_fragment_sizes_of_a_split_box():
    # Box 1 x 2 x 3 cut by the plane x = 0.5 into two boxes, each cut into 6 tets (Kuhn split).
    def kuhn(origin, dims):
        p = box_points(*dims) + origin
        tets = [[0, 4, 6, 7], [0, 4, 5, 7], [0, 1, 5, 7], [0, 1, 3, 7], [0, 2, 3, 7], [0, 2, 6, 7]]
        return p[np.array(tets)]

    corners = np.r_[kuhn([0, 0, 0], (0.5, 2, 3)), kuhn([0.5, 0, 0], (0.5, 2, 3))]  # 12 by 4 by 3
    points, inverse = np.unique(corners.reshape(-1, 3), axis=0, return_inverse=True)
    from grainbreak.meshing import orient_tets

    mesh = TetMesh(points, orient_tets(points, inverse.reshape(-1, 4)))
    assert mesh.volume == pytest.approx(6.0, rel=1e-14)
    whole = np.zeros(12, dtype=int)
    halves = np.repeat([0, 1], 6)
    sizes, amounts = fragment_sizes(whole, mesh.volumes)
    np.testing.assert_allclose(sizes, [(36 / np.pi) ** (1 / 3)], rtol=1e-14)
    np.testing.assert_allclose(amounts, [6.0], rtol=1e-14)
    sizes, amounts = fragment_sizes(whole, mesh.volumes, subgrain_points=mesh.points[mesh.tets], measure="sieve")
    assert sizes[0] == pytest.approx(2.0, rel=1e-12)
    sizes, amounts = fragment_sizes(halves, mesh.volumes, subgrain_points=mesh.points[mesh.tets], measure="sieve",
                                    masses=2.5 * mesh.volumes)
    np.testing.assert_allclose(sizes, [2.0, 2.0], rtol=1e-12)  # 0.5 x 2 x 3: middle extent 2
    np.testing.assert_allclose(amounts, [7.5, 7.5], rtol=1e-14)
    sizes, _ = fragment_sizes(halves, mesh.volumes)
    np.testing.assert_allclose(sizes, [(18 / np.pi) ** (1 / 3)] * 2, rtol=1e-14)
    with pytest.raises(ValueError, match="subgrain_points"):
        fragment_sizes(halves, mesh.volumes, measure="sieve")
    with pytest.raises(ValueError, match="measure"):
        fragment_sizes(halves, mesh.volumes, measure="mass")
    with pytest.raises(ValueError, match="without gaps"):
        fragment_sizes(halves * 2, mesh.volumes)


def test_passing_fraction_and_distribution():
    sizes = [3.0, 1.0, 2.0, 2.0]
    masses = [1.0, 2.0, 3.0, 4.0]
    np.testing.assert_allclose(passing_fraction(sizes, masses, [0.5, 1.0, 1.5, 2.0, 2.9, 3.0, 9.0]),
                               [0, 0.2, 0.2, 0.9, 0.9, 1.0, 1.0])
    d, F = grain_size_distribution(sizes, masses)
    np.testing.assert_array_equal(d, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(F, [0.2, 0.9, 1.0])
    assert mean_log_size(sizes, masses) == pytest.approx(0.1 * math.log(3) + 0.7 * LN2, rel=1e-15)
    with pytest.raises(ValueError, match="masses"):
        passing_fraction(sizes, [0, 0, 0, 0], 1.0)
    with pytest.raises(ValueError, match="sizes"):
        passing_fraction([1.0, -2.0], [1, 1], 1.0)
    with pytest.raises(ValueError, match="one length"):
        passing_fraction([1.0, 2.0], [1.0], 1.0)


def test_distribution_area_against_quadrature():
    rng = np.random.default_rng(1)
    sizes = np.exp(rng.uniform(-3, 0, 30))
    masses = rng.uniform(0.1, 1, 30)
    d_min, d_max = 0.1, 0.8  # some sizes fall outside
    area = distribution_area(sizes, masses, d_min, d_max)
    x = np.linspace(math.log(d_min), math.log(d_max), 2_000_001)
    mid = 0.5 * (x[1:] + x[:-1])
    quad = (passing_fraction(sizes, masses, np.exp(mid)) * np.diff(x)).sum()
    assert area == pytest.approx(quad, abs=2e-6)
    # Fractal F = (d/d_M)^(3-D): against quadrature, and with d_M inside the range.
    for D, d_m in ((2.5, None), (2.0, 0.5), (3 - 1e-9, None)):
        top = d_max if d_m is None else d_m
        F = np.minimum(np.exp(mid) / top, 1) ** (3 - D)
        assert fractal_area(D, d_min, d_max, d_m) == pytest.approx((F * np.diff(x)).sum(), rel=1e-9)


def test_two_grains_one_split_in_halves():
    # Two equal grains of size d0; one splits into two halves (size d0 / 2^(1/3)).
    # Final state: each grain is 4 equal subgrains (size d0 / 4^(1/3)).
    d0 = 0.04
    initial = ([d0, d0], [1.0, 1.0])
    current = ([d0, d0 / 2 ** (1 / 3), d0 / 2 ** (1 / 3)], [1.0, 0.5, 0.5])
    final = ([d0 / 4 ** (1 / 3)] * 8, [0.25] * 8)
    # By hand: F_current - F_initial = 1/2 on [d0 2^(-1/3), d0): B_t = (1/2)(ln 2)/3 = ln2/6;
    # F_final - F_initial = 1 on [d0 4^(-1/3), d0): B_p = 2 ln2 / 3; B_r = 1/4.
    result = breakage_ratio(initial, current, final)
    assert result.total_breakage == pytest.approx(LN2 / 6, rel=1e-14)
    assert result.breakage_potential == pytest.approx(2 * LN2 / 3, rel=1e-14)
    assert result.ratio == pytest.approx(0.25, rel=1e-14)
    assert result.d_min == pytest.approx(d0 / 4 ** (1 / 3), rel=1e-15) and result.d_max == d0
    assert log_size_breakage(initial, current, final) == pytest.approx(0.25, rel=1e-14)
    # Nothing broken / everything broken.
    assert breakage_ratio(initial, initial, final).ratio == 0
    assert breakage_ratio(initial, final, final).ratio == pytest.approx(1, rel=1e-15)


def test_area_formula_equals_log_identity_when_all_sizes_are_in_range():
    rng = np.random.default_rng(3)
    for _ in range(10):
        sub = rng.uniform(0.5, 2, 60)  # subgrain volumes
        grain = np.repeat(np.arange(6), 10)
        frag = grain * 3 + rng.integers(0, 3, 60)  # each grain broken into up to 3 fragments
        _, frag = np.unique(frag, return_inverse=True)
        initial = fragment_sizes(grain, sub)
        current = fragment_sizes(frag, sub)
        final = fragment_sizes(np.arange(60), sub)
        r = breakage_ratio(initial, current, final)
        assert r.ratio == pytest.approx(log_size_breakage(initial, current, final), rel=1e-12)
        assert r.d_min == final[0].min() and r.d_max == initial[0].max()
        assert 0 < r.ratio < 1


def test_area_formula_and_identity_differ_when_range_clips():
    d0 = 0.04
    initial = ([d0, d0], [1.0, 1.0])
    current = ([d0, d0 / 2 ** (1 / 3), d0 / 2 ** (1 / 3)], [1.0, 0.5, 0.5])
    final = ([d0 / 4 ** (1 / 3)] * 8, [0.25] * 8)
    # d_max below the halves' size: B_t = 0 while the identity still says 1/4.
    r = breakage_ratio(initial, current, final, d_max=0.03)
    assert r.total_breakage == 0 and r.ratio == 0
    # d_min above the halves' size (0.0317): F_current - F_initial = 1/2 and F_final - F_initial = 1
    # on all of [d_min, d0), so B_r = 1/2, twice the identity's 1/4.
    d_min = 0.035
    r = breakage_ratio(initial, current, final, d_min=d_min)
    assert r.breakage_potential == pytest.approx(math.log(d0 / d_min), rel=1e-14)
    assert r.total_breakage == pytest.approx(0.5 * math.log(d0 / d_min), rel=1e-14)
    assert r.ratio == pytest.approx(0.5, rel=1e-14)
    assert log_size_breakage(initial, current, final) == pytest.approx(0.25, rel=1e-14)


def test_fractal_reference():
    d0, d_min, D = 0.04, 0.004, 2.5
    initial = ([d0, d0], [1.0, 1.0])
    current = ([d0, d0 / 2 ** (1 / 3), d0 / 2 ** (1 / 3)], [1.0, 0.5, 0.5])
    # B_p = integral over [ln d_min, ln d0] of (d/d0)^(1/2) d ln d = 2 (1 - (d_min/d0)^(1/2)).
    r = breakage_ratio(initial, current, fractal_dimension=D, d_min=d_min)
    assert r.breakage_potential == pytest.approx(2 * (1 - math.sqrt(0.1)), rel=1e-14)
    assert r.ratio == pytest.approx((LN2 / 6) / (2 * (1 - math.sqrt(0.1))), rel=1e-14)
    with pytest.raises(ValueError, match="d_min"):
        breakage_ratio(initial, current, fractal_dimension=D)
    with pytest.raises(ValueError, match="fractal_dimension"):
        breakage_ratio(initial, current, fractal_dimension=3.0, d_min=d_min)
    with pytest.raises(ValueError, match="final"):
        breakage_ratio(initial, current)
    with pytest.raises(ValueError, match="d_min must be < d_max"):
        breakage_ratio(initial, current, fractal_dimension=D, d_min=0.05)
    with pytest.raises(ValueError, match="initial"):
        breakage_ratio(([d0], [1.0, 2.0]), current, fractal_dimension=D, d_min=d_min)


def test_running_median():
    y = [1.0, 100.0, 2.0, 3.0, 50.0, 4.0]
    np.testing.assert_allclose(running_median(y, 3), [50.5, 2, 3, 3, 4, 27])
    np.testing.assert_allclose(running_median(y, 1), y)
    # A linear signal is kept in the interior (median of a symmetric window = its centre);
    # isolated spikes on a piecewise-constant signal are removed exactly by a window of 5.
    t = np.arange(40.0)
    np.testing.assert_allclose(running_median(2 * t + 1, 5)[2:-2], (2 * t + 1)[2:-2])
    noisy = np.where(t < 20, 3.0, -1.0)
    noisy[[5, 13, 27, 31]] += [40, -70, 90, 1e6]
    smooth = running_median(noisy, 5)
    np.testing.assert_array_equal(smooth, np.where(t < 20, 3.0, -1.0))
    two = running_median(np.c_[noisy, -noisy], 5)
    np.testing.assert_allclose(two[:, 1], -smooth)
    for bad in (0, 4, 2.0, True):
        with pytest.raises(ValueError, match="window"):
            running_median(y, bad)
    with pytest.raises(ValueError, match="finite"):
        running_median([1.0, np.nan, 2.0], 3)
