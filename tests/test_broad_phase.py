import numpy as np

from grainbreak import _core


def brute_force(lo, hi):
    n = len(lo)
    pairs = set()
    for i in range(n):
        overlap = np.all((lo[i] <= hi[i + 1:]) & (lo[i + 1:] <= hi[i]), axis=1)
        for j in np.nonzero(overlap)[0]:
            pairs.add((i, i + 1 + j))
    return pairs


def test_pairs_match_brute_force_with_mixed_sizes():
    rng = np.random.default_rng(7)
    n = 600
    centers = rng.uniform(0, 10, (n, 3))
    half = rng.uniform(0.05, 0.4, (n, 3))
    # A few large boxes (walls, plates) that span many cells.
    half[:5] = [[6, 6, 0.2], [0.2, 6, 6], [6, 0.2, 6], [3, 3, 3], [10, 10, 10]]
    lo, hi = centers - half, centers + half
    found = [tuple(p) for p in _core.broad_phase_pairs(lo, hi)]
    assert len(found) == len(set(found)), "a pair was reported twice"
    assert all(i < j for i, j in found)
    assert set(found) == brute_force(lo, hi)


def test_touching_and_identical_boxes_are_reported_once():
    lo = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [5, 5, 5]], dtype=float)
    hi = np.array([[1, 1, 1], [2, 1, 1], [1, 1, 1], [6, 6, 6]], dtype=float)
    found = sorted(tuple(p) for p in _core.broad_phase_pairs(lo, hi))
    assert found == [(0, 1), (0, 2), (1, 2)]
